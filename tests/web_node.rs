//! wasm-bindgen tests of the exported JS API, run in headless Node (the CPU path).
#![cfg(target_arch = "wasm32")]

use rpg360::web::{evaluate_depth, merge_face_depths, refine_faces, run_panorama, split_panorama, synth_room, version};
use wasm_bindgen::JsValue;
use wasm_bindgen_test::*;

#[path = "common/families.rs"]
mod families;
#[path = "common/onnx.rs"]
mod onnx;

fn png_rgb(w: u32, h: u32) -> Vec<u8> {
    let img = rpg360::Image::filled(w as usize, h as usize, [0.25f32, 0.5, 0.75]);
    rpg360::io::encode_png_rgb(&img).unwrap()
}

/// The message of an error from a synchronous export, which must be an `Error` with one of
/// the library's codes (the same codes as the asynchronous API).
fn message(v: JsValue) -> String {
    assert!(v.is_instance_of::<js_sys::Error>(), "errors reach JS as Error objects");
    let code = js_sys::Reflect::get(&v, &"code".into()).ok().and_then(|c| c.as_string());
    let e = v.unchecked_into::<js_sys::Error>();
    let known = rpg360::ErrorCode::ALL.map(|c| c.as_str());
    assert!(
        code.as_deref().is_some_and(|c| known.contains(&c)),
        "the error '{}' has code {code:?}, not one of {known:?}",
        String::from(e.message())
    );
    String::from(e.message())
}

/// The code of an error from a synchronous export.
fn code_of(v: JsValue) -> String {
    js_sys::Reflect::get(&v, &"code".into()).ok().and_then(|c| c.as_string()).unwrap_or_default()
}

use wasm_bindgen::JsCast;

#[wasm_bindgen_test]
fn version_is_the_crate_version() {
    assert_eq!(version(), env!("CARGO_PKG_VERSION"));
}

#[wasm_bindgen_test]
fn splits_a_panorama_into_six_rgba_faces() {
    let faces = split_panorama(&png_rgb(64, 32), None).unwrap();
    assert_eq!(faces.size(), 16);
    for c in 0..6 {
        let rgba = faces.face_rgba(c).unwrap();
        assert_eq!(rgba.len(), 16 * 16 * 4);
        assert_eq!(&rgba[..4], &[64, 128, 191, 255]);
    }
    assert!(message(faces.face_rgba(6).unwrap_err()).contains("0 to 5"));
    let faces = split_panorama(&png_rgb(64, 32), Some(8)).unwrap();
    assert_eq!(faces.size(), 8);
}

#[wasm_bindgen_test]
fn bad_panoramas_are_js_errors_with_a_clear_message() {
    assert!(message(split_panorama(&png_rgb(60, 40), None).unwrap_err()).contains("twice as wide"));
    assert_eq!(code_of(split_panorama(&png_rgb(60, 40), None).unwrap_err()), "BAD_ASPECT");
    assert_eq!(code_of(split_panorama(b"not an image at all", None).unwrap_err()), "BAD_IMAGE");
    assert!(message(split_panorama(b"not an image at all", None).unwrap_err()).contains("not a PNG or JPEG"));
    let png = png_rgb(64, 32);
    assert!(message(split_panorama(&png[..png.len() / 2], None).unwrap_err()).contains("cannot decode"));
    assert!(message(split_panorama(&png, Some(0)).unwrap_err()).contains("face size 0"));
}

#[wasm_bindgen_test]
fn synthetic_room_evaluates_perfectly_against_itself() {
    let room = synth_room(4, 64).unwrap();
    assert_eq!((room.width(), room.height()), (64, 32));
    assert_eq!(room.rgba().len(), 64 * 32 * 4);
    assert_eq!(room.normals().len(), 64 * 32 * 3);
    let depth = room.depth_m();
    let m = evaluate_depth(depth.clone(), depth.clone(), 64, JsValue::UNDEFINED).unwrap();
    let abs_rel = js_sys::Reflect::get(&m, &"abs_rel".into()).unwrap().as_f64().unwrap();
    let f = js_sys::Reflect::get(&m, &"f_score".into()).unwrap().as_f64().unwrap();
    assert_eq!((abs_rel, f), (0.0, 100.0));
    // 10% too far without alignment: AbsRel 0.1.
    let far: Vec<f32> = depth.iter().map(|d| d * 1.1).collect();
    let opts = js_sys::Object::new();
    js_sys::Reflect::set(&opts, &"medianAlign".into(), &false.into()).unwrap();
    let m = evaluate_depth(far, depth.clone(), 64, opts.into()).unwrap();
    let abs_rel = js_sys::Reflect::get(&m, &"abs_rel".into()).unwrap().as_f64().unwrap();
    assert!((abs_rel - 0.1).abs() < 1e-5, "{abs_rel}");
    // Wrong lengths and unknown options are errors, not panics.
    assert!(message(evaluate_depth(vec![1.0; 10], depth.clone(), 64, JsValue::NULL).unwrap_err())
        .contains("pred holds 10 values"));
    let bad = js_sys::Object::new();
    js_sys::Reflect::set(&bad, &"maxDepth".into(), &5.into()).unwrap();
    assert!(message(evaluate_depth(depth.clone(), depth, 64, bad.into()).unwrap_err())
        .contains("evaluateDepth options.maxDepth is not an option"));
    assert!(message(synth_room(1, 63).unwrap_err()).contains("twice as wide"));
}

#[wasm_bindgen_test]
fn merges_face_depths_of_a_sphere() {
    let cam = rpg360::CubeFace::new(8).unwrap();
    let faces: Vec<js_sys::Float32Array> = (0..6)
        .map(|_| {
            let v: Vec<f32> = (0..64).map(|k| 2.0 / cam.rho_at_pixel(k % 8, k / 8)).collect();
            js_sys::Float32Array::from(v.as_slice())
        })
        .collect();
    let d = merge_face_depths(faces.clone(), 32).unwrap();
    assert_eq!(d.len(), 32 * 16);
    assert!(d.iter().all(|x| (x - 2.0).abs() < 1e-5));
    assert!(message(merge_face_depths(faces[..5].to_vec(), 32).unwrap_err()).contains("exactly 6 faces"));
    let mut uneven = faces.clone();
    uneven[2] = js_sys::Float32Array::new_with_length(10);
    assert!(message(merge_face_depths(uneven, 32).unwrap_err()).contains("face 2 holds 10 values"));
}

#[wasm_bindgen_test]
fn refines_scaled_faces_single_threaded() {
    let scene = rpg360::RoomScene::random(3);
    let grid = rpg360::ErpGrid::new(128, 64).unwrap();
    let erp = scene.render_erp(grid);
    let png = rpg360::io::encode_png_rgb(&erp.rgb).unwrap();
    let faces = scene.render_faces(rpg360::CubeFace::new(32).unwrap());
    let truth = [1.3f32, 0.7, 1.1, 0.9, 1.4, 0.8];
    let depth: Vec<js_sys::Float32Array> = (0..6)
        .map(|c| {
            let v: Vec<f32> = faces.z_depth_m[c].pixels.iter().map(|z| z * truth[c]).collect();
            js_sys::Float32Array::from(v.as_slice())
        })
        .collect();
    let seam = refine_faces(&png, depth.clone(), None, "seam").unwrap();
    let k: Vec<f32> = seam.scales_aligned().iter().zip(&truth).map(|(l, t)| l * t).collect();
    assert!(k.iter().all(|x| (x / k[0] - 1.0).abs() < 0.02), "{k:?}");
    let rpg = refine_faces(&png, depth.clone(), None, "rpg360").unwrap();
    assert_eq!(rpg.width(), 128);
    assert_eq!(rpg.backend(), "cpu");
    assert!(rpg.backend_reason().contains("single-threaded"), "{}", rpg.backend_reason());
    let d = rpg.depth_m();
    assert_eq!(d.len(), 128 * 64);
    assert!(d.iter().all(|x| x.is_finite() && *x > 0.0));
    let m = evaluate_depth(d, erp.radial_depth_m.pixels.clone(), 128, JsValue::UNDEFINED).unwrap();
    let abs_rel = js_sys::Reflect::get(&m, &"abs_rel".into()).unwrap().as_f64().unwrap();
    assert!(abs_rel < 0.05, "{abs_rel}");
    assert!(message(refine_faces(&png, depth[..4].to_vec(), None, "seam").unwrap_err()).contains("exactly 6 faces"));
    assert!(message(refine_faces(&png, depth.clone(), None, "best").unwrap_err()).contains("unknown method 'best'"));
    assert!(message(refine_faces(b"xx", depth, None, "seam").unwrap_err()).contains("cannot decode"));
}

#[wasm_bindgen::prelude::wasm_bindgen(module = "fs")]
extern "C" {
    #[wasm_bindgen(js_name = readFileSync, catch)]
    fn read_file_sync(path: &str) -> Result<js_sys::Uint8Array, JsValue>;
}

/// The FastDepth file cached by `rpg360 setup` (scripts/test.sh runs it before these tests).
fn fastdepth_bytes() -> Vec<u8> {
    let env = js_sys::Reflect::get(&js_sys::Reflect::get(&js_sys::global(), &"process".into()).unwrap(), &"env".into())
        .unwrap();
    let get = |k: &str| js_sys::Reflect::get(&env, &k.into()).ok().and_then(|v| v.as_string());
    let dir = get("RPG360_MODEL_DIR").unwrap_or_else(|| {
        let cache = get("XDG_CACHE_HOME").unwrap_or_else(|| format!("{}/.cache", get("HOME").unwrap_or_default()));
        format!("{cache}/rpg360/models")
    });
    let path = format!("{dir}/fastdepth.onnx");
    read_file_sync(&path).unwrap_or_else(|_| panic!("{path} missing: run `rpg360 setup` first")).to_vec()
}

#[wasm_bindgen_test]
fn runs_fastdepth_on_a_panorama_in_node() {
    let model = fastdepth_bytes();
    let scene = rpg360::RoomScene::random(8);
    let erp = scene.render_erp(rpg360::ErpGrid::new(256, 128).unwrap());
    let png = rpg360::io::encode_png_rgb(&erp.rgb).unwrap();
    let out = run_panorama(&png, &model, "seam", Some(64), JsValue::UNDEFINED).unwrap();
    assert_eq!(out.width(), 256);
    let d = out.depth_m();
    assert!(d.iter().all(|x| x.is_finite() && *x > 0.0));
    assert!(out.points_ply().unwrap().starts_with(b"ply\n"));
    assert_eq!(&out.scene_glb().unwrap()[..4], b"glTF");
    // Not a model, and a model refused for what it is.
    assert!(message(run_panorama(&png, b"nope", "seam", Some(64), JsValue::UNDEFINED).unwrap_err())
        .contains("not a valid ONNX model"));
    assert!(message(run_panorama(&png, &model, "best", Some(64), JsValue::UNDEFINED).unwrap_err())
        .contains("unknown method"));
    let bad = js_sys::Object::new();
    js_sys::Reflect::set(&bad, &"inputSise".into(), &5.into()).unwrap();
    assert!(message(run_panorama(&png, &model, "seam", Some(64), bad.into()).unwrap_err())
        .contains("facts.inputSise is not an option"));

    // An unknown model (a generated one): refused with the missing facts, accepted with them.
    let unknown = mean_model();
    let e = message(run_panorama(&png, &unknown, "seam", Some(64), JsValue::UNDEFINED).unwrap_err());
    assert!(e.contains("input size") && e.contains("normalisation") && e.contains("output means"), "{e}");
    let facts = js_sys::Object::new();
    js_sys::Reflect::set(&facts, &"inputMultiple".into(), &8.into()).unwrap();
    js_sys::Reflect::set(&facts, &"inputScale".into(), &(1.0 / 255.0).into()).unwrap();
    js_sys::Reflect::set(&facts, &"outputMeaning".into(), &"relative_depth".into()).unwrap();
    let out = run_panorama(&png, &unknown, "seam", Some(64), facts.into()).unwrap();
    assert!(out.depth_m().iter().all(|x| x.is_finite() && *x > 0.0));
}

/// Not a test: the wasm inference figure for the benchmark table (run with --include-ignored).
#[wasm_bindgen_test]
#[ignore]
fn bench_fastdepth_per_face_in_node() {
    let bytes = fastdepth_bytes();
    let manifest = rpg360::model::Manifest::bundled();
    for face in [224usize, 256] {
        let (spec, sha) = rpg360::model::resolve_spec(&bytes, &manifest, &Default::default()).unwrap();
        let model = rpg360::model::DepthModel::load(&bytes, spec, sha, face).unwrap();
        let img = rpg360::Image::filled(face, face, [0.4f32, 0.5, 0.6]);
        model.predict_face(&img).unwrap();
        let t = web_time::Instant::now();
        for _ in 0..6 {
            model.predict_face(&img).unwrap();
        }
        let ms = t.elapsed().as_secs_f64() * 1e3 / 6.0;
        web_sys::console::log_1(&format!("wasm (Node) FastDepth {face}x{face}: {ms:.1} ms / face").into());
    }
}

/// A tiny ONNX model: the mean over the colour channels (a positive "depth" map), 1×1×H×W.
fn mean_model() -> Vec<u8> {
    use prost::Message;
    use tract_onnx::pb::*;
    let vi = onnx::value_info;
    let attr_keep = AttributeProto {
        name: "keepdims".into(),
        r#type: attribute_proto::AttributeType::Int as i32,
        i: 1,
        ..Default::default()
    };
    let attr_axes = AttributeProto {
        name: "axes".into(),
        r#type: attribute_proto::AttributeType::Ints as i32,
        ints: vec![1],
        ..Default::default()
    };
    let node = NodeProto {
        op_type: "ReduceMean".into(),
        input: vec!["x".into()],
        output: vec!["y".into()],
        attribute: vec![attr_keep, attr_axes],
        ..Default::default()
    };
    ModelProto {
        ir_version: 7,
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: 11 }],
        graph: Some(GraphProto {
            node: vec![node],
            input: vec![vi("x", &[1, 3, 64, 64])],
            output: vec![vi("y", &[1, 1, 64, 64])],
            name: "mean".into(),
            ..Default::default()
        }),
        ..Default::default()
    }
    .encode_to_vec()
}

// ---- the asynchronous API (docs/wasm-api.md) ----

use rpg360::web::{backend_info, estimate_depth, refine_faces_with};

fn code_and_message(e: JsValue) -> (String, String) {
    assert!(e.is_instance_of::<js_sys::Error>(), "rejections are Error objects: {e:?}");
    let code = js_sys::Reflect::get(&e, &"code".into()).unwrap().as_string().unwrap_or_default();
    (code, String::from(e.unchecked_into::<js_sys::Error>().message()))
}

fn obj(pairs: &[(&str, JsValue)]) -> JsValue {
    let o = js_sys::Object::new();
    for (k, v) in pairs {
        js_sys::Reflect::set(&o, &(*k).into(), v).unwrap();
    }
    o.into()
}

fn bytes(b: &[u8]) -> JsValue {
    js_sys::Uint8Array::from(b).into()
}

#[wasm_bindgen_test]
async fn estimate_depth_runs_the_whole_pipeline_and_reports_every_stage() {
    let model = fastdepth_bytes();
    let scene = rpg360::RoomScene::random(8);
    let erp = scene.render_erp(rpg360::ErpGrid::new(128, 64).unwrap());
    let png = rpg360::io::encode_png_rgb(&erp.rgb).unwrap();
    let stages = std::rc::Rc::new(std::cell::RefCell::new(Vec::<String>::new()));
    let seen = stages.clone();
    // An onProgress that yields to the event loop (returns a Promise), as a Web Worker would.
    let cb = wasm_bindgen::closure::Closure::<dyn FnMut(String, f64, f64, JsValue) -> js_sys::Promise>::new(
        move |stage: String, _done: f64, _total: f64, _info: JsValue| {
            seen.borrow_mut().push(stage);
            js_sys::Promise::resolve(&JsValue::TRUE)
        },
    );
    let f: js_sys::Function = cb.as_ref().clone().unchecked_into();
    let options = obj(&[
        ("faceSize", 32.into()),
        ("params", obj(&[("iterations", js_sys::Array::of3(&30.into(), &10.into(), &4.into()).into())])),
    ]);
    let out = estimate_depth(bytes(&png), bytes(&model), options, Some(f)).await.unwrap();
    assert_eq!((out.width(), out.height()), (128, 64));
    assert_eq!(out.method(), "rpg360");
    assert_eq!(out.backend(), "cpu");
    assert!(out.backend_reason().contains("navigator.gpu"), "{}", out.backend_reason());
    let d = out.depth_m();
    assert!(d.iter().all(|x| x.is_finite() && *x > 0.0));
    assert_eq!(out.merged_depth_m().len(), d.len());
    assert_eq!(out.aligned_depth_m().len(), d.len());
    assert_eq!(out.rgba().len(), 128 * 64 * 4);
    assert_eq!(&out.depth_exr().unwrap()[..4], &[0x76, 0x2f, 0x31, 0x01]);
    assert_eq!(&out.normals_png().unwrap()[1..4], b"PNG");
    let t = out.timings();
    for k in ["decode", "model", "split", "inference", "prepare", "align", "solve", "total"] {
        let v = js_sys::Reflect::get(&t, &k.into()).unwrap().as_f64();
        assert!(v.is_some_and(|s| s >= 0.0), "timings.{k} = {v:?}");
    }
    let s = stages.borrow();
    let mut order: Vec<&str> = s.iter().map(|x| x.as_str()).collect();
    order.dedup();
    assert_eq!(order, ["decode", "model", "split", "inference", "prepare", "align", "solve", "done"]);
    // Two cubemaps by default (issue 15, DEFAULT_VIEWS): 0 of 12, then each face.
    assert_eq!(s.iter().filter(|x| *x == "inference").count(), 13, "0 of 12, then each face");
}

/// Issue 14: the model the last run compiled is kept for the next run of the same file, meaning
/// and face size, which then gets the same bits; another face size, another meaning
/// (`faceKind`) or another file compiles anew, and a run that fails leaves the next one right.
#[wasm_bindgen_test]
async fn the_next_run_reuses_the_compiled_model_and_gets_the_same_bits() {
    let model = fastdepth_bytes();
    let erp = rpg360::RoomScene::random(5).render_erp(rpg360::ErpGrid::new(128, 64).unwrap());
    let png = rpg360::io::encode_png_rgb(&erp.rgb).unwrap();
    let options = |face: u32, kind: Option<&str>| {
        let mut o = vec![
            ("faceSize", face.into()),
            ("views", 1.into()),
            ("params", obj(&[("iterations", js_sys::Array::of3(&6.into(), &3.into(), &2.into()).into())])),
        ];
        if let Some(k) = kind {
            o.push(("faceKind", k.into()));
        }
        obj(&o)
    };
    let run = |m: &[u8], o: JsValue| {
        let (png, m) = (bytes(&png), bytes(m));
        async move { estimate_depth(png, m, o, None).await.map_err(code_and_message) }
    };
    let bits = |d: Vec<f32>| d.into_iter().map(f32::to_bits).collect::<Vec<_>>();
    // Another model first, whatever the tests before this one left compiled.
    let other = families::FIXTURES[0].onnx;
    assert!(!run(other, options(32, None)).await.unwrap().model_reused());
    let first = run(&model, options(32, None)).await.unwrap();
    assert!(!first.model_reused(), "another file was kept");
    let again = run(&model, options(32, None)).await.unwrap();
    assert!(again.model_reused(), "the same file, meaning and face size");
    assert_eq!(bits(again.depth_m()), bits(first.depth_m()), "a reused model predicts what a new one does");
    assert_eq!(bits(again.merged_depth_m()), bits(first.merged_depth_m()));
    let wider = run(&model, options(48, None)).await.unwrap();
    assert!(!wider.model_reused(), "another face size");
    assert_eq!((wider.width(), wider.height()), (128, 64));
    let relative = run(&model, options(48, Some("relative"))).await.unwrap();
    assert!(!relative.model_reused(), "another meaning of the output");
    let back = run(&model, options(48, None)).await.unwrap();
    assert!(!back.model_reused(), "only the last model is kept");
    assert_eq!(bits(back.depth_m()), bits(wider.depth_m()));
    // A truncated file fails with a code; the next run is still right.
    let (code, _) = run(&model[..model.len() / 2], options(48, None)).await.unwrap_err();
    assert_eq!(code, "BAD_MODEL");
    let after = run(&model, options(48, None)).await.unwrap();
    assert_eq!(bits(after.depth_m()), bits(wider.depth_m()), "the run after a failed one");
    let plain = rpg360::web::refine_faces_with(
        bytes(&png),
        (0..6).map(|_| js_sys::Float32Array::from(&vec![2.0f32; 32 * 32][..])).collect(),
        None,
        JsValue::UNDEFINED,
        None,
    )
    .await
    .unwrap();
    assert!(!plain.model_reused(), "a run without a model");
}

#[wasm_bindgen_test]
async fn estimate_depth_cancels_and_rejects_bad_input_with_codes() {
    let model = fastdepth_bytes();
    let erp = rpg360::RoomScene::random(2).render_erp(rpg360::ErpGrid::new(64, 32).unwrap());
    let png = rpg360::io::encode_png_rgb(&erp.rgb).unwrap();
    let small = obj(&[("faceSize", 16.into())]);
    // onProgress answering false at the first face cancels.
    let cb = wasm_bindgen::closure::Closure::<dyn FnMut(String, f64) -> JsValue>::new(|stage: String, done: f64| {
        JsValue::from_bool(!(stage == "inference" && done >= 1.0))
    });
    let f: js_sys::Function = cb.as_ref().clone().unchecked_into();
    let e = estimate_depth(bytes(&png), bytes(&model), small.clone(), Some(f)).await.unwrap_err();
    assert_eq!(code_and_message(e).0, "CANCELLED");
    // A rejected Promise cancels too.
    let cb = wasm_bindgen::closure::Closure::<dyn FnMut(String) -> js_sys::Promise>::new(|_s: String| {
        js_sys::Promise::reject(&"stop".into())
    });
    let f: js_sys::Function = cb.as_ref().clone().unchecked_into();
    let e = estimate_depth(bytes(&png), bytes(&model), small.clone(), Some(f)).await.unwrap_err();
    assert_eq!(code_and_message(e).0, "CANCELLED");

    let cases: Vec<(JsValue, JsValue, JsValue, &str, &str)> = vec![
        (bytes(b"definitely not an image"), bytes(&model), small.clone(), "BAD_IMAGE", "not a PNG or JPEG"),
        (bytes(&png_rgb(96, 32)), bytes(&model), small.clone(), "BAD_ASPECT", "twice as wide"),
        (bytes(&png), bytes(&model), obj(&[("maxPixels", 1000.into())]), "TOO_LARGE", "maxPixels"),
        (bytes(&png), bytes(b"not onnx"), small.clone(), "BAD_MODEL", "not a valid ONNX"),
        (bytes(&png), JsValue::from(3), small.clone(), "BAD_MODEL", "bytes of an ONNX"),
        (bytes(&png), bytes(&model), obj(&[("bakend", "cpu".into())]), "BAD_OPTION", "bakend"),
        (bytes(&png), bytes(&model), obj(&[("backend", "tpu".into())]), "BAD_OPTION", "tpu"),
        (bytes(&png), bytes(&model), obj(&[("params", obj(&[("window", 4.into())]))]), "BAD_OPTION", "window = 4"),
        // Node has no navigator.gpu: asking for WebGPU fails clearly.
        (
            bytes(&png),
            bytes(&model),
            obj(&[("backend", "webgpu".into()), ("faceSize", 16.into())]),
            "GPU_UNAVAILABLE",
            "navigator.gpu",
        ),
        (
            obj(&[("width", 64.into()), ("height", 32.into()), ("data", bytes(&[0; 10]))]),
            bytes(&model),
            small.clone(),
            "BAD_IMAGE",
            "holds 10 bytes",
        ),
    ];
    for (image, m, options, code, text) in cases {
        let Err(e) = estimate_depth(image, m, options, None).await else { panic!("{code} ({text}): it ran") };
        let (c, msg) = code_and_message(e);
        assert_eq!(c, code, "{msg}");
        assert!(msg.contains(text), "{code}: {msg}");
    }
    // ImageData-like RGBA input works.
    let rgba: Vec<u8> = erp
        .rgb
        .pixels
        .iter()
        .flat_map(|p| [p[0], p[1], p[2]].map(|c| (c * 255.0) as u8).into_iter().chain([255]))
        .collect();
    let image = obj(&[
        ("width", 64.into()),
        ("height", 32.into()),
        ("data", js_sys::Uint8ClampedArray::from(rgba.as_slice()).into()),
    ]);
    let out = estimate_depth(image, bytes(&model), obj(&[("faceSize", 16.into()), ("method", "seam".into())]), None)
        .await
        .unwrap();
    assert_eq!(out.method(), "seam");
    let info = backend_info().await.unwrap();
    assert_eq!(js_sys::Reflect::get(&info, &"webgpu".into()).unwrap(), JsValue::FALSE);
}

#[wasm_bindgen_test]
async fn refine_faces_with_takes_own_predictions() {
    let scene = rpg360::RoomScene::random(3);
    let erp = scene.render_erp(rpg360::ErpGrid::new(128, 64).unwrap());
    let png = rpg360::io::encode_png_rgb(&erp.rgb).unwrap();
    let faces = scene.render_faces(rpg360::CubeFace::new(32).unwrap());
    let depth: Vec<js_sys::Float32Array> =
        (0..6).map(|c| js_sys::Float32Array::from(faces.z_depth_m[c].pixels.as_slice())).collect();
    let out =
        refine_faces_with(bytes(&png), depth.clone(), None, obj(&[("method", "seam".into())]), None).await.unwrap();
    let m = evaluate_depth(out.depth_m(), erp.radial_depth_m.pixels.clone(), 128, JsValue::UNDEFINED).unwrap();
    assert!(js_sys::Reflect::get(&m, &"abs_rel".into()).unwrap().as_f64().unwrap() < 0.05);
    let e = refine_faces_with(bytes(&png), depth[..5].to_vec(), None, JsValue::UNDEFINED, None).await.unwrap_err();
    let (code, msg) = code_and_message(e);
    assert_eq!(code, "BAD_OPTION");
    assert!(msg.contains("exactly 6 faces"), "{msg}");

    // A disparity model's raw faces with faceKind: aligned per face, then depth.
    let (raw, _) = rpg360::synth::faces_of_kind(&faces.z_depth_m, rpg360::optim::affine::FaceKind::Disparity, 3);
    let disparity: Vec<js_sys::Float32Array> =
        (0..6).map(|c| js_sys::Float32Array::from(raw[c].pixels.as_slice())).collect();
    let options = obj(&[("method", "seam".into()), ("faceKind", "disparity".into())]);
    let out = refine_faces_with(bytes(&png), disparity.clone(), None, options, None).await.unwrap();
    let m = evaluate_depth(out.depth_m(), erp.radial_depth_m.pixels.clone(), 128, JsValue::UNDEFINED).unwrap();
    let abs_rel = js_sys::Reflect::get(&m, &"abs_rel".into()).unwrap().as_f64().unwrap();
    assert!(abs_rel < 0.1, "disparity faces: AbsRel {abs_rel}");
    let options = obj(&[("faceKind", "inverse".into())]);
    let (code, msg) =
        code_and_message(refine_faces_with(bytes(&png), disparity, None, options, None).await.unwrap_err());
    assert_eq!(code, "BAD_OPTION");
    assert!(msg.contains("faceKind") && msg.contains("disparity"), "{msg}");
    // A misspelt option is named.
    let options = obj(&[("methd", "seam".into())]);
    let (code, msg) = code_and_message(refine_faces_with(bytes(&png), depth, None, options, None).await.unwrap_err());
    assert_eq!(code, "BAD_OPTION");
    assert!(msg.contains("methd"), "{msg}");
}

/// A panorama wider than `workingWidth` runs at the working size in wasm too, and keeps what the
/// full-size exports need: the input's size, the depth PNG at that size, the full colour in the GLB.
#[wasm_bindgen_test]
async fn estimate_depth_works_on_a_large_panorama_at_the_working_width() {
    let model = fastdepth_bytes();
    let erp = rpg360::RoomScene::random(4).render_erp(rpg360::ErpGrid::new(2048, 1024).unwrap());
    let png = rpg360::io::encode_png_rgb(&erp.rgb).unwrap();
    let options = obj(&[
        ("workingWidth", 128.into()),
        ("method", "seam".into()),
        ("params", obj(&[("iterations", js_sys::Array::of3(&1.into(), &1.into(), &1.into()).into())])),
    ]);
    let out = estimate_depth(bytes(&png), bytes(&model), options, None).await.unwrap();
    assert_eq!((out.width(), out.height()), (128, 64));
    assert_eq!((out.input_width(), out.input_height()), (2048, 1024));
    let full = rpg360::io::decode_depth_png16(&out.depth_png16_full().unwrap(), 1000.0).unwrap();
    assert_eq!((full.width, full.height), (2048, 1024));
    let depth = out.depth_m();
    // At a working pixel's centre the full-size depth is the working depth (mm rounding aside).
    let (x, y) = (40, 30);
    let d = depth[y * 128 + x];
    let f = *full.at(x * 16 + 8, y * 16 + 8);
    assert!((f - d).abs() < 0.02 * d + 0.001, "{f} vs {d}");
    let glb = out.scene_glb().unwrap();
    let json_len = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    let json = std::str::from_utf8(&glb[20..20 + json_len]).unwrap();
    assert!(json.contains("image/jpeg"), "the texture is the full-resolution JPEG: {json}");
    for (ww, text) in [(1001, "even number"), (8, "at least 16")] {
        let Err(e) = estimate_depth(bytes(&png), bytes(&model), obj(&[("workingWidth", ww.into())]), None).await else {
            panic!("workingWidth {ww} ran")
        };
        let (c, msg) = code_and_message(e);
        assert_eq!(c, "BAD_OPTION", "{msg}");
        assert!(msg.contains(text) && msg.contains("workingWidth"), "{msg}");
    }
}

// ---- the model families of issue 13, in wasm (tests/model_families.rs natively) ----

#[wasm_bindgen_test]
fn model_family_fixtures_match_onnxruntime_in_wasm() {
    for f in &families::FIXTURES {
        for (name, max, mean) in families::golden_diffs(f) {
            web_sys::console::log_1(
                &format!("wasm {} {name}: max abs {max:.3e}, mean abs {mean:.3e}", f.manifest_id).into(),
            );
            assert!(max <= f.max_abs && mean <= f.mean_abs, "{} {name}: max {max}, mean {mean}", f.manifest_id);
        }
    }
}

#[wasm_bindgen_test]
fn model_families_run_on_a_face_in_wasm() {
    for f in &families::FIXTURES {
        let spec = families::spec(f);
        let has_normals = spec.normals_output.is_some();
        let m = rpg360::model::DepthModel::load(f.onnx, spec, "x".into(), 32).unwrap();
        let out = m.predict_face(&rpg360::Image::filled(32, 32, [0.4f32, 0.5, 0.6])).unwrap();
        assert_eq!(out.z_depth.pixels.len(), 32 * 32);
        assert!(out.z_depth.pixels.iter().all(|d| d.is_finite()), "{}", f.manifest_id);
        assert_eq!(out.normals_cam.is_some(), has_normals, "{}", f.manifest_id);
    }
}

/// inspectModel: each family fixture is recognised (by its tensor names) with its meaning,
/// normals and input; FastDepth by its sha256 with an estimate; junk is BAD_MODEL (an unknown
/// model's missing facts: src/model/describe.rs).
#[wasm_bindgen_test]
fn inspect_model_describes_each_family_before_it_runs() {
    use rpg360::web::inspect_model;
    let get = |v: &JsValue, k: &str| js_sys::Reflect::get(v, &k.into()).unwrap();
    let want = [
        ("depth-anything-v2", "disparity", false),
        ("midas-v21-small", "disparity", false),
        ("metric3d-v2", "metric_depth", true),
    ];
    for (f, (family, meaning, normals)) in families::FIXTURES.iter().zip(want) {
        let d = inspect_model(bytes(f.onnx), obj(&[("faceSize", 256.into())])).unwrap();
        assert_eq!(get(&d, "family").as_string().as_deref(), Some(family));
        assert_eq!(get(&d, "recognisedBy").as_string().as_deref(), Some("tensor names"));
        assert_eq!(get(&d, "meaning").as_string().as_deref(), Some(meaning));
        assert_eq!(get(&d, "normals").as_bool(), Some(normals), "{family}");
        assert_eq!(js_sys::Array::from(&get(&d, "missingFacts")).length(), 0);
        let estimate = get(&d, "estimate");
        assert!(get(&estimate, "wasmSeconds").as_f64().unwrap() > get(&estimate, "nativeSeconds").as_f64().unwrap());
    }
    let d = inspect_model(bytes(&fastdepth_bytes()), JsValue::UNDEFINED).unwrap();
    assert_eq!(get(&d, "recognisedBy").as_string().as_deref(), Some("sha256"));
    assert_eq!(get(&d, "verified").as_bool(), Some(true));
    assert_eq!(code_of(inspect_model(bytes(b"junk junk junk"), JsValue::UNDEFINED).unwrap_err()), "BAD_MODEL");
    assert_eq!(code_of(inspect_model(bytes(f_bytes()), obj(&[("facesize", 1.into())])).unwrap_err()), "BAD_OPTION");
    fn f_bytes() -> &'static [u8] {
        families::FIXTURES[0].onnx
    }
}

/// estimateDepth with each family's fixture on a real panorama (the wasm half of
/// tests/model_families.rs's `rpg360 run` test): DAv2 and MiDaS without facts, the Metric3D-like
/// fixture at its baked size (`facts.inputSize`) with a widened depth range.
#[wasm_bindgen_test]
async fn every_family_runs_through_estimate_depth_on_a_real_panorama() {
    let pano = repo_file("tests/assets/panoramas/da2_b0.png");
    let iterations = || obj(&[("iterations", js_sys::Array::of3(&5.into(), &3.into(), &2.into()).into())]);
    for (f, facts, range) in [
        (&families::FIXTURES[0], JsValue::UNDEFINED, None),
        (&families::FIXTURES[1], JsValue::UNDEFINED, None),
        (
            &families::FIXTURES[2],
            obj(&[("inputSize", js_sys::Array::of2(&56.into(), &84.into()).into())]),
            Some((1e-6, 1e5)),
        ),
    ] {
        let params = iterations();
        if let Some((lo, hi)) = range {
            js_sys::Reflect::set(&params, &"minDepthM".into(), &JsValue::from_f64(lo)).unwrap();
            js_sys::Reflect::set(&params, &"maxDepthM".into(), &JsValue::from_f64(hi)).unwrap();
        }
        let options =
            obj(&[("workingWidth", 256.into()), ("backend", "cpu".into()), ("params", params), ("facts", facts)]);
        let out = match estimate_depth(bytes(&pano), bytes(f.onnx), options, None).await {
            Ok(o) => o,
            Err(e) => panic!("{}: {:?}", f.manifest_id, code_and_message(e)),
        };
        assert_eq!((out.width(), out.height()), (256, 128), "{}", f.manifest_id);
        assert!(out.depth_m().iter().all(|d| d.is_finite() && *d > 0.0), "{}", f.manifest_id);
    }
}

#[wasm_bindgen_test]
fn an_operator_tract_lacks_is_bad_model_naming_it_in_wasm() {
    let spec = rpg360::model::ModelSpec { fixed_size: Some([16, 16]), ..families::spec(&families::FIXTURES[0]) };
    let e = rpg360::model::DepthModel::load(families::UNSUPPORTED_COL2IM, spec, "x".into(), 16).unwrap_err();
    assert_eq!(e.code().as_str(), "BAD_MODEL");
    assert!(matches!(&e, rpg360::model::ModelError::UnsupportedOperator { op, .. } if op == "Col2Im"), "{e}");
}

// ---- bad input and truncation (issue 18): the files of tests/bad_inputs.rs, through the JS API ----

#[path = "common/prefixes.rs"]
mod prefixes;

/// A file of the repository (Node reads it; the path is fixed at compile time).
fn repo_file(rel: &str) -> Vec<u8> {
    let path = format!("{}/{rel}", env!("CARGO_MANIFEST_DIR"));
    read_file_sync(&path).unwrap_or_else(|_| panic!("{path} missing")).to_vec()
}

/// `estimateDepth` to its end: Ok, or the code of its rejection (which must be a coded Error).
async fn estimate_outcome(image: JsValue, model: JsValue, options: JsValue) -> Result<(), String> {
    match estimate_depth(image, model, options, None).await {
        Ok(out) => {
            assert!(out.depth_m().iter().all(|d| d.is_finite()), "a result with non-finite depth");
            Ok(())
        }
        Err(e) => {
            let (code, msg) = code_and_message(e);
            let known = rpg360::ErrorCode::ALL.map(|c| c.as_str());
            assert!(known.contains(&code.as_str()), "'{msg}' has code '{code}'");
            Err(code)
        }
    }
}

/// The facts a model the manifest does not know needs (so that one which parses is loaded).
fn user_model_options() -> JsValue {
    let facts = obj(&[
        ("inputMultiple", 8.into()),
        ("inputScale", (1.0 / 255.0).into()),
        ("outputMeaning", "relative_depth".into()),
    ]);
    obj(&[("faceSize", 16.into()), ("method", "naive".into()), ("facts", facts)])
}

fn naive_options(face_size: u32) -> JsValue {
    obj(&[("faceSize", face_size.into()), ("method", "naive".into())])
}

#[wasm_bindgen_test]
async fn every_bad_file_is_its_expected_error_in_node() {
    let expected: serde_json::Value = serde_json::from_slice(&repo_file("tests/bad/expected.json")).unwrap();
    let model = fastdepth_bytes();
    let erp = rpg360::RoomScene::random(5).render_erp(rpg360::ErpGrid::new(64, 32).unwrap());
    let png = rpg360::io::encode_png_rgb(&erp.rgb).unwrap();
    let mut checked = 0;
    for e in expected["files"].as_array().unwrap() {
        let (file, input, want) =
            (e["file"].as_str().unwrap(), e["input"].as_str().unwrap(), e["code"].as_str().unwrap());
        let bytes_of_file = repo_file(&format!("tests/bad/{file}"));
        let got = match input {
            "panorama" => {
                assert_eq!(
                    code_of(split_panorama(&bytes_of_file, Some(16)).unwrap_err()),
                    want,
                    "{file}: splitPanorama"
                );
                estimate_outcome(bytes(&bytes_of_file), bytes(&model), naive_options(16)).await
            }
            "model" => estimate_outcome(bytes(&png), bytes(&bytes_of_file), user_model_options()).await,
            "options" => {
                let options = js_sys::JSON::parse(std::str::from_utf8(&bytes_of_file).unwrap()).unwrap();
                estimate_outcome(bytes(&png), bytes(&model), options).await
            }
            // The JS API reads no .npy and no manifest but the bundled one (tests/bad_inputs.rs).
            _ => continue,
        };
        assert_eq!(got, Err(want.to_string()), "{file} ({})", e["what"]);
        checked += 1;
    }
    assert!(checked >= 15, "only {checked} files went through the JS API");
}

#[wasm_bindgen_test]
async fn truncated_fixtures_are_typed_errors_in_node() {
    let model = fastdepth_bytes();
    let erp = rpg360::RoomScene::random(5).render_erp(rpg360::ErpGrid::new(64, 32).unwrap());
    let png = rpg360::io::encode_png_rgb(&erp.rgb).unwrap();
    // Panoramas: through splitPanorama and estimateDepth (the page's worker calls the latter).
    for rel in ["tests/assets/panoramas/da2_a0.png", "tests/assets/panoramas/da2_a0_512.jpg"] {
        let file = repo_file(rel);
        for n in prefixes::prefix_lengths(file.len()) {
            let part = &file[..n];
            let what = format!("{rel}[..{n}]");
            let code = code_of(split_panorama(part, Some(16)).expect_err(&what));
            assert!(code == "BAD_IMAGE", "{what}: splitPanorama gave {code}");
            let got = estimate_outcome(bytes(part), bytes(&model), naive_options(32)).await;
            assert_eq!(got, Err("BAD_IMAGE".to_string()), "{what}: estimateDepth");
        }
        assert!(estimate_outcome(bytes(&file), bytes(&model), naive_options(32)).await.is_ok(), "the whole {rel}");
    }
    // The model: every prefix of FastDepth is BAD_MODEL, the whole file runs.
    for n in prefixes::prefix_lengths(model.len()) {
        let got = estimate_outcome(bytes(&png), bytes(&model[..n]), user_model_options()).await;
        assert_eq!(got, Err("BAD_MODEL".to_string()), "fastdepth.onnx[..{n}] of {}", model.len());
    }
    assert!(estimate_outcome(bytes(&png), bytes(&model), user_model_options()).await.is_ok(), "the whole model");
}
