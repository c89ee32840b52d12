//! The GPU solver against the CPU reference (parity), the backend choice and its fallbacks
//! (no adapter, a device lost mid-run), and cancellation. Natively the GPU is whatever wgpu finds;
//! CI installs Mesa's lavapipe and sets RPG360_REQUIRE_GPU=1, so a missing adapter fails there
//! instead of skipping.
#![cfg(all(not(target_arch = "wasm32"), feature = "gpu"))]

use std::ops::ControlFlow;

use rpg360::backend::{BackendChoice, SolverBackend};
use rpg360::geometry::{CubeFace, CubeView, ErpGrid, Image};
use rpg360::gpu::GpuOptions;
use rpg360::metrics::{evaluate_depth, DepthMetrics, EvalOptions};
use rpg360::optim::views::ViewFaces;
use rpg360::optim::{refine_views_with, Backend, FacePredictions, Method, RefineParams, RefineResult, SolveError};
use rpg360::progress::{ProgressSink, Stage};
use rpg360::synth::{simulate_model, ModelErrors, RoomScene};

struct Case {
    rgb: Image<[f32; 3]>,
    gt: Image<f32>,
    preds: FacePredictions,
    /// Issue 15: the other cubemaps' faces (each with its own simulated errors).
    more_views: Vec<FacePredictions>,
}

fn case(seed: u64, width: usize) -> Case {
    case_with(seed, width, true, 1)
}

/// `model_normals: false`: depth-only faces (plane-fit n̄, λ fixed, weaker L_p: issue 12).
/// `views` > 1: several cubemaps fused before the optimisation (issue 15).
fn case_with(seed: u64, width: usize, model_normals: bool, views: usize) -> Case {
    let scene = RoomScene::random(seed);
    let r = scene.render_erp(ErpGrid::from_width(width).unwrap());
    let cam = CubeFace::new(width / 4).unwrap();
    let set = CubeView::set(views).unwrap();
    let mut preds = set.iter().enumerate().map(|(v, view)| {
        let sim =
            simulate_model(&scene.render_faces_in_view(cam, view), &ModelErrors::default(), seed + 1000 * v as u64);
        FacePredictions {
            z_depth_m: sim.z_depth_m,
            normals_cam: model_normals.then_some(sim.normals_cam),
            per_face_affine: false,
        }
    });
    let first = preds.next().unwrap();
    Case { rgb: r.rgb, gt: r.radial_depth_m, preds: first, more_views: preds.collect() }
}

/// The forced GPU backend, or None (skip) when this machine has no adapter and CI does not
/// require one.
fn gpu_backend() -> Option<SolverBackend> {
    match pollster::block_on(SolverBackend::select(BackendChoice::Gpu)) {
        Ok(b) => {
            eprintln!("GPU adapter: {}", b.gpu_adapter().unwrap_or("?"));
            Some(b)
        }
        // Only a missing adapter skips; a GPU that exists but fails (a kernel that does not
        // compile, a refused device) is a failure.
        Err(e) if !e.to_string().contains("no GPU adapter") => panic!("the GPU solver does not start: {e}"),
        Err(e) if std::env::var("RPG360_REQUIRE_GPU").is_ok_and(|v| v == "1") => {
            panic!("RPG360_REQUIRE_GPU=1 but no GPU solver: {e}")
        }
        Err(e) => {
            eprintln!("skipped: no GPU adapter here ({e}); CI runs this on lavapipe");
            None
        }
    }
}

fn run(backend: &SolverBackend, c: &Case, params: &RefineParams) -> RefineResult {
    let views = CubeView::set(1 + c.more_views.len()).unwrap();
    let faces = std::iter::once(&c.preds).chain(&c.more_views);
    let vf = ViewFaces::pair(&views, faces);
    let params = RefineParams { views: vf.len(), ..params.clone() };
    pollster::block_on(refine_views_with(backend, &c.rgb, &vf, Method::Rpg360, &params, &mut |_| {})).unwrap()
}

fn metrics(r: &RefineResult, c: &Case) -> DepthMetrics {
    evaluate_depth(&r.radial_depth_m, &c.gt, &EvalOptions::default()).unwrap()
}

#[test]
fn gpu_and_cpu_solvers_agree() {
    let Some(gpu) = gpu_backend() else { return };
    let cpu = SolverBackend::cpu("reference");
    let params = RefineParams::default();
    // The last two: two cubemaps fused (issue 15), with and without model normals.
    for (seed, width, model_normals, views) in
        [(5u64, 256usize, true, 1usize), (11, 512, true, 1), (5, 256, false, 1), (7, 256, true, 2), (7, 256, false, 2)]
    {
        let c = case_with(seed, width, model_normals, views);
        let (a, b) = (run(&cpu, &c, &params), run(&gpu, &c, &params));
        assert_eq!(a.backend, Backend::Cpu);
        assert_eq!(b.backend, Backend::WebGpu, "{}", b.backend_reason);
        let mut rel: Vec<f32> =
            a.radial_depth_m.pixels.iter().zip(&b.radial_depth_m.pixels).map(|(x, y)| (x - y).abs() / x).collect();
        rel.sort_by(f32::total_cmp);
        let (median, p99, max) = (rel[rel.len() / 2], rel[rel.len() * 99 / 100], rel[rel.len() - 1]);
        let (ma, mb) = (metrics(&a, &c), metrics(&b, &c));
        let report = format!(
            "room {seed} at {width} (model normals {model_normals}, views {views}): per-pixel |ΔD|/D median {median:.2e}, p99 {p99:.2e}, max {max:.2e}\n  \
             CPU: AbsRel {:.4} F {:.2} IoU {:.2} Chamfer {:.4} λ {:?}\n  GPU: AbsRel {:.4} F {:.2} IoU {:.2} Chamfer {:.4} λ {:?}",
            ma.abs_rel, ma.f_score, ma.iou, ma.chamfer, a.scales_final, mb.abs_rel, mb.f_score, mb.iou, mb.chamfer, b.scales_final
        );
        eprintln!("{report}");
        // Tolerances: f32 reductions in another order, and L1 kinks (sign of a residual near 0)
        // that let single pixels take a slightly different path.
        assert!(median < 1e-3 && p99 < 2e-2, "per-pixel depth differs:\n{report}");
        for (name, x, y) in [
            ("AbsRel×100", ma.abs_rel * 100.0, mb.abs_rel * 100.0),
            ("F", ma.f_score, mb.f_score),
            ("IoU", ma.iou, mb.iou),
            ("δ1×100", ma.delta1 * 100.0, mb.delta1 * 100.0),
        ] {
            assert!((x - y).abs() < 0.5, "{name} differs by more than 0.5 points:\n{report}");
        }
        for f in 0..6 {
            assert!((a.scales_final[f] / b.scales_final[f] - 1.0).abs() < 5e-3, "λ differ:\n{report}");
        }
        assert_eq!(a.levels.len(), b.levels.len());
        for (la, lb) in a.levels.iter().zip(&b.levels) {
            assert_eq!(la.loss.len(), lb.loss.len(), "the same iterations are logged");
            let (fa, fb) = (la.loss[0].1, lb.loss[0].1);
            // Level 0 starts from the same point (the loss itself must agree to f32 rounding);
            // later levels start from each solver's own result.
            let tol = if la.level == 0 { 1e-4 } else { 1e-2 };
            assert!((fa - fb).abs() <= tol * fa.abs(), "level {} initial loss CPU {fa} vs GPU {fb}", la.level);
        }
    }
}

#[test]
fn no_adapter_means_the_cpu_result_and_says_why() {
    let none = GpuOptions { backends: wgpu::Backends::empty() };
    let auto = pollster::block_on(SolverBackend::select_with(BackendChoice::Auto, &none)).unwrap();
    assert!(auto.gpu_adapter().is_none());
    let c = case(3, 256);
    let params = RefineParams::default();
    let r = run(&auto, &c, &params);
    let reference = run(&SolverBackend::cpu("reference"), &c, &params);
    assert_eq!(r.backend, Backend::Cpu);
    assert!(r.backend_reason.contains("no GPU"), "{}", r.backend_reason);
    assert_eq!(r.radial_depth_m.pixels, reference.radial_depth_m.pixels, "the CPU result, exactly");
    let forced = pollster::block_on(SolverBackend::select_with(BackendChoice::Gpu, &none)).unwrap_err();
    assert!(matches!(forced, SolveError::GpuUnavailable(_)), "{forced}");
    assert!(forced.to_string().contains("GPU solver is unavailable"), "{forced}");
}

#[test]
fn a_device_lost_mid_run_falls_back_to_the_cpu() {
    let Some(mut gpu) = gpu_backend() else { return };
    gpu.lose_gpu_after_level(0);
    let c = case(4, 256);
    let params = RefineParams::default();
    let r = run(&gpu, &c, &params);
    let reference = run(&SolverBackend::cpu("reference"), &c, &params);
    assert_eq!(r.backend, Backend::Cpu);
    assert!(r.backend_reason.contains("failed mid-run"), "{}", r.backend_reason);
    assert_eq!(r.radial_depth_m.pixels, reference.radial_depth_m.pixels);
}

struct CancelAt(usize, usize);

impl ProgressSink for CancelAt {
    async fn report(&mut self, stage: Stage) -> ControlFlow<()> {
        if matches!(stage, Stage::Solve(_)) {
            self.0 += 1;
        }
        if self.0 >= self.1 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
}

#[test]
fn a_sink_can_cancel_either_solver() {
    let c = case(6, 256);
    let params = RefineParams::default();
    let mut backends = vec![SolverBackend::cpu("reference")];
    backends.extend(gpu_backend());
    for b in &backends {
        let mut sink = CancelAt(0, 3);
        let e = pollster::block_on(rpg360::optim::refine_with(b, &c.rgb, &c.preds, Method::Rpg360, &params, &mut sink))
            .unwrap_err();
        assert_eq!(e, SolveError::Cancelled, "{b:?}");
        assert_eq!(sink.0, 3, "stopped at the report that said so");
    }
}

#[test]
fn refine_cli_runs_each_backend_and_records_which_ran() {
    let dir = std::env::temp_dir().join(format!("rpg360-gpu-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let bin = || std::process::Command::new(env!("CARGO_BIN_EXE_rpg360"));
    let d = dir.to_str().unwrap();
    let out = bin().args(["synth", "--seed", "8", "--width", "128", "--out", d, "--faces"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let has_gpu = gpu_backend().is_some();
    for backend in ["cpu", "auto", "gpu"] {
        let o = dir.join(backend);
        let args = ["refine", "--rgb", &format!("{d}/rgb.png"), "--faces", &format!("{d}/faces"), "--out"];
        let out = bin().args(args).arg(&o).args(["--backend", backend]).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "{stderr}");
        if backend == "gpu" && !has_gpu {
            assert!(!out.status.success() && stderr.contains("GPU solver is unavailable"), "{stderr}");
            continue;
        }
        assert!(out.status.success(), "{backend}: {stderr}");
        let scales: serde_json::Value = serde_json::from_slice(&std::fs::read(o.join("scales.json")).unwrap()).unwrap();
        let ran = scales["backend"].as_str().unwrap();
        let why = scales["backend_reason"].as_str().unwrap();
        match backend {
            "cpu" => assert_eq!(ran, "cpu", "{why}"),
            "gpu" => assert_eq!(ran, "webgpu", "{why}"),
            // auto passes over software adapters natively; either way it says why.
            _ => assert!(why.starts_with("auto"), "{why}"),
        }
    }
}
