//! The GPU implementation of [`Solver`]: the whole optimisation of optim::cpu in WGSL compute
//! kernels (shaders/solver_*.wgsl), same maths, same schedule, same clamping and gauge. The
//! schedule itself (levels, step table, loss log, progress, cancellation, divergence) is the one
//! driver of [`crate::optim::solver`]; this file is the GPU's [`LevelKernels`], in three parts:
//! upload (a level's problem: pixels, graph, reverse adjacency, step table, bind groups), encode
//! (five dispatches per iteration in one compute pass: geometry (n̂, P), plane terms (pass 1),
//! gather (pass 2 + data terms), Adam on the pixels, finish (reduction, loss log, Adam on λ)) and
//! readback (the loss log after each chunk of about a tenth of a level, and the final result).
//! λ stays on the GPU; levels change on the GPU (solver_upsample). Reductions are f32 on the GPU
//! (f64 on the CPU): the two agree to rounding, and the parity tests state the tolerance.

use crate::optim::graph::Graph;
use crate::optim::loss::{partial, LossParts};
use crate::optim::prepare::{Level, Problem};
use crate::optim::solver::{drive, Backend, FinalVars, GradientParts, LevelKernels, LevelPlan, SolveOutput, Solver};
use crate::optim::{RefineParams, SolveError};
use crate::progress::ProgressSink;
use glam::Vec3;

use super::context::{GpuContext, GpuOptions};
use super::layout::{state, Kernel, LevelParams, PixelStatic, Step, KERNELS, PARTIALS, WORKGROUP};
use super::GpuError;

/// The WebGPU/wgpu solver.
pub struct GpuSolver {
    ctx: GpuContext,
    /// One pipeline per kernel, in [`Kernel`] order.
    pipelines: Vec<wgpu::ComputePipeline>,
    lose_device_after_level: Option<usize>,
}

const STORAGE: wgpu::BufferUsages =
    wgpu::BufferUsages::STORAGE.union(wgpu::BufferUsages::COPY_DST).union(wgpu::BufferUsages::COPY_SRC);
const READBACK: wgpu::BufferUsages = wgpu::BufferUsages::MAP_READ.union(wgpu::BufferUsages::COPY_DST);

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
        let pipelines = KERNELS
            .iter()
            .map(|def| {
                let module = ctx.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(def.name),
                    source: wgpu::ShaderSource::Wgsl(def.kernel.source().into()),
                });
                ctx.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(def.name),
                    layout: None,
                    module: &module,
                    entry_point: Some("main"),
                    compilation_options: Default::default(),
                    cache: None,
                })
            })
            .collect();
        if let Some(e) = scope.pop().await {
            return Err(GpuError::Failed(format!("compiling the solver kernels failed: {e}")));
        }
        ctx.take_error()?;
        Ok(Self { ctx, pipelines, lose_device_after_level: None })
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
    pub fn check_fits(&self, problem: &Problem, params: &RefineParams) -> Result<(), GpuError> {
        let limits = self.ctx.device.limits();
        let max_binding = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        for (level, _) in problem.levels() {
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

    fn pipeline(&self, kernel: Kernel) -> &wgpu::ComputePipeline {
        &self.pipelines[kernel as usize]
    }

    /// A bind group of `kernel` from buffers named as its WGSL bindings ([`KERNELS`]).
    fn bind(&self, kernel: Kernel, named: &[(&str, &wgpu::Buffer)]) -> Result<wgpu::BindGroup, GpuError> {
        let def = kernel.def();
        if named.len() != def.bindings.len() {
            return Err(GpuError::Failed(format!(
                "{} binds {} buffers, not {}",
                def.name,
                def.bindings.len(),
                named.len()
            )));
        }
        let mut entries = Vec::with_capacity(named.len());
        for (name, buffer) in named {
            let Some(binding) = def.bindings.iter().position(|b| b == name) else {
                return Err(GpuError::Failed(format!("{} has no binding named {name}", def.name)));
            };
            entries.push(wgpu::BindGroupEntry { binding: binding as u32, resource: buffer.as_entire_binding() });
        }
        Ok(self.ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(def.name),
            layout: &self.pipeline(kernel).get_bind_group_layout(0),
            entries: &entries,
        }))
    }

    /// The per-level kernels for `problem`, as the driver runs them.
    pub fn kernels<'a>(&'a self, problem: &Problem, scales: &[f32; 6], params: &'a RefineParams) -> GpuKernels<'a> {
        GpuKernels::new(self, problem, scales, params)
    }

    /// Solves on the GPU, keeping apart failures of the problem and failures of the GPU (which a
    /// caller can answer by running the CPU solver instead).
    pub async fn try_solve<P: ProgressSink + ?Sized>(
        &self,
        problem: &Problem,
        initial_scales: [f32; 6],
        params: &RefineParams,
        progress: &mut P,
    ) -> Result<SolveOutput, SolveFailure> {
        params.validate()?;
        self.check_fits(problem, params)?;
        let mut kernels = self.kernels(problem, &initial_scales, params);
        let mut out = drive(&mut kernels, problem, initial_scales, params, progress).await?;
        out.backend_reason = format!("WebGPU solver on {}", self.ctx.adapter);
        Ok(out)
    }
}

/// The GPU's per-level kernels for the driver, with the buffers of one solve that every level
/// shares (sized for the finest level). Public for the kernel-parity tests.
pub struct GpuKernels<'a> {
    gpu: &'a GpuSolver,
    params: &'a RefineParams,
    state: wgpu::Buffer,
    geo: wgpu::Buffer,
    grads: wgpu::Buffer,
    factors: wgpu::Buffer,
    partials: wgpu::Buffer,
    loss_staging: wgpu::Buffer,
}

/// One level on the GPU: its variables and what its iterations bind.
pub struct GpuLevel {
    vars: wgpu::Buffer,
    /// The level's pixels (the next level's correction upsampling reads D̄ and the face).
    pix: wgpu::Buffer,
    loss_log: wgpu::Buffer,
    /// Geometry, plane terms, gather, Adam, finish.
    iteration: [(Kernel, wgpu::BindGroup); 5],
    groups: u32,
}

impl<'a> GpuKernels<'a> {
    fn new(gpu: &'a GpuSolver, problem: &Problem, initial_scales: &[f32; 6], params: &'a RefineParams) -> Self {
        let n_max = problem.finest().len() as u64;
        let k_max = problem.levels().map(|(_, g)| g.k()).max().unwrap_or(1) as u64;
        let groups_max = (n_max as u32).div_ceil(WORKGROUP) as u64;
        let max_iters = params.iterations.iter().copied().max().unwrap_or(0) as u64;
        let mut state_init = [0f32; state::LEN];
        state_init[state::SCALE..state::SCALE + 6].copy_from_slice(initial_scales);
        state_init[state::GAUGE] = crate::optim::solver::log_geomean(initial_scales);
        Self {
            gpu,
            params,
            state: gpu.buffer("state", bytemuck::cast_slice(&state_init), STORAGE),
            geo: gpu.zeroed("geo", n_max * 32, STORAGE),
            grads: gpu.zeroed("grads", n_max * 16, STORAGE),
            factors: gpu.zeroed("edge factors", n_max * k_max * 8, STORAGE),
            partials: gpu.zeroed("partials", groups_max * PARTIALS as u64 * 4, STORAGE),
            loss_staging: gpu.zeroed("loss staging", (max_iters + 1) * 16, READBACK),
        }
    }

    /// Upload: the level's constants, pixels, graph and step table, and its bind groups.
    fn upload(
        &self,
        level: &Level,
        graph: &Graph,
        plan: &LevelPlan,
        coarse: Option<&(GpuLevel, &Level)>,
    ) -> Result<(GpuLevel, wgpu::BindGroup), GpuError> {
        let (gpu, params) = (self.gpu, self.params);
        let n = level.len();
        let groups = (n as u32).div_ceil(WORKGROUP);
        let reverse = graph.reverse();
        let pix: Vec<PixelStatic> = (0..n)
            .map(|i| PixelStatic {
                dir: level.dirs[i].to_array(),
                depth_bar: level.depth_bar[i],
                normal_bar: level.normal_bar[i].to_array(),
                confidence: level.confidence[i],
                face: level.face[i] as u32,
                rev_start: reverse.offset[i],
                rev_end: reverse.offset[i + 1],
                _pad: 0,
            })
            .collect();
        let edges: Vec<[u32; 2]> =
            graph.neighbours().iter().zip(graph.weights()).map(|(&j, &w)| [j, w.to_bits()]).collect();
        let steps: Vec<Step> = (0..=plan.iterations)
            .map(|it| {
                let s = plan.step(params, it);
                Step {
                    lr_depth: s.lr_depth,
                    lr_normal: s.lr_normal,
                    lr_scale: s.lr_scale,
                    c1: s.c1,
                    c2: s.c2,
                    update: s.update as u32,
                    _pad0: 0,
                    _pad1: 0,
                }
            })
            .collect();
        let [beta1, beta2, adam_eps] = params.adam;
        let lp = LevelParams {
            n: n as u32,
            k: graph.k() as u32,
            width: level.grid.width() as u32,
            height: level.grid.height() as u32,
            alpha: params.alpha,
            planar_scale: params.w_planar / n as f32,
            data_scale: 1.0 / level.confidence_sum,
            w_depth: params.w_depth,
            w_normal: params.w_normal,
            w_planar: params.w_planar,
            min_depth: params.min_depth_m,
            max_depth: params.max_depth_m,
            beta1,
            beta2,
            adam_eps,
            inv_n: 1.0 / n as f32,
            coarse_width: coarse.map_or(0, |c| c.1.grid.width() as u32),
            coarse_height: coarse.map_or(0, |c| c.1.grid.height() as u32),
            groups,
            upsample_correction: level.depth_only() as u32,
        };
        let lp = gpu.buffer("level params", bytemuck::bytes_of(&lp), wgpu::BufferUsages::UNIFORM);
        let pix = gpu.buffer("pixels", bytemuck::cast_slice(&pix), STORAGE);
        let edges = gpu.buffer("edges", bytemuck::cast_slice(&edges), STORAGE);
        let rev_edge = gpu.buffer("reverse edges", bytemuck::cast_slice(&reverse.edge), STORAGE);
        let steps = gpu.buffer("steps", bytemuck::cast_slice(&steps), STORAGE);
        let vars = gpu.zeroed("vars", n as u64 * 16, STORAGE);
        let moments = gpu.zeroed("moments", n as u64 * 32, STORAGE);
        let loss_log = gpu.zeroed("loss log", (plan.iterations as u64 + 1) * 16, STORAGE);
        let (state, geo, grads, factors, partials) =
            (&self.state, &self.geo, &self.grads, &self.factors, &self.partials);
        let start = match coarse {
            None => gpu.bind(Kernel::Init, &[("lp", &lp), ("pix", &pix), ("vars", &vars), ("state", state)])?,
            Some((c, _)) => gpu.bind(
                Kernel::Upsample,
                &[
                    ("lp", &lp),
                    ("pix", &pix),
                    ("coarse", &c.vars),
                    ("coarse_pix", &c.pix),
                    ("vars", &vars),
                    ("state", state),
                ],
            )?,
        };
        let iteration = [
            (
                Kernel::Geometry,
                gpu.bind(Kernel::Geometry, &[("lp", &lp), ("pix", &pix), ("vars", &vars), ("geo", geo)])?,
            ),
            (
                Kernel::PlaneTerms,
                gpu.bind(
                    Kernel::PlaneTerms,
                    &[
                        ("lp", &lp),
                        ("pix", &pix),
                        ("geo", geo),
                        ("edges", &edges),
                        ("factors", factors),
                        ("grads", grads),
                        ("partials", partials),
                    ],
                )?,
            ),
            (
                Kernel::Gather,
                gpu.bind(
                    Kernel::Gather,
                    &[
                        ("lp", &lp),
                        ("pix", &pix),
                        ("geo", geo),
                        ("factors", factors),
                        ("rev_edge", &rev_edge),
                        ("grads", grads),
                        ("partials", partials),
                        ("state", state),
                    ],
                )?,
            ),
            (
                Kernel::Adam,
                gpu.bind(
                    Kernel::Adam,
                    &[
                        ("lp", &lp),
                        ("grads", grads),
                        ("vars", &vars),
                        ("moments", &moments),
                        ("steps", &steps),
                        ("state", state),
                    ],
                )?,
            ),
            (
                Kernel::Finish,
                gpu.bind(
                    Kernel::Finish,
                    &[
                        ("lp", &lp),
                        ("partials", partials),
                        ("state", state),
                        ("steps", &steps),
                        ("loss_log", &loss_log),
                    ],
                )?,
            ),
        ];
        Ok((GpuLevel { vars, pix, loss_log, iteration, groups }, start))
    }

    /// Encode: iterations `first..=last` into one compute pass (the last evaluation of a level
    /// skips Adam on the pixels; solver_finish skips λ's step by the step table).
    fn encode(&self, enc: &mut wgpu::CommandEncoder, lvl: &GpuLevel, first: usize, last: usize, iterations: usize) {
        let mut pass = enc.begin_compute_pass(&Default::default());
        for it in first..=last {
            for (kernel, bind_group) in &lvl.iteration {
                if *kernel == Kernel::Adam && it == iterations {
                    continue;
                }
                pass.set_pipeline(self.gpu.pipeline(*kernel));
                pass.set_bind_group(0, bind_group, &[]);
                pass.dispatch_workgroups(if *kernel == Kernel::Finish { 1 } else { lvl.groups }, 1, 1);
            }
        }
    }
}

impl LevelKernels for GpuKernels<'_> {
    type Error = SolveFailure;
    type Vars = GpuLevel;
    const BACKEND: Backend = Backend::WebGpu;

    fn chunk(&self, plan: &LevelPlan) -> usize {
        // A host sync (loss readback) about ten times a level.
        plan.iterations.div_ceil(10)
    }

    async fn begin_level(
        &mut self,
        level: &Level,
        graph: &Graph,
        plan: &LevelPlan,
        coarse: Option<(GpuLevel, &Level)>,
        _scales: &[f32; 6],
    ) -> Result<GpuLevel, SolveFailure> {
        self.gpu.ctx.take_error()?;
        let (lvl, start) = self.upload(level, graph, plan, coarse.as_ref())?;
        let mut enc = self.gpu.ctx.device.create_command_encoder(&Default::default());
        // Fresh Adam moments of λ and iteration 0 for the level (λ itself carries over).
        let from = (state::M * 4) as u64;
        enc.clear_buffer(&self.state, from, Some((state::ITER * 4 + 4) as u64 - from));
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(self.gpu.pipeline(if coarse.is_none() { Kernel::Init } else { Kernel::Upsample }));
            pass.set_bind_group(0, &start, &[]);
            pass.dispatch_workgroups(lvl.groups, 1, 1);
        }
        self.gpu.ctx.queue.submit([enc.finish()]);
        Ok(lvl)
    }

    async fn run(
        &mut self,
        lvl: &mut GpuLevel,
        _level: &Level,
        _graph: &Graph,
        plan: &LevelPlan,
        first: usize,
        last: usize,
        losses: &mut Vec<LossParts>,
    ) -> Result<(), SolveFailure> {
        let mut enc = self.gpu.ctx.device.create_command_encoder(&Default::default());
        self.encode(&mut enc, lvl, first, last, plan.iterations);
        // Readback of the chunk's loss log.
        let bytes = ((last - first + 1) * 16) as u64;
        enc.copy_buffer_to_buffer(&lvl.loss_log, first as u64 * 16, &self.loss_staging, 0, bytes);
        self.gpu.ctx.queue.submit([enc.finish()]);
        let raw = self.gpu.ctx.read_back(&self.loss_staging, bytes).await?;
        let log: &[[f32; 4]] = bytemuck::cast_slice(&raw);
        losses.extend(log.iter().map(|&[total, planar, depth, normal]| LossParts {
            total: total as f64,
            planar: planar as f64,
            depth: depth as f64,
            normal: normal as f64,
        }));
        Ok(())
    }

    fn end_level(&mut self, plan: &LevelPlan) {
        if self.gpu.lose_device_after_level == Some(plan.level) {
            self.gpu.ctx.device.destroy();
        }
    }

    async fn read(&mut self, lvl: &GpuLevel, level: &Level) -> Result<FinalVars, SolveFailure> {
        let n = level.len() as u64;
        let state_bytes = (state::LEN * 4) as u64;
        let raw = self.read_buffers(&[(&lvl.vars, n * 16), (&self.state, state_bytes)]).await?;
        let vars: &[[f32; 4]] = bytemuck::cast_slice(&raw[0]);
        let st: &[f32] = bytemuck::cast_slice(&raw[1]);
        let depth_m: Vec<f32> = vars.iter().map(|v| v[3]).collect();
        let normals = vars.iter().map(|v| Vec3::new(v[0], v[1], v[2])).collect();
        let scales: [f32; 6] = std::array::from_fn(|c| st[state::SCALE + c]);
        if depth_m.iter().any(|d| !d.is_finite()) || scales.iter().any(|s| !s.is_finite()) {
            return Err(GpuError::Failed("the GPU returned non-finite values".into()).into());
        }
        Ok(FinalVars { depth_m, normals, scales })
    }

    async fn gradient(
        &mut self,
        lvl: &GpuLevel,
        level: &Level,
        _graph: &Graph,
    ) -> Result<(LossParts, GradientParts), SolveFailure> {
        let mut enc = self.gpu.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            for (kernel, bind_group) in &lvl.iteration[..3] {
                pass.set_pipeline(self.gpu.pipeline(*kernel));
                pass.set_bind_group(0, bind_group, &[]);
                pass.dispatch_workgroups(lvl.groups, 1, 1);
            }
        }
        self.gpu.ctx.queue.submit([enc.finish()]);
        let n = level.len() as u64;
        let partial_bytes = lvl.groups as u64 * PARTIALS as u64 * 4;
        let raw = self.read_buffers(&[(&self.grads, n * 16), (&self.partials, partial_bytes)]).await?;
        let grads: &[[f32; 4]] = bytemuck::cast_slice(&raw[0]);
        let partials: &[f32] = bytemuck::cast_slice(&raw[1]);
        let mut sums = [0f64; PARTIALS];
        for group in partials.chunks_exact(PARTIALS) {
            for (s, p) in sums.iter_mut().zip(group) {
                *s += *p as f64;
            }
        }
        let data_scale = 1.0 / level.confidence_sum as f64;
        let p = self.params;
        let planar = sums[partial::PLANAR] / n as f64;
        let (depth, normal) = (sums[partial::DEPTH] * data_scale, sums[partial::NORMAL] * data_scale);
        let total = p.w_planar as f64 * planar + p.w_depth as f64 * depth + p.w_normal as f64 * normal;
        let gradient = GradientParts {
            depth: grads.iter().map(|g| g[3]).collect(),
            normal: grads.iter().map(|g| Vec3::new(g[0], g[1], g[2])).collect(),
            scale: std::array::from_fn(|c| sums[partial::SCALE + c] * data_scale),
        };
        Ok((LossParts { total, planar, depth, normal }, gradient))
    }
}

impl GpuKernels<'_> {
    /// Readback: copies the buffers' first bytes to one staging buffer and maps it.
    async fn read_buffers(&self, buffers: &[(&wgpu::Buffer, u64)]) -> Result<Vec<Vec<u8>>, GpuError> {
        let total: u64 = buffers.iter().map(|(_, b)| b).sum();
        let staging = self.gpu.zeroed("readback staging", total, READBACK);
        let mut enc = self.gpu.ctx.device.create_command_encoder(&Default::default());
        let mut offset = 0;
        for (buffer, bytes) in buffers {
            enc.copy_buffer_to_buffer(buffer, 0, &staging, offset, *bytes);
            offset += bytes;
        }
        self.gpu.ctx.queue.submit([enc.finish()]);
        let raw = self.gpu.ctx.read_back(&staging, total).await?;
        let mut out = Vec::with_capacity(buffers.len());
        let mut at = 0usize;
        for (_, bytes) in buffers {
            out.push(raw[at..at + *bytes as usize].to_vec());
            at += *bytes as usize;
        }
        Ok(out)
    }
}

/// Why a GPU solve stopped: the problem itself (the CPU would fail too), or the GPU.
#[derive(Debug)]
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
        problem: &Problem,
        initial_scales: [f32; 6],
        params: &RefineParams,
        progress: &mut P,
    ) -> Result<SolveOutput, SolveError> {
        self.try_solve(problem, initial_scales, params, progress).await.map_err(|f| match f {
            SolveFailure::Problem(e) => e,
            SolveFailure::Gpu(e) => SolveError::GpuUnavailable(e.to_string()),
        })
    }
}
