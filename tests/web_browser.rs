//! wasm-bindgen tests in headless Chromium: the WebGPU solver (SwiftShader inside Chromium)
//! against the wasm CPU solver, through the JS API. Run by scripts/test.sh with
//! `WASM_BINDGEN_USE_BROWSER=1` and `webdriver.json` (Chromium with --enable-unsafe-webgpu); the
//! script checks that the number of tests run is not 0.
#![cfg(target_arch = "wasm32")]

use rpg360::web::{backend_info, evaluate_depth, refine_faces_with};
use wasm_bindgen::{JsCast, JsValue};
use wasm_bindgen_test::*;

wasm_bindgen_test_configure!(run_in_browser);

fn obj(pairs: &[(&str, JsValue)]) -> JsValue {
    let o = js_sys::Object::new();
    for (k, v) in pairs {
        js_sys::Reflect::set(&o, &(*k).into(), v).unwrap();
    }
    o.into()
}

fn get_f64(v: &JsValue, k: &str) -> f64 {
    js_sys::Reflect::get(v, &k.into()).unwrap().as_f64().unwrap()
}

#[wasm_bindgen_test]
async fn this_browser_has_a_webgpu_adapter_and_auto_says_what_it_does_with_it() {
    let info = backend_info().await.unwrap();
    let reason = js_sys::Reflect::get(&info, &"reason".into()).unwrap().as_string().unwrap();
    let adapter = js_sys::Reflect::get(&info, &"adapter".into()).unwrap();
    assert!(adapter.as_string().is_some_and(|a| !a.is_empty() && !a.starts_with(' ')), "{reason}");
    // SwiftShader (headless Chromium here) is a CPU device: auto keeps the CPU solver, and says so.
    if js_sys::Reflect::get(&info, &"webgpu".into()).unwrap() == JsValue::FALSE {
        assert!(reason.contains("software rasteriser"), "{reason}");
    }
}

#[wasm_bindgen_test]
async fn webgpu_and_cpu_solvers_agree_in_the_browser() {
    use rpg360::synth::{simulate_model, ModelErrors, RoomScene};
    let scene = RoomScene::random(5);
    let erp = scene.render_erp(rpg360::ErpGrid::new(256, 128).unwrap());
    let png = rpg360::io::encode_png_rgb(&erp.rgb).unwrap();
    let sim = simulate_model(&scene.render_faces(rpg360::CubeFace::new(64).unwrap()), &ModelErrors::default(), 5);
    let depth: Vec<js_sys::Float32Array> =
        (0..6).map(|c| js_sys::Float32Array::from(sim.z_depth_m[c].pixels.as_slice())).collect();
    let normals: Vec<js_sys::Float32Array> = (0..6)
        .map(|c| {
            let flat: Vec<f32> = sim.normals_cam[c].pixels.iter().flat_map(|n| n.to_array()).collect();
            js_sys::Float32Array::from(flat.as_slice())
        })
        .collect();
    let image: JsValue = js_sys::Uint8Array::from(png.as_slice()).into();
    let run = |backend: &str| {
        // A shortened schedule keeps the single-threaded CPU side of the comparison quick.
        let iterations = js_sys::Array::of3(&60.into(), &30.into(), &10.into());
        let options = obj(&[("backend", backend.into()), ("params", obj(&[("iterations", iterations.into())]))]);
        refine_faces_with(image.clone(), depth.clone(), Some(normals.clone()), options, None)
    };
    let gpu = match run("webgpu").await {
        Ok(o) => o,
        Err(e) => panic!("webgpu: {}", String::from(e.unchecked_into::<js_sys::Error>().message())),
    };
    let cpu = run("cpu").await.unwrap();
    assert_eq!(gpu.backend(), "webgpu", "{}", gpu.backend_reason());
    assert_eq!(cpu.backend(), "cpu");
    let (a, b) = (cpu.depth_m(), gpu.depth_m());
    let mut rel: Vec<f32> = a.iter().zip(&b).map(|(x, y)| (x - y).abs() / x).collect();
    rel.sort_by(f32::total_cmp);
    let (median, p99) = (rel[rel.len() / 2], rel[rel.len() * 99 / 100]);
    let gt = erp.radial_depth_m.pixels.clone();
    let (ma, mb) = (
        evaluate_depth(a, gt.clone(), 256, JsValue::UNDEFINED).unwrap(),
        evaluate_depth(b, gt, 256, JsValue::UNDEFINED).unwrap(),
    );
    let report = format!("median {median:.2e} p99 {p99:.2e}; {} / {}", gpu.backend_reason(), cpu.backend_reason());
    web_sys::console::log_1(&report.clone().into());
    assert!(median < 1e-3 && p99 < 2e-2, "{report}");
    for k in ["f_score", "iou"] {
        assert!((get_f64(&ma, k) - get_f64(&mb, k)).abs() < 0.5, "{k}: {report}");
    }
    assert!((get_f64(&ma, "abs_rel") - get_f64(&mb, "abs_rel")).abs() * 100.0 < 0.5, "{report}");
}

/// Issue 4's browser measurement (not a test): the full schedule through WebGPU and through the
/// wasm CPU solver at 1024×512 and 2048×1024. Run by hand, in release:
/// `WASM_BINDGEN_USE_BROWSER=1 WASM_BINDGEN_TEST_TIMEOUT=1800 cargo test --release --target
/// wasm32-unknown-unknown --test web_browser -- --ignored --nocapture`
#[wasm_bindgen_test]
#[ignore]
async fn bench_solver_webgpu_vs_wasm_cpu() {
    use rpg360::synth::{simulate_model, ModelErrors, RoomScene};
    for width in [1024usize, 2048] {
        let scene = RoomScene::random(1);
        let erp = scene.render_erp(rpg360::ErpGrid::new(width, width / 2).unwrap());
        let png = rpg360::io::encode_png_rgb(&erp.rgb).unwrap();
        let sim =
            simulate_model(&scene.render_faces(rpg360::CubeFace::new(width / 4).unwrap()), &ModelErrors::default(), 1);
        let depth: Vec<js_sys::Float32Array> =
            (0..6).map(|c| js_sys::Float32Array::from(sim.z_depth_m[c].pixels.as_slice())).collect();
        let image: JsValue = js_sys::Uint8Array::from(png.as_slice()).into();
        for backend in ["webgpu", "cpu"] {
            let options = obj(&[("backend", backend.into())]);
            let out = match refine_faces_with(image.clone(), depth.clone(), None, options, None).await {
                Ok(o) => o,
                Err(e) => panic!("{backend}: {}", String::from(e.unchecked_into::<js_sys::Error>().message())),
            };
            let levels = js_sys::Array::from(&out.levels().unwrap());
            let per_it: Vec<String> = levels
                .iter()
                .map(|l| format!("{:.2}", 1e3 * get_f64(&l, "seconds") / get_f64(&l, "iterations").max(1.0)))
                .collect();
            let line = format!(
                "| {width}×{} | {} | {} | solve {:.2} s | {} |",
                width / 2,
                out.backend(),
                per_it.join(" | "),
                get_f64(&out.timings(), "solve"),
                out.backend_reason()
            );
            web_sys::console::log_1(&line.into());
        }
    }
}
