//! `rpg360 refine`: bring your own per-face predictions, get one consistent ERP depth map.

use std::path::{Path, PathBuf};

use clap::Args;
use rpg360::backend::{BackendChoice, SolverBackend};
use rpg360::geometry::CubeView;
use rpg360::geometry::{FaceSet, Image};
use rpg360::io as rio;
use rpg360::js_options::{DEFAULT_BACKEND, DEFAULT_METHOD};
use rpg360::optim::affine::{faces_to_metric, AffineFit, FaceKind};
use rpg360::optim::views::ViewFaces;
use rpg360::optim::{refine_views_with, FacePredictions, Method, RefineParams};

use super::{in_file, make_dir, read, write, CliError, CliResult};

/// Three comma-separated values (per level, or per colour channel).
pub fn parse3<T: std::str::FromStr>(s: &str) -> Result<[T; 3], String> {
    let parts: Vec<T> = s
        .split(',')
        .map(|x| x.trim().parse::<T>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("'{s}' is not a comma-separated list of numbers"))?;
    parts.try_into().map_err(|_| format!("'{s}' must have exactly 3 values"))
}

/// Arguments of `rpg360 refine`; defaults are METHOD.md's.
#[derive(Args, Debug)]
pub struct RefineArgs {
    /// The colour panorama (PNG/JPEG, width = 2 × height), used for the texture-weighted graph.
    #[arg(long)]
    rgb: PathBuf,
    /// Folder with depth_0 … depth_5 (.npy float32 F×F z-depth in metres, or .png uint16 mm)
    /// and optionally normal_0.npy … normal_5.npy (float32 F×F×3, face camera frame). With
    /// --views N > 1, view v ≥ 1 is in depth_v_0 … depth_v_5 (and normal_v_c.npy) beside them,
    /// as `rpg360 run --views N` writes them.
    #[arg(long)]
    faces: PathBuf,
    /// Output folder (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// What depth_c holds: metric (z-depth in metres), relative (z-depth up to a per-face scale and
    /// shift) or disparity (1/z up to a per-face scale and shift): the model's raw output. Relative
    /// and disparity faces are aligned per face (affine) and put in metres by --camera-height
    /// (default 1.6 m, assumed and recorded in scales.json).
    #[arg(long, default_value_t = FaceKind::Metric)]
    face_kind: FaceKind,
    /// Working width: the solver sees the panorama at most this wide (area downscaled). A larger
    /// panorama keeps its full-resolution colour for the GLB texture, and `depth16_full.png`
    /// holds the depth at its size (edge-aware).
    #[arg(long, default_value_t = rpg360::geometry::scale::DEFAULT_WORKING_WIDTH)]
    working_width: usize,
    #[command(flatten)]
    pub solver: SolverArgs,
}

/// The solver's options, shared by `refine` and `run`.
#[derive(Args, Debug)]
pub struct SolverArgs {
    /// naive (merge only), seam (robust face alignment) or rpg360 (alignment + graph optimisation).
    #[arg(long, default_value_t = DEFAULT_METHOD)]
    pub method: Method,
    /// Solver backend: auto (a hardware GPU when one exists and the problem fits, else the CPU),
    /// gpu (the wgpu solver, or an error), cpu.
    #[arg(long, default_value_t = DEFAULT_BACKEND.to_string())]
    backend: String,
    /// Valid depth range, lower end (metres).
    #[arg(long, default_value_t = RefineParams::default().min_depth_m)]
    min_depth: f32,
    /// Valid depth range, upper end (metres; outdoor scenes need more).
    #[arg(long, default_value_t = RefineParams::default().max_depth_m)]
    max_depth: f32,
    /// Neighbour window (odd, pixels).
    #[arg(long, default_value_t = RefineParams::default().window)]
    window: usize,
    /// Neighbours kept per pixel.
    #[arg(long, default_value_t = RefineParams::default().neighbours)]
    neighbours: usize,
    /// Texture bandwidth σ_Q.
    #[arg(long, default_value_t = RefineParams::default().sigma_texture)]
    sigma_texture: f32,
    /// Spatial bandwidth σ_s (pixels).
    #[arg(long, default_value_t = RefineParams::default().sigma_spatial)]
    sigma_spatial: f32,
    /// Geometric edge bandwidth σ_g (relative point-to-plane distance; 0 = paper's texture-only graph).
    #[arg(long, default_value_t = RefineParams::default().sigma_geometry)]
    sigma_geometry: f32,
    /// α: normal smoothness inside L_p.
    #[arg(long, default_value_t = RefineParams::default().alpha)]
    alpha: f32,
    /// Weight of L_p.
    #[arg(long, default_value_t = RefineParams::default().w_planar)]
    w_planar: f32,
    /// Weight of L_d.
    #[arg(long, default_value_t = RefineParams::default().w_depth)]
    w_depth: f32,
    /// Weight of L_n.
    #[arg(long, default_value_t = RefineParams::default().w_normal)]
    w_normal: f32,
    /// Confidence clip, lower end.
    #[arg(long, default_value_t = RefineParams::default().confidence_clip[0])]
    confidence_min: f32,
    /// Iterations per level, coarsest first [default: METHOD.md's 300,150,30].
    #[arg(long, value_parser = parse3::<usize>)]
    iterations: Option<[usize; 3]>,
    /// Base learning rate per level, coarsest first [default: 0.5,0.05,0.005].
    #[arg(long, value_parser = parse3::<f32>)]
    learning_rates: Option<[f32; 3]>,
    /// Depth step per unit learning rate (metres).
    #[arg(long)]
    depth_lr: Option<f32>,
    /// Normal step per unit learning rate.
    #[arg(long)]
    normal_lr: Option<f32>,
    /// λ step per unit learning rate.
    #[arg(long)]
    scale_lr: Option<f32>,
    /// Anchor the scale to this camera height above the floor (metres) instead of the
    /// geometric mean of the face scales.
    #[arg(long)]
    camera_height: Option<f32>,
    /// Cubemaps fused into one optimisation: 1 (the paper's), 2 (plus one turned 45° about the
    /// vertical) or 3 (plus one tilted). Each view costs six more model passes. Default: 2 for
    /// `run` and `batch`; for `refine`, as many views as --faces holds.
    #[arg(long)]
    pub views: Option<usize>,
    /// The watchdog: a run that reports no progress for this many seconds is stopped with
    /// [STALLED] (exit status 3); 0 turns it off.
    #[arg(long = "watchdog", value_name = "SECONDS", default_value_t = super::watchdog::DEFAULT_WATCHDOG_SECONDS, value_parser = super::watchdog::parse_watchdog_seconds)]
    pub watchdog_s: f64,
}

impl SolverArgs {
    /// The backend choice (checked before any file is read).
    pub fn backend_choice(&self) -> CliResult<BackendChoice> {
        self.backend.parse().map_err(|e: String| CliError::Usage(format!("--backend: {e}")))
    }

    /// Opens the chosen backend (for `rpg360` only: the other methods do not optimise).
    pub fn open_backend(&self) -> CliResult<SolverBackend> {
        let choice = self.backend_choice()?;
        if self.method != Method::Rpg360 {
            return Ok(SolverBackend::cpu("this method has no optimisation"));
        }
        pollster::block_on(SolverBackend::select(choice)).map_err(|e| CliError::Usage(format!("--backend gpu: {e}")))
    }

    pub fn params(&self) -> RefineParams {
        let d = RefineParams::default();
        RefineParams {
            min_depth_m: self.min_depth,
            max_depth_m: self.max_depth,
            window: self.window,
            neighbours: self.neighbours,
            sigma_texture: self.sigma_texture,
            sigma_spatial: self.sigma_spatial,
            sigma_geometry: self.sigma_geometry,
            alpha: self.alpha,
            w_planar: self.w_planar,
            w_depth: self.w_depth,
            w_normal: self.w_normal,
            confidence_clip: [self.confidence_min, 1.0],
            iterations: self.iterations.unwrap_or(d.iterations),
            learning_rates: self.learning_rates.unwrap_or(d.learning_rates),
            depth_lr_m: self.depth_lr.unwrap_or(d.depth_lr_m),
            normal_lr: self.normal_lr.unwrap_or(d.normal_lr),
            scale_lr: self.scale_lr.unwrap_or(d.scale_lr),
            camera_height_m: self.camera_height,
            views: self.views.unwrap_or(rpg360::js_options::DEFAULT_VIEWS),
            ..d
        }
    }
}

/// The file stem of face `c` of view `view` (`depth`, `normal`, `face`): `{what}_{c}` for view 0,
/// `{what}_{view}_{c}` for the others.
pub fn face_file_stem(what: &str, view: usize, c: usize) -> String {
    if view == 0 {
        format!("{what}_{c}")
    } else {
        format!("{what}_{view}_{c}")
    }
}

/// Reads the six faces of view `view` from a folder ([`face_file_stem`]), in the formats
/// `rpg360 run` writes.
pub fn read_view_faces(dir: &Path, view: usize) -> CliResult<FacePredictions> {
    let mut depth = Vec::with_capacity(6);
    for c in 0..6 {
        let npy = dir.join(format!("{}.npy", face_file_stem("depth", view, c)));
        let png = dir.join(format!("{}.png", face_file_stem("depth", view, c)));
        let img = if npy.exists() {
            in_file(&npy, rio::read_npy_f32_2d(&read(&npy)?))?
        } else if png.exists() {
            in_file(&png, rio::decode_depth_png16(&read(&png)?, 1000.0))?
        } else {
            let of_view = if view > 0 { format!(" of view {view}") } else { String::new() };
            return Err(CliError::Usage(format!(
                "missing face {c}{of_view}: expected {} or {} (faces are numbered 0..5: +x, −x, +y, −y, +z, −z)",
                npy.display(),
                png.display()
            )));
        };
        depth.push(img);
    }
    let normal_paths: Vec<PathBuf> =
        (0..6).map(|c| dir.join(format!("{}.npy", face_file_stem("normal", view, c)))).collect();
    let present = normal_paths.iter().filter(|p| p.exists()).count();
    let normals_cam = match present {
        0 => None,
        6 => {
            let mut v = Vec::with_capacity(6);
            for p in &normal_paths {
                v.push(in_file(p, rio::read_npy_f32_vec3(&read(p)?))?);
            }
            Some(to_set(v))
        }
        k => {
            return Err(CliError::Usage(format!(
                "found {k} of the 6 normal files in {}: give all of {}.npy … {}.npy or none",
                dir.display(),
                face_file_stem("normal", view, 0),
                face_file_stem("normal", view, 5)
            )))
        }
    };
    Ok(FacePredictions { z_depth_m: to_set(depth), normals_cam, per_face_affine: false })
}

fn to_set<T: Clone>(v: Vec<Image<T>>) -> FaceSet<T> {
    let mut it = v.into_iter();
    std::array::from_fn(|_| it.next().unwrap_or(Image { width: 0, height: 0, pixels: Vec::new() }))
}

pub fn refine_command(args: RefineArgs) -> CliResult<()> {
    args.solver.backend_choice()?;
    let pano = in_file(&args.rgb, rio::decode_panorama_working(&read(&args.rgb)?, args.working_width))?;
    let rgb = &pano.working;
    let mut params = args.solver.params();
    // Without --views: as many views as the folder holds (view v ≥ 1 is depth_v_0 …).
    params.views = args.solver.views.unwrap_or_else(|| {
        let has = |v: usize| {
            ["npy", "png"].iter().any(|e| args.faces.join(format!("{}.{e}", face_file_stem("depth", v, 0))).exists())
        };
        (1..rpg360::geometry::MAX_VIEWS).take_while(|&v| has(v)).count() + 1
    });
    let cube_views = CubeView::set(params.views).map_err(|e| CliError::Usage(format!("--views: {e}")))?;
    let mut views = Vec::with_capacity(cube_views.len());
    let mut affine = None;
    for v in 0..cube_views.len() {
        let preds = read_view_faces(&args.faces, v)?;
        let f = preds.z_depth_m[0].width;
        if f * 16 < rgb.width || f > rgb.width {
            return Err(CliError::Usage(format!(
                "the faces are {f}×{f} but the panorama is {}×{}: faces must be between width/16 and width pixels (default width/4 = {})",
                rgb.width,
                rgb.height,
                rgb.width / 4
            )));
        }
        let FacePredictions { z_depth_m, normals_cam, .. } = preds;
        let (z_depth_m, fit) =
            faces_to_metric(z_depth_m, args.face_kind, params.camera_height_m).map_err(rpg360::Error::from)?;
        views.push(FacePredictions { z_depth_m, normals_cam, per_face_affine: fit.is_some() });
        if v == 0 {
            affine = fit;
        }
    }
    if let Some(fit) = &affine {
        eprintln!(
            "{} faces aligned per face (affine) and scaled to a camera height of {} m{}",
            fit.kind,
            fit.camera_height_m,
            if fit.camera_height_assumed { " (assumed: give --camera-height)" } else { "" }
        );
    }
    let mut last_level = usize::MAX;
    let backend = args.solver.open_backend()?;
    let dog = super::watchdog::Watchdog::start(args.solver.watchdog_s, format!("refine into '{}'", args.out.display()));
    let mut report = |s: rpg360::progress::Stage| {
        dog.beat(s.name());
        super::watchdog::test_stall(s.name());
        let rpg360::progress::Stage::Solve(p) = s else { return };
        if p.level != last_level {
            eprintln!("level {} ({} iterations): loss {:.5}", p.level, p.iterations, p.loss);
            last_level = p.level;
        }
    };
    let view_faces = ViewFaces::pair(&cube_views, &views);
    let result =
        pollster::block_on(refine_views_with(&backend, rgb, &view_faces, args.solver.method, &params, &mut report))
            .map_err(rpg360::Error::from)?;
    write_refine_outputs(&args.out, &result, rgb, pano.full.as_ref(), &params, affine.as_ref())?;
    if result.invalid_face_pixels > 0 {
        eprintln!(
            "note: {} face pixels had no usable depth (NaN, ∞, ≤ 0): masked and filled",
            result.invalid_face_pixels
        );
    }
    eprintln!(
        "refined with {:?} on {} ({}): scales {:?} → {:?}; wrote {}",
        result.method,
        result.backend,
        result.backend_reason,
        result.scales_aligned,
        result.scales_final,
        args.out.display()
    );
    Ok(())
}

/// Writes everything `refine` (and `run`) produce into `out`.
pub fn write_refine_outputs(
    out: &Path,
    result: &rpg360::optim::RefineResult,
    rgb: &Image<[f32; 3]>,
    full: Option<&rpg360::geometry::scale::ColourRgb8>,
    params: &RefineParams,
    affine: Option<&AffineFit>,
) -> CliResult<()> {
    make_dir(out)?;
    let lib = |e: rio::IoError| CliError::Lib(e.into());
    write(&out.join("depth.npy"), &rio::write_npy_f32_2d(&result.radial_depth_m).map_err(lib)?)?;
    write(&out.join("depth16.png"), &rio::encode_depth_png16_mm(&result.radial_depth_m).map_err(lib)?)?;
    write(&out.join("depth.exr"), &rpg360::export::depth_exr(&result.radial_depth_m).map_err(lib)?)?;
    write(&out.join("normals.npy"), &rio::write_npy_f32_vec3(&result.normals_world).map_err(lib)?)?;
    write(&out.join("normals.png"), &rpg360::export::normals_png(&result.normals_world).map_err(lib)?)?;
    write(&out.join("confidence.png"), &rio::encode_png_grey(&result.confidence).map_err(lib)?)?;
    let ply = rpg360::export::point_cloud_ply(&result.radial_depth_m, rgb, Some(&result.normals_world)).map_err(lib)?;
    write(&out.join("points.ply"), &ply)?;
    let texture = rpg360::export::panorama_texture(rgb, full).map_err(lib)?;
    let glb = rpg360::export::scene_glb(&result.radial_depth_m, &texture, &Default::default()).map_err(lib)?;
    drop(texture);
    write(&out.join("scene.glb"), &glb)?;
    drop(glb);
    if full.is_some() {
        // Streamed to the file: at 12K the PNG is never held in memory.
        let path = out.join("depth16_full.png");
        let file = std::fs::File::create(&path).map_err(|source| CliError::Write { path: path.clone(), source })?;
        rpg360::export::write_depth_png16_full(std::io::BufWriter::new(file), &result.radial_depth_m, rgb, full)
            .map_err(lib)?;
    }
    // Depth images that panorama-with-depth viewers (three.js's webxr_vr_panorama_depth,
    // A-Frame-style displacement spheres) read directly: near = white, and the range in metres.
    use rpg360::export::{viewer_depth_png, NearIs};
    let (png8, range) = viewer_depth_png(&result.radial_depth_m, 8, NearIs::White).map_err(lib)?;
    write(&out.join("depth_viewer8.png"), &png8)?;
    write(
        &out.join("depth_viewer16.png"),
        &viewer_depth_png(&result.radial_depth_m, 16, NearIs::White).map_err(lib)?.0,
    )?;
    let viewer = serde_json::json!({
        "files": ["depth_viewer8.png", "depth_viewer16.png"],
        "near_m": range.near_m,
        "far_m": range.far_m,
        "near_is": "white",
        "value": "v = (far_m - d) / (far_m - near_m), clamped to [0, 1] (v = 1 white = near); invalid depth is far",
        "depth_m": "d = far_m - v * (far_m - near_m)",
        "three_js": "webxr_vr_panorama_depth: SphereGeometry(6), displacementScale -4: radius 2 at near_m, 6 at far_m",
    });
    write(&out.join("depth_viewer.json"), serde_json::to_string_pretty(&viewer).unwrap_or_default().as_bytes())?;
    let scales = serde_json::json!({
        "method": result.method,
        "backend": result.backend,
        "backend_reason": result.backend_reason,
        "aligned": result.scales_aligned,
        "final": result.scales_final,
        "views": params.views,
        "view_scales": result.view_scales,
        "face_affine": result.face_affine,
        "seam_mismatch_before_blend": result.seam_mismatch_before_blend,
        "invalid_face_pixels": result.invalid_face_pixels,
        "face_kind": affine.map_or(FaceKind::Metric, |a| a.kind),
        "affine": affine,
    });
    write(&out.join("scales.json"), serde_json::to_string_pretty(&scales).unwrap_or_default().as_bytes())?;
    let log =
        serde_json::json!({ "params": params, "prepare_seconds": result.prepare_seconds, "levels": result.levels });
    write(&out.join("loss.json"), serde_json::to_string_pretty(&log).unwrap_or_default().as_bytes())?;
    Ok(())
}
