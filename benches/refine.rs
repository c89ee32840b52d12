//! Issue 3's measurement: naive vs seam vs rpg360 on synthetic rooms with simulated perspective
//! model errors (per-face scale U[0.6, 1.6], ±5 % smooth warp, 2 % pixel noise, 3° normal noise).
//! Prints a markdown table (and writes it to `out/bench/refine.md`), plus wall time per level.
//!
//! Run: `cargo bench --bench refine` (all: 8 rooms at 512×256 and 1024×512, faces with model
//! normals and depth only, the default error model).
//! Environment: RPG360_BENCH_WIDTHS=512,1024  RPG360_BENCH_ROOMS=8  (fewer for a quick look),
//! RPG360_BENCH_FACES=normals,depth,relative,disparity (faces with model normals, depth-only
//! faces, and affine-invariant relative-depth / disparity faces without normals),
//! RPG360_BENCH_ERRORS=default,noisy,smooth,offset,correlated (`ModelErrors::preset`; `all`),
//! RPG360_BENCH_ONE_THREAD=1 (one rayon thread).

#[cfg(not(target_arch = "wasm32"))]
mod native {
    use std::fmt::Write as _;

    use rpg360::geometry::{CubeFace, ErpGrid};
    use rpg360::metrics::{evaluate_depth, mean_metrics, DepthMetrics, EvalOptions};
    use rpg360::optim::affine::{faces_to_metric, FaceKind};
    use rpg360::optim::{refine, FacePredictions, Method, RefineParams};
    use rpg360::synth::{faces_of_kind, simulate_model, ModelErrors, RoomScene};

    fn env_list(name: &str, default: &[usize]) -> Vec<usize> {
        std::env::var(name)
            .ok()
            .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
            .unwrap_or_else(|| default.to_vec())
    }

    fn peak_rss_mb() -> Option<f64> {
        let status = std::fs::read_to_string("/proc/self/status").ok()?;
        let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
        let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kb / 1024.0)
    }

    pub fn main() {
        if std::env::var("RPG360_BENCH_ONE_THREAD").is_ok() {
            rayon::ThreadPoolBuilder::new().num_threads(1).build_global().ok();
        }
        let widths = env_list("RPG360_BENCH_WIDTHS", &[512, 1024]);
        let rooms = env_list("RPG360_BENCH_ROOMS", &[8])[0];
        let faces_kinds: Vec<String> = std::env::var("RPG360_BENCH_FACES")
            .unwrap_or_else(|_| "normals,depth".into())
            .split(',')
            .map(|s| s.trim().to_string())
            .collect();
        let error_names: Vec<String> = match std::env::var("RPG360_BENCH_ERRORS").as_deref() {
            Ok("all") => ModelErrors::PRESETS.iter().map(|s| s.to_string()).collect(),
            Ok(list) => list.split(',').map(|s| s.trim().to_string()).collect(),
            Err(_) => vec!["default".into()],
        };
        let mut params = RefineParams::default();
        // RPG360_BENCH_PARAMS="w_normal=1,scale_lr=0": overrides for experiments.
        if let Ok(list) = std::env::var("RPG360_BENCH_PARAMS") {
            for kv in list.split(',').filter(|s| !s.is_empty()) {
                let (k, v) = kv.split_once('=').expect("key=value");
                let v: f32 = v.parse().expect("a number");
                match k {
                    "w_normal" => params.w_normal = v,
                    "w_planar" => params.w_planar = v,
                    "w_depth" => params.w_depth = v,
                    "alpha" => params.alpha = v,
                    "scale_lr" => params.scale_lr = v,
                    "depth_lr_m" => params.depth_lr_m = v,
                    "normal_lr" => params.normal_lr = v,
                    "sigma_geometry" => params.sigma_geometry = v,
                    "iters0" => params.iterations[0] = v as usize,
                    "iters1" => params.iterations[1] = v as usize,
                    "iters2" => params.iterations[2] = v as usize,
                    "lr0" => params.learning_rates[0] = v,
                    "lr1" => params.learning_rates[1] = v,
                    "lr2" => params.learning_rates[2] = v,
                    other => panic!("RPG360_BENCH_PARAMS: unknown {other}"),
                }
            }
        }
        let opts = EvalOptions::default();
        let mut md = String::new();
        let _ = writeln!(md, "# naive vs seam vs rpg360 — {rooms} synthetic rooms, simulated model errors\n");
        let mut summary = String::new();
        let _ = writeln!(summary, "| size | errors | faces | seam Chamfer | rpg360 Chamfer | seam F@0.1 | rpg360 F@0.1 | seam IoU | rpg360 IoU | start Chamfer / F / IoU | blended start Chamfer / F / IoU |");
        let _ = writeln!(summary, "|---|---|---|---|---|---|---|---|---|---|---|");
        for &w in &widths {
            for error_name in &error_names {
                let errors = ModelErrors::preset(error_name)
                    .unwrap_or_else(|| panic!("unknown error model {error_name}: use {:?}", ModelErrors::PRESETS));
                for faces_kind in &faces_kinds {
                    let (with_normals, kind) = match faces_kind.as_str() {
                        "normals" => (true, FaceKind::Metric),
                        "depth" => (false, FaceKind::Metric),
                        "relative" => (false, FaceKind::Relative),
                        "disparity" => (false, FaceKind::Disparity),
                        other => panic!(
                            "unknown RPG360_BENCH_FACES entry {other}: use normals, depth, relative or disparity"
                        ),
                    };
                    let faces_label = match kind {
                        FaceKind::Metric if with_normals => "depth + model normals".to_string(),
                        FaceKind::Metric => "depth only".to_string(),
                        k => format!("{k} (y = s_c·x/median + t_c per face, s_c ∈ U[0.5, 2], t_c ∈ U[−0.5, 0.5], on top of the errors; no normals; camera height given) — naive/seam/rpg360 after the affine alignment"),
                    };
                    let _ = writeln!(md, "Errors `{error_name}` per face: scale U[{:.1}, {:.1}], ±{:.0} % warp, {:.0} % pixel noise, {:.0} % correlated noise, ±{:.0} % offset, {} px blur, {:.0}° normal noise; faces: {}. Metrics after median alignment, τ = 0.1 m. {} rayon threads.\n",
            errors.scale_range[0], errors.scale_range[1], errors.warp * 100.0, errors.pixel_noise * 100.0, errors.correlated_noise * 100.0, errors.offset_rel * 100.0, errors.blur_px, errors.normal_noise_deg,
            faces_label, rayon::current_num_threads());
                    let grid = ErpGrid::from_width(w).expect("bench width");
                    let face = CubeFace::new(w / 4).expect("face size");
                    let mut per_method: Vec<Vec<DepthMetrics>> = vec![Vec::new(); 5];
                    let mut level_secs = [0.0f64; 3];
                    let mut total_secs = 0.0;
                    let mut prep_secs = 0.0;
                    let mut loss_fell = true;
                    for seed in 0..rooms as u64 {
                        let scene = RoomScene::random(seed);
                        let gt = scene.render_erp(grid);
                        let sim = simulate_model(&scene.render_faces(face), &errors, seed);
                        let (raw, _) = faces_of_kind(&sim.z_depth_m, kind, seed);
                        let camera_height = -scene.room_min.y;
                        let (z_depth_m, fit) = faces_to_metric(raw, kind, Some(camera_height)).expect("affine");
                        let preds = FacePredictions {
                            z_depth_m,
                            normals_cam: with_normals.then(|| sim.normals_cam.clone()),
                            per_face_affine: fit.is_some(),
                        };
                        for (k, method) in [Method::Naive, Method::Seam, Method::Rpg360].into_iter().enumerate() {
                            let t = std::time::Instant::now();
                            let r = refine(&gt.rgb, &preds, method, &params, &mut |_| {}).expect("refine");
                            let secs = t.elapsed().as_secs_f64();
                            let m = evaluate_depth(&r.radial_depth_m, &gt.radial_depth_m, &opts).expect("eval");
                            if std::env::var("RPG360_BENCH_VERBOSE").is_ok() && method != Method::Naive {
                                let k = |s: &[f32; 6]| -> Vec<f32> {
                                    let v: Vec<f32> = (0..6).map(|c| s[c] * sim.scales[c]).collect();
                                    v.iter().map(|x| x / v[0]).collect()
                                };
                                eprintln!(
                                    "  λ·truth aligned {:?} final {:?}",
                                    k(&r.scales_aligned),
                                    k(&r.scales_final)
                                );
                                for l in &r.levels {
                                    let f = l.loss.first().unwrap();
                                    let e = l.loss.last().unwrap();
                                    eprintln!(
                                "  level {} ({}): loss {:.4} → {:.4} (Lp {:.4}→{:.4}, Ld {:.4}→{:.4}, Ln {:.4}→{:.4})",
                                l.level, l.width, f.1, e.1, f.2, e.2, f.3, e.3, f.4, e.4
                            );
                                }
                            }
                            if method == Method::Rpg360 {
                                total_secs += secs;
                                prep_secs += r.prepare_seconds;
                                for l in &r.levels {
                                    level_secs[l.level] += l.seconds;
                                    let (first, last) = (l.loss.first().map(|x| x.1), l.loss.last().map(|x| x.1));
                                    if let (Some(a), Some(b)) = (first, last) {
                                        loss_fell &= b < a;
                                    }
                                }
                            }
                            eprintln!("{w}×{} {error_name} {faces_kind} room {seed} {method:?}: AbsRel {:.4} RMSE {:.3} δ1 {:.3} Chamfer {:.4} F {:.2} IoU {:.2} ({secs:.2} s)", w / 2, m.abs_rel, m.rmse, m.delta1, m.chamfer, m.f_score, m.iou);
                            per_method[k].push(m);
                        }
                        if !with_normals && !preds.per_face_affine {
                            // rpg360's own start without model normals: the seam alignment of
                            // the per-face affine-corrected faces (the solver must not end worse).
                            let (z, _) = rpg360::optim::affine::metric_faces_affine(preds.z_depth_m.clone())
                                .expect("metric affine");
                            let start = FacePredictions { z_depth_m: z, normals_cam: None, per_face_affine: false };
                            let r = refine(&gt.rgb, &start, Method::Seam, &params, &mut |_| {}).expect("refine");
                            per_method[3]
                                .push(evaluate_depth(&r.radial_depth_m, &gt.radial_depth_m, &opts).expect("eval"));
                            // And after the seam blend: what the solver itself starts from.
                            let blended = rpg360::optim::depth_only_start(&preds).expect("depth-only start").faces;
                            let r = refine(&gt.rgb, &blended, Method::Seam, &params, &mut |_| {}).expect("refine");
                            per_method[4]
                                .push(evaluate_depth(&r.radial_depth_m, &gt.radial_depth_m, &opts).expect("eval"));
                        }
                    }
                    let _ = writeln!(
                        md,
                        "## {}×{} (face size {}), errors `{error_name}`, {}\n",
                        w,
                        w / 2,
                        w / 4,
                        faces_kind
                    );
                    let _ = writeln!(md, "| method | AbsRel | RMSE (m) | δ1 | Chamfer (m) | F@0.1 | IoU@0.1 | F@0.2 |");
                    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
                    let names =
                        ["naive", "seam", "rpg360", "rpg360's start (affine seam)", "its start after the seam blend"];
                    let means: Vec<DepthMetrics> = per_method.iter().filter_map(|v| mean_metrics(v)).collect();
                    for (name, m) in names.iter().zip(&means) {
                        let _ = writeln!(
                            md,
                            "| {name} | {:.4} | {:.4} | {:.4} | {:.4} | {:.2} | {:.2} | {:.2} |",
                            m.abs_rel, m.rmse, m.delta1, m.chamfer, m.f_score, m.iou, m.f_score_20
                        );
                    }
                    let (s, r) = (&means[1], &means[2]);
                    let _ = writeln!(md, "\nrpg360 − seam: Chamfer {:+.4} m, F {:+.2}, IoU {:+.2}, AbsRel {:+.4}, RMSE {:+.4}, δ1 {:+.4}. Loss fell at every level of every room: {loss_fell}.",
                r.chamfer - s.chamfer, r.f_score - s.f_score, r.iou - s.iou, r.abs_rel - s.abs_rel, r.rmse - s.rmse, r.delta1 - s.delta1);
                    let _ = writeln!(
                        summary,
                        "| {w}×{} | {error_name} | {faces_kind} | {:.4} | {:.4} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} |",
                        w / 2,
                        s.chamfer,
                        r.chamfer,
                        s.f_score,
                        r.f_score,
                        s.iou,
                        r.iou,
                        means.get(3).map_or("–".to_string(), |m| format!(
                            "{:.4} / {:.2} / {:.2}",
                            m.chamfer, m.f_score, m.iou
                        )),
                        means.get(4).map_or("–".to_string(), |m| format!(
                            "{:.4} / {:.2} / {:.2}",
                            m.chamfer, m.f_score, m.iou
                        ))
                    );
                    let n = rooms as f64;
                    let _ = writeln!(md, "\nrpg360 wall time per room (mean): prepare + align {:.2} s, level 0 {:.2} s, level 1 {:.2} s, level 2 {:.2} s, total {:.2} s.\n",
                prep_secs / n, level_secs[0] / n, level_secs[1] / n, level_secs[2] / n, total_secs / n);
                }
            }
        }
        let _ = writeln!(md, "## Summary (mean over rooms)\n\n{summary}");
        if let Some(mb) = peak_rss_mb() {
            let _ = writeln!(md, "Peak resident memory of the bench process: {mb:.0} MB.");
        }
        print!("{md}");
        let _ = std::fs::create_dir_all("out/bench");
        let _ = std::fs::write("out/bench/refine.md", &md);
    }
}

fn main() {
    #[cfg(not(target_arch = "wasm32"))]
    native::main();
}
