//! Issue 15 on synthetic rooms: one, two and three cubemaps, each view with its own simulated
//! model (its faces get their own errors, as a real model's do), scored on Chamfer, F@0.1 and
//! IoU@0.1 against the ground truth. Prints a markdown table (also `out/bench/views.md`) and the
//! time per view count.
//!
//! Run: `cargo bench --bench views`.
//! Environment: RPG360_BENCH_WIDTHS=512, RPG360_BENCH_ROOMS=4, RPG360_BENCH_VIEWS=1,2,3,
//! RPG360_BENCH_FACES=normals,depth (also relative, disparity), RPG360_BENCH_ERRORS=default,correlated (`all`).

#[cfg(not(target_arch = "wasm32"))]
mod native {
    use std::fmt::Write as _;

    use rpg360::geometry::{CubeFace, CubeView, ErpGrid};
    use rpg360::metrics::{evaluate_depth, mean_metrics, DepthMetrics, EvalOptions};
    use rpg360::optim::affine::{faces_to_metric, FaceKind};
    use rpg360::optim::views::ViewFaces;
    use rpg360::optim::{cpu::CpuSolver, refine_views_with, FacePredictions, Method, RefineParams};
    use rpg360::progress::run_ready;
    use rpg360::synth::{faces_of_kind, simulate_model, ModelErrors, RoomScene};

    fn env_list(name: &str, default: &str) -> Vec<String> {
        std::env::var(name).unwrap_or_else(|_| default.into()).split(',').map(|s| s.trim().to_string()).collect()
    }

    pub fn main() {
        let widths: Vec<usize> = env_list("RPG360_BENCH_WIDTHS", "512").iter().filter_map(|s| s.parse().ok()).collect();
        let rooms: u64 = std::env::var("RPG360_BENCH_ROOMS").ok().and_then(|s| s.parse().ok()).unwrap_or(4);
        let views_list: Vec<usize> =
            env_list("RPG360_BENCH_VIEWS", "1,2,3").iter().filter_map(|s| s.parse().ok()).collect();
        let kinds = env_list("RPG360_BENCH_FACES", "normals,depth");
        let errors: Vec<String> = match std::env::var("RPG360_BENCH_ERRORS").as_deref() {
            Ok("all") => ModelErrors::PRESETS.iter().map(|s| s.to_string()).collect(),
            _ => env_list("RPG360_BENCH_ERRORS", "default,correlated"),
        };
        let opts = EvalOptions::default();
        let mut md = String::new();
        let _ = writeln!(md, "# Several cubemaps on synthetic rooms ({rooms} rooms; each view's faces with their own simulated errors; metrics after median alignment, τ = 0.1 m)\n");
        let _ = writeln!(
            md,
            "| size | errors | faces | views | seam Chamfer | F | IoU | rpg360 Chamfer | F | IoU | rpg360 s / room |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|");
        for &w in &widths {
            let grid = ErpGrid::from_width(w).expect("width");
            let cam = CubeFace::new(w / 4).expect("face");
            for error_name in &errors {
                let model = ModelErrors::preset(error_name).unwrap_or_else(|| panic!("unknown errors {error_name}"));
                for kind in &kinds {
                    let (with_normals, face_kind) = match kind.as_str() {
                        "normals" => (true, FaceKind::Metric),
                        "depth" => (false, FaceKind::Metric),
                        "relative" => (false, FaceKind::Relative),
                        "disparity" => (false, FaceKind::Disparity),
                        other => panic!("RPG360_BENCH_FACES: {other} (use normals, depth, relative or disparity)"),
                    };
                    for &views in &views_list {
                        let cube_views = CubeView::set(views).expect("views");
                        let params = RefineParams { views, ..RefineParams::default() };
                        let mut per: [Vec<DepthMetrics>; 2] = [Vec::new(), Vec::new()];
                        let mut secs = 0.0;
                        for seed in 0..rooms {
                            let scene = RoomScene::random(seed);
                            let gt = scene.render_erp(grid);
                            // View 0 keeps the seed of the one-view run: views = 1 is the same problem.
                            let preds: Vec<FacePredictions> = cube_views
                                .iter()
                                .enumerate()
                                .map(|(v, view)| {
                                    let sim = simulate_model(
                                        &scene.render_faces_in_view(cam, view),
                                        &model,
                                        seed + 1000 * v as u64,
                                    );
                                    // Relative and disparity faces: each view's faces get their own
                                    // affine distortion, and their own per-face affine alignment.
                                    let (raw, _) = faces_of_kind(&sim.z_depth_m, face_kind, seed + 1000 * v as u64);
                                    let camera_height = -scene.room_min.y;
                                    let (z_depth_m, fit) =
                                        faces_to_metric(raw, face_kind, Some(camera_height)).expect("affine");
                                    FacePredictions {
                                        z_depth_m,
                                        normals_cam: with_normals.then_some(sim.normals_cam),
                                        per_face_affine: fit.is_some(),
                                    }
                                })
                                .collect();
                            let vf = ViewFaces::pair(&cube_views, &preds);
                            for (k, method) in [Method::Seam, Method::Rpg360].into_iter().enumerate() {
                                let t = std::time::Instant::now();
                                let r = run_ready(refine_views_with(
                                    &CpuSolver,
                                    &gt.rgb,
                                    &vf,
                                    method,
                                    &params,
                                    &mut |_| {},
                                ))
                                .expect("ready")
                                .expect("refine");
                                if method == Method::Rpg360 {
                                    secs += t.elapsed().as_secs_f64();
                                }
                                let m = evaluate_depth(&r.radial_depth_m, &gt.radial_depth_m, &opts).expect("eval");
                                eprintln!("{w} {error_name} {kind} views {views} room {seed} {method}: Chamfer {:.4} F {:.2} IoU {:.2}", m.chamfer, m.f_score, m.iou);
                                per[k].push(m);
                            }
                        }
                        let [s, r] = [&per[0], &per[1]].map(|v| mean_metrics(v).expect("rooms"));
                        let _ = writeln!(
                            md,
                            "| {w}×{} | {error_name} | {kind} | {views} | {:.4} | {:.2} | {:.2} | {:.4} | {:.2} | {:.2} | {:.2} |",
                            w / 2,
                            s.chamfer,
                            s.f_score,
                            s.iou,
                            r.chamfer,
                            r.f_score,
                            r.iou,
                            secs / rooms as f64
                        );
                    }
                }
            }
        }
        print!("{md}");
        let _ = std::fs::create_dir_all("out/bench");
        let _ = std::fs::write("out/bench/views.md", &md);
    }
}

fn main() {
    #[cfg(not(target_arch = "wasm32"))]
    native::main();
}
