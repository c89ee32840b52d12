//! Which solver runs, and why: `auto` takes the GPU solver when an adapter with compute exists
//! and the problem fits its limits, else the CPU solver; `gpu` insists (and errors clearly when
//! it cannot); `cpu` never touches the GPU. A GPU that fails mid-run (device lost, a failed
//! dispatch, out of memory) is answered by running the CPU solver: the caller still gets a
//! result, and [`crate::optim::RefineResult::backend_reason`] says what happened.
//!
//! `auto` passes over software adapters (lavapipe, WARP natively; SwiftShader in a browser, which
//! reports itself as a CPU device): the CPU solver is faster than a rasteriser emulating a GPU on
//! the same cores (measured: 8.8× natively on lavapipe, 24× in Chromium on SwiftShader).

use crate::optim::cpu::CpuSolver;
use crate::optim::prepare::Problem;
use crate::optim::solver::{SolveOutput, Solver};
use crate::optim::{RefineParams, SolveError};
use crate::progress::ProgressSink;

/// The caller's choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendChoice {
    /// The GPU when it can, else the CPU.
    Auto,
    /// The GPU or an error.
    Gpu,
    /// The CPU.
    Cpu,
}

impl std::fmt::Display for BackendChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            BackendChoice::Auto => "auto",
            BackendChoice::Gpu => "gpu",
            BackendChoice::Cpu => "cpu",
        })
    }
}

impl std::str::FromStr for BackendChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(BackendChoice::Auto),
            "gpu" | "webgpu" => Ok(BackendChoice::Gpu),
            "cpu" => Ok(BackendChoice::Cpu),
            other => Err(format!("unknown backend '{other}': use auto, gpu (webgpu) or cpu")),
        }
    }
}

/// The selected solver: the GPU (if chosen and available) with the CPU behind it.
pub struct SolverBackend {
    choice: BackendChoice,
    #[cfg(feature = "gpu")]
    gpu: Option<crate::gpu::GpuSolver>,
    why_cpu: String,
    /// A software adapter that `auto` passed over.
    software_adapter: Option<String>,
}

impl std::fmt::Debug for SolverBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SolverBackend").field("choice", &self.choice).field("gpu", &self.gpu_adapter()).finish()
    }
}

impl SolverBackend {
    /// The CPU solver only.
    pub fn cpu(reason: impl Into<String>) -> Self {
        Self {
            choice: BackendChoice::Cpu,
            #[cfg(feature = "gpu")]
            gpu: None,
            why_cpu: reason.into(),
            software_adapter: None,
        }
    }

    /// Selects with the default adapters of this platform.
    pub async fn select(choice: BackendChoice) -> Result<Self, SolveError> {
        #[cfg(feature = "gpu")]
        return Self::select_with(choice, &crate::gpu::GpuOptions::default()).await;
        #[cfg(not(feature = "gpu"))]
        match choice {
            BackendChoice::Gpu => {
                Err(SolveError::GpuUnavailable("this build has no GPU solver (the `gpu` feature is off)".into()))
            }
            BackendChoice::Auto => Ok(Self::cpu("auto: this build has no GPU solver (the `gpu` feature is off)")),
            BackendChoice::Cpu => Ok(Self::cpu("the CPU solver was asked for")),
        }
    }

    /// Selects among the adapters that `options` allows (tests use no backends at all to prove
    /// the fallback).
    #[cfg(feature = "gpu")]
    pub async fn select_with(choice: BackendChoice, options: &crate::gpu::GpuOptions) -> Result<Self, SolveError> {
        if choice == BackendChoice::Cpu {
            return Ok(Self::cpu("the CPU solver was asked for"));
        }
        match crate::gpu::GpuSolver::new(options).await {
            Ok(gpu) if choice == BackendChoice::Auto && gpu.is_software() => Ok(Self {
                choice,
                why_cpu: format!(
                    "auto: the only GPU adapter is a software rasteriser ({}); the CPU solver is faster (ask for the GPU to use it anyway)",
                    gpu.adapter()
                ),
                software_adapter: Some(gpu.adapter().to_string()),
                gpu: None,
            }),
            Ok(gpu) => Ok(Self { choice, gpu: Some(gpu), why_cpu: String::new(), software_adapter: None }),
            Err(e) if choice == BackendChoice::Gpu => Err(SolveError::GpuUnavailable(e.to_string())),
            Err(e) => Ok(Self::cpu(format!("auto: {e}"))),
        }
    }

    /// The GPU adapter that will be tried first, if any.
    pub fn gpu_adapter(&self) -> Option<&str> {
        #[cfg(feature = "gpu")]
        return self.gpu.as_ref().map(|g| g.adapter());
        #[cfg(not(feature = "gpu"))]
        None
    }

    /// Test hook: the GPU device is destroyed after `level`, as a lost device would be.
    #[cfg(feature = "gpu")]
    #[doc(hidden)]
    pub fn lose_gpu_after_level(&mut self, level: usize) {
        if let Some(g) = &mut self.gpu {
            g.lose_device_after_level(level);
        }
    }

    /// Any GPU adapter found: the one that will run, or the software one `auto` passed over.
    pub fn any_adapter(&self) -> Option<&str> {
        self.gpu_adapter().or(self.software_adapter.as_deref())
    }

    /// Why the CPU would run (empty while the GPU is selected).
    pub fn cpu_reason(&self) -> &str {
        &self.why_cpu
    }
}

impl Solver for SolverBackend {
    async fn solve<P: ProgressSink + ?Sized>(
        &self,
        problem: &Problem,
        initial_scales: [f32; 6],
        params: &RefineParams,
        progress: &mut P,
    ) -> Result<SolveOutput, SolveError> {
        #[allow(unused_mut)]
        let mut why_cpu = self.why_cpu.clone();
        #[cfg(feature = "gpu")]
        if let Some(gpu) = &self.gpu {
            use crate::gpu::SolveFailure;
            let how = if self.choice == BackendChoice::Gpu { "asked for" } else { "auto" };
            match gpu.check_fits(problem, params) {
                Err(e) if self.choice == BackendChoice::Gpu => return Err(SolveError::GpuUnavailable(e.to_string())),
                Err(e) => why_cpu = format!("auto: {e}; the CPU solver ran instead"),
                Ok(()) => match gpu.try_solve(problem, initial_scales, params, progress).await {
                    Ok(mut out) => {
                        out.backend_reason = format!("{how}: {}", out.backend_reason);
                        return Ok(out);
                    }
                    Err(SolveFailure::Problem(e)) => return Err(e),
                    Err(SolveFailure::Gpu(e)) => {
                        why_cpu = format!("the WebGPU solver failed mid-run ({e}); the CPU solver ran instead")
                    }
                },
            }
        }
        let mut out = CpuSolver.solve(problem, initial_scales, params, progress).await?;
        out.backend_reason = format!("{why_cpu} — {}", out.backend_reason);
        Ok(out)
    }
}
