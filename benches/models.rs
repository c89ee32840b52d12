//! Issue 13's measurement: each model family at full size (the architecture of the public export,
//! random weights, from `scripts/models/make_models.py full`), ms per face at the model's native
//! input size with tract, and the process's peak memory. Each family runs in a child process of
//! its own so that its peak RSS is its own. One thread by default
//! (`model::set_inference_threads(1)`); `RPG360_TRACT_THREADS=2` runs tract's matrix products on
//! a pool of two threads, `RPG360_TRACT_THREADS=0` on rayon's global pool (the native default).
//! `benches/ort_models.py` times onnxruntime on the same files.
//!
//! Run: `cargo bench --bench models` with the exports in $RPG360_FULL_MODELS_DIR (default
//! ~/.cache/rpg360/models/full); families whose file is absent are skipped with a message.

#[cfg(all(not(target_arch = "wasm32"), feature = "onnx"))]
mod native {
    use std::path::PathBuf;
    use std::time::Instant;

    use rpg360::model::{DepthModel, Manifest, ModelSpec};

    /// (file, manifest entry, face size that gives the native input).
    const FAMILIES: [(&str, &str, usize); 3] = [
        ("depth-anything-v2.onnx", "depth-anything-v2-small", 518),
        ("midas-v21-small.onnx", "midas-v21-small", 256),
        ("metric3d-like.onnx", "metric3d-v2-small", 616),
    ];
    const CHILD: &str = "RPG360_BENCH_MODELS_ONE";

    fn dir() -> PathBuf {
        std::env::var_os("RPG360_FULL_MODELS_DIR").map(PathBuf::from).unwrap_or_else(|| {
            PathBuf::from(std::env::var_os("HOME").unwrap_or_default()).join(".cache/rpg360/models/full")
        })
    }

    /// Threads of tract's matrix products: `RPG360_TRACT_THREADS` (default 1; 0: rayon's pool).
    fn threads() -> usize {
        std::env::var("RPG360_TRACT_THREADS").ok().and_then(|v| v.parse().ok()).unwrap_or(1)
    }

    fn peak_rss_mib() -> f64 {
        let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
        let kib = status
            .lines()
            .find_map(|l| l.strip_prefix("VmHWM:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
            .unwrap_or(f64::NAN);
        kib / 1024.0
    }

    /// One family in this process: prints a table row.
    fn one(file: &str, id: &str, face: usize) {
        let threads = threads();
        rpg360::model::set_inference_threads(threads).expect("an inference thread pool");
        let bytes = std::fs::read(dir().join(file)).expect("model file");
        let spec = ModelSpec::from_entry(Manifest::bundled().by_id(id).expect("manifest entry"));
        let t = Instant::now();
        let model = DepthModel::load(&bytes, spec, "bench".into(), face).expect("loads");
        let load_ms = t.elapsed().as_secs_f64() * 1e3;
        let [h, w] = model.input_size();
        // A deterministic, image-like normalised input.
        let input: Vec<f32> = (0..3 * h * w).map(|k| ((k * 7919) % 1000) as f32 / 500.0 - 1.0).collect();
        model.run_nchw(input.clone()).expect("runs"); // warm-up
        let runs = if h * w > 300_000 { 3 } else { 5 };
        let mut ms: Vec<f64> = (0..runs)
            .map(|_| {
                let t = Instant::now();
                model.run_nchw(input.clone()).expect("runs");
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        ms.sort_by(f64::total_cmp);
        println!(
            "| {id} | {h}×{w} | {threads} | {load_ms:.0} | {:.0} | {:.0} | {:.0} |",
            ms[ms.len() / 2],
            ms[0],
            peak_rss_mib()
        );
    }

    pub fn main() {
        if let Ok(k) = std::env::var(CHILD) {
            let (file, id, face) = FAMILIES[k.parse::<usize>().unwrap_or(0)];
            one(file, id, face);
            return;
        }
        let exe = std::env::current_exe().expect("own path");
        println!("tract, full-size exports in {} (random weights)\n", dir().display());
        println!("| family (manifest id) | input | threads | load ms | ms / face (median) | best | peak RSS MiB |");
        println!("|---|---|---|---|---|---|---|");
        for (k, (file, id, _)) in FAMILIES.iter().enumerate() {
            if !dir().join(file).exists() {
                println!("| {id} | — | — | — | skipped: {file} absent (scripts/models/make_models.py full) | | |");
                continue;
            }
            let out = std::process::Command::new(&exe).env(CHILD, k.to_string()).output().expect("child bench");
            print!("{}", String::from_utf8_lossy(&out.stdout));
            if !out.status.success() {
                println!("| {id} | failed: {} |", String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or(""));
            }
        }
    }
}

fn main() {
    #[cfg(all(not(target_arch = "wasm32"), feature = "onnx"))]
    native::main();
}
