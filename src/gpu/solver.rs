//! The GPU implementation of [`Solver`]: the whole optimisation of optim::cpu in WGSL compute
//! kernels (shaders/solver_*.wgsl), same maths, same schedule, same clamping and gauge.
//!
//! Per level: the problem (pixels, graph, reverse adjacency, step table) is uploaded once; each
//! iteration is five dispatches in one compute pass — geometry (n̂, P), plane terms (pass 1),
//! gather (pass 2 + data terms), Adam on the pixels, finish (reduction, loss log, Adam on λ).
//! λ stays on the GPU; levels change on the GPU (solver_upsample). The host reads back only the
//! loss log, after each chunk of about a tenth of a level (progress, divergence, cancellation),
//! and the final result. Reductions are f32 on the GPU (f64 on the CPU): the two agree to
//! rounding, and the parity test states the tolerance.

use crate::optim::cpu::{Progress, SolveOutput, Solver};
use crate::optim::prepare::{Level, Prepared};
use crate::optim::{LevelLog, RefineParams, SolveError};
use crate::progress::{ProgressSink, Stage};
use glam::Vec3;

use super::context::{GpuContext, GpuOptions};
use super::layout::{state, LevelParams, PixelStatic, Step, PARTIALS, WORKGROUP};
use super::GpuError;

/// The kernels, each prepended with the shared declarations (as the device compiles them).
pub const KERNELS: [(&str, &str); 7] = [
    ("solver_init", include_str!("../../shaders/solver_init.wgsl")),
    ("solver_upsample", include_str!("../../shaders/solver_upsample.wgsl")),
    ("solver_geometry", include_str!("../../shaders/solver_geometry.wgsl")),
    ("solver_plane_terms", include_str!("../../shaders/solver_plane_terms.wgsl")),
    ("solver_gather", include_str!("../../shaders/solver_gather.wgsl")),
    ("solver_adam", include_str!("../../shaders/solver_adam.wgsl")),
    ("solver_finish", include_str!("../../shaders/solver_finish.wgsl")),
];

/// The declarations every kernel shares.
pub const COMMON: &str = include_str!("../../shaders/solver_common.wgsl");

/// The full WGSL source of a kernel.
pub fn kernel_source(body: &str) -> String {
    format!("{COMMON}\n{body}")
}

struct Pipelines {
    init: wgpu::ComputePipeline,
    upsample: wgpu::ComputePipeline,
    geometry: wgpu::ComputePipeline,
    plane_terms: wgpu::ComputePipeline,
    gather: wgpu::ComputePipeline,
    adam: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
}

/// The WebGPU/wgpu solver.
pub struct GpuSolver {
    ctx: GpuContext,
    pipelines: Pipelines,
    lose_device_after_level: Option<usize>,
}

const STORAGE: wgpu::BufferUsages =
    wgpu::BufferUsages::STORAGE.union(wgpu::BufferUsages::COPY_DST).union(wgpu::BufferUsages::COPY_SRC);

/// Bytes of the largest buffer of one level, with its name.
fn largest_buffer(level: &Level, k: usize) -> (&'static str, u64) {
    let n = level.len() as u64;
    let k = k as u64;
    [
        ("edges", n * k * 8),
        ("edge factors", n * k * 8),
        ("reverse edges", n * k * 4),
        ("pixels", n * 48),
        ("geometry", n * 32),
        ("moments", n * 32),
    ]
    .into_iter()
    .max_by_key(|(_, b)| *b)
    .unwrap_or(("pixels", 0))
}

impl GpuSolver {
    /// Opens a device and compiles the kernels.
    pub async fn new(options: &GpuOptions) -> Result<Self, GpuError> {
        let ctx = GpuContext::request(options).await?;
        let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let make = |name: &str, body: &str| {
            let module = ctx.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(name),
                source: wgpu::ShaderSource::Wgsl(kernel_source(body).into()),
            });
            ctx.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(name),
                layout: None,
                module: &module,
                entry_point: Some("main"),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let [init, upsample, geometry, plane_terms, gather, adam, finish] = KERNELS.map(|(n, b)| make(n, b));
        if let Some(e) = scope.pop().await {
            return Err(GpuError::Failed(format!("compiling the solver kernels failed: {e}")));
        }
        ctx.take_error()?;
        Ok(Self {
            ctx,
            pipelines: Pipelines { init, upsample, geometry, plane_terms, gather, adam, finish },
            lose_device_after_level: None,
        })
    }

    /// The adapter, as "name (backend, device type)".
    pub fn adapter(&self) -> &str {
        &self.ctx.adapter
    }

    /// Whether the adapter is a CPU rasteriser (lavapipe, SwiftShader).
    pub fn is_software(&self) -> bool {
        self.ctx.software
    }

    /// Test hook: destroys the device once the given level is done, as a lost GPU would
    /// (the caller must then fall back to the CPU).
    #[doc(hidden)]
    pub fn lose_device_after_level(&mut self, level: usize) {
        self.lose_device_after_level = Some(level);
    }

    /// Whether every buffer of the problem fits the device's limits; the error names the buffer.
    pub fn check_fits(&self, prepared: &Prepared, params: &RefineParams) -> Result<(), GpuError> {
        let limits = self.ctx.device.limits();
        let max_binding = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        for level in &prepared.levels {
            let (what, bytes) = largest_buffer(level, params.neighbours);
            if bytes > max_binding {
                return Err(GpuError::TooLarge {
                    what,
                    width: level.grid.width(),
                    mib: bytes.div_ceil(1 << 20),
                    limit_mib: max_binding >> 20,
                });
            }
            let groups = (level.len() as u32).div_ceil(WORKGROUP);
            if groups > limits.max_compute_workgroups_per_dimension {
                return Err(GpuError::TooManyGroups {
                    width: level.grid.width(),
                    groups,
                    limit: limits.max_compute_workgroups_per_dimension,
                });
            }
        }
        if limits.max_storage_buffers_per_shader_stage < 7 || limits.max_compute_invocations_per_workgroup < WORKGROUP {
            return Err(GpuError::NoAdapter(format!(
                "{} has too few storage buffers or invocations",
                self.ctx.adapter
            )));
        }
        Ok(())
    }

    /// A buffer holding `contents`. Not `create_buffer_init`: that maps at creation and panics on
    /// a lost device, where this records an error that the next readback reports.
    fn buffer(&self, label: &str, contents: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
        let size = (contents.len() as u64).next_multiple_of(4).max(16);
        let buffer = self.zeroed(label, size, usage | wgpu::BufferUsages::COPY_DST);
        let aligned = contents.len() / 4 * 4;
        self.ctx.queue.write_buffer(&buffer, 0, &contents[..aligned]);
        if aligned < contents.len() {
            let mut tail = [0u8; 4];
            tail[..contents.len() - aligned].copy_from_slice(&contents[aligned..]);
            self.ctx.queue.write_buffer(&buffer, aligned as u64, &tail);
        }
        buffer
    }

    fn zeroed(&self, label: &str, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
        self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(16),
            usage,
            mapped_at_creation: false,
        })
    }

    fn bind(&self, pipeline: &wgpu::ComputePipeline, buffers: &[&wgpu::Buffer]) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
            .collect();
        self.ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        })
    }

    /// Solves on the GPU, keeping apart failures of the problem and failures of the GPU (which a
    /// caller can answer by running the CPU solver instead).
    pub async fn try_solve<P: ProgressSink + ?Sized>(
        &self,
        prepared: &Prepared,
        initial_scales: [f32; 6],
        params: &RefineParams,
        progress: &mut P,
    ) -> Result<SolveOutput, SolveFailure> {
        params.validate()?;
        self.check_fits(prepared, params)?;
        let dev = &self.ctx.device;
        let finest = prepared.levels.last().ok_or(GpuError::Failed("no levels".into()))?;
        let k_max = prepared.levels.iter().filter_map(|l| l.graph.as_ref().map(|g| g.k)).max().unwrap_or(1);
        let n_max = finest.len() as u64;
        let groups_max = (n_max as u32).div_ceil(WORKGROUP) as u64;
        let max_iters = params.iterations.iter().copied().max().unwrap_or(0) as u64;

        let gauge = initial_scales.iter().map(|s| s.ln()).sum::<f32>() / 6.0;
        let mut state_init = [0f32; state::LEN];
        state_init[state::SCALE..state::SCALE + 6].copy_from_slice(&initial_scales);
        state_init[state::GAUGE] = gauge;
        let state_buf = self.buffer("state", bytemuck::cast_slice(&state_init), STORAGE);
        let geo = self.zeroed("geo", n_max * 32, STORAGE);
        let grads = self.zeroed("grads", n_max * 16, STORAGE);
        let factors = self.zeroed("edge factors", n_max * k_max as u64 * 8, STORAGE);
        let partials = self.zeroed("partials", groups_max * PARTIALS as u64 * 4, STORAGE);
        let read_usage = wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST;
        let loss_staging = self.zeroed("loss staging", (max_iters + 1) * 16, read_usage);

        let (lo, hi) = (params.min_depth_m, params.max_depth_m);
        let [b1, b2, eps] = params.adam;
        let levels = prepared.levels.len();
        let mut logs = Vec::new();
        let mut prev: Option<(wgpu::Buffer, usize, usize)> = None;
        for (l, level) in prepared.levels.iter().enumerate() {
            let graph = level.graph.as_ref().ok_or(SolveError::BadParameter {
                name: "graph",
                value: l as f64,
                why: "the problem was prepared without graphs",
            })?;
            self.ctx.take_error()?;
            let start = web_time::Instant::now();
            let n = level.len();
            let k = graph.k;
            let groups = (n as u32).div_ceil(WORKGROUP);
            let sched = params.iterations.len() - levels + l;
            let iters = params.iterations[sched];
            let base_lr = params.learning_rates[sched];

            let pix: Vec<PixelStatic> = (0..n)
                .map(|i| PixelStatic {
                    dir: level.dirs[i].to_array(),
                    depth_bar: level.depth_bar[i],
                    normal_bar: level.normal_bar[i].to_array(),
                    confidence: level.confidence[i],
                    face: level.face[i] as u32,
                    rev_start: graph.rev_offset[i],
                    rev_end: graph.rev_offset[i + 1],
                    _pad: 0,
                })
                .collect();
            let edges: Vec<[u32; 2]> = graph.nbr.iter().zip(&graph.weight).map(|(&j, &w)| [j, w.to_bits()]).collect();
            let steps: Vec<Step> = (0..=iters)
                .map(|it| {
                    let lr = params.lr_at(base_lr, it, iters);
                    let t = it as i32 + 1;
                    Step {
                        lr_depth: lr * params.depth_lr_m,
                        lr_normal: lr * params.normal_lr,
                        lr_scale: lr * params.scale_lr,
                        c1: 1.0 - b1.powi(t),
                        c2: 1.0 - b2.powi(t),
                        update: (it < iters) as u32,
                        _pad0: 0,
                        _pad1: 0,
                    }
                })
                .collect();
            let lp = LevelParams {
                n: n as u32,
                k: k as u32,
                width: level.grid.width() as u32,
                height: level.grid.height() as u32,
                alpha: params.alpha,
                planar_scale: params.w_planar / n as f32,
                data_scale: 1.0 / level.confidence_sum,
                w_depth: params.w_depth,
                w_normal: params.w_normal,
                w_planar: params.w_planar,
                min_depth: lo,
                max_depth: hi,
                beta1: b1,
                beta2: b2,
                adam_eps: eps,
                inv_n: 1.0 / n as f32,
                coarse_width: prev.as_ref().map_or(0, |p| p.1 as u32),
                coarse_height: prev.as_ref().map_or(0, |p| p.2 as u32),
                groups,
                _pad: 0,
            };
            let lp_buf = self.buffer("level params", bytemuck::bytes_of(&lp), wgpu::BufferUsages::UNIFORM);
            let pix_buf = self.buffer("pixels", bytemuck::cast_slice(&pix), STORAGE);
            let edge_buf = self.buffer("edges", bytemuck::cast_slice(&edges), STORAGE);
            let rev_buf = self.buffer("reverse edges", bytemuck::cast_slice(&graph.rev_edge), STORAGE);
            let step_buf = self.buffer("steps", bytemuck::cast_slice(&steps), STORAGE);
            let vars = self.zeroed("vars", n as u64 * 16, STORAGE);
            let moments = self.zeroed("moments", n as u64 * 32, STORAGE);
            let loss_log = self.zeroed("loss log", (iters as u64 + 1) * 16, STORAGE);
            drop((pix, edges, steps));

            let p = &self.pipelines;
            let start_bg = match &prev {
                None => self.bind(&p.init, &[&lp_buf, &pix_buf, &vars, &state_buf]),
                Some((coarse, _, _)) => self.bind(&p.upsample, &[&lp_buf, &pix_buf, coarse, &vars, &state_buf]),
            };
            let geometry_bg = self.bind(&p.geometry, &[&lp_buf, &pix_buf, &vars, &geo]);
            let plane_bg =
                self.bind(&p.plane_terms, &[&lp_buf, &pix_buf, &geo, &edge_buf, &factors, &grads, &partials]);
            let gather_bg =
                self.bind(&p.gather, &[&lp_buf, &pix_buf, &geo, &factors, &rev_buf, &grads, &partials, &state_buf]);
            let adam_bg = self.bind(&p.adam, &[&lp_buf, &grads, &vars, &moments, &step_buf, &state_buf]);
            let finish_bg = self.bind(&p.finish, &[&lp_buf, &partials, &state_buf, &step_buf, &loss_log]);

            let log_every = (iters / 30).max(1);
            let chunk = iters.div_ceil(10).max(1);
            let mut log = Vec::new();
            let mut first = 0usize;
            while first <= iters {
                let last = (first + chunk - 1).min(iters);
                let mut enc = dev.create_command_encoder(&Default::default());
                if first == 0 {
                    // Fresh Adam moments of λ and iteration 0 for the level (λ itself carries over).
                    let from = (state::M * 4) as u64;
                    enc.clear_buffer(&state_buf, from, Some((state::ITER * 4 + 4) as u64 - from));
                }
                {
                    let mut pass = enc.begin_compute_pass(&Default::default());
                    if first == 0 {
                        pass.set_pipeline(if prev.is_none() { &p.init } else { &p.upsample });
                        pass.set_bind_group(0, &start_bg, &[]);
                        pass.dispatch_workgroups(groups, 1, 1);
                    }
                    for it in first..=last {
                        for (pipeline, bg) in [
                            (&p.geometry, &geometry_bg),
                            (&p.plane_terms, &plane_bg),
                            (&p.gather, &gather_bg),
                            (&p.adam, &adam_bg),
                        ] {
                            if it == iters && std::ptr::eq(pipeline, &p.adam) {
                                continue; // the last evaluation only records the final loss
                            }
                            pass.set_pipeline(pipeline);
                            pass.set_bind_group(0, bg, &[]);
                            pass.dispatch_workgroups(groups, 1, 1);
                        }
                        pass.set_pipeline(&p.finish);
                        pass.set_bind_group(0, &finish_bg, &[]);
                        pass.dispatch_workgroups(1, 1, 1);
                    }
                }
                let bytes = ((last - first + 1) * 16) as u64;
                enc.copy_buffer_to_buffer(&loss_log, first as u64 * 16, &loss_staging, 0, bytes);
                self.ctx.queue.submit([enc.finish()]);
                let raw = self.ctx.read_back(&loss_staging, bytes).await?;
                let losses: &[[f32; 4]] = bytemuck::cast_slice(&raw);
                for (offset, &[total, planar, depth, normal]) in losses.iter().enumerate() {
                    let it = first + offset;
                    if !total.is_finite() {
                        return Err(SolveError::Diverged { level: l, iteration: it, loss: total as f64 }.into());
                    }
                    if it % log_every == 0 || it == iters {
                        log.push((it, total as f64, planar as f64, depth as f64, normal as f64));
                        let report =
                            Progress { level: l, levels, iteration: it, iterations: iters, loss: total as f64 };
                        if progress.report(Stage::Solve(report)).await.is_break() {
                            return Err(SolveError::Cancelled.into());
                        }
                    }
                }
                first = last + 1;
            }
            logs.push(LevelLog {
                level: l,
                width: level.grid.width(),
                iterations: iters,
                loss: log,
                seconds: start.elapsed().as_secs_f64(),
            });
            if self.lose_device_after_level == Some(l) {
                dev.destroy();
            }
            prev = Some((vars, level.grid.width(), level.grid.height()));
        }

        let (vars, _, _) = prev.ok_or(GpuError::Failed("no levels".into()))?;
        let n = finest.len() as u64;
        let result_staging = self.zeroed(
            "result staging",
            n * 16 + (state::LEN * 4) as u64,
            wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        );
        let mut enc = dev.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(&vars, 0, &result_staging, 0, n * 16);
        enc.copy_buffer_to_buffer(&state_buf, 0, &result_staging, n * 16, (state::LEN * 4) as u64);
        self.ctx.queue.submit([enc.finish()]);
        let raw = self.ctx.read_back(&result_staging, n * 16 + (state::LEN * 4) as u64).await?;
        let (vars_raw, state_raw) = raw.split_at((n * 16) as usize);
        let vars: &[[f32; 4]] = bytemuck::cast_slice(vars_raw);
        let st: &[f32] = bytemuck::cast_slice(state_raw);
        let depth_m: Vec<f32> = vars.iter().map(|v| v[3]).collect();
        let normals =
            vars.iter().zip(&finest.dirs).map(|(v, s)| Vec3::new(v[0], v[1], v[2]).normalize_or(-*s)).collect();
        let scales = std::array::from_fn(|c| st[state::SCALE + c]);
        if depth_m.iter().any(|d| !d.is_finite()) || scales.iter().any(|s: &f32| !s.is_finite()) {
            return Err(GpuError::Failed("the GPU returned non-finite values".into()).into());
        }
        Ok(SolveOutput {
            depth_m,
            normals,
            scales,
            levels: logs,
            backend: "webgpu",
            backend_reason: format!("WebGPU solver on {}", self.ctx.adapter),
        })
    }
}

/// Why a GPU solve stopped: the problem itself (the CPU would fail too), or the GPU.
pub enum SolveFailure {
    /// Bad parameters, divergence, cancellation.
    Problem(SolveError),
    /// The device: lost, out of memory, a failed dispatch, too small.
    Gpu(GpuError),
}

impl From<SolveError> for SolveFailure {
    fn from(e: SolveError) -> Self {
        SolveFailure::Problem(e)
    }
}

impl From<GpuError> for SolveFailure {
    fn from(e: GpuError) -> Self {
        SolveFailure::Gpu(e)
    }
}

impl Solver for GpuSolver {
    async fn solve<P: ProgressSink + ?Sized>(
        &self,
        prepared: &Prepared,
        initial_scales: [f32; 6],
        params: &RefineParams,
        progress: &mut P,
    ) -> Result<SolveOutput, SolveError> {
        self.try_solve(prepared, initial_scales, params, progress).await.map_err(|f| match f {
            SolveFailure::Problem(e) => e,
            SolveFailure::Gpu(e) => SolveError::GpuUnavailable(e.to_string()),
        })
    }
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests {
    use super::*;

    /// Every kernel parses and validates with naga (the compiler inside wgpu), so a WGSL error
    /// fails `cargo test` on a machine without any GPU.
    #[test]
    fn every_kernel_validates_with_naga() {
        for (name, body) in KERNELS {
            let source = kernel_source(body);
            let module = naga::front::wgsl::parse_str(&source)
                .unwrap_or_else(|e| panic!("{name}.wgsl does not parse:\n{}", e.emit_to_string(&source)));
            let mut validator =
                naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty());
            validator
                .validate(&module)
                .unwrap_or_else(|e| panic!("{name}.wgsl does not validate:\n{}", e.emit_to_string(&source)));
            assert!(module.entry_points.iter().any(|e| e.name == "main"), "{name} has no main");
        }
        // Every shader file in shaders/ is a kernel or the common part (none forgotten).
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
        for entry in std::fs::read_dir(dir).unwrap() {
            let name = entry.unwrap().file_name().to_string_lossy().into_owned();
            if let Some(stem) = name.strip_suffix(".wgsl") {
                assert!(stem == "solver_common" || KERNELS.iter().any(|(k, _)| *k == stem), "{name} is not used");
            }
        }
    }

    /// The kernels' storage buffers stay within WebGPU's default 8 per stage.
    #[test]
    fn kernels_fit_the_default_binding_limits() {
        for (name, body) in KERNELS {
            let storage = body.matches("var<storage").count();
            assert!(storage <= 8, "{name} binds {storage} storage buffers");
        }
    }
}
