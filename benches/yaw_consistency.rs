//! Self-consistency on real panoramas, which needs no ground truth (issues 12 and 15): the same
//! panorama turned about the vertical axis must give the same depth once turned back. For each
//! bundled panorama and each yaw, FastDepth runs on the turned panorama's faces, each method
//! merges/refines them, the result is rolled back, median-scaled onto the unturned run's result
//! (metric scale is not what is compared) and the median relative difference |s·a − b| / b over
//! the panorama is printed, per method. Also the median seam jump of each method at yaw 0.
//!
//! Issue 15: every row is run for each number of cubemaps (`views`), and the time per view count
//! is printed.
//!
//! Run: `cargo bench --bench yaw_consistency` (needs `rpg360 setup` first: FastDepth).
//! Environment: RPG360_BENCH_WIDTH=512 (working width), RPG360_BENCH_YAWS=45,90 (degrees; each a
//! whole number of pixel columns, e.g. 22.5 at 512), RPG360_BENCH_PANOS=da2_a0,da2_a3,da2_b0
//! (tests/assets/panoramas), RPG360_BENCH_VIEWS=1,2,3.

#[cfg(all(not(target_arch = "wasm32"), feature = "onnx"))]
mod native {
    use std::fmt::Write as _;

    use rpg360::geometry::CubeView;
    use rpg360::io::decode_panorama_working;
    use rpg360::model::{resolve_spec, DepthModel, Manifest, ModelFacts};
    use rpg360::optim::views::ViewFaces;
    use rpg360::optim::{cpu::CpuSolver, refine_views_with, Method, RefineParams};
    use rpg360::pipeline::run_pipeline;
    use rpg360::progress::run_ready;
    use rpg360::Image;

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

    fn list<T: std::str::FromStr>(name: &str, default: &str) -> Vec<T> {
        std::env::var(name)
            .unwrap_or_else(|_| default.into())
            .split(',')
            .filter_map(|s| s.trim().parse().ok())
            .collect()
    }

    pub fn main() {
        let width: usize = std::env::var("RPG360_BENCH_WIDTH").ok().and_then(|s| s.parse().ok()).unwrap_or(512);
        let yaws: Vec<f64> = list("RPG360_BENCH_YAWS", "45,90");
        let views_list: Vec<usize> = list("RPG360_BENCH_VIEWS", "1,2,3");
        let panos: Vec<String> = list("RPG360_BENCH_PANOS", "da2_a0,da2_a3,da2_b0");
        let dir = std::env::var("RPG360_MODEL_DIR")
            .unwrap_or_else(|_| format!("{}/.cache/rpg360/models", std::env::var("HOME").unwrap_or_default()));
        let bytes = std::fs::read(format!("{dir}/fastdepth.onnx")).expect("run `rpg360 setup` first");
        let face = width / 4;
        let (spec, sha) = resolve_spec(&bytes, &Manifest::bundled(), &ModelFacts::default()).expect("spec");
        let model = DepthModel::load(&bytes, spec, sha, face).expect("FastDepth");
        let methods = [Method::Naive, Method::Seam, Method::Rpg360];
        let mut md = String::new();
        let _ = writeln!(
            md,
            "# Yaw self-consistency, FastDepth, {width}×{} (face {face}): median relative difference after turning back and median scaling\n",
            width / 2
        );
        let _ = writeln!(md, "| panorama | views | yaw | naive | seam | rpg360 |");
        let _ = writeln!(md, "|---|---|---|---|---|---|");
        let mut jumps = String::new();
        let _ = writeln!(jumps, "\n| panorama | views | seam jump naive | seam | rpg360 |\n|---|---|---|---|---|");
        let mut times = String::new();
        let _ = writeln!(times, "\n| views | seconds per run (model + naive + seam + rpg360), mean |\n|---|---|");
        let mut sums = vec![vec![[0.0f64; 3]; yaws.len()]; views_list.len()];
        let mut seconds = vec![(0.0f64, 0usize); views_list.len()];
        for name in &panos {
            let path = format!("{}/tests/assets/panoramas/{name}.png", env!("CARGO_MANIFEST_DIR"));
            let file = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
            let rgb = decode_panorama_working(&file, width).expect("panorama").working;
            assert_eq!(rgb.width, width, "{name}: narrower than {width}");
            for (vi, &views) in views_list.iter().enumerate() {
                let params = RefineParams { views, ..RefineParams::default() };
                let cube_views = CubeView::set(views).expect("views");
                // Faces once per yaw, every method on the same faces.
                let mut run = |img: &Image<[f32; 3]>| -> Vec<rpg360::optim::RefineResult> {
                    let t = std::time::Instant::now();
                    let out = run_pipeline(img, &model, face, Method::Naive, &params, &mut |_| {}).expect("pipeline");
                    let all: Vec<_> = std::iter::once(&out.faces).chain(&out.more_views).collect();
                    let vf = ViewFaces::pair(&cube_views, all);
                    let r = methods
                        .iter()
                        .map(|&m| {
                            run_ready(refine_views_with(&CpuSolver, img, &vf, m, &params, &mut |_| {}))
                                .expect("ready")
                                .expect("refine")
                        })
                        .collect();
                    seconds[vi].0 += t.elapsed().as_secs_f64();
                    seconds[vi].1 += 1;
                    r
                };
                let base = run(&rgb);
                let j: Vec<f64> = base
                    .iter()
                    .map(|r| median_seam_jump(&r.radial_depth_m, &r.face_index).unwrap_or(f64::NAN))
                    .collect();
                let _ = writeln!(jumps, "| {name} | {views} | {:.3} | {:.3} | {:.3} |", j[0], j[1], j[2]);
                for (k, &yaw) in yaws.iter().enumerate() {
                    let cols = yaw * width as f64 / 360.0;
                    assert!(
                        (cols - cols.round()).abs() < 1e-9,
                        "yaw {yaw}° is not a whole number of columns at {width}"
                    );
                    let shift = cols.round() as usize;
                    let turned = run(&rgb.roll_columns(shift));
                    let mut row = Vec::new();
                    for (m, (t, b)) in turned.iter().zip(&base).enumerate() {
                        // Turned back: column u of the original is column u − shift of the turned one.
                        let back = t.radial_depth_m.roll_columns(width - shift);
                        let d = rpg360::metrics::median_scaled_rel_difference(&back.pixels, &b.radial_depth_m.pixels)
                            .expect("no pixel with depth in both");
                        sums[vi][k][m] += d;
                        row.push(d);
                    }
                    let _ =
                        writeln!(md, "| {name} | {views} | {yaw}° | {:.4} | {:.4} | {:.4} |", row[0], row[1], row[2]);
                    eprintln!(
                        "{name} views {views} {yaw}°: naive {:.4} seam {:.4} rpg360 {:.4}",
                        row[0], row[1], row[2]
                    );
                }
            }
        }
        let n = panos.len() as f64;
        for (vi, &views) in views_list.iter().enumerate() {
            for (k, &yaw) in yaws.iter().enumerate() {
                let s = sums[vi][k];
                let _ = writeln!(
                    md,
                    "| **mean** | {views} | {yaw}° | {:.4} | {:.4} | {:.4} |",
                    s[0] / n,
                    s[1] / n,
                    s[2] / n
                );
            }
            let (t, c) = seconds[vi];
            let _ = writeln!(times, "| {views} | {:.2} |", t / c.max(1) as f64);
        }
        md.push_str(&jumps);
        md.push_str(&times);
        print!("{md}");
        let _ = std::fs::create_dir_all("out/bench");
        let _ = std::fs::write("out/bench/yaw_consistency.md", &md);
    }
}

fn main() {
    #[cfg(all(not(target_arch = "wasm32"), feature = "onnx"))]
    native::main();
}
