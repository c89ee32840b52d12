//! Inference with tract: the legacy-op rewrite on small generated models, typed errors for bad
//! models, and the real FastDepth (fetched by `rpg360 setup`, as CI does) on one face with a
//! golden reference output; the full pipeline end to end on a bundled panorama.
#![cfg(all(not(target_arch = "wasm32"), feature = "onnx"))]

use std::path::Path;

use prost::Message;
use rpg360::geometry::{faces_from_erp_colour, Image};
use rpg360::model::{
    resolve_spec, rewrite_legacy_ops, DepthModel, Manifest, ModelError, ModelFacts, ModelSpec, OutputMeaning,
};
use tract_onnx::pb::{
    attribute_proto::AttributeType, AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto,
    ValueInfoProto,
};
use tract_onnx::prelude::*;

#[path = "common/model_cache.rs"]
mod model_cache;
#[path = "common/onnx.rs"]
mod onnx;
use onnx::value_info;

fn node(op: &str, inputs: &[&str], outputs: &[&str], attrs: Vec<AttributeProto>) -> NodeProto {
    NodeProto {
        op_type: op.into(),
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: outputs.iter().map(|s| s.to_string()).collect(),
        attribute: attrs,
        ..Default::default()
    }
}

fn model(nodes: Vec<NodeProto>, input: ValueInfoProto, output: ValueInfoProto, opset: i64) -> ModelProto {
    ModelProto {
        ir_version: 3,
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: opset }],
        graph: Some(GraphProto {
            node: nodes,
            input: vec![input],
            output: vec![output],
            name: "g".into(),
            ..Default::default()
        }),
        ..Default::default()
    }
}

fn upsample_model() -> ModelProto {
    let scales = AttributeProto {
        name: "scales".into(),
        r#type: AttributeType::Floats as i32,
        floats: vec![1.0, 1.0, 2.0, 2.0],
        ..Default::default()
    };
    let mode = AttributeProto {
        name: "mode".into(),
        r#type: AttributeType::String as i32,
        s: b"nearest".to_vec(),
        ..Default::default()
    };
    model(
        vec![node("Upsample", &["x"], &["y"], vec![scales, mode])],
        value_info("x", &[1, 1, 2, 3]),
        value_info("y", &[1, 1, 4, 6]),
        7,
    )
}

#[test]
fn upsample_is_rewritten_to_an_equivalent_resize() {
    // Without the rewrite tract refuses the opset-7 Upsample.
    let proto = upsample_model();
    let plain = tract_onnx::onnx().model_for_proto_model(&proto).and_then(|m| m.into_optimized());
    assert!(plain.is_err(), "tract learnt Upsample: the rewrite may no longer be needed");

    let mut proto = upsample_model();
    assert_eq!(rewrite_legacy_ops(&mut proto), 1);
    let plan =
        tract_onnx::onnx().model_for_proto_model(&proto).unwrap().into_optimized().unwrap().into_runnable().unwrap();
    let x = tract_ndarray::Array4::from_shape_vec((1, 1, 2, 3), vec![1f32, 2., 3., 4., 5., 6.]).unwrap();
    let y = plan.run(tvec!(Tensor::from(x).into())).unwrap();
    let y: Vec<f32> = y[0].to_plain_array_view::<f32>().unwrap().iter().copied().collect();
    // Nearest ×2: each input pixel becomes a 2×2 block.
    let expect = [1., 1., 2., 2., 3., 3., 1., 1., 2., 2., 3., 3., 4., 4., 5., 5., 6., 6., 4., 4., 5., 5., 6., 6.];
    assert_eq!(y, expect);
}

fn spec(meaning: OutputMeaning) -> ModelSpec {
    ModelSpec {
        name: "test model".into(),
        multiple_of: Some(8),
        fixed_size: None,
        scale: 1.0 / 255.0,
        mean: [0.0; 3],
        std: [1.0; 3],
        bgr: false,
        meaning,
        normals_output: None,
        canonical_focal_over_width: None,
    }
}

fn face(size: usize) -> Image<[f32; 3]> {
    Image::from_fn(size, size, |i, j| [0.3 + 0.01 * (i % 7) as f32, 0.5, 0.2 + 0.01 * (j % 5) as f32])
}

#[test]
fn bad_models_are_typed_errors_naming_the_model() {
    let e = DepthModel::load(b"this is not onnx", spec(OutputMeaning::MetricDepth), "x".into(), 16).unwrap_err();
    assert!(matches!(e, ModelError::NotOnnx(_)) && e.to_string().contains("not a valid ONNX model"), "{e}");

    // A classifier: global pooling to a 1×3 vector.
    let classifier = model(
        vec![node("GlobalAveragePool", &["x"], &["p"], vec![]), node("Flatten", &["p"], &["y"], vec![])],
        value_info("x", &[1, 3, 16, 16]),
        value_info("y", &[1, 3]),
        11,
    );
    let m = DepthModel::load(&classifier.encode_to_vec(), spec(OutputMeaning::MetricDepth), "x".into(), 16).unwrap();
    let e = m.predict_face(&face(16)).unwrap_err();
    assert!(e.to_string().contains("not a depth map") && e.to_string().contains("test model"), "{e}");

    // A model whose output is ≤ 0 everywhere: −mean over channels.
    let keep =
        AttributeProto { name: "keepdims".into(), r#type: AttributeType::Int as i32, i: 1, ..Default::default() };
    let axes =
        AttributeProto { name: "axes".into(), r#type: AttributeType::Ints as i32, ints: vec![1], ..Default::default() };
    let negative = model(
        vec![node("ReduceMean", &["x"], &["m"], vec![keep, axes]), node("Neg", &["m"], &["y"], vec![])],
        value_info("x", &[1, 3, 16, 16]),
        value_info("y", &[1, 1, 16, 16]),
        11,
    );
    let m = DepthModel::load(&negative.encode_to_vec(), spec(OutputMeaning::MetricDepth), "x".into(), 16).unwrap();
    let e = m.predict_face(&face(16)).unwrap_err();
    assert!(matches!(e, ModelError::BadValues { bad: 256, total: 256, .. }), "{e}");

    // An operator tract does not know: found before tract is asked, named with its node.
    let mut alien_node = node("NoSuchOperator", &["x"], &["y"], vec![]);
    alien_node.name = "head/alien".into();
    let alien = model(vec![alien_node], value_info("x", &[1, 3, 16, 16]), value_info("y", &[1, 1, 16, 16]), 11);
    let e = DepthModel::load(&alien.encode_to_vec(), spec(OutputMeaning::MetricDepth), "x".into(), 16).unwrap_err();
    assert!(
        matches!(&e, ModelError::UnsupportedOperator { op, node, .. } if op == "NoSuchOperator" && node == "head/alien")
            && e.to_string().contains("test model"),
        "{e}"
    );

    // Disparity loads, and its raw output (negative here) is not refused as depth would be: the
    // affine alignment (optim::affine) brings it to depth, never the raw values themselves.
    let m = DepthModel::load(&negative.encode_to_vec(), spec(OutputMeaning::Disparity), "x".into(), 16).unwrap();
    assert!(m.predict_face(&face(16)).is_ok());

    // An unknown model without facts: the error lists exactly what is missing.
    let e = resolve_spec(&negative.encode_to_vec(), &Manifest::bundled(), &ModelFacts::default()).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("input size") && msg.contains("normalisation") && msg.contains("output means"), "{msg}");
    let facts = ModelFacts {
        multiple_of: Some(8),
        normalisation: None,
        meaning: Some(OutputMeaning::MetricDepth),
        ..Default::default()
    };
    let msg = resolve_spec(&negative.encode_to_vec(), &Manifest::bundled(), &facts).unwrap_err().to_string();
    assert!(msg.contains("normalisation") && !msg.contains("input size"), "{msg}");
    let facts = ModelFacts { normalisation: Some((1.0 / 255.0, [0.0; 3], [1.0; 3])), ..facts };
    let (spec, _) = resolve_spec(&negative.encode_to_vec(), &Manifest::bundled(), &facts).unwrap();
    assert_eq!(spec.input_size(30), [32, 32]);
}

/// The model `scripts/fetch_model.sh` / `rpg360 setup` caches.
fn fastdepth_bytes() -> Vec<u8> {
    model_cache::fastdepth().1
}

fn panorama(name: &str) -> Image<[f32; 3]> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/assets/panoramas").join(name);
    rpg360::io::decode_panorama(&std::fs::read(p).unwrap()).unwrap()
}

#[test]
fn fastdepth_is_identified_and_matches_its_golden_output() {
    let bytes = fastdepth_bytes();
    let (spec, sha) = resolve_spec(&bytes, &Manifest::bundled(), &ModelFacts::default()).unwrap();
    assert!(spec.name.starts_with("FastDepth"));
    assert_eq!(spec.meaning, OutputMeaning::MetricDepth);
    let model = DepthModel::load(&bytes, spec, sha, 64).unwrap();
    assert_eq!(model.input_size(), [64, 64]);
    let faces = faces_from_erp_colour(&panorama("da2_a0.png"), 64).unwrap();
    let out = model.predict_face(&faces[4]).unwrap();
    assert_eq!((out.z_depth.width, out.z_depth.height), (64, 64));
    assert!(out.z_depth.pixels.iter().all(|d| d.is_finite() && *d > 0.1 && *d < 20.0));

    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/fastdepth_da2_a0_face4_64.npy");
    match std::fs::read(&golden) {
        Ok(b) => {
            let reference = rpg360::io::read_npy_f32_2d(&b).unwrap();
            let max =
                reference.pixels.iter().zip(&out.z_depth.pixels).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(max < 1e-3, "FastDepth output moved from the golden reference by {max} m");
        }
        Err(_) => {
            std::fs::create_dir_all(golden.parent().unwrap()).unwrap();
            std::fs::write(&golden, rpg360::io::write_npy_f32_2d(&out.z_depth).unwrap()).unwrap();
            panic!("wrote missing golden file {}: verify it and commit it", golden.display());
        }
    }
}

/// Natively the model's matrix products run on rayon's pool by default; one thread, a pool of
/// two and rayon's pool must give the same bits (tract splits products by output tiles, each
/// computed by the same kernel), on a face large enough for tract to split its products.
#[test]
fn fastdepth_gives_the_same_bits_on_one_thread_and_on_pools() {
    let bytes = fastdepth_bytes();
    let faces = faces_from_erp_colour(&panorama("da2_a0.png"), 256).unwrap();
    let run = |threads: usize| {
        rpg360::model::set_inference_threads(threads).unwrap();
        let (spec, sha) = resolve_spec(&bytes, &Manifest::bundled(), &ModelFacts::default()).unwrap();
        let model = DepthModel::load(&bytes, spec, sha, 256).unwrap();
        [1, 4].map(|f| model.predict_face(&faces[f]).unwrap().z_depth.pixels)
    };
    let single = run(1);
    let pool = run(2);
    let global = run(0); // the default, restored for the other tests of this binary
    for f in 0..2 {
        assert!(single[f].iter().all(|d| d.is_finite()));
        let bits = |v: &[f32]| v.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&single[f]), bits(&pool[f]), "a pool of two threads changed the output");
        assert_eq!(bits(&single[f]), bits(&global[f]), "rayon's pool changed the output");
    }
}

/// Faces side by side (the threaded wasm build's inference, `DepthModel::faces_at_once`): each
/// face must get the bits that predicting it alone gives, in face order; the budget must keep
/// large inputs and large models to one face at a time; natively the pipeline runs one face at a
/// time and still reports every face in order.
#[test]
fn faces_side_by_side_give_the_bits_of_one_face_at_a_time() {
    use rpg360::model::{side_by_side_faces, CONCURRENT_FACES_MAX_BYTES};
    use rpg360::optim::{Method, RefineParams};
    use rpg360::progress::Stage;
    let bytes = fastdepth_bytes();
    let (fd_spec, sha) = resolve_spec(&bytes, &Manifest::bundled(), &ModelFacts::default()).unwrap();
    let fastdepth = DepthModel::load(&bytes, fd_spec, sha, 64).unwrap();
    let faces = faces_from_erp_colour(&panorama("da2_a0.png"), 64).unwrap();
    let bits = |v: &[f32]| v.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
    let side = fastdepth.predict_faces(&faces, true);
    let alone = fastdepth.predict_faces(&faces, false);
    assert_eq!((side.len(), alone.len()), (6, 6));
    for (c, (s, a)) in side.into_iter().zip(alone).enumerate() {
        let (s, a) = (s.unwrap().z_depth.pixels, a.unwrap().z_depth.pixels);
        assert_eq!(bits(&s), bits(&a), "face {c} changed when run beside others");
        assert_eq!(bits(&a), bits(&fastdepth.predict_face(&faces[c]).unwrap().z_depth.pixels));
    }

    // The budget: two 256² faces (FastDepth at 1024×512), none beyond the threads or six, one
    // for a 384² input (a camera-size panorama at the default working size) or a large file.
    let small = 6 << 20;
    assert_eq!(side_by_side_faces([256, 256], small, 2), 2);
    assert_eq!(side_by_side_faces([256, 256], small, 16), 2);
    assert_eq!(side_by_side_faces([224, 224], small, 16), 2);
    assert_eq!(side_by_side_faces([128, 128], small, 16), 6);
    assert_eq!(side_by_side_faces([128, 128], small, 3), 3);
    assert_eq!(side_by_side_faces([256, 256], small, 1), 1);
    assert_eq!(side_by_side_faces([384, 384], small, 16), 1);
    assert_eq!(side_by_side_faces([256, 256], CONCURRENT_FACES_MAX_BYTES + 1, 16), 1);
    assert_eq!(fastdepth.faces_at_once(), 1, "natively tract splits a face's products itself");

    // The pipeline (natively one face at a time) reports the faces in order.
    let rgb = rpg360::optim::prepare::downsample_rgb(&panorama("da2_a0.png"), 256, 128);
    let mut done = Vec::new();
    rpg360::pipeline::run_pipeline(&rgb, &fastdepth, 64, Method::Seam, &RefineParams::default(), &mut |s| {
        if let Stage::Inference { done: d, .. } = s {
            done.push(d)
        }
    })
    .unwrap();
    assert_eq!(done, (0..=6).collect::<Vec<_>>(), "inference progress in face order");
}
