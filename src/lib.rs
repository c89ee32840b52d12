//! rpg360: 360° monocular depth that runs entirely in the browser (and natively).
//!
//! An equirectangular (ERP) panorama is split into six 90° cube faces, a perspective depth
//! model predicts each face, the faces are merged back onto the ERP grid, and a graph
//! optimisation (RPG360) removes the scale jumps between faces. See `shared/METHOD.md` for the
//! method; the conventions every module uses are stated once in [`geometry`].
//!
//! Layout:
//! - the pure core, std + glam (+ rayon natively): [`geometry`] (ERP, cube faces, resampling),
//!   [`optim`] (the method: prepare, confidence, graph, alignment, loss, the solver driver and its
//!   CPU kernels), [`metrics`], [`synth`] (synthetic rooms, simulated model errors);
//! - formats over bytes: [`io`] (PNG/JPEG, depth PNG, .npy), [`export`] (PLY, GLB, EXR);
//! - the contract with callers: [`error`] ([`Error`], [`ErrorCode`]), [`progress`] (stages, sink),
//!   [`js_options`] (the JS API's options, keys and defaults);
//! - backends: `gpu` (the wgpu kernels of the same driver, feature `gpu`), [`backend`] (which
//!   solver runs and why), `model` (manifest and specs; tract inference with feature `onnx`) and `pipeline`
//!   (feature `onnx`);
//! - bindings: `web` (wasm-bindgen, wasm32 only); the CLI is the binary (`src/main.rs`, `src/cli/`).

// Index loops are the clearest form of the numeric kernels (and mirror the WGSL ones).
#![allow(clippy::needless_range_loop, clippy::too_many_arguments)]

pub mod backend;
pub mod error;
pub mod export;
pub mod geometry;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod io;
pub mod js_options;
pub mod metrics;
pub mod model;
pub mod optim;
pub(crate) mod par;
#[cfg(feature = "onnx")]
pub mod pipeline;
pub mod progress;
pub mod synth;

#[cfg(target_arch = "wasm32")]
pub mod web;

pub use error::{Error, ErrorCode, Result};
pub use geometry::{CubeFace, ErpFaceMap, ErpGrid, Face, FaceSet, GeometryError, Image};
pub use metrics::{evaluate_depth, DepthMetrics, EvalOptions};
pub use synth::RoomScene;
