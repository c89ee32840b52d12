//! The CPU solver: the reference implementation of [`Solver`] (Adam, the step schedule, three
//! levels coarsest first, clamping, λ shared across levels, gauge fixed after every step).

use std::future::Future;

use glam::Vec3;

pub use crate::progress::Progress;
use crate::progress::{run_ready, ProgressSink, Stage};

use super::loss::{loss_and_gradient, Gradient, LossParts};
use super::prepare::{Level, Prepared};
use super::{LevelLog, RefineParams, SolveError};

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
    /// Which backend ran ("cpu" or "webgpu").
    pub backend: &'static str,
    /// Why that backend ran.
    pub backend_reason: String,
}

/// The solver interface: the CPU reference here, a GPU implementation elsewhere. Async because
/// GPU readback is async on the web.
pub trait Solver {
    /// Runs the optimisation from the aligned scales, reporting [`Stage::Solve`] to `progress`
    /// (a `Break` answer cancels: [`SolveError::Cancelled`]).
    fn solve<P: ProgressSink + ?Sized>(
        &self,
        prepared: &Prepared,
        initial_scales: [f32; 6],
        params: &RefineParams,
        progress: &mut P,
    ) -> impl Future<Output = Result<SolveOutput, SolveError>>;
}

/// The CPU reference solver (multi-threaded natively, single-threaded in wasm).
#[derive(Clone, Copy, Debug, Default)]
pub struct CpuSolver;

/// Width of the log-depth bandwidth of the edge-aware upsampling (≈ 5 % depth difference).
const UPSAMPLE_SIGMA_LOG: f32 = 0.05;

/// Edge-aware ×2 upsampling of depth and normals: bilinear weights of the 2×2 coarse
/// neighbours times a range weight on log depth against the finer level's λ·D̄ (the guide).
/// Where no coarse neighbour matches the guide (a thin structure the coarse level lost), the
/// guide itself and n̄ are used.
pub fn upsample(
    coarse: &Level,
    depth_c: &[f32],
    normal_c: &[Vec3],
    fine: &Level,
    scales: &[f32; 6],
) -> (Vec<f32>, Vec<Vec3>) {
    let (wc, hc) = (coarse.grid.width(), coarse.grid.height());
    let (wf, hf) = (fine.grid.width(), fine.grid.height());
    let inv_2s2 = 1.0 / (2.0 * UPSAMPLE_SIGMA_LOG * UPSAMPLE_SIGMA_LOG);
    let mut depth = Vec::with_capacity(fine.len());
    let mut normals = Vec::with_capacity(fine.len());
    for v in 0..hf {
        for u in 0..wf {
            let i = v * wf + u;
            let guide = scales[fine.face[i] as usize] * fine.depth_bar[i];
            let xc = (u as f32 + 0.5) * wc as f32 / wf as f32 - 0.5;
            let yc = ((v as f32 + 0.5) * hc as f32 / hf as f32 - 0.5).clamp(0.0, (hc - 1) as f32);
            let (x0, y0) = (xc.floor(), yc.floor());
            let (fx, fy) = (xc - x0, yc - y0);
            let mut wsum = 0.0;
            let mut dsum = 0.0;
            let mut nsum = Vec3::ZERO;
            for (dx, dy, b) in
                [(0, 0, (1.0 - fx) * (1.0 - fy)), (1, 0, fx * (1.0 - fy)), (0, 1, (1.0 - fx) * fy), (1, 1, fx * fy)]
            {
                let cu = (x0 as i64 + dx).rem_euclid(wc as i64) as usize;
                let cv = (y0 as usize + dy).min(hc - 1);
                let k = cv * wc + cu;
                let ld = (depth_c[k] / guide).ln();
                let w = b * (-ld * ld * inv_2s2).exp();
                wsum += w;
                dsum += w * depth_c[k];
                nsum += w * normal_c[k];
            }
            if wsum > 1e-4 {
                depth.push(dsum / wsum);
                normals.push(nsum.normalize_or(fine.normal_bar[i]));
            } else {
                depth.push(guide);
                normals.push(fine.normal_bar[i]);
            }
        }
    }
    (depth, normals)
}

struct Adam {
    moments: Vec<(f32, f32)>,
    t: i32,
}

impl Adam {
    fn new(n: usize) -> Self {
        Self { moments: vec![(0.0, 0.0); n], t: 0 }
    }
}

const ADAM_CHUNK: usize = 8192;

fn adam_step(x: &mut [f32], g: &[f32], st: &mut Adam, lr: f32, [b1, b2, eps]: [f32; 3]) {
    st.t += 1;
    let c1 = 1.0 - b1.powi(st.t);
    let c2 = 1.0 - b2.powi(st.t);
    super::par::for_each_chunk_pair_mut(x, &mut st.moments, ADAM_CHUNK, 1, |chunk, xs, ms| {
        let base = chunk * ADAM_CHUNK;
        for (k, (x, (m, v))) in xs.iter_mut().zip(ms.iter_mut()).enumerate() {
            let gk = g[base + k];
            *m = b1 * *m + (1.0 - b1) * gk;
            *v = b2 * *v + (1.0 - b2) * gk * gk;
            *x -= lr * (*m / c1) / ((*v / c2).sqrt() + eps);
        }
    });
}

fn log_geomean(s: &[f32; 6]) -> f32 {
    s.iter().map(|x| x.ln()).sum::<f32>() / 6.0
}

impl CpuSolver {
    /// [`Solver::solve`] with a closure sink, on this thread (it never waits).
    pub fn solve_sync(
        &self,
        prepared: &Prepared,
        initial_scales: [f32; 6],
        params: &RefineParams,
        progress: &mut dyn FnMut(Stage),
    ) -> Result<SolveOutput, SolveError> {
        run_ready(self.solve_async(prepared, initial_scales, params, progress)).unwrap_or(Err(
            SolveError::BadParameter { name: "progress", value: 0.0, why: "a closure sink never waits" },
        ))
    }

    /// The body of [`Solver::solve`]: awaits the sink at each progress report (every 1/30 of a
    /// level), so that a web caller can yield and cancel.
    pub async fn solve_async<P: ProgressSink + ?Sized>(
        &self,
        prepared: &Prepared,
        initial_scales: [f32; 6],
        params: &RefineParams,
        progress: &mut P,
    ) -> Result<SolveOutput, SolveError> {
        params.validate()?;
        let (lo, hi) = (params.min_depth_m, params.max_depth_m);
        let gauge = log_geomean(&initial_scales);
        let mut scales = initial_scales;
        let mut depth: Vec<f32> = Vec::new();
        let mut normal: Vec<Vec3> = Vec::new();
        let mut logs = Vec::new();
        for (l, level) in prepared.levels.iter().enumerate() {
            let Some(graph) = &level.graph else {
                return Err(SolveError::BadParameter {
                    name: "graph",
                    value: l as f64,
                    why: "the problem was prepared without graphs",
                });
            };
            let start = web_time::Instant::now();
            if l == 0 {
                depth = (0..level.len()).map(|i| scales[level.face[i] as usize] * level.depth_bar[i]).collect();
                normal = level.normal_bar.clone();
            } else {
                (depth, normal) = upsample(&prepared.levels[l - 1], &depth, &normal, level, &scales);
            }
            depth.iter_mut().for_each(|d| *d = d.clamp(lo, hi));
            // The schedule is indexed from the full-resolution end: a prepared problem may hold
            // fewer levels (then the finest ones are run).
            let sched = params.iterations.len() - prepared.levels.len() + l;
            let iters = params.iterations[sched];
            let base_lr = params.learning_rates[sched];
            let n = level.len();
            let mut grad = Gradient::zeros(n);
            let (mut adam_d, mut adam_n, mut adam_s) = (Adam::new(n), Adam::new(3 * n), Adam::new(6));
            let log_every = (iters / 30).max(1);
            let mut log = Vec::new();
            for it in 0..=iters {
                let parts: LossParts = loss_and_gradient(level, graph, &depth, &normal, &scales, params, &mut grad);
                if !parts.total.is_finite() {
                    return Err(SolveError::Diverged { level: l, iteration: it, loss: parts.total });
                }
                if it % log_every == 0 || it == iters {
                    log.push((it, parts.total, parts.planar, parts.depth, parts.normal));
                    let p = Progress {
                        level: l,
                        levels: prepared.levels.len(),
                        iteration: it,
                        iterations: iters,
                        loss: parts.total,
                    };
                    if progress.report(Stage::Solve(p)).await.is_break() {
                        return Err(SolveError::Cancelled);
                    }
                }
                if it == iters {
                    break; // the last evaluation only records the final loss
                }
                let lr = params.lr_at(base_lr, it, iters);
                adam_step(&mut depth, &grad.depth, &mut adam_d, lr * params.depth_lr_m, params.adam);
                let flat_n: &mut [f32] = bytemuck::cast_slice_mut(normal.as_mut_slice());
                let flat_g: &[f32] = bytemuck::cast_slice(grad.normal.as_slice());
                adam_step(flat_n, flat_g, &mut adam_n, lr * params.normal_lr, params.adam);
                let gs: Vec<f32> = grad.scale.iter().map(|&g| g as f32).collect();
                adam_step(&mut scales, &gs, &mut adam_s, lr * params.scale_lr, params.adam);
                depth.iter_mut().for_each(|d| *d = d.clamp(lo, hi));
                scales.iter_mut().for_each(|s| *s = s.max(1e-3));
                let shift = (gauge - log_geomean(&scales)).exp();
                scales.iter_mut().for_each(|s| *s *= shift);
            }
            logs.push(LevelLog {
                level: l,
                width: level.grid.width(),
                iterations: iters,
                loss: log,
                seconds: start.elapsed().as_secs_f64(),
            });
        }
        let normals = normal
            .iter()
            .zip(&prepared.levels[prepared.levels.len() - 1].dirs)
            .map(|(n, s)| n.normalize_or(-*s))
            .collect();
        Ok(SolveOutput { depth_m: depth, normals, scales, levels: logs, backend: "cpu", backend_reason: String::new() })
    }
}

impl Solver for CpuSolver {
    async fn solve<P: ProgressSink + ?Sized>(
        &self,
        prepared: &Prepared,
        initial_scales: [f32; 6],
        params: &RefineParams,
        progress: &mut P,
    ) -> Result<SolveOutput, SolveError> {
        let mut out = self.solve_async(prepared, initial_scales, params, progress).await?;
        out.backend_reason = format!(
            "CPU reference solver{}",
            if cfg!(target_arch = "wasm32") { ", single-threaded" } else { ", multi-threaded" }
        );
        Ok(out)
    }
}
