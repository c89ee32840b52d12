//! The whole pipeline, platform-free: ERP → six faces → depth model per face → merge → align →
//! optimise (METHOD.md §2). Reports progress; the caller decides where files go.

use crate::geometry::{faces_from_erp_colour, FaceSet, Image};
use crate::model::{DepthModel, ModelError, OutputMeaning};
use crate::optim::{refine, FacePredictions, Method, RefineParams, RefineResult};

/// Progress of [`run_pipeline`].
#[derive(Clone, Debug)]
pub enum PipelineProgress {
    /// Face `index` (0..6) has been predicted.
    Face { index: usize },
    /// The solver reports.
    Solve(crate::optim::cpu::Progress),
}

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
}

/// Runs the model on the six faces of `rgb` and refines the result.
pub fn run_pipeline(
    rgb: &Image<[f32; 3]>,
    model: &DepthModel,
    face_size: usize,
    method: Method,
    params: &RefineParams,
    progress: &mut dyn FnMut(PipelineProgress),
) -> Result<PipelineOutput, crate::Error> {
    let face_rgb = faces_from_erp_colour(rgb, face_size)?;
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
        progress(PipelineProgress::Face { index });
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
    let refined = refine(rgb, &faces, method, params, &mut |p| progress(PipelineProgress::Solve(p)))?;
    Ok(PipelineOutput { refined, faces, face_rgb, relative, inference_seconds })
}
