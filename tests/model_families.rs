//! The model families users bring (issue 13), proven in tract on architecture-faithful fixtures
//! with random weights (tests/assets/models, scripts/models/make_models.py): each runs, matches
//! onnxruntime on a fixed input, agrees with its manifest entry's I/O, and works through the face
//! path; an export with an operator tract lacks is a typed BAD_MODEL naming operator and node.
#![cfg(all(not(target_arch = "wasm32"), feature = "onnx"))]

use prost::Message;
use rpg360::geometry::Image;
use rpg360::model::{resolve_spec, DepthModel, Manifest, ModelError, ModelFacts, ModelSpec, OutputMeaning};

#[path = "common/families.rs"]
mod families;
use families::{golden_diffs, spec, FIXTURES, UNSUPPORTED_COL2IM};

#[test]
fn every_family_fixture_matches_onnxruntime() {
    for f in &FIXTURES {
        for (name, max, mean) in golden_diffs(f) {
            println!("{} {name}: tract vs onnxruntime max abs {max:.3e}, mean abs {mean:.3e}", f.manifest_id);
            assert!(max <= f.max_abs, "{} {name}: max abs diff {max} > {}", f.manifest_id, f.max_abs);
            assert!(mean <= f.mean_abs, "{} {name}: mean abs diff {mean} > {}", f.manifest_id, f.mean_abs);
        }
    }
}

#[test]
fn fixtures_have_the_io_of_their_manifest_entries() {
    let manifest = Manifest::bundled();
    for f in &FIXTURES {
        let entry = manifest.by_id(f.manifest_id).unwrap();
        let proto = tract_onnx::pb::ModelProto::decode(f.onnx).unwrap();
        let graph = proto.graph.as_ref().unwrap();
        let inputs: Vec<&str> = graph.input.iter().map(|v| v.name.as_str()).collect();
        let outputs: Vec<&str> = graph.output.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(inputs, [entry.input.name.as_str()], "{}", f.manifest_id);
        let expected: Vec<&str> = entry.outputs.iter().map(|o| o.name.as_str()).collect();
        assert_eq!(outputs, expected, "{}", f.manifest_id);
    }
}

fn face(size: usize) -> Image<[f32; 3]> {
    Image::from_fn(size, size, |i, j| [0.2 + 0.6 * i as f32 / size as f32, 0.5, 0.8 - 0.5 * j as f32 / size as f32])
}

#[test]
fn every_family_runs_on_a_face_with_its_manifest_facts() {
    let manifest = Manifest::bundled();
    // Depth Anything V2 takes any multiple of 14 (dynamic axes): the face size decides.
    let dav2 = &FIXTURES[0];
    let entry_spec = ModelSpec::from_entry(manifest.by_id(dav2.manifest_id).unwrap());
    assert_eq!((entry_spec.multiple_of, entry_spec.meaning), (Some(14), OutputMeaning::Disparity));
    for face_size in [40, 70] {
        let m = DepthModel::load(dav2.onnx, entry_spec.clone(), "x".into(), face_size).unwrap();
        assert_eq!(m.input_size()[0] % 14, 0);
        let out = m.predict_face(&face(face_size)).unwrap();
        assert_eq!((out.z_depth.width, out.z_depth.height), (face_size, face_size));
        assert!(out.z_depth.pixels.iter().all(|d| d.is_finite()));
        assert!(out.normals_cam.is_none());
    }
    // The fixed-size exports, at their fixtures' sizes (the public files' are in the manifest).
    for f in &FIXTURES[1..] {
        let spec = spec(f);
        let m = DepthModel::load(f.onnx, spec.clone(), "x".into(), 48).unwrap();
        let out = m.predict_face(&face(48)).unwrap();
        assert_eq!((out.z_depth.width, out.z_depth.height), (48, 48), "{}", f.manifest_id);
        assert!(out.z_depth.pixels.iter().all(|d| d.is_finite()), "{}", f.manifest_id);
        if spec.meaning == OutputMeaning::MetricDepth {
            assert!(out.z_depth.pixels.iter().all(|d| *d > 0.0), "{}", f.manifest_id);
        }
        assert_eq!(out.normals_cam.is_some(), spec.normals_output.is_some(), "{}", f.manifest_id);
        if let Some(n) = out.normals_cam {
            assert!(n.pixels.iter().all(|v| (v.length() - 1.0).abs() < 1e-3), "unit normals");
        }
    }
}

#[test]
fn an_operator_tract_lacks_is_a_typed_bad_model_naming_it_and_its_node() {
    let spec = ModelSpec { fixed_size: Some([16, 16]), ..spec(&FIXTURES[0]) };
    let e = DepthModel::load(UNSUPPORTED_COL2IM, spec, "x".into(), 16).unwrap_err();
    let ModelError::UnsupportedOperator { op, node, .. } = &e else { panic!("not UnsupportedOperator: {e}") };
    assert_eq!(op, "Col2Im");
    assert!(!node.is_empty());
    let msg = e.to_string();
    assert!(msg.contains("'Col2Im'") && msg.contains(node.as_str()) && msg.contains("Depth Anything"), "{msg}");
    assert_eq!(e.code().as_str(), "BAD_MODEL");
}

#[test]
fn a_dropped_file_of_a_known_family_is_recognised_by_its_tensor_names() {
    let manifest = Manifest::bundled();
    for f in &FIXTURES {
        let entry = manifest.by_id(f.manifest_id).unwrap();
        let (spec, _) = resolve_spec(f.onnx, &manifest, &ModelFacts::default()).unwrap();
        assert!(spec.name.starts_with(&entry.name) && spec.name.contains("recognised"), "{}", spec.name);
        assert_eq!(spec.meaning, ModelSpec::from_entry(entry).meaning);
        assert_eq!((spec.multiple_of, spec.fixed_size), (entry.input.size.multiple_of, entry.input.size.fixed));
        // The caller's facts win over the family's.
        let facts = ModelFacts {
            fixed_size: Some([28, 28]),
            meaning: Some(OutputMeaning::RelativeDepth),
            ..Default::default()
        };
        let (spec, _) = resolve_spec(f.onnx, &manifest, &facts).unwrap();
        assert_eq!(
            (spec.fixed_size, spec.multiple_of, spec.meaning),
            (Some([28, 28]), None, OutputMeaning::RelativeDepth)
        );
    }
}

/// Each family runs end to end through `rpg360 run --model FILE` on a real panorama (issue 13's
/// "done when"): DAv2 and MiDaS with no facts at all (recognised by their tensor names, at the
/// input their policy gives), the Metric3D-like fixture at its own fixed size (`--input-size`:
/// the fixture's graph is baked at 56×84, the public export at 616×1064). Random weights make
/// no sense of the scene, so only the run is judged: every output written, depth finite and
/// positive, normals used when the model gives them, the face kind its meaning implies.
#[test]
fn every_family_runs_end_to_end_through_rpg360_run_on_a_real_panorama() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let pano = root.join("tests/assets/panoramas/da2_b0.png");
    let cases: [(&str, &[&str], &str, bool); 3] = [
        ("depth-anything-v2-tiny.onnx", &[], "disparity", false),
        ("midas-v21-small-tiny.onnx", &[], "disparity", false),
        // Random weights give a metric depth of millimetres: widen the valid range.
        (
            "metric3d-like-tiny.onnx",
            &["--input-size", "56x84", "--min-depth", "1e-6", "--max-depth", "1e5"],
            "metric",
            true,
        ),
    ];
    for (file, extra, kind, normals) in cases {
        let out = std::env::temp_dir().join(format!("rpg360-family-{}-{file}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_rpg360"))
            .args(["run", "--image", pano.to_str().unwrap(), "--model"])
            .arg(root.join("tests/assets/models").join(file))
            .args([
                "--out",
                out.to_str().unwrap(),
                "--working-width",
                "512",
                "--iterations",
                "20,10,5",
                "--backend",
                "cpu",
            ])
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{file}: {}", String::from_utf8_lossy(&o.stderr));
        let run: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap();
        assert_eq!(run["face_kind"], kind, "{file}: {run}");
        assert_eq!(run["working_size"], serde_json::json!([512, 256]));
        let depth = rpg360::io::read_npy_f32_2d(&std::fs::read(out.join("depth.npy")).unwrap()).unwrap();
        assert_eq!((depth.width, depth.height), (512, 256));
        assert!(depth.pixels.iter().all(|d| d.is_finite() && *d > 0.0), "{file}");
        assert_eq!(
            out.join("faces/normal_0.npy").exists(),
            normals,
            "{file}: model normals written iff the model gives them"
        );
        for f in ["points.ply", "scene.glb", "depth16.png", "normals.png"] {
            assert!(out.join(f).exists(), "{file}: {f}");
        }
    }
}

/// A graph baked at one size (the Metric3D-like fixture's reshapes, 56×84) run at another is a
/// BAD_MODEL that says so, names the node whose shapes failed and keeps tract's symbolic shape
/// dump (kilobytes) out of the message.
#[test]
fn a_graph_baked_at_another_size_is_a_bad_model_naming_the_size_and_node() {
    let f = &FIXTURES[2];
    let spec = ModelSpec { fixed_size: Some([616, 1064]), ..spec(f) };
    let e = DepthModel::load(f.onnx, spec, "x".into(), 128).unwrap_err();
    assert_eq!(e.code().as_str(), "BAD_MODEL");
    let ModelError::InputShape { h, w, node, op, .. } = &e else { panic!("not InputShape: {e}") };
    assert_eq!((*h, *w), (616, 1064));
    assert!(!node.is_empty() && op.chars().all(|c| c.is_alphanumeric() || c == '_'), "{node} / {op}");
    let message = e.to_string();
    println!("{message}");
    assert!(
        message.contains("616×1064") && message.contains(node.as_str()) && message.contains("fixed size"),
        "{message}"
    );
    assert!(message.chars().count() < 700, "{} characters: {message}", message.chars().count());
}
