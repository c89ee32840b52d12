//! Issue 5's measurement: FastDepth with tract, ms per face and for all six faces at the face
//! size the pipeline uses, and the total wall time of the pipeline at 1024×512.
//! `benches/ort_fastdepth.py` times onnxruntime on the same model and thread count.
//!
//! Run: `cargo bench --bench inference` (needs `rpg360 setup` first); one thread, or
//! `RPG360_BENCH_THREADS=N` for tract's matrix products (and the solver) on rayon's pool of N.

#[cfg(all(not(target_arch = "wasm32"), feature = "onnx"))]
mod native {
    use std::time::Instant;

    use rpg360::geometry::faces_from_erp_colour;
    use rpg360::model::{resolve_spec, DepthModel, Manifest, ModelFacts};
    use rpg360::optim::{Method, RefineParams};
    use rpg360::pipeline::run_pipeline;

    pub fn main() {
        // Threads for the model (and the pipeline's solver): RPG360_BENCH_THREADS, default 1.
        let threads: usize = std::env::var("RPG360_BENCH_THREADS").ok().and_then(|v| v.parse().ok()).unwrap_or(1);
        rayon::ThreadPoolBuilder::new().num_threads(threads).build_global().ok();
        let dir = std::env::var("RPG360_MODEL_DIR")
            .unwrap_or_else(|_| format!("{}/.cache/rpg360/models", std::env::var("HOME").unwrap_or_default()));
        let bytes = std::fs::read(format!("{dir}/fastdepth.onnx")).expect("run `rpg360 setup` first");
        let pano = image::open(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/assets/panoramas/da2_a0.png"))
            .expect("panorama")
            .to_rgb8();
        let pano = image::imageops::resize(&pano, 1024, 512, image::imageops::FilterType::Triangle);
        let rgb = rpg360::Image {
            width: 1024,
            height: 512,
            pixels: pano.pixels().map(|p| p.0.map(|c| c as f32 / 255.0)).collect(),
        };
        println!("{threads} thread(s)\n\n| face size | model input | load ms | ms / face (median of 5 × 6) | ms for 6 faces |");
        println!("|---|---|---|---|---|");
        for face in [224usize, 256] {
            let (spec, sha) = resolve_spec(&bytes, &Manifest::bundled(), &ModelFacts::default()).unwrap();
            let t = Instant::now();
            let model = DepthModel::load(&bytes, spec, sha, face).unwrap();
            let load_ms = t.elapsed().as_secs_f64() * 1e3;
            let faces = faces_from_erp_colour(&rgb, face).unwrap();
            let mut per_face = Vec::new();
            for _ in 0..5 {
                for f in &faces {
                    let t = Instant::now();
                    model.predict_face(f).unwrap();
                    per_face.push(t.elapsed().as_secs_f64() * 1e3);
                }
            }
            per_face.sort_by(f64::total_cmp);
            let median = per_face[per_face.len() / 2];
            println!("| {face} | {:?} | {load_ms:.0} | {median:.1} | {:.0} |", model.input_size(), 6.0 * median);
        }
        // The pipeline at 1024×512 (face 256), on the same threads as above.
        let (spec, sha) = resolve_spec(&bytes, &Manifest::bundled(), &ModelFacts::default()).unwrap();
        let model = DepthModel::load(&bytes, spec, sha, 256).unwrap();
        let t = Instant::now();
        let out = run_pipeline(&rgb, &model, 256, Method::Rpg360, &RefineParams::default(), &mut |_| {}).unwrap();
        println!(
            "\npipeline at 1024×512 (face 256, rpg360, {threads} thread(s)): total {:.1} s, of which model {:.2} s",
            t.elapsed().as_secs_f64(),
            out.inference_seconds
        );
    }
}

fn main() {
    #[cfg(all(not(target_arch = "wasm32"), feature = "onnx"))]
    native::main();
}
