//! Small dense numerics shared by the alignments: Gaussian elimination and the median.

/// Solves A x = b by Gaussian elimination with partial pivoting (small n); a pivot below 1e-300
/// leaves its unknown at 0.
pub fn solve_dense(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
    let n = b.len();
    for col in 0..n {
        let piv = (col..n).max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs())).unwrap_or(col);
        a.swap(col, piv);
        b.swap(col, piv);
        let d = a[col][col];
        if d.abs() < 1e-300 {
            continue;
        }
        for r in col + 1..n {
            let f = a[r][col] / d;
            for c in col..n {
                a[r][c] -= f * a[col][c];
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = b[r] - (r + 1..n).map(|c| a[r][c] * x[c]).sum::<f64>();
        x[r] = if a[r][r].abs() > 1e-300 { s / a[r][r] } else { 0.0 };
    }
    x
}

/// The median (the upper one for an even count; 0 for none), reordering `v`.
pub fn median<T: Copy + Default>(v: &mut [T], cmp: impl Fn(&T, &T) -> std::cmp::Ordering) -> T {
    if v.is_empty() {
        return T::default();
    }
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, cmp).1
}
