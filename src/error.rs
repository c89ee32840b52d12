//! The crate's top-level error: one variant per module error, each handled once where it is
//! raised and carried to the caller (the CLI prints it, the wasm bindings turn it into a JS
//! `Error`).

use crate::geometry::GeometryError;
use crate::io::IoError;
use crate::metrics::MetricsError;
use crate::optim::SolveError;

/// Any error rpg360 reports.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// ERP or cubemap sizes.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// Decoding and encoding files.
    #[error(transparent)]
    Io(#[from] IoError),
    /// Evaluation.
    #[error(transparent)]
    Metrics(#[from] MetricsError),
    /// Refinement (merge, alignment, optimisation).
    #[error(transparent)]
    Solve(#[from] SolveError),
    /// Loading or running a depth model.
    #[cfg(feature = "onnx")]
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
}

/// Result with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
