//! Kernel-level parity of the two solver backends, in the style of tract's linalg tests: one
//! generic body runs each per-level kernel of a [`LevelKernels`] implementation — the start of a
//! level (λ·D̄, n̄), a few iterations (loss + gradient, Adam on pixels and λ, clamping, gauge),
//! the loss and gradient at the reached point, and the edge-aware upsampling to the next level —
//! and the CPU reference and the WGSL kernels are compared on small random problems (proptest:
//! rooms, per-face scales, error models, with and without model normals). The tolerances are
//! in one table, [`TOLERANCES`]. The full-schedule parity is in tests/gpu.rs.
#![cfg(all(not(target_arch = "wasm32"), feature = "gpu"))]
// Index loops over the six faces mirror the kernels.
#![allow(clippy::needless_range_loop)]

use proptest::prelude::*;
use rpg360::geometry::{CubeFace, ErpGrid};
use rpg360::gpu::{GpuOptions, GpuSolver};
use rpg360::optim::cpu::CpuSolver;
use rpg360::optim::loss::LossParts;
use rpg360::optim::prepare::{prepare, Problem};
use rpg360::optim::solver::{log_geomean, FinalVars, GradientParts, LevelKernels, LevelPlan};
use rpg360::optim::{FacePredictions, Method, RefineParams};
use rpg360::synth::{simulate_model, ModelErrors, RoomScene};

/// Iterations run after the gradient is compared.
const STEPS: usize = 4;

/// Per output: the largest median and 95th percentile of the per-element difference (relative
/// to the CPU value for depth, absolute for unit normals, relative to the vector's norm for
/// gradients). f32 reductions in another order, FMA contraction, and L1 kinks (a residual's sign
/// at 0) let single elements take another path; the medians and percentiles bound everything
/// else. Scalars (loss terms, λ, ∂L/∂λ) use the first column as their relative bound.
const TOLERANCES: [(&str, f32, f32); 10] = [
    ("init depth", 1e-6, 1e-6),
    ("init normals", 1e-6, 1e-6),
    ("stepped depth", 1e-4, 2e-3),
    ("stepped normals", 1e-4, 2e-3),
    ("upsampled depth", 1e-4, 2e-3),
    ("gradient", 1e-3, 2e-2),
    ("loss, first iteration", 1e-4, 0.0),
    ("loss, later iterations", 1e-2, 0.0),
    ("λ", 1e-4, 0.0),
    ("∂L/∂λ", 2e-2, 0.0),
];

fn tolerance(what: &str) -> (f32, f32) {
    TOLERANCES.iter().find(|t| t.0 == what).map(|t| (t.1, t.2)).expect("a tolerance")
}

/// Everything the kernels produce on one problem.
struct KernelOutputs {
    init: FinalVars,
    upsampled: FinalVars,
    loss_at_start: LossParts,
    gradient: GradientParts,
    losses: Vec<LossParts>,
    stepped: FinalVars,
}

/// The one test body: every kernel of `kernels` on `problem`. Level 0 starts (λ·D̄, n̄), level 1
/// starts from it by the upsampling, and the comparisons of the loss, the gradient and the
/// steps are made there: a generic point, where no residual sits exactly at an L1 kink (at
/// λ·D̄ every r = D − λD̄ is 0 and the sign of its gradient is rounding).
async fn kernel_outputs<K: LevelKernels>(
    kernels: &mut K,
    problem: &Problem,
    scales: [f32; 6],
    params: &RefineParams,
) -> Result<KernelOutputs, K::Error> {
    let gauge = log_geomean(&scales);
    let (l0, g0) = problem.level(0);
    let plan0 = LevelPlan::new(0, problem.len(), params, gauge);
    let v0 = kernels.begin_level(l0, g0, &plan0, None, &scales).await?;
    let init = kernels.read(&v0, l0).await?;
    let (l1, g1) = problem.level(1);
    let plan1 = LevelPlan::new(1, problem.len(), params, gauge);
    let mut v = kernels.begin_level(l1, g1, &plan1, Some((v0, l0)), &scales).await?;
    let upsampled = kernels.read(&v, l1).await?;
    let (loss_at_start, gradient) = kernels.gradient(&v, l1, g1).await?;
    let mut losses = Vec::new();
    kernels.run(&mut v, l1, g1, &plan1, 0, STEPS - 1, &mut losses).await?;
    let stepped = kernels.read(&v, l1).await?;
    Ok(KernelOutputs { init, upsampled, loss_at_start, gradient, losses, stepped })
}

/// (median, p95) of `diff` over the elements.
fn median_p95(mut diff: Vec<f32>) -> (f32, f32) {
    diff.sort_by(f32::total_cmp);
    (diff[diff.len() / 2], diff[diff.len() * 95 / 100])
}

fn check(what: &str, diff: Vec<f32>) -> Result<(), TestCaseError> {
    let (median, p95) = median_p95(diff);
    let (tm, tp) = tolerance(what);
    prop_assert!(median <= tm && p95 <= tp, "{what}: median {median:.2e} (≤ {tm:.0e}), p95 {p95:.2e} (≤ {tp:.0e})");
    Ok(())
}

fn rel(a: &[f32], b: &[f32]) -> Vec<f32> {
    a.iter().zip(b).map(|(x, y)| (x - y).abs() / x.abs().max(1e-6)).collect()
}

fn unit_diff(a: &FinalVars, b: &FinalVars) -> Vec<f32> {
    a.normals.iter().zip(&b.normals).map(|(x, y)| (x.normalize() - y.normalize()).length()).collect()
}

/// Per face, the most that pixels sitting at the kink of L_d (|D − λD̄| within rounding of 0,
/// where the two backends may take opposite signs) can change ∂L/∂λ: Σ 2·w_d·D̄·m / Σm.
fn kink_budget(problem: &Problem, vars: &FinalVars, params: &RefineParams) -> [f64; 6] {
    let (level, _) = problem.level(1);
    let mut budget = [0f64; 6];
    for q in 0..level.len() {
        let c = level.face[q] as usize;
        let r = vars.depth_m[q] - vars.scales[c] * level.depth_bar[q];
        if r.abs() <= 1e-5 * level.depth_bar[q] {
            budget[c] +=
                2.0 * (params.w_depth * level.depth_bar[q] * level.confidence[q] / level.confidence_sum) as f64;
        }
    }
    budget
}

fn gpu() -> Option<GpuSolver> {
    match pollster::block_on(GpuSolver::new(&GpuOptions::default())) {
        Ok(g) => Some(g),
        Err(e) if std::env::var("RPG360_REQUIRE_GPU").is_ok_and(|v| v == "1") => {
            panic!("RPG360_REQUIRE_GPU=1 but no GPU: {e}")
        }
        Err(e) => {
            eprintln!("skipped: no GPU adapter here ({e}); CI runs this on lavapipe");
            None
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 6, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn kernel_parity_cpu_vs_gpu(
        seed in 0u64..1000,
        scale_jitter in proptest::array::uniform6(0.8f32..1.25),
        preset in 0usize..ModelErrors::PRESETS.len(),
        model_normals in any::<bool>(),
    ) {
        let Some(gpu) = gpu() else { return Ok(()) };
        let scene = RoomScene::random(seed);
        let rgb = scene.render_erp(ErpGrid::from_width(128).unwrap()).rgb;
        let errors = ModelErrors::preset(ModelErrors::PRESETS[preset]).unwrap();
        let sim = simulate_model(&scene.render_faces(CubeFace::new(32).unwrap()), &errors, seed);
        let preds = FacePredictions { z_depth_m: sim.z_depth_m, normals_cam: model_normals.then_some(sim.normals_cam), per_face_affine: false };
        let params = RefineParams::default().effective(model_normals);
        let mut prepared = prepare(&rgb, &preds, &params, Method::Rpg360).unwrap();
        rpg360::optim::prepare::derive_normals_without_model(&mut prepared, &scale_jitter, &params);
        let problem = Problem::new(prepared, &scale_jitter, &params).unwrap();

        let cpu_out = pollster::block_on(kernel_outputs(&mut CpuSolver::kernels(&params), &problem, scale_jitter, &params)).unwrap();
        let gpu_out = pollster::block_on(kernel_outputs(&mut gpu.kernels(&problem, &scale_jitter, &params), &problem, scale_jitter, &params)).unwrap();
        let (c, g) = (&cpu_out, &gpu_out);
        let scale_s = c.gradient.scale.iter().fold(0f64, |m, x| m.max(x.abs())).max(1e-12);
        let kinks = kink_budget(&problem, &c.upsampled, &params);

        check("init depth", rel(&c.init.depth_m, &g.init.depth_m))?;
        check("init normals", unit_diff(&c.init, &g.init))?;
        prop_assert_eq!(c.losses.len(), STEPS);
        prop_assert_eq!(g.losses.len(), STEPS);
        for (it, (a, b)) in c.losses.iter().zip(&g.losses).enumerate() {
            let tol = tolerance(if it == 0 { "loss, first iteration" } else { "loss, later iterations" }).0 as f64;
            for (term, x, y) in [("total", a.total, b.total), ("L_p", a.planar, b.planar), ("L_d", a.depth, b.depth), ("L_n", a.normal, b.normal)] {
                prop_assert!((x - y).abs() <= tol * x.abs() + 1e-7, "iteration {}: {} CPU {} GPU {}", it, term, x, y);
            }
        }
        check("stepped depth", rel(&c.stepped.depth_m, &g.stepped.depth_m))?;
        check("stepped normals", unit_diff(&c.stepped, &g.stepped))?;
        let lr_scale = LevelPlan::new(1, problem.len(), &params, 0.0).step(&params, 0).lr_scale;
        for k in 0..6 {
            // Where the kinks could flip the sign of ∂L/∂λ_k, Adam's steps (± lr each) may differ.
            let flip = c.gradient.scale[k].abs() <= kinks[k] + tolerance("∂L/∂λ").0 as f64 * scale_s;
            let bound = if flip { 2.0 * STEPS as f32 * lr_scale } else { tolerance("λ").0 * c.stepped.scales[k] };
            // Plus a few f32 ulps of λ: with λ fixed (faces without normals, lr_scale 0) only the
            // gauge's renormalisation moves it, by an ulp or two that differ between the backends
            // (seed 965: 1.0395048 vs 1.0395046).
            let ulps = 8.0 * f32::EPSILON * c.stepped.scales[k].abs();
            prop_assert!((c.stepped.scales[k] - g.stepped.scales[k]).abs() <= bound + ulps + 1e-7, "λ_{}: {:?} vs {:?}", k, c.stepped.scales, g.stepped.scales);
        }
        let tol = tolerance("loss, first iteration").0 as f64;
        prop_assert!((c.loss_at_start.total - g.loss_at_start.total).abs() <= tol * c.loss_at_start.total.abs());
        // Gradients: per element, relative to the largest magnitude of the CPU's field.
        let scale_d = c.gradient.depth.iter().fold(0f32, |m, x| m.max(x.abs())).max(1e-12);
        check("gradient", c.gradient.depth.iter().zip(&g.gradient.depth).map(|(x, y)| (x - y).abs() / scale_d).collect())?;
        let scale_n = c.gradient.normal.iter().fold(0f32, |m, x| m.max(x.length())).max(1e-12);
        check("gradient", c.gradient.normal.iter().zip(&g.gradient.normal).map(|(x, y)| (*x - *y).length() / scale_n).collect())?;
        for k in 0..6 {
            let bound = tolerance("∂L/∂λ").0 as f64 * scale_s + kinks[k];
            prop_assert!((c.gradient.scale[k] - g.gradient.scale[k]).abs() <= bound, "∂L/∂λ_{}: {:?} vs {:?} (kink budget {:?})", k, c.gradient.scale, g.gradient.scale, kinks);
        }
        check("upsampled depth", rel(&c.upsampled.depth_m, &g.upsampled.depth_m))?;
    }
}
