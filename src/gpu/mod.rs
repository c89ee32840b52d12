//! The wgpu backend of the solver (WebGPU in browsers; Vulkan, Metal, DX12 or GL natively, e.g.
//! Mesa's lavapipe in CI). It implements [`crate::optim::solver::Solver`], the interface of the CPU
//! reference, as [`crate::optim::solver::LevelKernels`] under the shared schedule driver, with WGSL kernels in `shaders/` (validated by naga in a native test, so a WGSL
//! error fails `cargo test` without any GPU). Nothing in optim depends on this module.

pub mod context;
pub mod layout;
pub mod solver;

pub use context::{GpuContext, GpuOptions};
pub use solver::{GpuSolver, SolveFailure};

/// Errors of the GPU backend. Every one of them makes `auto` run the CPU solver instead.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum GpuError {
    /// A JS global without `navigator.gpu` (Node, a browser without WebGPU).
    #[error("no WebGPU here (navigator.gpu is undefined)")]
    NoWebGpu,
    /// No adapter with compute.
    #[error("no GPU adapter with compute shaders: {0}")]
    NoAdapter(String),
    /// The adapter refused a device.
    #[error("the GPU adapter refused a device: {0}")]
    RequestDevice(String),
    /// A buffer of the problem exceeds the device's limits.
    #[error("the {what} buffer of the {width}-pixel-wide level needs {mib} MiB, but this GPU allows {limit_mib} MiB per buffer")]
    TooLarge { what: &'static str, width: usize, mib: u64, limit_mib: u64 },
    /// The level has more workgroups than one dispatch may have.
    #[error("the {width}-pixel-wide level needs {groups} workgroups, but this GPU allows {limit} per dispatch")]
    TooManyGroups { width: usize, groups: u32, limit: u32 },
    /// Validation, out of memory, device loss or a failed readback during the run.
    #[error("the GPU failed: {0}")]
    Failed(String),
}
