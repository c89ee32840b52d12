//! The CPU solver: the reference implementation of [`Solver`]. Its per-level kernels (Adam,
//! clamping, the gauge after every step, the edge-aware upsampling between levels) plug into the
//! one schedule driver, [`super::solver::drive`], that the GPU solver runs under too.

use glam::{Vec3, Vec4};

use crate::progress::{run_ready, ProgressSink, Stage};

use super::graph::Graph;
use super::lanes;
use super::loss::{loss_and_gradient, loss_and_gradient_loaded, loss_and_step, Gradient, LossParts};
use super::prepare::{Level, Problem};
use super::solver::{
    drive, log_geomean, Backend, FinalVars, GradientParts, LevelKernels, LevelPlan, SolveOutput, Solver, StepRates,
};
use super::{RefineParams, SolveError};

/// The CPU reference solver (multi-threaded natively and in the threaded wasm build,
/// single-threaded in the plain wasm build).
#[derive(Clone, Copy, Debug, Default)]
pub struct CpuSolver;

/// Width of the log-depth bandwidth of the edge-aware upsampling (≈ 5 % depth difference).
pub const UPSAMPLE_SIGMA_LOG: f32 = 0.05;

/// Edge-aware ×2 upsampling of depth and normals: bilinear weights of the 2×2 coarse
/// neighbours times a range weight on log depth against the finer level's λ·D̄ (the guide).
/// Where no coarse neighbour matches the guide (a thin structure the coarse level lost), the
/// guide itself and n̄ are used.
///
/// Faces without model normals ([`Level::depth_only`]) upsample the coarse level's *correction*
/// instead of its depth: D = λ·D̄ · exp(⟨ln(D_c / λ·D̄_c)⟩), the same weights (a multigrid
/// correction step). The coarse levels remove what is low-frequency (the steps where faces meet,
/// a face's tilt) and the finer level starts from its own data plus that correction, so the
/// detail that a coarse grid cannot hold is not smoothed away before the level starts (issue 12,
/// `cargo bench --bench refine`: at 512 wide F rose on four of five error models, e.g. noisy
/// 87.49 → 87.66, offset 93.12 → 93.22).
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
    let correction = fine.depth_only();
    // Each fine pixel on its own: in parallel (the same arithmetic per pixel).
    super::par::map_range(wf * hf, |i| {
        let (u, v) = (i % wf, i / wf);
        let guide = scales[fine.face[i] as usize] * fine.depth_bar[i];
        let xc = (u as f32 + 0.5) * wc as f32 / wf as f32 - 0.5;
        let yc = ((v as f32 + 0.5) * hc as f32 / hf as f32 - 0.5).clamp(0.0, (hc - 1) as f32);
        let (x0, y0) = (xc.floor(), yc.floor());
        let (fx, fy) = (xc - x0, yc - y0);
        let mut wsum = 0.0;
        let mut dsum = 0.0;
        let mut nsum = Vec3::ZERO;
        let mut log_correction = 0.0;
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
            if correction {
                log_correction += w * (depth_c[k] / (scales[coarse.face[k] as usize] * coarse.depth_bar[k])).ln();
            }
        }
        if wsum > 1e-4 {
            (
                if correction { guide * (log_correction / wsum).exp() } else { dsum / wsum },
                nsum.normalize_or(fine.normal_bar[i]),
            )
        } else {
            (guide, fine.normal_bar[i])
        }
    })
    .into_iter()
    .unzip()
}

struct Adam {
    moments: Vec<(f32, f32)>,
}

impl Adam {
    fn new(n: usize) -> Self {
        Self { moments: vec![(0.0, 0.0); n] }
    }
}

const ADAM_CHUNK: usize = 8192;

/// One Adam step with the bias corrections `c1`, `c2` of the step (1 − β^t).
fn adam_step(x: &mut [f32], g: &[f32], st: &mut Adam, lr: f32, [b1, b2, eps]: [f32; 3], c1: f32, c2: f32) {
    super::par::for_each_chunk_pair_mut(x, &mut st.moments, ADAM_CHUNK, 1, |chunk, xs, ms| {
        let base = chunk * ADAM_CHUNK;
        for (k, (x, mv)) in xs.iter_mut().zip(ms.iter_mut()).enumerate() {
            adam_one(x, mv, g[base + k], lr, [b1, b2, eps], c1, c2);
        }
    });
}

/// One Adam step of one variable.
#[inline(always)]
fn adam_one(x: &mut f32, (m, v): &mut (f32, f32), g: f32, lr: f32, [b1, b2, eps]: [f32; 3], c1: f32, c2: f32) {
    *m = b1 * *m + (1.0 - b1) * g;
    *v = b2 * *v + (1.0 - b2) * g * g;
    *x -= lr * (*m / c1) / ((*v / c2).sqrt() + eps);
}

/// The Adam step of one pixel's depth (then clamped to `[lo, hi]`) and normal at once: the four
/// variables are the four lanes of one [`Vec4`], each lane computed exactly as [`adam_one`]
/// would. `moments` holds the lanes' m and v.
#[derive(Clone, Copy)]
struct PixelAdam {
    lr: Vec4,
    c1: Vec4,
    c2: Vec4,
    b1: Vec4,
    b2: Vec4,
    one_b1: Vec4,
    one_b2: Vec4,
    eps: Vec4,
    lo: f32,
    hi: f32,
}

impl PixelAdam {
    fn new(step: &StepRates, [b1, b2, eps]: [f32; 3], [lo, hi]: [f32; 2]) -> Self {
        let (b1, b2) = (Vec4::splat(b1), Vec4::splat(b2));
        Self {
            lr: Vec4::new(step.lr_depth, step.lr_normal, step.lr_normal, step.lr_normal),
            c1: Vec4::splat(step.c1),
            c2: Vec4::splat(step.c2),
            b1,
            b2,
            one_b1: Vec4::ONE - b1,
            one_b2: Vec4::ONE - b2,
            eps: Vec4::splat(eps),
            lo,
            hi,
        }
    }

    /// The step of one pixel's x = (D, n) with g = (∂L/∂D, ∂L/∂n); returns the new (D, n).
    #[inline(always)]
    fn step(&self, x: Vec4, [m, v]: &mut [Vec4; 2], g: Vec4) -> Vec4 {
        *m = self.b1 * *m + self.one_b1 * g;
        *v = self.b2 * *v + self.one_b2 * g * g;
        let x = x - self.lr * (*m / self.c1) / (lanes::sqrt(*v / self.c2) + self.eps);
        x.with_x(x.x.clamp(self.lo, self.hi))
    }
}

/// Smallest λ a step may leave (before the gauge shift).
pub const MIN_SCALE: f32 = 1e-3;

/// The variables of one level on the CPU, with their Adam moments and gradient scratch.
pub struct CpuVars {
    depth: Vec<f32>,
    normal: Vec<Vec3>,
    scales: [f32; 6],
    grad: Gradient,
    /// Per pixel: m and v of (depth, n.x, n.y, n.z).
    moments: Vec<[Vec4; 2]>,
    adam_s: Adam,
}

/// The CPU's per-level kernels for [`drive`] (public for the kernel-parity tests).
pub struct CpuKernels<'a> {
    params: &'a RefineParams,
}

impl LevelKernels for CpuKernels<'_> {
    type Error = SolveError;
    type Vars = CpuVars;
    const BACKEND: Backend = Backend::Cpu;

    fn chunk(&self, plan: &LevelPlan) -> usize {
        // Nothing to sync: return at each loss sample, so progress and cancellation keep pace.
        plan.log_every()
    }

    async fn begin_level(
        &mut self,
        level: &Level,
        _graph: &Graph,
        _plan: &LevelPlan,
        coarse: Option<(CpuVars, &Level)>,
        scales: &[f32; 6],
    ) -> Result<CpuVars, SolveError> {
        let (lo, hi) = (self.params.min_depth_m, self.params.max_depth_m);
        let (mut depth, normal, scales) = match coarse {
            None => {
                let depth = (0..level.len()).map(|i| scales[level.face[i] as usize] * level.depth_bar[i]).collect();
                (depth, level.normal_bar.clone(), *scales)
            }
            Some((v, coarse_level)) => {
                let (d, n) = upsample(coarse_level, &v.depth, &v.normal, level, &v.scales);
                (d, n, v.scales)
            }
        };
        depth.iter_mut().for_each(|d| *d = d.clamp(lo, hi));
        let n = level.len();
        let mut grad = Gradient::zeros(n);
        grad.load(level, &depth, &normal);
        Ok(CpuVars { depth, normal, scales, grad, moments: vec![[Vec4::ZERO; 2]; n], adam_s: Adam::new(6) })
    }

    async fn run(
        &mut self,
        v: &mut CpuVars,
        level: &Level,
        graph: &Graph,
        plan: &LevelPlan,
        first: usize,
        last: usize,
        losses: &mut Vec<LossParts>,
    ) -> Result<(), SolveError> {
        let params = self.params;
        let (lo, hi) = (params.min_depth_m, params.max_depth_m);
        // The iterations on a pool thread: their parallel passes then start from a worker instead
        // of being queued to the pool and waited for, three times per iteration (par::on_pool).
        super::par::on_pool(|| {
            for it in first..=last {
                let step = plan.step(params, it);
                if !step.update {
                    // The last evaluation only records the loss.
                    losses.push(loss_and_gradient_loaded(
                        level,
                        graph,
                        &v.depth,
                        &v.normal,
                        &v.scales,
                        params,
                        &mut v.grad,
                    ));
                    break;
                }
                // The loss at the current variables and, in the same pass, every pixel's Adam step.
                let adam = PixelAdam::new(&step, params.adam, [lo, hi]);
                let parts = loss_and_step(
                    level,
                    graph,
                    &mut v.depth,
                    &mut v.normal,
                    &mut v.moments,
                    &v.scales,
                    params,
                    &mut v.grad,
                    |x, mv, g| adam.step(x, mv, g),
                );
                losses.push(parts);
                if !parts.total.is_finite() {
                    break; // the driver reports the divergence
                }
                let (c1, c2) = (step.c1, step.c2);
                let gs: [f32; 6] = v.grad.scale.map(|g| g as f32);
                adam_step(&mut v.scales, &gs, &mut v.adam_s, step.lr_scale, params.adam, c1, c2);
                v.scales.iter_mut().for_each(|s| *s = s.max(MIN_SCALE));
                let shift = (plan.gauge - log_geomean(&v.scales)).exp();
                v.scales.iter_mut().for_each(|s| *s *= shift);
            }
        });
        Ok(())
    }

    async fn read(&mut self, v: &CpuVars, _level: &Level) -> Result<FinalVars, SolveError> {
        Ok(FinalVars { depth_m: v.depth.clone(), normals: v.normal.clone(), scales: v.scales })
    }

    async fn gradient(
        &mut self,
        v: &CpuVars,
        level: &Level,
        graph: &Graph,
    ) -> Result<(LossParts, GradientParts), SolveError> {
        let mut grad = Gradient::zeros(level.len());
        let parts = loss_and_gradient(level, graph, &v.depth, &v.normal, &v.scales, self.params, &mut grad);
        Ok((parts, GradientParts { depth: grad.depth, normal: grad.normal, scale: grad.scale }))
    }
}

impl CpuSolver {
    /// The per-level kernels, as [`drive`] runs them.
    pub fn kernels(params: &RefineParams) -> CpuKernels<'_> {
        CpuKernels { params }
    }

    /// [`Solver::solve`] with a closure sink, on this thread (it never waits).
    pub fn solve_sync(
        &self,
        problem: &Problem,
        initial_scales: [f32; 6],
        params: &RefineParams,
        progress: &mut dyn FnMut(Stage),
    ) -> Result<SolveOutput, SolveError> {
        run_ready(self.solve(problem, initial_scales, params, progress))
            .unwrap_or(Err(SolveError::Internal("the CPU solver waited on a closure sink")))
    }
}

impl Solver for CpuSolver {
    async fn solve<P: ProgressSink + ?Sized>(
        &self,
        problem: &Problem,
        initial_scales: [f32; 6],
        params: &RefineParams,
        progress: &mut P,
    ) -> Result<SolveOutput, SolveError> {
        let mut out = drive(&mut CpuKernels { params }, problem, initial_scales, params, progress).await?;
        out.backend_reason = format!(
            "CPU reference solver{}",
            if cfg!(all(target_arch = "wasm32", not(feature = "threads"))) {
                ", single-threaded"
            } else {
                ", multi-threaded"
            }
        );
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CubeFace, ErpGrid};
    use crate::optim::prepare::{derive_normals_without_model, prepare};
    use crate::optim::{FacePredictions, Method};
    use crate::synth::{simulate_model, ModelErrors, RoomScene};

    /// Level 1 upsampled from level 0 whose depth is λ·D̄ × 1.03 everywhere: depth-only levels
    /// carry that correction onto their own λ·D̄ (so their detail survives; where no coarse
    /// neighbour is within the range weight, the guide itself), levels with model normals
    /// interpolate the coarse depth.
    #[test]
    fn depth_only_levels_upsample_the_correction_and_keep_their_detail() {
        let scene = RoomScene::random(3);
        let rgb = scene.render_erp(ErpGrid::from_width(256).unwrap()).rgb;
        let sim = simulate_model(&scene.render_faces(CubeFace::new(64).unwrap()), &ModelErrors::default(), 3);
        let scales = [1.1, 0.9, 1.0, 1.2, 0.8, 1.05];
        let upsampled = |model_normals: bool| {
            let preds = FacePredictions {
                z_depth_m: sim.z_depth_m.clone(),
                normals_cam: model_normals.then(|| sim.normals_cam.clone()),
                per_face_affine: false,
            };
            let params = RefineParams::default();
            let mut prepared = prepare(&rgb, &preds, &params, Method::Rpg360).unwrap();
            derive_normals_without_model(&mut prepared, &scales, &params);
            let (coarse, fine) = (&prepared.levels[0], &prepared.levels[1]);
            assert_eq!(fine.depth_only(), !model_normals);
            let depth_c: Vec<f32> =
                (0..coarse.len()).map(|i| 1.03 * scales[coarse.face[i] as usize] * coarse.depth_bar[i]).collect();
            let (depth, _) = upsample(coarse, &depth_c, &coarse.normal_bar, fine, &scales);
            let guide: Vec<f32> = (0..fine.len()).map(|i| scales[fine.face[i] as usize] * fine.depth_bar[i]).collect();
            // The fraction of pixels at 1.03·λD̄ (the rest: no coarse neighbour within the range
            // weight, where the guide itself is used).
            depth.iter().zip(&guide).filter(|(d, g)| (*d / (1.03 * *g) - 1.0).abs() < 1e-5).count() as f64
                / fine.len() as f64
        };
        let depth_only = upsampled(false);
        assert!(depth_only > 0.97, "depth-only: {depth_only} of the pixels carry the correction exactly");
        let with_normals = upsampled(true);
        assert!(with_normals < 0.5, "with model normals the coarse depth is interpolated: {with_normals}");
    }
}
