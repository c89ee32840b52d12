//! The whole pipeline, platform-free: ERP → six faces → depth model per face → merge → align →
//! optimise (METHOD.md §2). Reports progress; the caller decides where files go.

use crate::geometry::{faces_from_erp_colour, FaceSet, Image};
use crate::model::{DepthModel, ModelError, OutputMeaning};
use crate::optim::cpu::CpuSolver;
use crate::optim::Solver;
use crate::optim::{refine_with, FacePredictions, Method, RefineParams, RefineResult, SolveError};
use crate::progress::{run_ready, ProgressSink, Stage};

/// Everything the pipeline produced.
#[derive(Clone, Debug)]
pub struct PipelineOutput {
    /// The refined panorama.
    pub refined: RefineResult,
    /// The model's face predictions (z-depth in metres, or relative units scaled to a 2 m median).
    pub faces: FacePredictions,
    /// The colour faces the model saw.
    pub face_rgb: FaceSet<[f32; 3]>,
    /// Whether depth is relative (the model is not metric).
    pub relative: bool,
    /// Seconds spent in the model.
    pub inference_seconds: f64,
    /// Seconds spent splitting the panorama into faces.
    pub split_seconds: f64,
}

/// Runs the model on the six faces of `rgb` and refines the result with the CPU solver, on this
/// thread (the closure sink never waits).
pub fn run_pipeline(
    rgb: &Image<[f32; 3]>,
    model: &DepthModel,
    face_size: usize,
    method: Method,
    params: &RefineParams,
    progress: &mut dyn FnMut(Stage),
) -> Result<PipelineOutput, crate::Error> {
    run_ready(run_pipeline_with(&CpuSolver, rgb, model, face_size, method, params, progress)).unwrap_or(Err(
        SolveError::BadParameter { name: "solver", value: 0.0, why: "an asynchronous solver needs run_pipeline_with" }
            .into(),
    ))
}

/// Runs the model on the six faces of `rgb` and refines the result with `solver`, reporting
/// every stage to `progress` (which may cancel).
pub async fn run_pipeline_with<S: Solver, P: ProgressSink + ?Sized>(
    solver: &S,
    rgb: &Image<[f32; 3]>,
    model: &DepthModel,
    face_size: usize,
    method: Method,
    params: &RefineParams,
    progress: &mut P,
) -> Result<PipelineOutput, crate::Error> {
    let cancelled = || crate::Error::Solve(SolveError::Cancelled);
    if progress.report(Stage::Split).await.is_break() {
        return Err(cancelled());
    }
    let t_split = web_time::Instant::now();
    let face_rgb = faces_from_erp_colour(rgb, face_size)?;
    let split_seconds = t_split.elapsed().as_secs_f64();
    if progress.report(Stage::Inference { done: 0, total: 6 }).await.is_break() {
        return Err(cancelled());
    }
    let t0 = web_time::Instant::now();
    let mut depth = Vec::with_capacity(6);
    let mut normals = Vec::with_capacity(6);
    for (index, face) in face_rgb.iter().enumerate() {
        let p = model.predict_face(face).map_err(|e| match e {
            ModelError::BadValues { model, bad, total } => {
                ModelError::BadValues { model: format!("{model} (face {index})"), bad, total }
            }
            other => other,
        })?;
        depth.push(p.z_depth);
        normals.push(p.normals_cam);
        if progress.report(Stage::Inference { done: index + 1, total: 6 }).await.is_break() {
            return Err(cancelled());
        }
    }
    let inference_seconds = t0.elapsed().as_secs_f64();
    let relative = model.spec().meaning == OutputMeaning::RelativeDepth;
    if relative {
        // One global factor keeps the faces' ratios (which the seam alignment fixes) and puts the
        // median at 2 m, inside the solver's metric depth range.
        let mut all: Vec<f32> =
            depth.iter().flat_map(|d| d.pixels.iter().copied()).filter(|v| v.is_finite() && *v > 0.0).collect();
        if !all.is_empty() {
            let mid = all.len() / 2;
            let median = *all.select_nth_unstable_by(mid, f32::total_cmp).1;
            let k = 2.0 / median;
            depth.iter_mut().for_each(|d| d.pixels.iter_mut().for_each(|v| *v *= k));
        }
    }
    let mut it = depth.into_iter();
    let z_depth_m: FaceSet<f32> = std::array::from_fn(|_| it.next().unwrap_or_else(|| Image::filled(0, 0, 0.0)));
    let normals_cam = if normals.iter().all(|n| n.is_some()) {
        let mut it = normals.into_iter().flatten();
        Some(std::array::from_fn(|_| it.next().unwrap_or_else(|| Image::filled(0, 0, glam::Vec3::ZERO))))
    } else {
        None
    };
    let faces = FacePredictions { z_depth_m, normals_cam };
    let refined = refine_with(solver, rgb, &faces, method, params, progress).await?;
    Ok(PipelineOutput { refined, faces, face_rgb, relative, inference_seconds, split_seconds })
}
