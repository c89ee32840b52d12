//! The JavaScript API (wasm32 only). Each export converts its arguments, calls the library and
//! converts the result; every error reaches JS as a real `Error` whose message names the problem.
//! Nothing here panics on bad input, and nothing is sent over the network.

use wasm_bindgen::prelude::*;

use crate::geometry::scale::DEFAULT_WORKING_WIDTH;
use crate::geometry::{faces_from_erp_colour, CubeFace, ErpFaceMap, ErpGrid, FaceSet, Image};
use crate::io::{decode_panorama, decode_panorama_working, rgb8_bytes, Panorama};
use crate::js_options::{field_names, EvalOptionsJs};
use crate::metrics::evaluate_depth as evaluate;
use crate::optim::{refine, FacePredictions, Method, RefineParams};
use crate::synth::RoomScene;

mod alloc;
mod compiled;
mod errors;
mod estimate;
#[cfg(feature = "threads")]
mod threads;
pub use alloc::{failed_allocation_address, failed_allocation_bytes};
pub use estimate::{backend_info, estimate_depth, inspect_model, refine_faces_with};
#[cfg(feature = "threads")]
pub use threads::{init_thread_pool, thread_count, use_threads_for_inference};

use errors::{bad_option, check_keys, internal, lib_err};

#[wasm_bindgen(start)]
fn start() {
    console_error_panic_hook::set_once();
}

/// The crate version.
#[wasm_bindgen]
pub fn version() -> String {
    env!("CARGO_PKG_VERSION").to_string()
}

/// How this build was compiled: `{ simd, threads }` (SIMD128 kernels; the `threads` build, which
/// exports `initThreadPool`).
#[wasm_bindgen(js_name = buildInfo)]
pub fn build_info() -> Result<JsValue, JsValue> {
    let obj = js_sys::Object::new();
    js_sys::Reflect::set(&obj, &"simd".into(), &cfg!(target_feature = "simd128").into())?;
    js_sys::Reflect::set(&obj, &"threads".into(), &cfg!(feature = "threads").into())?;
    Ok(obj.into())
}

fn rgba_from_rgb(img: &Image<[f32; 3]>) -> Vec<u8> {
    rgb8_bytes(img).chunks_exact(3).flat_map(|c| [c[0], c[1], c[2], 255]).collect()
}

/// Six cube faces as RGBA bytes (ready for `ImageData`).
#[wasm_bindgen]
#[derive(Debug)]
pub struct CubeFaces {
    size: usize,
    rgba: Vec<Vec<u8>>,
}

#[wasm_bindgen]
impl CubeFaces {
    /// Face size F in pixels.
    #[wasm_bindgen(getter)]
    pub fn size(&self) -> usize {
        self.size
    }

    /// RGBA bytes (F·F·4) of face `index` (0..6: +x, −x, +y, −y, +z, −z).
    #[wasm_bindgen(js_name = faceRgba)]
    pub fn face_rgba(&self, index: usize) -> Result<Vec<u8>, JsValue> {
        self.rgba
            .get(index)
            .cloned()
            .ok_or_else(|| bad_option(format!("face index {index} is out of range: faces are numbered 0 to 5")))
    }
}

/// Splits an encoded panorama (PNG/JPEG bytes, width = 2 × height) into six faces.
/// `faceSize` defaults to width / 4.
#[wasm_bindgen(js_name = splitPanorama)]
pub fn split_panorama(bytes: &[u8], face_size: Option<usize>) -> Result<CubeFaces, JsValue> {
    let erp = decode_panorama(bytes).map_err(lib_err)?;
    let size = face_size.unwrap_or(erp.width / 4);
    let faces = faces_from_erp_colour(&erp, size).map_err(lib_err)?;
    Ok(CubeFaces { size, rgba: faces.iter().map(rgba_from_rgb).collect() })
}

/// Merges six face z-depth maps (each a `Float32Array` of F·F metres, METHOD.md face order) into
/// an ERP radial depth map of the given width (height = width / 2), returned row-major.
#[wasm_bindgen(js_name = mergeFaceDepths)]
pub fn merge_face_depths(faces: Vec<js_sys::Float32Array>, width: usize) -> Result<Vec<f32>, JsValue> {
    if faces.len() != 6 {
        return Err(bad_option(format!("mergeFaceDepths needs exactly 6 faces, got {}", faces.len())));
    }
    let len = faces[0].length() as usize;
    let size = (len as f64).sqrt().round() as usize;
    let mut set = Vec::with_capacity(6);
    for (c, f) in faces.iter().enumerate() {
        let data = f.to_vec();
        if data.len() != size * size {
            return Err(bad_option(format!(
                "face {c} holds {} values, but every face must hold {}×{} = {} (the size of face 0)",
                data.len(),
                size,
                size,
                size * size
            )));
        }
        set.push(Image { width: size, height: size, pixels: data });
    }
    let set: FaceSet<f32> = set.try_into().map_err(|_| bad_option("six faces expected"))?;
    CubeFace::new(size).map_err(lib_err)?;
    let grid = ErpGrid::from_width(width).map_err(lib_err)?;
    let map = ErpFaceMap::new(grid, size).map_err(lib_err)?;
    Ok(map.radial_depth_from_faces(&set).map_err(lib_err)?.pixels)
}

/// A synthetic room with exact ground truth.
#[wasm_bindgen]
#[derive(Debug)]
pub struct SynthRoom {
    width: usize,
    height: usize,
    rgba: Vec<u8>,
    depth_m: Vec<f32>,
    normals: Vec<f32>,
}

#[wasm_bindgen]
impl SynthRoom {
    /// Width in pixels.
    #[wasm_bindgen(getter)]
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in pixels.
    #[wasm_bindgen(getter)]
    pub fn height(&self) -> usize {
        self.height
    }
    /// RGBA bytes, row-major.
    pub fn rgba(&self) -> Vec<u8> {
        self.rgba.clone()
    }
    /// Radial depth in metres, row-major.
    #[wasm_bindgen(js_name = depthM)]
    pub fn depth_m(&self) -> Vec<f32> {
        self.depth_m.clone()
    }
    /// World normals (x, y, z per pixel), row-major.
    pub fn normals(&self) -> Vec<f32> {
        self.normals.clone()
    }
}

/// Renders the synthetic room `seed` at `width` × `width / 2`.
#[wasm_bindgen(js_name = synthRoom)]
pub fn synth_room(seed: u32, width: usize) -> Result<SynthRoom, JsValue> {
    let grid = ErpGrid::from_width(width).map_err(lib_err)?;
    let r = RoomScene::random(seed as u64).render_erp(grid);
    Ok(SynthRoom {
        width: grid.width(),
        height: grid.height(),
        rgba: rgba_from_rgb(&r.rgb),
        depth_m: r.radial_depth_m.pixels,
        normals: r.normals_world.pixels.iter().flat_map(|n| n.to_array()).collect(),
    })
}

/// Evaluates predicted against ground-truth radial depth (metres, row-major ERP of `width`).
/// `options` (optional): `{ maxDepthM, cropFraction, medianAlign }`. Returns the metrics object
/// with the same fields as `rpg360 eval`.
#[wasm_bindgen(js_name = evaluateDepth)]
pub fn evaluate_depth(pred: Vec<f32>, gt: Vec<f32>, width: usize, options: JsValue) -> Result<JsValue, JsValue> {
    let opts = if options.is_undefined() || options.is_null() {
        EvalOptionsJs::default()
    } else {
        check_keys(&options, "evaluateDepth options", field_names::<EvalOptionsJs>())?;
        serde_wasm_bindgen::from_value(options).map_err(|e| bad_option(format!("evaluateDepth options: {e}")))?
    }
    .apply();
    let height = width / 2;
    let pred = Image::from_vec("pred", width, height, pred).map_err(lib_err)?;
    let gt = Image::from_vec("gt", width, height, gt).map_err(lib_err)?;
    let m = evaluate(&pred, &gt, &opts).map_err(lib_err)?;
    serde_wasm_bindgen::to_value(&m).map_err(internal)
}

pub(crate) fn faces_from_js(
    what: &str,
    faces: &[js_sys::Float32Array],
    per_pixel: usize,
) -> Result<(usize, Vec<Vec<f32>>), JsValue> {
    if faces.len() != 6 {
        return Err(bad_option(format!("{what} needs exactly 6 faces (+x, −x, +y, −y, +z, −z), got {}", faces.len())));
    }
    let size = ((faces[0].length() as usize / per_pixel) as f64).sqrt().round() as usize;
    let mut out = Vec::with_capacity(6);
    for (c, f) in faces.iter().enumerate() {
        let data = f.to_vec();
        if data.len() != size * size * per_pixel {
            return Err(bad_option(format!(
                "{what}: face {c} holds {} values, but every face must hold {size}×{size}×{per_pixel} = {} (the size of face 0)",
                data.len(),
                size * size * per_pixel
            )));
        }
        out.push(data);
    }
    Ok((size, out))
}

/// Six depth faces (F·F metres each) and optional six normal faces (F·F·3, face camera frame),
/// as `refineFaces` and `refineFacesWith` take them.
pub(crate) fn predictions_from_js(
    what: &str,
    depth_faces: &[js_sys::Float32Array],
    normal_faces: Option<&[js_sys::Float32Array]>,
) -> Result<FacePredictions, JsValue> {
    let (size, depth) = faces_from_js(&format!("{what} depth"), depth_faces, 1)?;
    let z_depth_m: FaceSet<f32> = depth
        .try_into()
        .map_err(|_| bad_option(format!("{what}: six depth faces expected")))
        .map(|d: [Vec<f32>; 6]| d.map(|pixels| Image { width: size, height: size, pixels }))?;
    let normals_cam = match normal_faces {
        None => None,
        Some(n) => {
            let (nsize, data) = faces_from_js(&format!("{what} normals"), n, 3)?;
            if nsize != size {
                return Err(bad_option(format!(
                    "{what}: normals are {nsize}×{nsize} per face but depth is {size}×{size}"
                )));
            }
            let faces: [Vec<f32>; 6] =
                data.try_into().map_err(|_| bad_option(format!("{what}: six normal faces expected")))?;
            Some(faces.map(|f| Image {
                width: size,
                height: size,
                pixels: f.chunks_exact(3).map(|v| glam::Vec3::new(v[0], v[1], v[2])).collect(),
            }))
        }
    };
    Ok(FacePredictions { z_depth_m, normals_cam, per_face_affine: false })
}

/// The result of the pipeline (`estimateDepth`, `refineFacesWith`, `runPanorama`, `refineFaces`).
#[wasm_bindgen]
pub struct RefineOutput {
    method: String,
    confidence: Vec<f32>,
    scales_aligned: [f32; 6],
    scales_final: [f32; 6],
    backend: String,
    backend_reason: String,
    invalid_face_pixels: usize,
    rgb: Image<[f32; 3]>,
    /// The input's colour when it was larger than the working size (exports).
    full: Option<crate::geometry::scale::ColourRgb8>,
    depth_image: Image<f32>,
    normals_image: Image<glam::Vec3>,
    merged_depth: Vec<f32>,
    face_index: Vec<u8>,
    timings: Vec<(&'static str, f64)>,
    levels: Vec<crate::optim::LevelLog>,
    /// The run used the model the run before it compiled (`compiled`); false without a model.
    model_reused: bool,
}

impl std::fmt::Debug for RefineOutput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "RefineOutput({}×{}, {}, {})", self.width(), self.height(), self.method, self.backend)
    }
}

#[wasm_bindgen]
impl RefineOutput {
    /// The input panorama's width (larger than `width` when it was worked on downscaled).
    #[wasm_bindgen(getter, js_name = inputWidth)]
    pub fn input_width(&self) -> usize {
        self.full.as_ref().map_or(self.depth_image.width, |f| f.width)
    }
    /// The input panorama's height.
    #[wasm_bindgen(getter, js_name = inputHeight)]
    pub fn input_height(&self) -> usize {
        self.full.as_ref().map_or(self.depth_image.height, |f| f.height)
    }
    /// Panorama width (the working resolution of the depth, normals and confidence).
    #[wasm_bindgen(getter)]
    pub fn width(&self) -> usize {
        self.depth_image.width
    }
    /// Panorama height (width / 2).
    #[wasm_bindgen(getter)]
    pub fn height(&self) -> usize {
        self.depth_image.height
    }
    /// The method that ran: "naive", "seam" or "rpg360".
    #[wasm_bindgen(getter)]
    pub fn method(&self) -> String {
        self.method.clone()
    }
    /// Refined radial depth (metres), row-major.
    #[wasm_bindgen(js_name = depthM)]
    pub fn depth_m(&self) -> Vec<f32> {
        self.depth_image.pixels.clone()
    }
    /// The merged depth D̄ before any alignment (radial metres): the "before" of a before/after view.
    #[wasm_bindgen(js_name = mergedDepthM)]
    pub fn merged_depth_m(&self) -> Vec<f32> {
        self.merged_depth.clone()
    }
    /// λ_c·D̄ after seam alignment (radial metres).
    #[wasm_bindgen(js_name = alignedDepthM)]
    pub fn aligned_depth_m(&self) -> Vec<f32> {
        self.merged_depth.iter().zip(&self.face_index).map(|(d, &c)| d * self.scales_aligned[c as usize]).collect()
    }
    /// Refined world normals (x, y, z per pixel).
    pub fn normals(&self) -> Vec<f32> {
        self.normals_image.pixels.iter().flat_map(|n| n.to_array()).collect()
    }
    /// Confidence m per pixel.
    pub fn confidence(&self) -> Vec<f32> {
        self.confidence.clone()
    }
    /// The panorama as RGBA bytes (W×H×4), e.g. to colour a point cloud.
    pub fn rgba(&self) -> Vec<u8> {
        rgba_from_rgb(&self.rgb)
    }
    /// λ_c after seam alignment.
    #[wasm_bindgen(js_name = scalesAligned)]
    pub fn scales_aligned(&self) -> Vec<f32> {
        self.scales_aligned.to_vec()
    }
    /// λ_c after the optimisation.
    #[wasm_bindgen(js_name = scalesFinal)]
    pub fn scales_final(&self) -> Vec<f32> {
        self.scales_final.to_vec()
    }
    /// Which backend ran: "webgpu" or "cpu".
    #[wasm_bindgen(getter)]
    pub fn backend(&self) -> String {
        self.backend.clone()
    }
    /// Why that backend ran (and what failed, after a fallback).
    #[wasm_bindgen(getter, js_name = backendReason)]
    pub fn backend_reason(&self) -> String {
        self.backend_reason.clone()
    }
    /// Face pixels without usable depth (masked).
    #[wasm_bindgen(getter, js_name = invalidFacePixels)]
    pub fn invalid_face_pixels(&self) -> usize {
        self.invalid_face_pixels
    }
    /// Whether the run reused the model that the run before it compiled from the same file,
    /// meaning and face size (then its `model` stage took only the file's sha256); false for a
    /// run without a model (`refineFacesWith`, `refineFaces`).
    #[wasm_bindgen(getter, js_name = modelReused)]
    pub fn model_reused(&self) -> bool {
        self.model_reused
    }
    /// Seconds per stage: `{ decode, model, split, inference, prepare, align, solve, total }`.
    pub fn timings(&self) -> JsValue {
        let obj = js_sys::Object::new();
        for (k, v) in &self.timings {
            let _ = js_sys::Reflect::set(&obj, &(*k).into(), &(*v).into());
        }
        obj.into()
    }
    /// The solver's levels: `[{ level, width, iterations, seconds, loss: [[iteration, total,
    /// planar, depth, normal], …] }]` (empty unless the method is rpg360).
    pub fn levels(&self) -> Result<JsValue, JsValue> {
        serde_wasm_bindgen::to_value(&self.levels).map_err(internal)
    }
    /// The point cloud as binary PLY (right-handed y-up, metres, with colour and normals).
    #[wasm_bindgen(js_name = pointsPly)]
    pub fn points_ply(&self) -> Result<Vec<u8>, JsValue> {
        crate::export::point_cloud_ply(&self.depth_image, &self.rgb, Some(&self.normals_image)).map_err(lib_err)
    }
    /// The depth-displaced textured sphere as GLB (right-handed y-up).
    #[wasm_bindgen(js_name = sceneGlb)]
    pub fn scene_glb(&self) -> Result<Vec<u8>, JsValue> {
        let texture = crate::export::panorama_texture(&self.rgb, self.full.as_ref()).map_err(lib_err)?;
        crate::export::scene_glb(&self.depth_image, &texture, &Default::default()).map_err(lib_err)
    }
    /// Depth at the input's size (`inputWidth × inputHeight`) as a uint16 PNG in millimetres,
    /// upsampled edge-aware with the full-resolution colour as the guide (the same as
    /// `depthPng16` when the input was not larger than the working size).
    #[wasm_bindgen(js_name = depthPng16Full)]
    pub fn depth_png16_full(&self) -> Result<Vec<u8>, JsValue> {
        crate::export::depth_png16_full(&self.depth_image, &self.rgb, self.full.as_ref()).map_err(lib_err)
    }
    /// Depth as a uint16 PNG in millimetres.
    #[wasm_bindgen(js_name = depthPng16)]
    pub fn depth_png16(&self) -> Result<Vec<u8>, JsValue> {
        crate::io::encode_depth_png16_mm(&self.depth_image).map_err(lib_err)
    }
    /// Depth as a float32 OpenEXR (metres).
    #[wasm_bindgen(js_name = depthExr)]
    pub fn depth_exr(&self) -> Result<Vec<u8>, JsValue> {
        crate::export::depth_exr(&self.depth_image).map_err(lib_err)
    }
    /// Depth for panorama-with-depth viewers (three.js's webxr_vr_panorama_depth, A-Frame-style
    /// displacement spheres): 8-bit grey, near = white, linear between the 1st and 99th
    /// percentile of the depth (`viewerDepthRange`).
    #[wasm_bindgen(js_name = viewerDepthPng8)]
    pub fn viewer_depth_png8(&self) -> Result<Vec<u8>, JsValue> {
        crate::export::viewer_depth_png(&self.depth_image, 8, crate::export::NearIs::White)
            .map(|r| r.0)
            .map_err(lib_err)
    }
    /// The same at 16 bits.
    #[wasm_bindgen(js_name = viewerDepthPng16)]
    pub fn viewer_depth_png16(&self) -> Result<Vec<u8>, JsValue> {
        crate::export::viewer_depth_png(&self.depth_image, 16, crate::export::NearIs::White)
            .map(|r| r.0)
            .map_err(lib_err)
    }
    /// `[near_m, far_m]` of the viewer depth images (value v ↦ depth far − v·(far − near)).
    #[wasm_bindgen(js_name = viewerDepthRange)]
    pub fn viewer_depth_range(&self) -> Vec<f32> {
        crate::export::viewer_depth_range(&self.depth_image).map_or_else(Vec::new, |r| vec![r.near_m, r.far_m])
    }
    /// Normals as an 8-bit RGB PNG ((n + 1) / 2).
    #[wasm_bindgen(js_name = normalsPng)]
    pub fn normals_png(&self) -> Result<Vec<u8>, JsValue> {
        crate::export::normals_png(&self.normals_image).map_err(lib_err)
    }
}

/// The JS result of a run; `model_reused`: the run's model was the one the run before compiled.
fn output_of(
    r: crate::optim::RefineResult,
    pano: Panorama,
    timings: Vec<(&'static str, f64)>,
    model_reused: bool,
) -> RefineOutput {
    let Panorama { working: rgb, full } = pano;
    RefineOutput {
        method: r.method.to_string(),
        confidence: r.confidence.pixels,
        // With several views the fused map starts at λ = 1: the "aligned" view is view 0's own
        // merge under its joint λ (issue 15).
        scales_aligned: r.view_scales.first().copied().unwrap_or(r.scales_aligned),
        scales_final: r.scales_final,
        backend: r.backend.to_string(),
        backend_reason: r.backend_reason,
        invalid_face_pixels: r.invalid_face_pixels,
        rgb,
        full,
        depth_image: r.radial_depth_m,
        normals_image: r.normals_world,
        merged_depth: r.merged_depth_m.pixels,
        face_index: r.face_index.pixels,
        levels: r.levels,
        timings,
        model_reused,
    }
}

pub(crate) fn facts_from_js(facts: &JsValue) -> Result<crate::model::ModelFacts, JsValue> {
    use crate::model::{ModelFacts, OutputMeaning};
    let mut out = ModelFacts::default();
    if facts.is_undefined() || facts.is_null() {
        return Ok(out);
    }
    let bad = |k: &str, why: &str| bad_option(format!("facts.{k}: {why}"));
    let get = |k: &str| js_sys::Reflect::get(facts, &k.into()).ok().filter(|v| !v.is_undefined() && !v.is_null());
    let nums = |k: &str, n: usize| -> Result<Option<Vec<f64>>, JsValue> {
        match get(k) {
            None => Ok(None),
            Some(v) => {
                let arr: Vec<f64> = js_sys::Array::from(&v).iter().filter_map(|x| x.as_f64()).collect();
                if arr.len() == n {
                    Ok(Some(arr))
                } else {
                    Err(bad(k, &format!("needs {n} numbers")))
                }
            }
        }
    };
    check_keys(facts, "facts", &crate::js_options::FACT_KEYS)?;
    out.multiple_of = get("inputMultiple").and_then(|v| v.as_f64()).map(|v| v as usize);
    out.fixed_size = nums("inputSize", 2)?.map(|v| [v[0] as usize, v[1] as usize]);
    let scale = get("inputScale").and_then(|v| v.as_f64());
    let (mean, std) = (nums("inputMean", 3)?, nums("inputStd", 3)?);
    if scale.is_some() || mean.is_some() || std.is_some() {
        let three = |v: Option<Vec<f64>>, d: f32| v.map(|v| [v[0] as f32, v[1] as f32, v[2] as f32]).unwrap_or([d; 3]);
        out.normalisation = Some((scale.unwrap_or(1.0 / 255.0) as f32, three(mean, 0.0), three(std, 1.0)));
    }
    out.meaning = match get("outputMeaning").and_then(|v| v.as_string()).as_deref() {
        None => None,
        Some("metric_depth") => Some(OutputMeaning::MetricDepth),
        Some("relative_depth") => Some(OutputMeaning::RelativeDepth),
        Some("disparity") => Some(OutputMeaning::Disparity),
        Some(other) => {
            return Err(bad("outputMeaning", &format!("'{other}': use metric_depth, relative_depth or disparity")))
        }
    };
    Ok(out)
}

/// The full pipeline on an encoded panorama with a user-supplied ONNX depth model (bytes of a
/// browser File, a fetch, a file): faces → model → merge → align → optimise, on the CPU solver.
/// A model that is not in models-manifest.json needs `facts`: `{ inputMultiple | inputSize: [h, w],
/// inputScale, inputMean: [3], inputStd: [3], outputMeaning }`; without them the error lists
/// exactly what is missing.
#[wasm_bindgen(js_name = runPanorama)]
pub fn run_panorama(
    panorama: &[u8],
    model: &[u8],
    method: &str,
    face_size: Option<usize>,
    facts: JsValue,
) -> Result<RefineOutput, JsValue> {
    let method: Method = method.parse().map_err(bad_option)?;
    let pano = decode_panorama_working(panorama, DEFAULT_WORKING_WIDTH).map_err(lib_err)?;
    let rgb = &pano.working;
    let face_size = face_size.unwrap_or(rgb.width / 4);
    let manifest = crate::model::Manifest::bundled();
    let facts = facts_from_js(&facts)?;
    let (spec, sha) = crate::model::resolve_spec(model, &manifest, &facts).map_err(lib_err)?;
    let (model, model_reused) = compiled::compiled_model(model, spec, sha, face_size).map_err(lib_err)?;
    let out = crate::pipeline::run_pipeline(rgb, &model, face_size, method, &RefineParams::default(), &mut |_| {})
        .map_err(lib_err)?;
    Ok(output_of(out.refined, pano, Vec::new(), model_reused))
}

/// Refines six per-face z-depth maps (`Float32Array`s of F·F metres, METHOD.md order) with the
/// colour panorama (PNG/JPEG bytes). `normals`: optional six `Float32Array`s of F·F·3 (face
/// camera frame) or `undefined`. `method`: "naive", "seam" or "rpg360". CPU solver.
#[wasm_bindgen(js_name = refineFaces)]
pub fn refine_faces(
    panorama: &[u8],
    depth_faces: Vec<js_sys::Float32Array>,
    normal_faces: Option<Vec<js_sys::Float32Array>>,
    method: &str,
) -> Result<RefineOutput, JsValue> {
    let method: Method = method.parse().map_err(bad_option)?;
    let pano = decode_panorama_working(panorama, DEFAULT_WORKING_WIDTH).map_err(lib_err)?;
    let preds = predictions_from_js("refineFaces", &depth_faces, normal_faces.as_deref())?;
    let r = refine(&pano.working, &preds, method, &RefineParams::default(), &mut |_| {}).map_err(lib_err)?;
    Ok(output_of(r, pano, Vec::new(), false))
}
