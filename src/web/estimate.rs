//! The asynchronous JS API (docs/wasm-api.md): `estimateDepth`, `refineFacesWith`, `backendInfo`.
//! Every stage reports to the caller's `onProgress`, whose answer (a value or a Promise) is
//! awaited, so a caller can yield to the event loop and cancel. Errors are JS `Error`s with a
//! `code` a program can switch on.

use std::ops::ControlFlow;

use js_sys::{Object, Reflect, Uint8Array};
use serde::Serialize;
use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;

use crate::backend::{BackendChoice, SolverBackend};
use crate::geometry::CubeView;
use crate::geometry::ErpGrid;
use crate::io::Panorama;
use crate::optim::affine::{faces_to_metric, FaceKind};
use crate::optim::views::ViewFaces;
use crate::optim::{refine_views_with, FacePredictions, Method, RefineParams};
use crate::progress::{ProgressSink, Stage};

use super::errors::{bad_option, check_keys, coded, lib_err};
use super::{facts_from_js, output_of, predictions_from_js, RefineOutput};
use crate::error::ErrorCode;
use crate::js_options::{field_names, OptionsJs, ParamsJs};

/// Options, parsed and checked ([`OptionsJs::check`], the same code that the native fuzz target
/// runs), with the JS object of the model facts.
struct Options {
    method: Method,
    face_size: Option<usize>,
    backend: BackendChoice,
    facts: JsValue,
    params: RefineParams,
    max_pixels: usize,
    working_width: usize,
    face_kind: Option<FaceKind>,
    /// `options.views` when given (`params.views` holds it or the default).
    views: Option<usize>,
}

fn parse_options(options: &JsValue) -> Result<Options, JsValue> {
    check_keys(options, "options", field_names::<OptionsJs>())?;
    if !(options.is_undefined() || options.is_null()) {
        check_keys(
            &Reflect::get(options, &"params".into()).unwrap_or(JsValue::UNDEFINED),
            "options.params",
            field_names::<ParamsJs>(),
        )?;
    }
    let raw: OptionsJs = if options.is_undefined() || options.is_null() {
        OptionsJs::default()
    } else {
        serde_wasm_bindgen::from_value(options.clone()).map_err(|e| bad_option(format!("options: {e}")))?
    };
    let checked = raw.check().map_err(bad_option)?;
    let facts = if checked.has_facts {
        Reflect::get(options, &"facts".into()).unwrap_or(JsValue::UNDEFINED)
    } else {
        JsValue::UNDEFINED
    };
    Ok(Options {
        method: checked.method,
        face_size: checked.face_size,
        backend: checked.backend,
        facts,
        params: checked.params,
        max_pixels: checked.max_pixels,
        working_width: checked.working_width,
        face_kind: checked.face_kind,
        views: checked.views,
    })
}

fn check_pixels(width: usize, height: usize, max_pixels: usize) -> Result<(), JsValue> {
    // In u64: on wasm32 a header's 100000×50000 overflows usize (the message's product panicked).
    let pixels = width as u64 * height as u64;
    if pixels > max_pixels as u64 {
        return Err(coded(
            ErrorCode::TooLarge,
            format!(
                "the panorama is {width}×{height} = {pixels} pixels, more than the limit of {max_pixels} (options.maxPixels); downscale it first"
            ),
        ));
    }
    Ok(())
}

/// The panorama: encoded PNG/JPEG bytes, or `{ width, height, data }` RGBA (an ImageData).
fn panorama_from_js(image: &JsValue, max_pixels: usize, working_width: usize) -> Result<Panorama, JsValue> {
    if let Some(bytes) = bytes_of(image) {
        // Read the size from the header first: a huge panorama is refused before it is decoded.
        let (w, h) = crate::io::panorama_size(&bytes).map_err(lib_err)?;
        check_pixels(w, h, max_pixels)?;
        return crate::io::decode_panorama_working(&bytes, working_width).map_err(lib_err);
    }
    let get = |k: &str| Reflect::get(image, &k.into()).ok().filter(|v| !v.is_undefined());
    let (Some(w), Some(h), Some(data)) = (get("width"), get("height"), get("data")) else {
        return Err(coded(
            ErrorCode::BadImage,
            "image must be the bytes of a PNG/JPEG (Uint8Array or ArrayBuffer) or an ImageData-like { width, height, data }",
        ));
    };
    let (w, h) = (w.as_f64().unwrap_or(0.0) as usize, h.as_f64().unwrap_or(0.0) as usize);
    check_pixels(w, h, max_pixels)?;
    ErpGrid::new(w, h).map_err(lib_err)?;
    let data: Vec<u8> = if data.is_instance_of::<js_sys::Uint8ClampedArray>() {
        js_sys::Uint8ClampedArray::from(data).to_vec()
    } else if data.is_instance_of::<Uint8Array>() {
        Uint8Array::from(data).to_vec()
    } else {
        return Err(coded(ErrorCode::BadImage, "image.data must be a Uint8Array or Uint8ClampedArray of RGBA bytes"));
    };
    if data.len() != w * h * 4 {
        return Err(coded(
            ErrorCode::BadImage,
            format!("image.data holds {} bytes, but {w}×{h} RGBA needs {}", data.len(), w * h * 4),
        ));
    }
    Panorama::from_rgba(w, h, &data, working_width).map_err(lib_err)
}

fn bytes_of(v: &JsValue) -> Option<Vec<u8>> {
    if v.is_instance_of::<Uint8Array>() {
        Some(Uint8Array::from(v.clone()).to_vec())
    } else if v.is_instance_of::<js_sys::ArrayBuffer>() {
        Some(Uint8Array::new(v).to_vec())
    } else {
        None
    }
}

/// Reports to the JS callback, awaits its answer, and times the stages.
struct JsSink {
    callback: Option<js_sys::Function>,
    thrown: Option<JsValue>,
    current: Option<(&'static str, web_time::Instant)>,
    timings: Vec<(&'static str, f64)>,
}

impl JsSink {
    fn new(callback: Option<js_sys::Function>) -> Self {
        Self { callback, thrown: None, current: None, timings: Vec::new() }
    }

    fn close_stage(&mut self) {
        if let Some((name, t)) = self.current.take() {
            let secs = t.elapsed().as_secs_f64();
            match self.timings.iter_mut().find(|(n, _)| *n == name) {
                Some((_, s)) => *s += secs,
                None => self.timings.push((name, secs)),
            }
        }
    }

    fn finish(mut self) -> Vec<(&'static str, f64)> {
        self.close_stage();
        let total = self.timings.iter().map(|(_, s)| s).sum();
        self.timings.push(("total", total));
        self.timings
    }

    /// The error to reject with when the run stopped: what the callback threw, else CANCELLED.
    fn stop_error(&mut self, e: JsValue) -> JsValue {
        self.thrown.take().unwrap_or(e)
    }
}

impl ProgressSink for JsSink {
    async fn report(&mut self, stage: Stage) -> ControlFlow<()> {
        if self.current.map(|(n, _)| n) != Some(stage.name()) {
            self.close_stage();
            if stage != Stage::Done {
                self.current = Some((stage.name(), web_time::Instant::now()));
            }
        }
        let Some(f) = &self.callback else { return ControlFlow::Continue(()) };
        let (done, total) = stage.fraction();
        let info = Object::new();
        if let Stage::Solve(p) = stage {
            let _ = Reflect::set(&info, &"level".into(), &(p.level as f64).into());
            let _ = Reflect::set(&info, &"levels".into(), &(p.levels as f64).into());
            let _ = Reflect::set(&info, &"loss".into(), &p.loss.into());
        }
        let args = js_sys::Array::of4(&stage.name().into(), &(done as f64).into(), &(total as f64).into(), &info);
        let answer = match f.apply(&JsValue::NULL, &args) {
            Ok(v) => v,
            Err(e) => {
                self.thrown = Some(e);
                return ControlFlow::Break(());
            }
        };
        let answer = match answer.dyn_into::<js_sys::Promise>() {
            Ok(p) => match wasm_bindgen_futures::JsFuture::from(p).await {
                Ok(v) => v,
                Err(_) => return ControlFlow::Break(()),
            },
            Err(v) => v,
        };
        if answer == JsValue::FALSE {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
}

async fn open_backend(method: Method, choice: BackendChoice) -> Result<SolverBackend, JsValue> {
    if method != Method::Rpg360 {
        return Ok(SolverBackend::cpu("this method has no optimisation"));
    }
    SolverBackend::select(choice).await.map_err(lib_err)
}

fn cancelled() -> JsValue {
    coded(ErrorCode::Cancelled, "cancelled")
}

/// The full pipeline on a panorama with a user-supplied ONNX model (docs/wasm-api.md).
#[wasm_bindgen(js_name = estimateDepth)]
pub async fn estimate_depth(
    image: JsValue,
    model: JsValue,
    options: JsValue,
    on_progress: Option<js_sys::Function>,
) -> Result<RefineOutput, JsValue> {
    let opts = parse_options(&options)?;
    let mut sink = JsSink::new(on_progress);
    let stop = |sink: &mut JsSink, e: JsValue| sink.stop_error(e);
    if sink.report(Stage::Decode).await.is_break() {
        return Err(stop(&mut sink, cancelled()));
    }
    let pano = panorama_from_js(&image, opts.max_pixels, opts.working_width)?;
    let rgb = &pano.working;
    let model_bytes = bytes_of(&model).ok_or_else(|| {
        coded(ErrorCode::BadModel, "model must be the bytes of an ONNX file (Uint8Array or ArrayBuffer)")
    })?;
    let face_size = opts.face_size.unwrap_or(rgb.width / 4);
    if sink.report(Stage::Model).await.is_break() {
        return Err(stop(&mut sink, cancelled()));
    }
    let facts = facts_from_js(&opts.facts)?;
    let manifest = crate::model::Manifest::bundled();
    let (mut spec, sha) = crate::model::resolve_spec(&model_bytes, &manifest, &facts).map_err(lib_err)?;
    // The model's own meaning (manifest or facts) unless the caller says otherwise.
    if let Some(kind) = opts.face_kind {
        spec.meaning = kind.into();
    }
    let (depth_model, model_reused) =
        super::compiled::compiled_model(&model_bytes, spec, sha, face_size).map_err(lib_err)?;
    drop(model_bytes);
    let backend = open_backend(opts.method, opts.backend).await?;
    let out = crate::pipeline::run_pipeline_with(
        &backend,
        rgb,
        &depth_model,
        face_size,
        opts.method,
        &opts.params,
        &mut sink,
    )
    .await;
    let out = match out {
        Ok(o) => o,
        Err(e) => {
            let e = lib_err(e);
            return Err(stop(&mut sink, e));
        }
    };
    let _ = sink.report(Stage::Done).await;
    Ok(output_of(out.refined, pano, sink.finish(), model_reused))
}

/// Bring-your-own per-face predictions (docs/wasm-api.md).
#[wasm_bindgen(js_name = refineFacesWith)]
pub async fn refine_faces_with(
    image: JsValue,
    depth_faces: Vec<js_sys::Float32Array>,
    normal_faces: Option<Vec<js_sys::Float32Array>>,
    options: JsValue,
    on_progress: Option<js_sys::Function>,
) -> Result<RefineOutput, JsValue> {
    let opts = parse_options(&options)?;
    let mut sink = JsSink::new(on_progress);
    if sink.report(Stage::Decode).await.is_break() {
        return Err(sink.stop_error(cancelled()));
    }
    let pano = panorama_from_js(&image, opts.max_pixels, opts.working_width)?;
    // Without options.views, as many views as faces given (6 per view).
    let n = opts.views.unwrap_or_else(|| (depth_faces.len() / 6).max(1));
    let cube_views = CubeView::set(n).map_err(|e| bad_option(format!("refineFacesWith: {e}")))?;
    let mut opts = opts;
    opts.params.views = n;
    if depth_faces.len() != 6 * n || normal_faces.as_ref().is_some_and(|f| f.len() != 6 * n) {
        return Err(bad_option(format!(
            "refineFacesWith with views = {n} needs exactly {} faces (6 per view, view 0 first, each +x, −x, +y, −y, +z, −z){}, got {}",
            6 * n,
            if normal_faces.is_some() { " of depth and as many of normals" } else { "" },
            depth_faces.len()
        )));
    }
    let kind = opts.face_kind.unwrap_or(FaceKind::Metric);
    let mut views = Vec::with_capacity(n);
    for v in 0..n {
        let what = if n > 1 { format!("refineFacesWith (view {v})") } else { "refineFacesWith".to_string() };
        let range = 6 * v..6 * v + 6;
        let FacePredictions { z_depth_m, normals_cam, .. } =
            predictions_from_js(&what, &depth_faces[range.clone()], normal_faces.as_deref().map(|f| &f[range]))?;
        let (z_depth_m, fit) = faces_to_metric(z_depth_m, kind, opts.params.camera_height_m).map_err(lib_err)?;
        views.push(FacePredictions { z_depth_m, normals_cam, per_face_affine: fit.is_some() });
    }
    let view_faces = ViewFaces::pair(&cube_views, &views);
    let backend = open_backend(opts.method, opts.backend).await?;
    let r = match refine_views_with(&backend, &pano.working, &view_faces, opts.method, &opts.params, &mut sink).await {
        Ok(r) => r,
        Err(e) => {
            let e = lib_err(e);
            return Err(sink.stop_error(e));
        }
    };
    let _ = sink.report(Stage::Done).await;
    Ok(output_of(r, pano, sink.finish(), false))
}

/// Whether `backend: 'auto'` would use WebGPU here, and why: `{ webgpu, adapter, reason }`
/// (`adapter`: any WebGPU adapter found, also a software one that `auto` passes over, or null).
#[wasm_bindgen(js_name = backendInfo)]
pub async fn backend_info() -> Result<JsValue, JsValue> {
    let b = SolverBackend::select(BackendChoice::Auto).await.map_err(lib_err)?;
    let obj = Object::new();
    let adapter = b.gpu_adapter().map(str::to_string);
    Reflect::set(&obj, &"webgpu".into(), &adapter.is_some().into())?;
    let any = b.any_adapter().map_or(JsValue::NULL, JsValue::from);
    Reflect::set(&obj, &"adapter".into(), &any)?;
    let reason = match adapter {
        Some(a) => format!("auto: WebGPU solver on {a}"),
        None => b.cpu_reason().to_string(),
    };
    Reflect::set(&obj, &"reason".into(), &reason.into())?;
    Ok(obj.into())
}

/// What a model file is, before anything runs (docs/wasm-api.md): `{ name, id, family,
/// recognisedBy, verified, sha256, sizeBytes, meaning, meaningText, normals, inputPolicy,
/// inputSize, missingFacts, estimate: { nativeSeconds, wasmSeconds, basis } | null }` for a run
/// with faces of `options.faceSize` (default 384, the default working width's). An unknown model
/// is described with the facts it still needs (`missingFacts`), not refused; bytes that are not
/// ONNX are BAD_MODEL.
#[wasm_bindgen(js_name = inspectModel)]
pub fn inspect_model(model: JsValue, options: JsValue) -> Result<JsValue, JsValue> {
    let bytes = bytes_of(&model).ok_or_else(|| {
        coded(ErrorCode::BadModel, "model must be the bytes of an ONNX file (Uint8Array or ArrayBuffer)")
    })?;
    check_keys(&options, "inspectModel options", &["faceSize", "facts"])?;
    let get = |k: &str| Reflect::get(&options, &k.into()).ok().filter(|v| !v.is_undefined() && !v.is_null());
    let face_size = match get("faceSize") {
        None => crate::geometry::scale::DEFAULT_WORKING_WIDTH / 4,
        Some(v) => match v.as_f64() {
            Some(f) if f.fract() == 0.0 && (1.0..=65536.0).contains(&f) => f as usize,
            _ => return Err(bad_option("inspectModel: options.faceSize must be a whole number of pixels, 1 to 65536")),
        },
    };
    let facts = facts_from_js(&get("facts").unwrap_or(JsValue::UNDEFINED))?;
    let d = crate::model::describe::describe_model(&bytes, &crate::model::Manifest::bundled(), &facts, face_size)
        .map_err(lib_err)?;
    d.serialize(&serde_wasm_bindgen::Serializer::json_compatible()).map_err(super::errors::internal)
}
