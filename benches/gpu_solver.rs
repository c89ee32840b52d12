//! Issue 4's measurement: the full RPG360 schedule (300/150/30 iterations, three levels) on the
//! GPU solver vs the CPU solver, natively, at 1024×512 and 2048×1024 (a synthetic room with
//! simulated model errors). Prints per level the time per iteration and the total, and the
//! per-pixel agreement of the two results. On lavapipe the "GPU" is the same CPU cores, so the
//! ratio there only proves the path works; on a real GPU it is the speed-up.
//!
//! Run: `cargo bench --bench gpu_solver`; RPG360_BENCH_WIDTHS=1024 for one size.

#[cfg(all(not(target_arch = "wasm32"), feature = "gpu"))]
mod native {
    use rpg360::backend::{BackendChoice, SolverBackend};
    use rpg360::geometry::{CubeFace, ErpGrid};
    use rpg360::optim::{refine_with, FacePredictions, Method, RefineParams, RefineResult};
    use rpg360::synth::{simulate_model, ModelErrors, RoomScene};

    fn solve_seconds(r: &RefineResult) -> f64 {
        r.levels.iter().map(|l| l.seconds).sum()
    }

    pub fn main() {
        let widths: Vec<usize> = std::env::var("RPG360_BENCH_WIDTHS")
            .ok()
            .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
            .unwrap_or_else(|| vec![1024, 2048]);
        let gpu = match pollster::block_on(SolverBackend::select(BackendChoice::Gpu)) {
            Ok(g) => g,
            Err(e) => {
                println!("no GPU solver here: {e}");
                return;
            }
        };
        let cpu = SolverBackend::cpu("bench");
        let params = RefineParams::default();
        println!("GPU adapter: {}", gpu.gpu_adapter().unwrap_or("?"));
        println!("CPU: {} rayon threads\n", rayon::current_num_threads());
        println!("| size | backend | level 0 ms/it | level 1 ms/it | level 2 ms/it | solve s | prepare s |");
        println!("|---|---|---|---|---|---|---|");
        for w in widths {
            let scene = RoomScene::random(1);
            let rgb = scene.render_erp(ErpGrid::from_width(w).expect("width")).rgb;
            let sim =
                simulate_model(&scene.render_faces(CubeFace::new(w / 4).expect("face")), &ModelErrors::default(), 1);
            let preds = FacePredictions {
                z_depth_m: sim.z_depth_m,
                normals_cam: Some(sim.normals_cam),
                per_face_affine: false,
            };
            let mut results = Vec::new();
            for (name, backend) in [("cpu", &cpu), ("gpu", &gpu)] {
                let r = match pollster::block_on(refine_with(
                    backend,
                    &rgb,
                    &preds,
                    Method::Rpg360,
                    &params,
                    &mut |_| {},
                )) {
                    Ok(r) => r,
                    Err(e) => {
                        println!("| {w}×{} | {name} | — | — | — | — | {e} |", w / 2);
                        continue;
                    }
                };
                let per_it: Vec<String> =
                    r.levels.iter().map(|l| format!("{:.2}", 1e3 * l.seconds / l.iterations.max(1) as f64)).collect();
                println!(
                    "| {w}×{} | {name} ({}) | {} | {:.2} | {:.2} |",
                    w / 2,
                    r.backend,
                    per_it.join(" | "),
                    solve_seconds(&r),
                    r.prepare_seconds
                );
                results.push(r);
            }
            let [a, b] = &results[..] else { continue };
            if b.backend != rpg360::optim::Backend::WebGpu {
                println!("  (the GPU did not run: {})", b.backend_reason);
                continue;
            }
            let mut rel: Vec<f32> =
                a.radial_depth_m.pixels.iter().zip(&b.radial_depth_m.pixels).map(|(x, y)| (x - y).abs() / x).collect();
            rel.sort_by(f32::total_cmp);
            println!(
                "  {w}: GPU/CPU solve time {:.2}×; per-pixel |ΔD|/D median {:.1e}, p99 {:.1e}",
                solve_seconds(b) / solve_seconds(a),
                rel[rel.len() / 2],
                rel[rel.len() * 99 / 100]
            );
        }
    }
}

fn main() {
    #[cfg(all(not(target_arch = "wasm32"), feature = "gpu"))]
    native::main();
}
