//! The whole pipeline, platform-free: ERP → six faces → depth model per face → merge → align →
//! optimise (METHOD.md §2). Reports progress; the caller decides where files go.

use crate::geometry::{faces_from_erp_colour_in_view, CubeView, FaceSet, Image};
use crate::model::{DepthModel, ModelError};
use crate::optim::affine::{faces_to_metric, AffineFit, FaceKind};
use crate::optim::cpu::CpuSolver;
use crate::optim::views::ViewFaces;
use crate::optim::Solver;
use crate::optim::{refine_views_with, FacePredictions, Method, RefineParams, RefineResult, SolveError};
use crate::progress::{run_ready, ProgressSink, Stage};

/// Everything the pipeline produced.
#[derive(Clone, Debug)]
pub struct PipelineOutput {
    /// The refined panorama.
    pub refined: RefineResult,
    /// The face predictions as metric z-depth (for a relative or disparity model, after the
    /// affine alignment of [`crate::optim::affine`]): what `refine --faces` reads back.
    pub faces: FacePredictions,
    /// With `params.views` > 1 (issue 15): the other cubemaps' face predictions, view 1 first,
    /// as `faces` is for view 0.
    pub more_views: Vec<FacePredictions>,
    /// How relative or disparity faces were brought to depth (None for a metric model).
    pub affine: Option<AffineFit>,
    /// The colour faces the model saw (view 0).
    pub face_rgb: FaceSet<[f32; 3]>,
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
    run_ready(run_pipeline_with(&CpuSolver, rgb, model, face_size, method, params, progress))
        .unwrap_or(Err(SolveError::Internal("the CPU solver waited on a closure sink").into()))
}

/// Runs the model on the six faces of each of `params.views` cubemaps of `rgb` and refines the
/// result with `solver`, reporting every stage to `progress` (which may cancel).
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
    params.validate()?;
    if progress.report(Stage::Split).await.is_break() {
        return Err(cancelled());
    }
    let cube_views = CubeView::set(params.views)?;
    let total = 6 * cube_views.len();
    let t_split = web_time::Instant::now();
    let mut face_rgb_views = Vec::with_capacity(cube_views.len());
    for view in &cube_views {
        face_rgb_views.push(faces_from_erp_colour_in_view(rgb, face_size, view)?);
    }
    let split_seconds = t_split.elapsed().as_secs_f64();
    if progress.report(Stage::Inference { done: 0, total }).await.is_break() {
        return Err(cancelled());
    }
    let t0 = web_time::Instant::now();
    let mut inference_seconds = 0.0;
    let mut affine = None;
    let mut predictions = Vec::with_capacity(cube_views.len());
    // Normals-first models are refused at load; anything else here is depth of some kind.
    let kind = model.spec().meaning.face_kind().unwrap_or(FaceKind::Metric);
    for (v, faces) in face_rgb_views.iter().enumerate() {
        let mut depth = Vec::with_capacity(6);
        let mut normals = Vec::with_capacity(6);
        // In the threaded wasm build a small model's faces run side by side, one per worker
        // (DepthModel::faces_at_once); each face is reported, in face order, once its group is
        // done, and the first failing face (in face order) is the error.
        let at_once = model.faces_at_once();
        for (group, group_faces) in faces.chunks(at_once).enumerate() {
            let results = model.predict_faces(group_faces, at_once > 1);
            for (k, p) in results.into_iter().enumerate() {
                let index = group * at_once + k;
                let p = p.map_err(|e| match e {
                    ModelError::BadValues { model, bad, total } => {
                        let which = if cube_views.len() > 1 {
                            format!("view {v}, face {index}")
                        } else {
                            format!("face {index}")
                        };
                        ModelError::BadValues { model: format!("{model} ({which})"), bad, total }
                    }
                    other => other,
                })?;
                depth.push(p.z_depth);
                normals.push(p.normals_cam);
                if progress.report(Stage::Inference { done: 6 * v + index + 1, total }).await.is_break() {
                    return Err(cancelled());
                }
            }
        }
        inference_seconds = t0.elapsed().as_secs_f64();
        let mut it = depth.into_iter();
        let raw: FaceSet<f32> = std::array::from_fn(|_| it.next().unwrap_or_else(|| Image::filled(0, 0, 0.0)));
        // Each view's faces get their own per-face affine map (relative and disparity models).
        let (z_depth_m, fit) = faces_to_metric(raw, kind, params.camera_height_m)?;
        let normals_cam = if normals.iter().all(|n| n.is_some()) {
            let mut it = normals.into_iter().flatten();
            Some(std::array::from_fn(|_| it.next().unwrap_or_else(|| Image::filled(0, 0, glam::Vec3::ZERO))))
        } else {
            None
        };
        predictions.push(FacePredictions { z_depth_m, normals_cam, per_face_affine: fit.is_some() });
        if v == 0 {
            affine = fit;
        }
    }
    let view_faces = ViewFaces::pair(&cube_views, &predictions);
    let refined = refine_views_with(solver, rgb, &view_faces, method, params, progress).await?;
    let mut predictions = predictions.into_iter();
    let faces = predictions.next().ok_or(SolveError::Internal("no view was predicted"))?;
    let more_views = predictions.collect();
    let face_rgb = face_rgb_views.swap_remove(0);
    Ok(PipelineOutput { refined, faces, more_views, affine, face_rgb, inference_seconds, split_seconds })
}
