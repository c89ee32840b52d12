//! Robust seam alignment of the six face scales λ_c (METHOD.md §3, first trap).
//!
//! Every pair of 4-neighbouring ERP pixels (columns wrapping) that comes from two different faces
//! gives one equation s_a − s_b = ln D̄_j − ln D̄_i in s = ln λ. The six s are the weighted least
//! squares solution, started from the per-seam medians and then iteratively reweighted with a
//! Cauchy weight whose scale comes from the residuals' MAD, so pairs that straddle a depth edge
//! (large residuals) stop counting. The gauge is fixed by Σ s = 0 (geometric mean of λ = 1), or
//! by a camera height when the caller gives one.

use glam::Vec3;

/// One seam equation: faces (a, b) and r = ln D̄_i − ln D̄_j for pixel i on a, j on b.
#[derive(Clone, Copy, Debug)]
pub struct SeamPair {
    /// Face of pixel i.
    pub a: u8,
    /// Face of pixel j.
    pub b: u8,
    /// ln D̄_i − ln D̄_j.
    pub log_ratio: f32,
}

/// Collects the seam pairs of a merged depth map. For each pair of 4-neighbours i | j across a
/// seam, both sides extrapolate linearly to the seam midpoint (from i−1, i on one face and j,
/// j+1 on the other), so a slanted surface does not bias the ratio by its depth gradient.
pub fn seam_pairs(depth: &[f32], face: &[u8], valid: &[bool], width: usize, height: usize) -> Vec<SeamPair> {
    let mut out = Vec::new();
    let at = |u: usize, v: usize| v * width + u;
    let mut push = |before: usize, i: usize, j: usize, after: usize| {
        let (a, b) = (face[i], face[j]);
        if a == b || face[before] != a || face[after] != b || !(valid[before] && valid[i] && valid[j] && valid[after]) {
            return;
        }
        let est_a = 1.5 * depth[i] - 0.5 * depth[before];
        let est_b = 1.5 * depth[j] - 0.5 * depth[after];
        if est_a > 0.0 && est_b > 0.0 {
            out.push(SeamPair { a, b, log_ratio: est_a.ln() - est_b.ln() });
        }
    };
    for v in 0..height {
        for u in 0..width {
            let (l, r, rr) = ((u + width - 1) % width, (u + 1) % width, (u + 2) % width);
            push(at(l, v), at(u, v), at(r, v), at(rr, v));
            if v >= 1 && v + 2 < height {
                push(at(u, v - 1), at(u, v), at(u, v + 1), at(u, v + 2));
            }
        }
    }
    out
}

/// One equation of a joint alignment over several cubemaps (issue 15): s_a − s_b = −r for faces
/// a, b of any views (index 6·view + face), with a weight.
#[derive(Clone, Copy, Debug)]
pub struct WeightedPair {
    /// Face of the first sample.
    pub a: u8,
    /// Face of the second sample.
    pub b: u8,
    /// ln D̄ of the first sample − ln D̄ of the second.
    pub log_ratio: f32,
    /// Weight (1 for a seam pair).
    pub weight: f32,
}

impl From<&SeamPair> for WeightedPair {
    fn from(p: &SeamPair) -> Self {
        Self { a: p.a, b: p.b, log_ratio: p.log_ratio, weight: 1.0 }
    }
}

/// Weighted least squares of s_a − s_b = −r over `n` faces with Σ s = 0.
fn weighted_solve(pairs: &[(u8, u8, f64, f64)], n: usize) -> Vec<f64> {
    let mut a = vec![vec![0.0; n]; n];
    let mut b = vec![0.0; n];
    for &(fa, fb, r, w) in pairs {
        let (fa, fb) = (fa as usize, fb as usize);
        a[fa][fa] += w;
        a[fb][fb] += w;
        a[fa][fb] -= w;
        a[fb][fa] -= w;
        b[fa] -= w * r;
        b[fb] += w * r;
    }
    let total: f64 = pairs.iter().map(|p| p.3).sum::<f64>().max(1.0);
    for (r, row) in a.iter_mut().enumerate() {
        for x in row.iter_mut() {
            *x += total * 1e-3; // gauge Σ s = 0 (added as a penalty on (Σ s)²)
        }
        row[r] += total * 1e-9; // a face without seams keeps s = 0
    }
    // The system is SPD after the gauge row.
    let mut s = super::linalg::solve_dense(a, b);
    let mean = s.iter().sum::<f64>() / n as f64;
    s.iter_mut().for_each(|x| *x -= mean);
    s
}

fn median(v: &mut [f64]) -> f64 {
    super::linalg::median(v, f64::total_cmp)
}

/// The six λ_c from seam pairs, geometric mean 1.
pub fn fit_scales(pairs: &[SeamPair]) -> [f32; 6] {
    let weighted: Vec<WeightedPair> = pairs.iter().map(WeightedPair::from).collect();
    let s = fit_scales_weighted(&weighted, 6);
    std::array::from_fn(|c| s[c])
}

/// The λ of `n` faces (several cubemaps' faces together) from weighted pairs, geometric mean 1:
/// seeded with one equation per face pair (its median ratio, weighted by its total weight), then
/// iteratively reweighted with a Cauchy weight on the MAD scale. Faces that no pair reaches keep
/// λ = 1 relative to the gauge.
pub fn fit_scales_weighted(pairs: &[WeightedPair], n: usize) -> Vec<f32> {
    if pairs.is_empty() || n == 0 {
        return vec![1.0; n];
    }
    let pairs: Vec<&WeightedPair> = pairs.iter().filter(|p| (p.a as usize) < n && (p.b as usize) < n).collect();
    // Start: one equation per seam (face pair) with its median ratio, weighted by its count.
    let mut per_seam: std::collections::BTreeMap<(u8, u8), (Vec<f64>, f64)> = Default::default();
    for p in &pairs {
        let (key, r) = if p.a < p.b { ((p.a, p.b), p.log_ratio as f64) } else { ((p.b, p.a), -p.log_ratio as f64) };
        let e = per_seam.entry(key).or_default();
        e.0.push(r);
        e.1 += p.weight as f64;
    }
    let seeds: Vec<(u8, u8, f64, f64)> = per_seam.iter_mut().map(|(&(a, b), (rs, w))| (a, b, median(rs), *w)).collect();
    let mut s = weighted_solve(&seeds, n);

    // IRLS with Cauchy weights on all pairs.
    for _ in 0..30 {
        let residual = |p: &WeightedPair| s[p.a as usize] - s[p.b as usize] + p.log_ratio as f64;
        let mut abs_res: Vec<f64> = pairs.iter().map(|p| residual(p).abs()).collect();
        let mad = median(&mut abs_res);
        let c = (2.385 * 1.4826 * mad).max(0.005);
        let weighted: Vec<(u8, u8, f64, f64)> = pairs
            .iter()
            .map(|p| {
                let e = residual(p) / c;
                (p.a, p.b, p.log_ratio as f64, p.weight as f64 / (1.0 + e * e))
            })
            .collect();
        let next = weighted_solve(&weighted, n);
        let change = next.iter().zip(&s).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        s = next;
        if change < 1e-7 {
            break;
        }
    }
    s.iter().map(|x| x.exp() as f32).collect()
}

/// Rescales λ so that the floor seen by the down face (−y) lies `camera_height_m` below the
/// camera (median over its valid pixels). Leaves λ unchanged when the floor face has no valid pixel.
pub fn anchor_to_camera_height(
    scales: &mut [f32; 6],
    camera_height_m: f32,
    depth: &[f32],
    dirs: &[Vec3],
    face: &[u8],
    valid: &[bool],
) {
    let mut heights: Vec<f64> = (0..depth.len())
        .filter(|&i| valid[i] && face[i] == 3 && dirs[i].y < -0.9)
        .map(|i| (-(depth[i] * scales[3]) * dirs[i].y) as f64)
        .collect();
    if heights.is_empty() {
        return;
    }
    let h = median(&mut heights);
    if h > 0.0 {
        let k = (camera_height_m as f64 / h) as f32;
        scales.iter_mut().for_each(|s| *s *= k);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CubeFace, ErpFaceMap, ErpGrid};
    use crate::synth::RoomScene;

    #[test]
    fn recovers_pure_scale_errors_exactly() {
        let grid = ErpGrid::new(256, 128).unwrap();
        let scene = RoomScene::random(1);
        let mut faces = scene.render_faces(CubeFace::new(64).unwrap()).z_depth_m;
        let truth = [1.3f32, 0.7, 1.1, 0.9, 1.5, 0.8];
        for (c, f) in faces.iter_mut().enumerate() {
            f.pixels.iter_mut().for_each(|z| *z *= truth[c]);
        }
        let map = ErpFaceMap::new(grid, 64).unwrap();
        let d = map.radial_depth_from_faces(&faces).unwrap();
        let fi = map.face_index();
        let valid = vec![true; grid.len()];
        let pairs = seam_pairs(&d.pixels, &fi.pixels, &valid, 256, 128);
        let lambda = fit_scales(&pairs);
        // λ_c · truth_c should be one constant (the gauge): compare ratios.
        let k: Vec<f32> = (0..6).map(|c| lambda[c] * truth[c]).collect();
        for c in 0..6 {
            assert!((k[c] / k[0] - 1.0).abs() < 0.01, "face {c}: {:?}", k);
        }
        let geo: f32 = lambda.iter().map(|l| l.ln()).sum::<f32>();
        assert!(geo.abs() < 1e-4);
    }
}
