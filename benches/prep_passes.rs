//! Issue 14's microbenchmark of the solver's preparation at 1024×512 (the part of the "full
//! schedule" before the first level): the merge of the faces (`prepare`), the normals and
//! confidence of faces without model normals (the plane fits), and the three neighbour graphs
//! (`Problem::new`), each repeated. Prints the minimum and median ms of each: the minimum is what
//! the code costs, the median how noisy the machine was. Compare builds on the same machine.
//!
//! Run: `cargo bench --bench prep_passes` (RPG360_BENCH_WIDTH=1024; RPG360_BENCH_REPS=5).

#[cfg(not(target_arch = "wasm32"))]
fn main() {
    use std::time::Instant;

    use rpg360::geometry::{CubeFace, ErpGrid};
    use rpg360::optim::prepare::{derive_normals_without_model, prepare, Problem};
    use rpg360::optim::{FacePredictions, Method, RefineParams};
    use rpg360::synth::{simulate_model, ModelErrors, RoomScene};

    let w: usize = std::env::var("RPG360_BENCH_WIDTH").ok().and_then(|s| s.parse().ok()).unwrap_or(1024);
    let reps: usize = std::env::var("RPG360_BENCH_REPS").ok().and_then(|s| s.parse().ok()).unwrap_or(5).max(1);
    let params = RefineParams::default();
    let scene = RoomScene::random(1);
    let rgb = scene.render_erp(ErpGrid::from_width(w).expect("width")).rgb;
    let sim = simulate_model(&scene.render_faces(CubeFace::new(w / 4).expect("face")), &ModelErrors::default(), 1);
    // Without model normals, as FastDepth and most downloaded models: the plane fits run.
    let preds = FacePredictions { z_depth_m: sim.z_depth_m, normals_cam: None, per_face_affine: false };
    let scales = [1.0; 6];
    let mut times: [Vec<f64>; 3] = Default::default();
    for _ in 0..reps {
        let t = Instant::now();
        let mut prepared = prepare(&rgb, &preds, &params, Method::Rpg360).expect("prepare");
        times[0].push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        derive_normals_without_model(&mut prepared, &scales, &params);
        times[1].push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let problem = Problem::new(prepared, &scales, &params).expect("problem");
        times[2].push(t.elapsed().as_secs_f64());
        std::hint::black_box(problem);
    }
    println!("CPU: {} rayon threads, {w}×{}, {reps} repetitions\n", rayon::current_num_threads(), w / 2);
    println!("| pass | min ms | median ms |");
    println!("|---|---|---|");
    for (name, t) in ["prepare (merge, levels)", "normals without a model (plane fits)", "graphs (Problem::new)"]
        .iter()
        .zip(&mut times)
    {
        t.sort_by(f64::total_cmp);
        println!("| {name} | {:.1} | {:.1} |", 1e3 * t[0], 1e3 * t[t.len() / 2]);
    }
}

#[cfg(target_arch = "wasm32")]
fn main() {}
