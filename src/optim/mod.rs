//! The RPG360 optimisation (METHOD.md §2 steps 3–7), CPU reference. Pure: std + glam (+ rayon
//! natively and in the threaded wasm build for threads; the same code runs single-threaded in the
//! plain wasm build).
//!
//! Stages, each its own module:
//! - [`prepare`]: faces → per-level problems: merged radial depth D̄, normals n̄ (from the model
//!   or from face depth), confidence m, face index, and the texture-weighted graph.
//! - [`affine`]: relative-depth and disparity faces → metric z-depth faces (per-face affine from
//!   the seams, the global shift from seam smoothness, the metric scale from the camera height).
//! - [`align`]: robust seam alignment of the six λ_c (METHOD.md §3, first trap), gauge fixed to
//!   geometric mean 1. It is the `seam` method, and the initialisation of `rpg360`.
//! - [`loss`]: L = 50·L_p + 0.5·L_d + 10·L_n with hand-derived gradients (checked against central
//!   finite differences in tests).
//! - [`solver`]: the [`solver::Solver`] interface, its output, and the one level-schedule driver
//!   (schedule, gauge, loss log, progress, cancellation) that both backends plug kernels into.
//! - [`cpu`]: the CPU reference kernels: Adam, clamping, the edge-aware upsampling between levels.
//!
//! Deviations from the paper's text, each measured (see the bench `refine`):
//! - Learning rates are per variable group: the schedule's lr (0.5, 0.05, 0.005) multiplies
//!   `depth_lr_m` for depth (metres), `normal_lr` for normals and `scale_lr` for λ. Plain lr 0.5
//!   on depth in metres makes every pixel jump by decimetres per step (METHOD.md §3).
//! - Between levels depth passes by an edge-aware (joint bilateral) ×2 upsampling guided by the
//!   finer level's λ·D̄, instead of nearest, so planes stay smooth and edges stay sharp.

pub mod affine;
pub mod align;
pub mod blend;
pub mod confidence;
pub mod cpu;
pub mod graph;
pub mod guard;
mod lanes;
pub mod linalg;
pub mod loss;
use crate::par;
pub mod prepare;
pub mod solver;
pub mod views;

use glam::Vec3;
use serde::Serialize;

use crate::geometry::{FaceSet, GeometryError, Image};
use crate::progress::{run_ready, ProgressSink, Stage};
pub use solver::{Backend, SolveOutput, Solver};

/// Errors of the solver.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SolveError {
    /// Geometry (sizes of faces and panorama).
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// The colour panorama does not fit the faces' implied size.
    #[error("the panorama is {width}×{height}, which is too small for the solver's {levels} levels (each 2× smaller); use at least {min_width} pixels wide")]
    TooSmallForLevels { width: usize, height: usize, levels: usize, min_width: usize },
    /// Almost no usable depth.
    #[error("only {valid} of {total} face pixels have a finite, positive depth inside [{min_m}, {max_m}] m; nothing to refine (check the model output and the depth range)")]
    NoValidDepth { valid: usize, total: usize, min_m: f32, max_m: f32 },
    /// A parameter out of its range.
    #[error("parameter {name} = {value} is invalid: {why}")]
    BadParameter { name: &'static str, value: f64, why: &'static str },
    /// The caller cancelled the run (its progress sink answered `Break`).
    #[error("cancelled")]
    Cancelled,
    /// The GPU was asked for (`--backend gpu`, `backend: 'webgpu'`) but cannot run this problem.
    #[error("the GPU solver is unavailable: {0}")]
    GpuUnavailable(String),
    /// Relative or disparity faces that cannot be brought to depth (constant, all invalid, ≤ 0).
    #[error("the model's faces cannot be aligned{}: {why}", face.map(|c| format!(" (face {c})")).unwrap_or_default())]
    BadFaces { face: Option<usize>, why: String },
    /// An invariant of rpg360 itself did not hold (a bug, whatever the input).
    #[error("internal error: {0} (a bug in rpg360; please report it)")]
    Internal(&'static str),
    /// The optimisation produced non-finite values (a bug or a diverging schedule).
    #[error(
        "the optimisation diverged at level {level}, iteration {iteration} (loss {loss}); try a smaller learning rate"
    )]
    Diverged { level: usize, iteration: usize, loss: f64 },
}

/// What to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Merge only: λ = 1, D = D̄.
    Naive,
    /// Robust seam alignment of λ_c, D = λ·D̄.
    Seam,
    /// Seam alignment, then the graph optimisation.
    Rpg360,
}

impl Method {
    /// The name the CLI and JS use.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Naive => "naive",
            Method::Seam => "seam",
            Method::Rpg360 => "rpg360",
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "naive" => Ok(Method::Naive),
            "seam" => Ok(Method::Seam),
            "rpg360" => Ok(Method::Rpg360),
            other => Err(format!("unknown method '{other}': use naive, seam or rpg360")),
        }
    }
}

/// Every parameter of the method, with METHOD.md defaults.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RefineParams {
    /// Valid depth range (metres); confidence is 0 outside, depth is clamped into it.
    pub min_depth_m: f32,
    /// Upper end of the valid range (indoor 10 m; outdoor scenes need more).
    pub max_depth_m: f32,
    /// Neighbour window (pixels, odd): 9 → 9×9.
    pub window: usize,
    /// Neighbours kept per pixel.
    pub neighbours: usize,
    /// Texture bandwidth σ_Q of the 3×3 grey-patch distance.
    pub sigma_texture: f32,
    /// Spatial bandwidth σ_s (pixels).
    pub sigma_spatial: f32,
    /// Geometric bandwidth σ_g of the edge weights (relative point-to-plane distance on the
    /// aligned input; 0 = texture and space only, as in the paper).
    pub sigma_geometry: f32,
    /// α: weight of normal smoothness inside L_p.
    pub alpha: f32,
    /// Weight of L_p.
    pub w_planar: f32,
    /// Weight of L_d.
    pub w_depth: f32,
    /// Weight of L_n.
    pub w_normal: f32,
    /// Confidence clip range after the 5×5 blur.
    pub confidence_clip: [f32; 2],
    /// Iterations per level, coarsest first.
    pub iterations: [usize; 3],
    /// Base learning rate per level, coarsest first.
    pub learning_rates: [f32; 3],
    /// Step schedule inside a level: the rate drops 10× after each slot (relative lengths).
    pub lr_slots: Vec<usize>,
    /// Depth step per unit of learning rate (metres).
    pub depth_lr_m: f32,
    /// Normal step per unit of learning rate.
    pub normal_lr: f32,
    /// λ step per unit of learning rate.
    pub scale_lr: f32,
    /// Adam β1, β2, ε.
    pub adam: [f32; 3],
    /// Optional camera height above the floor (metres) to anchor the gauge instead of
    /// geometric-mean λ = 1.
    pub camera_height_m: Option<f32>,
    /// Number of cubemaps (1 ..= 3, issue 15): 1 is the paper's; 2 adds one turned 45° about
    /// the vertical, 3 one tilted as well ([`crate::geometry::CubeView::set`]). Each costs one
    /// more model pass per face.
    pub views: usize,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            min_depth_m: 0.01,
            max_depth_m: 10.0,
            window: 9,
            neighbours: 20,
            sigma_texture: 0.07,
            sigma_spatial: 3.0,
            sigma_geometry: 0.05,
            alpha: 0.5,
            w_planar: 50.0,
            w_depth: 0.5,
            w_normal: 10.0,
            confidence_clip: [0.35, 1.0],
            iterations: [300, 150, 30],
            learning_rates: [0.5, 0.05, 0.005],
            lr_slots: vec![2, 2, 1],
            depth_lr_m: 0.1,
            normal_lr: 0.02,
            scale_lr: 0.002,
            adam: [0.9, 0.999, 1e-8],
            camera_height_m: None,
            views: 1,
        }
    }
}

impl RefineParams {
    /// Checks every parameter; the error names the bad one.
    pub fn validate(&self) -> Result<(), SolveError> {
        let bad = |name, value: f64, why| Err(SolveError::BadParameter { name, value, why });
        if !(self.sigma_geometry >= 0.0 && self.sigma_geometry.is_finite()) {
            return bad("sigma_geometry", self.sigma_geometry as f64, "must be zero (off) or positive");
        }
        if !(self.min_depth_m > 0.0 && self.min_depth_m.is_finite()) {
            return bad("min_depth_m", self.min_depth_m as f64, "must be positive");
        }
        if !(self.max_depth_m > self.min_depth_m && self.max_depth_m.is_finite()) {
            return bad("max_depth_m", self.max_depth_m as f64, "must be finite and above min_depth_m");
        }
        if self.window < 3 || self.window % 2 == 0 || self.window > 31 {
            return bad("window", self.window as f64, "must be odd, between 3 and 31");
        }
        if self.neighbours == 0 || self.neighbours >= self.window * self.window {
            return bad("neighbours", self.neighbours as f64, "must be between 1 and window² − 1");
        }
        for (name, v) in [
            ("sigma_texture", self.sigma_texture),
            ("sigma_spatial", self.sigma_spatial),
            ("depth_lr_m", self.depth_lr_m),
            ("normal_lr", self.normal_lr),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return bad(name, v as f64, "must be positive and finite");
            }
        }
        for (name, v) in [
            ("alpha", self.alpha),
            ("w_planar", self.w_planar),
            ("w_depth", self.w_depth),
            ("w_normal", self.w_normal),
            ("scale_lr", self.scale_lr),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(name, v as f64, "must be zero or positive, and finite");
            }
        }
        let [lo, hi] = self.confidence_clip;
        if !(0.0..=1.0).contains(&lo) || !(lo..=1.0).contains(&hi) {
            return bad("confidence_clip", lo as f64, "must satisfy 0 ≤ low ≤ high ≤ 1");
        }
        if self.lr_slots.is_empty() || self.lr_slots.contains(&0) {
            return bad("lr_slots", self.lr_slots.len() as f64, "must be a non-empty list of positive lengths");
        }
        if !(1..=crate::geometry::MAX_VIEWS).contains(&self.views) {
            return bad("views", self.views as f64, "must be 1, 2 or 3");
        }
        if let Some(h) = self.camera_height_m {
            if !(h > 0.0 && h.is_finite()) {
                return bad("camera_height_m", h as f64, "must be positive");
            }
        }
        Ok(())
    }

    /// The parameters the solver runs with. Faces with model normals: these. Faces without
    /// (every model users can run today), issue 12, measured with `cargo bench --bench refine`:
    /// - λ stays at the seam alignment and L_p's weight is multiplied by
    ///   [`DEPTH_ONLY_PLANAR_FACTOR`]: with the paper's weights and free λ, depth-only rpg360 fell
    ///   from seam's F 95.8 to 73.6 (planarity without independent normals flattens toward the
    ///   depth's own noise and lets λ drift up to 8 %).
    /// - The finest level's learning rate is multiplied by [`DEPTH_ONLY_FINEST_LR_FACTOR`]: at the
    ///   paper's 0.005 (0.5 mm steps) the finest level cannot move, so the output was the coarser
    ///   levels' solution upsampled, with the detail of clean faces smoothed away (on faces with
    ///   soft edges and 1 % noise rpg360 ended below its own start: F 92.95 → 92.37 at 512). A
    ///   factor that fell with the measured pixel noise (denoising left to the coarse levels on
    ///   noisy faces) lost 0.2 F on the default model and Chamfer on the correlated one: not kept.
    pub fn effective(&self, model_normals: bool) -> RefineParams {
        if model_normals {
            return self.clone();
        }
        let mut learning_rates = self.learning_rates;
        learning_rates[2] *= DEPTH_ONLY_FINEST_LR_FACTOR;
        RefineParams {
            w_planar: self.w_planar * DEPTH_ONLY_PLANAR_FACTOR,
            scale_lr: 0.0,
            learning_rates,
            ..self.clone()
        }
    }

    /// For faces without model normals, [`Self::effective`]'s L_p weight scaled by
    /// (σ̂ / [`DEPTH_ONLY_NOISE_REF`])², clamped to [1/16, 16], σ̂ the measured pixel noise of the
    /// full-resolution level (`prepare::noise_level_rel`); unchanged for `None` (model normals).
    /// Planarity is what denoises, and how much denoising pays depends on the noise: with a fixed
    /// weight, faces whose error is a smooth bias with little noise lost what their start had
    /// (`smooth`, 3 rooms at 512: F 92.50 against its start's 92.84), and very noisy faces kept
    /// their noise (`noisy`: F 87.85). Measured with the variance rule (`cargo bench --bench
    /// refine`): `smooth` (σ̂ 0.008) 92.80, `noisy` (σ̂ 0.038) 91.98; the rule with σ̂ itself
    /// instead of σ̂² gave 92.72 and 92.03.
    pub fn scaled_to_noise(mut self, noise_rel: Option<f32>) -> Self {
        if let Some(sigma) = noise_rel.filter(|s| s.is_finite()) {
            let factor = (sigma / DEPTH_ONLY_NOISE_REF).powi(2).clamp(1.0 / 16.0, 16.0);
            self.w_planar *= factor;
        }
        self
    }

    /// The learning rate at `iteration` of a level with base rate `lr` and `total` iterations.
    pub fn lr_at(&self, lr: f32, iteration: usize, total: usize) -> f32 {
        let slots: usize = self.lr_slots.iter().sum();
        let mut end = 0usize;
        let mut rate = lr;
        for &s in &self.lr_slots {
            end += s;
            // Slot boundaries at iteration = total · end / slots.
            if iteration * slots < total * end {
                return rate;
            }
            rate *= 0.1;
        }
        rate / 0.1
    }
}

/// L_p's weight relative to the paper's for faces without model normals ([`RefineParams::effective`]).
pub const DEPTH_ONLY_PLANAR_FACTOR: f32 = 0.02;

/// The pixel noise (σ̂, relative) at which [`DEPTH_ONLY_PLANAR_FACTOR`] was measured (the
/// `default` error model's 2 % noise reads 0.015): [`RefineParams::scaled_to_noise`].
pub const DEPTH_ONLY_NOISE_REF: f32 = 0.015;

/// The finest level's learning rate relative to the paper's for faces without model normals
/// ([`RefineParams::effective`]): 0.005 → 0.5, the coarsest level's rate.
pub const DEPTH_ONLY_FINEST_LR_FACTOR: f32 = 100.0;

/// What a perspective model gave for the six faces.
#[derive(Clone, Debug)]
pub struct FacePredictions {
    /// z-depth (metres) per face, F×F, row 0 at the top of the face image.
    pub z_depth_m: FaceSet<f32>,
    /// Optional unit normals in the face camera frame (x right, y down, z forward), toward the camera.
    pub normals_cam: Option<FaceSet<Vec3>>,
    /// Whether the depth was already corrected per face by an affine map (relative and disparity
    /// faces through [`affine::faces_to_metric`]): rpg360 then fits no other.
    pub per_face_affine: bool,
}

/// Loss record of one level.
#[derive(Clone, Debug, Serialize)]
pub struct LevelLog {
    /// Level index, 0 = coarsest.
    pub level: usize,
    /// ERP width at this level.
    pub width: usize,
    /// Iterations run.
    pub iterations: usize,
    /// (iteration, total loss, L_p, L_d, L_n) sampled through the level, first and last included.
    pub loss: Vec<(usize, f64, f64, f64, f64)>,
    /// Wall time of the level (seconds), graph construction excluded.
    pub seconds: f64,
}

/// The refined panorama.
#[derive(Clone, Debug)]
pub struct RefineResult {
    /// Which method ran.
    pub method: Method,
    /// Refined radial depth (metres).
    pub radial_depth_m: Image<f32>,
    /// Refined unit normals (world frame, toward the camera).
    pub normals_world: Image<Vec3>,
    /// Confidence m at full resolution.
    pub confidence: Image<f32>,
    /// Merged input depth D̄ (radial metres, before any scale; after the per-face affine
    /// correction when `face_affine` is set, and after the seam blend when
    /// `seam_mismatch_before_blend` is). With several views: view 0's faces merged alone, before
    /// any scale (the fused map is already aligned).
    pub merged_depth_m: Image<f32>,
    /// `rpg360` on metric faces without model normals: the per-face correction z ↦ α_c·z + β_c
    /// (β in metres) from the seams that it starts from ([`affine::metric_faces_affine`]); `None`
    /// otherwise, or when the fit was unusable (the faces are then used as they are).
    pub face_affine: Option<[[f32; 2]; 6]>,
    /// `rpg360` without model normals: the median |Δ ln r| where faces meet before the seam
    /// blend ([`blend::seam_blend`]) that the solver starts from; `None` otherwise.
    pub seam_mismatch_before_blend: Option<f32>,
    /// Face index per pixel (of view 0, with several views).
    pub face_index: Image<u8>,
    /// With several cubemaps (issue 15): the joint λ of every view's faces that the views were
    /// fused with, view 0 first; empty for one view. The fused map's own λ then start at 1.
    pub view_scales: Vec<[f32; 6]>,
    /// λ_c after seam alignment (1 for `naive`).
    pub scales_aligned: [f32; 6],
    /// λ_c after the optimisation (equal to `scales_aligned` unless `rpg360`).
    pub scales_final: [f32; 6],
    /// Per-level loss log (`rpg360` only).
    pub levels: Vec<LevelLog>,
    /// Face pixels whose depth was not finite, ≤ 0, or out of range (masked and filled).
    pub invalid_face_pixels: usize,
    /// Which backend ran.
    pub backend: Backend,
    /// Why that backend ran (and, after a fallback, what failed on the GPU).
    pub backend_reason: String,
    /// Seconds spent preparing (merge, confidence, graph) and aligning.
    pub prepare_seconds: f64,
}

/// Merges, aligns and (for `rpg360`) optimises with the given solver.
pub async fn refine_with<S: Solver, P: ProgressSink + ?Sized>(
    solver: &S,
    rgb: &Image<[f32; 3]>,
    preds: &FacePredictions,
    method: Method,
    params: &RefineParams,
    progress: &mut P,
) -> Result<RefineResult, SolveError> {
    refine_views_with(solver, rgb, &[views::ViewFaces::front(preds)], method, params, progress).await
}

/// [`refine_with`] for one or several cubemaps (issue 15, [`views`]): `views` holds
/// `params.views` views, view 0 the paper's cubemap.
pub async fn refine_views_with<S: Solver, P: ProgressSink + ?Sized>(
    solver: &S,
    rgb: &Image<[f32; 3]>,
    views: &[views::ViewFaces<'_>],
    method: Method,
    params: &RefineParams,
    progress: &mut P,
) -> Result<RefineResult, SolveError> {
    let start = web_time::Instant::now();
    if progress.report(Stage::Prepare).await.is_break() {
        return Err(SolveError::Cancelled);
    }
    params.validate()?;
    if views.len() != params.views {
        return Err(SolveError::BadParameter {
            name: "views",
            value: params.views as f64,
            why: "does not match the number of cubemaps of face predictions given",
        });
    }
    let without_normals = views.iter().any(|v| v.faces.normals_cam.is_none());
    let depth_only: Vec<DepthOnlyStart> = if method == Method::Rpg360 && without_normals {
        views.iter().map(|v| depth_only_start(v.faces)).collect::<Result<_, _>>()?
    } else {
        Vec::new()
    };
    let started: Vec<views::ViewFaces> = if depth_only.is_empty() {
        views.to_vec()
    } else {
        views.iter().zip(&depth_only).map(|(v, d)| views::ViewFaces { view: v.view, faces: &d.faces }).collect()
    };
    let (face_affine, seam_mismatch_before_blend) = match depth_only.first() {
        Some(d) => (d.face_affine, Some(d.seam_mismatch_before_blend)),
        None => (None, None),
    };
    let (mut prepared, view_scales) = prepare::prepare_views(rgb, &started, params, method)?;
    let full = &prepared.levels[prepared.levels.len() - 1];
    let (w, h) = (full.grid.width(), full.grid.height());
    if progress.report(Stage::Align).await.is_break() {
        return Err(SolveError::Cancelled);
    }
    let scales_aligned = match method {
        Method::Naive => [1.0; 6],
        Method::Seam | Method::Rpg360 => {
            // Several views are fused after their joint alignment: the fused map starts at λ = 1.
            let mut s = if view_scales.is_empty() {
                let pairs = align::seam_pairs(&full.depth_bar, &full.face, &full.valid, w, h);
                align::fit_scales(&pairs)
            } else {
                [1.0; 6]
            };
            if let Some(cam_h) = params.camera_height_m {
                align::anchor_to_camera_height(&mut s, cam_h, &full.depth_bar, &full.dirs, &full.face, &full.valid);
            }
            s
        }
    };
    prepare::derive_normals_without_model(&mut prepared, &scales_aligned, params);
    let noise_rel = prepared.levels.last().and_then(|l| l.noise_rel);
    let solver_params = params.effective(prepared.model_normals).scaled_to_noise(noise_rel);
    let params = &solver_params;
    let (prepared, depth, normals, scales_final, levels, backend, backend_reason, prepare_seconds) = if method
        == Method::Rpg360
    {
        let problem = prepare::Problem::new(prepared, &scales_aligned, params)?;
        let prepare_seconds = start.elapsed().as_secs_f64();
        let out = solver.solve(&problem, scales_aligned, params, progress).await?;
        let prepared = problem.into_prepared();
        (prepared, out.depth_m, out.normals, out.scales, out.levels, out.backend, out.backend_reason, prepare_seconds)
    } else {
        let full = &prepared.levels[prepared.levels.len() - 1];
        let depth = (0..full.len())
            .map(|i| {
                (scales_aligned[full.face[i] as usize] * full.depth_bar[i])
                    .clamp(params.min_depth_m, params.max_depth_m)
            })
            .collect();
        let why = format!("the {method:?} method has no optimisation; merge and alignment run on the CPU");
        let normals = full.normal_bar.clone();
        let prepare_seconds = start.elapsed().as_secs_f64();
        (prepared, depth, normals, scales_aligned, Vec::new(), Backend::Cpu, why, prepare_seconds)
    };
    let full = &prepared.levels[prepared.levels.len() - 1];
    let merged_depth = match &prepared.view0_merged_depth_m {
        Some(d) => d.clone(),
        None => full.depth_bar.clone(),
    };
    Ok(RefineResult {
        method,
        radial_depth_m: Image { width: w, height: h, pixels: depth },
        normals_world: Image { width: w, height: h, pixels: normals },
        confidence: Image { width: w, height: h, pixels: full.confidence.clone() },
        merged_depth_m: Image { width: w, height: h, pixels: merged_depth },
        face_index: Image { width: w, height: h, pixels: full.face.clone() },
        view_scales,
        face_affine,
        seam_mismatch_before_blend,
        scales_aligned,
        scales_final,
        levels,
        invalid_face_pixels: prepared.invalid_face_pixels,
        backend,
        backend_reason,
        prepare_seconds,
    })
}

/// What rpg360 starts from on faces without model normals ([`depth_only_start`]).
#[derive(Clone, Debug)]
pub struct DepthOnlyStart {
    /// The corrected faces (no normals).
    pub faces: FacePredictions,
    /// The metric per-face affine map, when one was fitted and usable ([`RefineResult::face_affine`]).
    pub face_affine: Option<[[f32; 2]; 6]>,
    /// The median seam mismatch before the blend ([`RefineResult::seam_mismatch_before_blend`]).
    pub seam_mismatch_before_blend: f32,
}

/// The faces rpg360 optimises when they come without model normals (issue 12, `cargo bench
/// --bench refine`): metric faces are first corrected per face by an affine map from the seams
/// (a perspective model's per-face error is a scale *and* an offset, and the paper's scale-only
/// alignment leaves the offset; relative and disparity faces already had theirs, and an unusable
/// fit leaves the faces as they are); then the warp that the seams show is spread over each face
/// as a harmonic field ([`blend::seam_blend`]), so the solver starts from faces that agree at
/// the seams. Model normals, if any, are dropped.
pub fn depth_only_start(preds: &FacePredictions) -> Result<DepthOnlyStart, SolveError> {
    let corrected = if preds.per_face_affine { None } else { usable_affine(&preds.z_depth_m) };
    let (faces, face_affine) = match corrected {
        Some((faces, ab)) => (faces, Some(ab)),
        None => (preds.z_depth_m.clone(), None),
    };
    let blend = blend::seam_blend(&faces)?;
    Ok(DepthOnlyStart {
        faces: FacePredictions {
            z_depth_m: blend::apply(faces, &blend),
            normals_cam: None,
            per_face_affine: preds.per_face_affine || face_affine.is_some(),
        },
        face_affine,
        seam_mismatch_before_blend: blend.median_mismatch,
    })
}

/// The per-face affine correction of metric faces ([`affine::metric_faces_affine`]) when it is
/// usable: every α_c positive and finite, and no face losing more than 1 % of its valid pixels to
/// a non-positive corrected depth. Otherwise `None`, and the faces are used as they are.
fn usable_affine(faces: &FaceSet<f32>) -> Option<(FaceSet<f32>, [[f32; 2]; 6])> {
    let (corrected, ab) = affine::metric_faces_affine(faces.clone()).ok()?;
    if !ab.iter().all(|[a, b]| a.is_finite() && *a > 0.0 && b.is_finite()) {
        return None;
    }
    for (before, after) in faces.iter().zip(&corrected) {
        let valid = |f: &Image<f32>| f.pixels.iter().filter(|z| z.is_finite() && **z > 0.0).count();
        if valid(after) * 100 < valid(before) * 99 {
            return None;
        }
    }
    Some((corrected, ab))
}

/// [`refine_with`] on the CPU solver, synchronously (the CPU future is ready at once).
pub fn refine(
    rgb: &Image<[f32; 3]>,
    preds: &FacePredictions,
    method: Method,
    params: &RefineParams,
    progress: &mut dyn FnMut(Stage),
) -> Result<RefineResult, SolveError> {
    // The CPU solver with a closure sink never waits.
    run_ready(refine_with(&cpu::CpuSolver, rgb, preds, method, params, progress))
        .unwrap_or(Err(SolveError::Internal("the CPU solver waited on a closure sink")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_schedule_matches_the_reference() {
        let p = RefineParams::default();
        // 300 iterations, slots [2, 2, 1]: 0–119 at lr, 120–239 at lr/10, 240–299 at lr/100.
        assert_eq!(p.lr_at(0.5, 0, 300), 0.5);
        assert_eq!(p.lr_at(0.5, 119, 300), 0.5);
        assert!((p.lr_at(0.5, 120, 300) - 0.05).abs() < 1e-7);
        assert!((p.lr_at(0.5, 239, 300) - 0.05).abs() < 1e-7);
        assert!((p.lr_at(0.5, 240, 300) - 0.005).abs() < 1e-7);
        assert!((p.lr_at(0.5, 299, 300) - 0.005).abs() < 1e-7);
    }

    #[test]
    fn planarity_follows_the_measured_noise_without_model_normals() {
        let p = RefineParams::default().effective(false);
        let w = |noise: Option<f32>| p.clone().scaled_to_noise(noise).w_planar;
        assert_eq!(w(None), p.w_planar);
        assert_eq!(w(Some(f32::NAN)), p.w_planar);
        assert!((w(Some(DEPTH_ONLY_NOISE_REF)) / p.w_planar - 1.0).abs() < 1e-6);
        assert!((w(Some(2.0 * DEPTH_ONLY_NOISE_REF)) / p.w_planar - 4.0).abs() < 1e-5);
        assert!((w(Some(1.0)) / p.w_planar - 16.0).abs() < 1e-5);
        assert!((w(Some(0.0)) / p.w_planar - 1.0 / 16.0).abs() < 1e-6);
        assert!(p.clone().scaled_to_noise(Some(0.05)).validate().is_ok());
    }

    #[test]
    fn bad_parameters_are_named() {
        let p = RefineParams { window: 8, ..Default::default() };
        assert!(p.validate().unwrap_err().to_string().contains("window = 8"));
        let p = RefineParams { max_depth_m: 0.001, ..Default::default() };
        assert!(p.validate().unwrap_err().to_string().contains("max_depth_m"));
        assert!(RefineParams::default().validate().is_ok());
        assert_eq!("seam".parse::<Method>(), Ok(Method::Seam));
        assert!("fancy".parse::<Method>().is_err());
    }
}
