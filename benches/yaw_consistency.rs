//! Self-consistency on real panoramas, which needs no ground truth (issues 12 and 15): the same
//! panorama turned about the vertical axis must give the same depth once turned back. For each
//! bundled panorama and each yaw, FastDepth runs on the turned panorama's faces, each method
//! merges/refines them, the result is rolled back, median-scaled onto the unturned run's result
//! (metric scale is not what is compared) and the median relative difference |s·a − b| / b over
//! the panorama is printed, per method. Also the median seam jump of each method at yaw 0.
//!
//! Run: `cargo bench --bench yaw_consistency` (needs `rpg360 setup` first: FastDepth).
//! Environment: RPG360_BENCH_WIDTH=512 (working width), RPG360_BENCH_YAWS=45,90 (degrees; each a
//! whole number of pixel columns), RPG360_BENCH_PANOS=da2_a0,da2_a3,da2_b0 (tests/assets/panoramas).

#[cfg(all(not(target_arch = "wasm32"), feature = "onnx"))]
mod native {
    use std::fmt::Write as _;

    use rpg360::io::decode_panorama_working;
    use rpg360::model::{resolve_spec, DepthModel, Manifest, ModelFacts};
    use rpg360::optim::{refine, Method, RefineParams};
    use rpg360::pipeline::run_pipeline;
    use rpg360::Image;

    /// The image turned by `shift` columns: column u of the result is column u + shift of `img`.
    fn roll<T: Copy>(img: &Image<T>, shift: usize) -> Image<T> {
        let w = img.width;
        Image::from_fn(w, img.height, |u, v| *img.at((u + shift) % w, v))
    }

    /// Median of |s·a − b| / b over pixels where both are positive, s the median of b / a.
    fn median_rel_difference(a: &[f32], b: &[f32]) -> f64 {
        let ok: Vec<(f64, f64)> = a
            .iter()
            .zip(b)
            .filter(|(x, y)| **x > 0.0 && **y > 0.0 && x.is_finite() && y.is_finite())
            .map(|(&x, &y)| (x as f64, y as f64))
            .collect();
        let median = |mut v: Vec<f64>| -> f64 {
            let mid = v.len() / 2;
            *v.select_nth_unstable_by(mid, f64::total_cmp).1
        };
        let s = median(ok.iter().map(|(x, y)| y / x).collect());
        median(ok.iter().map(|(x, y)| (s * x - y).abs() / y).collect())
    }

    /// Median |ln D_i − ln D_j| over 4-neighbours i, j on different faces (as `rpg360 run`
    /// reports it).
    fn median_seam_jump(depth: &Image<f32>, face: &Image<u8>) -> Option<f64> {
        let (w, h) = (depth.width, depth.height);
        let (d, f) = (&depth.pixels, &face.pixels);
        let mut v = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                for j in std::iter::once(y * w + (x + 1) % w).chain((y + 1 < h).then_some(i + w)) {
                    if f[i] != f[j] && d[i] > 0.0 && d[j] > 0.0 {
                        v.push((d[i].ln() - d[j].ln()).abs() as f64);
                    }
                }
            }
        }
        let mid = v.len() / 2;
        (!v.is_empty()).then(|| *v.select_nth_unstable_by(mid, f64::total_cmp).1)
    }

    pub fn main() {
        let width: usize = std::env::var("RPG360_BENCH_WIDTH").ok().and_then(|s| s.parse().ok()).unwrap_or(512);
        let yaws: Vec<usize> = std::env::var("RPG360_BENCH_YAWS")
            .unwrap_or_else(|_| "45,90".into())
            .split(',')
            .filter_map(|s| s.trim().parse().ok())
            .collect();
        let panos: Vec<String> = std::env::var("RPG360_BENCH_PANOS")
            .unwrap_or_else(|_| "da2_a0,da2_a3,da2_b0".into())
            .split(',')
            .map(|s| s.trim().to_string())
            .collect();
        let dir = std::env::var("RPG360_MODEL_DIR")
            .unwrap_or_else(|_| format!("{}/.cache/rpg360/models", std::env::var("HOME").unwrap_or_default()));
        let bytes = std::fs::read(format!("{dir}/fastdepth.onnx")).expect("run `rpg360 setup` first");
        let face = width / 4;
        let (spec, sha) = resolve_spec(&bytes, &Manifest::bundled(), &ModelFacts::default()).expect("spec");
        let model = DepthModel::load(&bytes, spec, sha, face).expect("FastDepth");
        let params = RefineParams::default();
        let methods = [Method::Naive, Method::Seam, Method::Rpg360];
        let mut md = String::new();
        let _ = writeln!(
            md,
            "# Yaw self-consistency, FastDepth, {width}×{} (face {face}): median relative difference after turning back and median scaling\n",
            width / 2
        );
        let _ = writeln!(md, "| panorama | yaw | naive | seam | rpg360 |");
        let _ = writeln!(md, "|---|---|---|---|---|");
        let mut jumps = String::new();
        let _ = writeln!(jumps, "\n| panorama | seam jump naive | seam | rpg360 |\n|---|---|---|---|");
        let mut sums = vec![[0.0f64; 3]; yaws.len()];
        for name in &panos {
            let path = format!("{}/tests/assets/panoramas/{name}.png", env!("CARGO_MANIFEST_DIR"));
            let file = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
            let rgb = decode_panorama_working(&file, width).expect("panorama").working;
            assert_eq!(rgb.width, width, "{name}: narrower than {width}");
            // Faces once per yaw, every method on the same faces.
            let run = |img: &Image<[f32; 3]>| -> Vec<rpg360::optim::RefineResult> {
                let out = run_pipeline(img, &model, face, Method::Naive, &params, &mut |_| {}).expect("pipeline");
                methods.iter().map(|&m| refine(img, &out.faces, m, &params, &mut |_| {}).expect("refine")).collect()
            };
            let base = run(&rgb);
            let j: Vec<f64> =
                base.iter().map(|r| median_seam_jump(&r.radial_depth_m, &r.face_index).unwrap_or(f64::NAN)).collect();
            let _ = writeln!(jumps, "| {name} | {:.3} | {:.3} | {:.3} |", j[0], j[1], j[2]);
            for (k, &yaw) in yaws.iter().enumerate() {
                assert_eq!(yaw * width % 360, 0, "yaw {yaw}° is not a whole number of columns at {width}");
                let shift = yaw * width / 360;
                let turned = run(&roll(&rgb, shift));
                let mut row = Vec::new();
                for (m, (t, b)) in turned.iter().zip(&base).enumerate() {
                    // Turned back: column u of the original is column u − shift of the turned one.
                    let back = roll(&t.radial_depth_m, width - shift);
                    let d = median_rel_difference(&back.pixels, &b.radial_depth_m.pixels);
                    sums[k][m] += d;
                    row.push(d);
                }
                let _ = writeln!(md, "| {name} | {yaw}° | {:.4} | {:.4} | {:.4} |", row[0], row[1], row[2]);
                eprintln!("{name} {yaw}°: naive {:.4} seam {:.4} rpg360 {:.4}", row[0], row[1], row[2]);
            }
        }
        let n = panos.len() as f64;
        for (k, &yaw) in yaws.iter().enumerate() {
            let s = sums[k];
            let _ = writeln!(md, "| **mean** | {yaw}° | {:.4} | {:.4} | {:.4} |", s[0] / n, s[1] / n, s[2] / n);
        }
        md.push_str(&jumps);
        print!("{md}");
        let _ = std::fs::create_dir_all("out/bench");
        let _ = std::fs::write("out/bench/yaw_consistency.md", &md);
    }
}

fn main() {
    #[cfg(all(not(target_arch = "wasm32"), feature = "onnx"))]
    native::main();
}
