//! The solver interface and the one level-schedule driver both backends run under.
//!
//! A backend (the CPU reference in [`super::cpu`], the WGSL kernels in `crate::gpu`) implements
//! [`LevelKernels`]: start a level (from the aligned scales, or by upsampling the previous level),
//! run a chunk of iterations and hand back their losses, read the result. Everything else is
//! written once, here: parameter checks, the schedule index of each level, the step table,
//! the gauge, the loss log, progress and cancellation, divergence, and the final normals.

use std::future::Future;

use glam::Vec3;
use serde::Serialize;

pub use crate::progress::Progress;
use crate::progress::{ProgressSink, Stage};

use super::graph::Graph;
use super::loss::LossParts;
use super::prepare::{Level, Problem};
use super::{LevelLog, RefineParams, SolveError};

/// Which implementation ran the optimisation (or, for `naive`/`seam`, the merge).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The CPU reference solver.
    Cpu,
    /// The WGSL kernels on WebGPU (or wgpu's native backends).
    #[serde(rename = "webgpu")]
    WebGpu,
}

impl Backend {
    /// The name the CLI's JSON and the JS API use: "cpu" or "webgpu".
    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Cpu => "cpu",
            Backend::WebGpu => "webgpu",
        }
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What a solver returns at full resolution.
#[derive(Clone, Debug)]
pub struct SolveOutput {
    /// Refined radial depth (metres).
    pub depth_m: Vec<f32>,
    /// Refined unit normals.
    pub normals: Vec<Vec3>,
    /// Final λ_c.
    pub scales: [f32; 6],
    /// Loss log per level.
    pub levels: Vec<LevelLog>,
    /// Which backend ran.
    pub backend: Backend,
    /// Why that backend ran.
    pub backend_reason: String,
}

/// The solver interface: the CPU reference, the GPU solver, and the backend choice that picks
/// between them. Async because GPU readback is async on the web.
pub trait Solver {
    /// Runs the optimisation from the aligned scales, reporting [`Stage::Solve`] to `progress`
    /// (a `Break` answer cancels: [`SolveError::Cancelled`]).
    fn solve<P: ProgressSink + ?Sized>(
        &self,
        problem: &Problem,
        initial_scales: [f32; 6],
        params: &RefineParams,
        progress: &mut P,
    ) -> impl Future<Output = Result<SolveOutput, SolveError>>;
}

/// One level's place in the schedule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelPlan {
    /// Level index in the problem (0 = coarsest).
    pub level: usize,
    /// Levels in the problem.
    pub levels: usize,
    /// Iterations of the level (each one an update; one more evaluation records the last loss).
    pub iterations: usize,
    /// The schedule's base learning rate of the level.
    pub base_lr: f32,
    /// The gauge: mean ln λ, held after every step.
    pub gauge: f32,
}

/// One iteration's step sizes and Adam bias corrections.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepRates {
    /// Depth step (metres per unit).
    pub lr_depth: f32,
    /// Normal step.
    pub lr_normal: f32,
    /// λ step.
    pub lr_scale: f32,
    /// 1 − β1^t, t counted from 1 within the level.
    pub c1: f32,
    /// 1 − β2^t.
    pub c2: f32,
    /// False for the last evaluation of a level (loss only, no update).
    pub update: bool,
}

impl LevelPlan {
    /// The plan of level `l` of a problem with `levels` levels. The schedule is indexed from the
    /// full-resolution end: a problem with fewer levels runs the finest entries.
    pub fn new(l: usize, levels: usize, params: &RefineParams, gauge: f32) -> Self {
        let sched = params.iterations.len() - levels + l;
        Self { level: l, levels, iterations: params.iterations[sched], base_lr: params.learning_rates[sched], gauge }
    }

    /// The step of iteration `it` (0..=iterations).
    pub fn step(&self, params: &RefineParams, it: usize) -> StepRates {
        let lr = params.lr_at(self.base_lr, it, self.iterations);
        let [b1, b2, _] = params.adam;
        let t = it as i32 + 1;
        StepRates {
            lr_depth: lr * params.depth_lr_m,
            lr_normal: lr * params.normal_lr,
            lr_scale: lr * params.scale_lr,
            c1: 1.0 - b1.powi(t),
            c2: 1.0 - b2.powi(t),
            update: it < self.iterations,
        }
    }

    /// Iterations between two loss samples of the log (and progress reports): 1/30 of a level.
    pub fn log_every(&self) -> usize {
        (self.iterations / 30).max(1)
    }
}

/// The finest level's variables as a backend reads them back.
#[derive(Clone, Debug)]
pub struct FinalVars {
    /// Depth (metres).
    pub depth_m: Vec<f32>,
    /// Normals, unnormalised (the driver normalises them).
    pub normals: Vec<Vec3>,
    /// λ_c.
    pub scales: [f32; 6],
}

/// What a backend does per level; [`drive`] does the rest.
pub trait LevelKernels {
    /// The backend's error: problem errors ([`SolveError`]) plus its own.
    type Error: From<SolveError>;
    /// The variables of a level (depth, normals, λ and the Adam moments), wherever they live.
    type Vars;
    /// Which backend this is.
    const BACKEND: Backend;

    /// Iterations to run between two returns to the driver (a host sync on a GPU).
    fn chunk(&self, plan: &LevelPlan) -> usize;

    /// Starts a level: λ·D̄ and n̄ from `scales` on level 0, else the edge-aware upsampling of
    /// the previous level's variables (`coarse`); Adam moments fresh, λ carried over.
    fn begin_level(
        &mut self,
        level: &Level,
        graph: &Graph,
        plan: &LevelPlan,
        coarse: Option<(Self::Vars, &Level)>,
        scales: &[f32; 6],
    ) -> impl Future<Output = Result<Self::Vars, Self::Error>>;

    /// Runs iterations `first..=last` of the level, pushing each one's loss (before its update)
    /// to `losses`. It may stop after a non-finite loss.
    fn run(
        &mut self,
        vars: &mut Self::Vars,
        level: &Level,
        graph: &Graph,
        plan: &LevelPlan,
        first: usize,
        last: usize,
        losses: &mut Vec<LossParts>,
    ) -> impl Future<Output = Result<(), Self::Error>>;

    /// Called after each level (the GPU's device-loss test hook).
    fn end_level(&mut self, _plan: &LevelPlan) {}

    /// Reads a level's variables: depth (metres), normals (unnormalised), λ.
    fn read(&mut self, vars: &Self::Vars, level: &Level) -> impl Future<Output = Result<FinalVars, Self::Error>>;

    /// The loss and its gradient at the current variables, without a step (what one iteration
    /// computes before Adam; the kernel-parity tests compare the backends on it).
    fn gradient(
        &mut self,
        vars: &Self::Vars,
        level: &Level,
        graph: &Graph,
    ) -> impl Future<Output = Result<(LossParts, GradientParts), Self::Error>>;
}

/// ∂L/∂D, ∂L/∂n and ∂L/∂λ at one point, as a backend reads them back.
#[derive(Clone, Debug)]
pub struct GradientParts {
    /// ∂L/∂D per pixel.
    pub depth: Vec<f32>,
    /// ∂L/∂n per pixel (n unnormalised).
    pub normal: Vec<Vec3>,
    /// ∂L/∂λ_c.
    pub scale: [f64; 6],
}

/// Mean ln λ.
pub fn log_geomean(s: &[f32; 6]) -> f32 {
    s.iter().map(|x| x.ln()).sum::<f32>() / 6.0
}

/// Runs the level schedule with `kernels`: levels coarsest first, each from the previous one,
/// with the loss log, progress, cancellation and divergence checks. `backend_reason` is left
/// empty for the caller.
pub async fn drive<K: LevelKernels, P: ProgressSink + ?Sized>(
    kernels: &mut K,
    problem: &Problem,
    initial_scales: [f32; 6],
    params: &RefineParams,
    progress: &mut P,
) -> Result<SolveOutput, K::Error> {
    params.validate()?;
    let levels = problem.len();
    let gauge = log_geomean(&initial_scales);
    let mut logs = Vec::with_capacity(levels);
    let mut vars: Option<(K::Vars, &Level)> = None;
    let mut losses = Vec::new();
    for (l, (level, graph)) in problem.levels().enumerate() {
        let start = web_time::Instant::now();
        let plan = LevelPlan::new(l, levels, params, gauge);
        let mut v = kernels.begin_level(level, graph, &plan, vars.take(), &initial_scales).await?;
        let (log_every, chunk) = (plan.log_every(), kernels.chunk(&plan).max(1));
        let mut log = Vec::new();
        let mut first = 0usize;
        while first <= plan.iterations {
            let last = (first + chunk - 1).min(plan.iterations);
            losses.clear();
            kernels.run(&mut v, level, graph, &plan, first, last, &mut losses).await?;
            for (offset, parts) in losses.iter().enumerate() {
                let it = first + offset;
                if !parts.total.is_finite() {
                    return Err(SolveError::Diverged { level: l, iteration: it, loss: parts.total }.into());
                }
                if it % log_every == 0 || it == plan.iterations {
                    log.push((it, parts.total, parts.planar, parts.depth, parts.normal));
                    let p =
                        Progress { level: l, levels, iteration: it, iterations: plan.iterations, loss: parts.total };
                    if progress.report(Stage::Solve(p)).await.is_break() {
                        return Err(SolveError::Cancelled.into());
                    }
                }
            }
            if losses.len() != last - first + 1 {
                return Err(SolveError::Internal("a solver backend returned fewer losses than iterations").into());
            }
            first = last + 1;
        }
        logs.push(LevelLog {
            level: l,
            width: level.grid.width(),
            iterations: plan.iterations,
            loss: log,
            seconds: start.elapsed().as_secs_f64(),
        });
        kernels.end_level(&plan);
        vars = Some((v, level));
    }
    let (v, finest) = vars.ok_or(SolveError::Internal("a problem without levels"))?;
    let FinalVars { mut depth_m, normals, scales } = kernels.read(&v, finest).await?;
    super::guard::guard_depth(&mut depth_m, finest, &scales);
    let normals = normals.iter().zip(&finest.dirs).map(|(n, s)| n.normalize_or(-*s)).collect();
    Ok(SolveOutput { depth_m, normals, scales, levels: logs, backend: K::BACKEND, backend_reason: String::new() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_run_the_finest_schedule_entries() {
        let p = RefineParams::default();
        let full: Vec<usize> = (0..3).map(|l| LevelPlan::new(l, 3, &p, 0.0).iterations).collect();
        assert_eq!(full, [300, 150, 30]);
        assert_eq!(LevelPlan::new(0, 1, &p, 0.0).iterations, 30);
        let plan = LevelPlan::new(0, 3, &p, 0.0);
        assert_eq!(plan.log_every(), 10);
        assert!(plan.step(&p, 299).update && !plan.step(&p, 300).update);
        assert_eq!(Backend::WebGpu.as_str(), "webgpu");
        assert_eq!(serde_json::to_string(&Backend::WebGpu).unwrap(), "\"webgpu\"");
    }
}
