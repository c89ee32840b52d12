//! Issue 14's microbenchmark of the CPU solver's hot loop: one loss-and-gradient evaluation (the
//! edge pass and the per-pixel end) per level of a 1024×512 synthetic room, repeated, and the
//! whole CPU solve once. Prints the minimum and median ms per evaluation: the minimum is what
//! the code costs, the median how noisy the machine was. Compare builds on the same machine.
//!
//! Run: `cargo bench --bench solver_passes` (RPG360_BENCH_WIDTHS=512,1024; RPG360_BENCH_REPS=20).

#[cfg(not(target_arch = "wasm32"))]
fn main() {
    use std::time::Instant;

    use glam::Vec3;
    use rpg360::geometry::{CubeFace, ErpGrid};
    use rpg360::optim::cpu::CpuSolver;
    use rpg360::optim::loss::{loss_and_gradient, Gradient};
    use rpg360::optim::prepare::{prepare, Problem};
    use rpg360::optim::{FacePredictions, Method, RefineParams};
    use rpg360::synth::{simulate_model, ModelErrors, RoomScene};

    let widths: Vec<usize> = std::env::var("RPG360_BENCH_WIDTHS")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![1024]);
    let reps: usize = std::env::var("RPG360_BENCH_REPS").ok().and_then(|s| s.parse().ok()).unwrap_or(20);
    let params = RefineParams::default();
    println!("CPU: {} rayon threads, {reps} evaluations per level\n", rayon::current_num_threads());
    println!("| size | level | pixels | min ms/eval | median ms/eval | solve s |");
    println!("|---|---|---|---|---|---|");
    for w in widths {
        let scene = RoomScene::random(1);
        let rgb = scene.render_erp(ErpGrid::from_width(w).expect("width")).rgb;
        let sim = simulate_model(&scene.render_faces(CubeFace::new(w / 4).expect("face")), &ModelErrors::default(), 1);
        let preds =
            FacePredictions { z_depth_m: sim.z_depth_m, normals_cam: Some(sim.normals_cam), per_face_affine: false };
        let prepared = prepare(&rgb, &preds, &params, Method::Rpg360).expect("prepare");
        let problem = Problem::new(prepared, &[1.0; 6], &params).expect("problem");
        let t = Instant::now();
        CpuSolver.solve_sync(&problem, [1.0; 6], &params, &mut |_| {}).expect("solve");
        let solve_s = t.elapsed().as_secs_f64();
        for l in 0..problem.prepared().levels.len() {
            let (level, graph) = problem.level(l);
            let n = level.len();
            let depth: Vec<f32> = (0..n).map(|i| level.depth_bar[i] * (1.0 + 0.01 * ((i % 7) as f32 - 3.0))).collect();
            let normal: Vec<Vec3> = level.normal_bar.clone();
            let mut grad = Gradient::zeros(n);
            let mut ms: Vec<f64> = (0..reps.max(1))
                .map(|_| {
                    let t = Instant::now();
                    let parts = loss_and_gradient(level, graph, &depth, &normal, &[1.0; 6], &params, &mut grad);
                    std::hint::black_box(parts);
                    1e3 * t.elapsed().as_secs_f64()
                })
                .collect();
            ms.sort_by(f64::total_cmp);
            println!(
                "| {w}×{} | {l} | {n} | {:.2} | {:.2} | {} |",
                w / 2,
                ms[0],
                ms[ms.len() / 2],
                if l == 0 { format!("{solve_s:.2}") } else { String::new() }
            );
        }
    }
}

#[cfg(target_arch = "wasm32")]
fn main() {}
