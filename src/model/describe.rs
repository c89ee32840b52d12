//! What a model file is, before anything runs: which known family it belongs to (and how that
//! was decided), what its output means, whether it gives normals, its input size policy, the
//! facts still missing for an unknown model, and an estimated inference time. The page shows
//! this when a model is dropped; `inspectModel` gives it to JS.

use serde::Serialize;

use super::{ModelEntry, ModelSpec, OutputMeaning};

/// wasm (tract in the browser or Node, no SIMD) over native tract, per face: FastDepth measures
/// 159 ms in Node against 19.4 ms natively on the same 2-core machine (README, "Inference").
pub const WASM_OVER_NATIVE: f64 = 8.2;

/// The estimate of the model's part of a run (six faces).
#[derive(Clone, Debug, Serialize, PartialEq)]
#[serde(rename_all = "camelCase")]
pub struct InferenceEstimate {
    /// Six faces natively, seconds.
    pub native_seconds: f64,
    /// Six faces in wasm, seconds.
    pub wasm_seconds: f64,
    /// What the estimate rests on, in words.
    pub basis: String,
}

/// A model file, described.
#[derive(Clone, Debug, Serialize, PartialEq)]
#[serde(rename_all = "camelCase")]
pub struct ModelDescription {
    /// The model's name (the manifest's, or "user model <sha>").
    pub name: String,
    /// The manifest id, when recognised.
    pub id: Option<String>,
    /// The architecture family, when recognised.
    pub family: Option<String>,
    /// "sha256" (exactly a listed file), "tensor names" (the graph of a listed family), or None
    /// (unknown: it runs with the caller's facts, or needs them).
    pub recognised_by: Option<&'static str>,
    /// Whether the manifest entry was run with real weights.
    pub verified: bool,
    /// sha256 of the file.
    pub sha256: String,
    /// File size in bytes.
    pub size_bytes: u64,
    /// What the depth output means (None: unknown and not given).
    pub meaning: Option<OutputMeaning>,
    /// The meaning and what rpg360 does with it, in words.
    pub meaning_text: String,
    /// Whether the model also gives camera-frame normals.
    pub normals: bool,
    /// The input size policy in words ("fixed 616×1064", "any multiple of 14").
    pub input_policy: String,
    /// The model input (height, width) for the face size asked about (None: unknown policy).
    pub input_size: Option<[usize; 2]>,
    /// The facts an unknown model still needs before it can run (empty: it can run).
    pub missing_facts: Vec<String>,
    /// The model's share of a run's time, when the manifest has a measured figure.
    pub estimate: Option<InferenceEstimate>,
}

/// The meaning in words, with what rpg360 does about it.
pub fn meaning_in_words(meaning: Option<OutputMeaning>) -> String {
    match meaning {
        Some(OutputMeaning::MetricDepth) => "metric depth (metres): faces are aligned by scale".into(),
        Some(OutputMeaning::RelativeDepth) => {
            "relative depth (unknown scale and shift): aligned per face, put in metres by the camera height".into()
        }
        Some(OutputMeaning::Disparity) => "relative inverse depth (disparity): aligned per face as disparity, \
             inverted, put in metres by the camera height"
            .into(),
        Some(OutputMeaning::Normals) => "normals only: no depth output".into(),
        None => "unknown: say what the output means".into(),
    }
}

fn policy_in_words(fixed: Option<[usize; 2]>, multiple_of: Option<usize>) -> String {
    match (fixed, multiple_of) {
        (Some([h, w]), _) => format!("fixed {h}×{w} (a face is resized to it)"),
        (None, Some(m)) => format!("any multiple of {m} (near the face size)"),
        (None, None) => "unknown: say the input size".into(),
    }
}

/// The estimate for six faces at `input` from a manifest entry's measured figure. Time scales with
/// the input's pixels (a first-order model: attention grows faster, so large inputs of a ViT are
/// underestimated).
pub fn estimate_for(entry: &ModelEntry, input: [usize; 2]) -> Option<InferenceEstimate> {
    let b = entry.bench.as_ref()?;
    let ratio = (input[0] * input[1]) as f64 / (b.input[0] * b.input[1]).max(1) as f64;
    // Six faces at `input`, from a figure per face at the measured input.
    let six_faces_seconds = |ms_per_face: f64| 6.0 * ms_per_face * ratio / 1000.0;
    let native = six_faces_seconds(b.ms_per_face);
    let (wasm_seconds, wasm_basis) = match b.wasm_ms_per_face {
        Some(ms) => (six_faces_seconds(ms), format!("wasm {ms:.0} ms per face measured")),
        None => (native * WASM_OVER_NATIVE, format!("wasm ×{WASM_OVER_NATIVE} as FastDepth measures")),
    };
    Some(InferenceEstimate {
        native_seconds: native,
        wasm_seconds,
        basis: format!(
            "{:.0} ms per {}×{} face measured ({}), scaled to {}×{}; {wasm_basis}",
            b.ms_per_face, b.input[0], b.input[1], b.measured, input[0], input[1]
        ),
    })
}

impl ModelDescription {
    /// A description from what is known: the manifest entry (if recognised), the spec that would
    /// run (None when facts are missing), and the caller's facts.
    pub(super) fn build(
        bytes_len: usize,
        sha256: String,
        known: Option<(&ModelEntry, super::Recognised)>,
        spec: Option<&ModelSpec>,
        missing: Vec<String>,
        facts: &super::ModelFacts,
        face_size: usize,
    ) -> Self {
        let entry = known.map(|(e, _)| e);
        let meaning = spec.map(|s| s.meaning).or(facts.meaning);
        let (fixed, multiple) = match spec {
            Some(s) => (s.fixed_size, s.multiple_of),
            None => (facts.fixed_size, facts.multiple_of),
        };
        let input_size = spec.map(|s| s.input_size(face_size));
        Self {
            name: spec.map_or_else(|| format!("user model {}", &sha256[..12]), |s| s.name.clone()),
            id: entry.map(|e| e.id.clone()),
            family: entry.and_then(|e| e.family.clone()),
            recognised_by: known.map(|(_, r)| r.as_str()),
            verified: entry.is_some_and(|e| e.verified) && matches!(known, Some((_, super::Recognised::Sha256))),
            sha256,
            size_bytes: bytes_len as u64,
            meaning,
            meaning_text: meaning_in_words(meaning),
            normals: spec.is_some_and(|s| s.normals_output.is_some()),
            input_policy: policy_in_words(fixed, multiple),
            input_size,
            missing_facts: missing,
            estimate: entry.zip(input_size).and_then(|(e, i)| estimate_for(e, i)),
        }
    }
}

#[cfg(feature = "onnx")]
/// Describes a model file for a run at `face_size`. An unknown model without the facts it
/// needs is described (with `missing_facts`), not refused; bytes that are not ONNX are.
pub fn describe_model(
    bytes: &[u8],
    manifest: &super::Manifest,
    facts: &super::ModelFacts,
    face_size: usize,
) -> Result<ModelDescription, super::ModelError> {
    let (sha, known) = super::recognise(bytes, manifest)?;
    match super::spec_of_recognised(sha.clone(), known, facts) {
        Ok((spec, _)) => {
            Ok(ModelDescription::build(bytes.len(), sha, known, Some(&spec), Vec::new(), facts, face_size))
        }
        Err(super::ModelError::Unknown { missing, .. }) => Ok(ModelDescription::build(
            bytes.len(),
            sha,
            known,
            None,
            missing.into_iter().map(str::to_string).collect(),
            facts,
            face_size,
        )),
        Err(e) => Err(e),
    }
}

#[cfg(all(test, feature = "onnx"))]
mod tests {
    use super::*;
    use crate::model::{Manifest, ModelFacts};

    fn fixture(name: &str) -> Vec<u8> {
        std::fs::read(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/assets/models").join(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
    }

    #[test]
    fn known_families_are_described_by_their_tensor_names() {
        let m = Manifest::bundled();
        let none = ModelFacts::default();
        let d = describe_model(&fixture("depth-anything-v2-tiny.onnx"), &m, &none, 384).unwrap();
        assert_eq!(d.family.as_deref(), Some("depth-anything-v2"));
        assert_eq!(d.recognised_by, Some("tensor names"));
        assert_eq!(d.meaning, Some(OutputMeaning::Disparity));
        assert!(!d.normals && !d.verified && d.missing_facts.is_empty());
        assert_eq!(d.input_size, Some([378, 378]), "the multiple of 14 nearest 384");
        let e = d.estimate.expect("the manifest has a figure");
        // The manifest's ms per 518² face, scaled to 378², six faces; wasm from its own figure.
        let b = m.by_id("depth-anything-v2-small").unwrap().bench.clone().unwrap();
        assert_eq!(b.input, [518, 518]);
        let scale = 6.0 * (378.0 * 378.0) / (518.0 * 518.0) / 1000.0;
        let wasm_ms = b.wasm_ms_per_face.expect("measured in wasm (benches/wasm_models.mjs)");
        assert!((e.native_seconds - b.ms_per_face * scale).abs() < 1e-6, "{e:?}");
        assert!((e.wasm_seconds - wasm_ms * scale).abs() < 1e-6 && e.basis.contains("wasm"), "{e:?}");

        let d = describe_model(&fixture("metric3d-like-tiny.onnx"), &m, &none, 256).unwrap();
        assert_eq!(
            (d.family.as_deref(), d.meaning, d.normals),
            (Some("metric3d-v2"), Some(OutputMeaning::MetricDepth), true)
        );
        assert_eq!(d.input_size, Some([616, 1064]));
        assert!(d.input_policy.starts_with("fixed 616×1064"));
        let d = describe_model(&fixture("midas-v21-small-tiny.onnx"), &m, &none, 256).unwrap();
        assert_eq!((d.family.as_deref(), d.meaning), (Some("midas-v21-small"), Some(OutputMeaning::Disparity)));
    }

    #[test]
    fn an_unknown_model_lists_the_facts_it_needs_and_runs_with_them() {
        // The DAv2 fixture against an empty manifest: a graph rpg360 knows nothing about.
        let m = Manifest::parse(r#"{"schema_version": 1, "models": []}"#).unwrap();
        let bytes = fixture("depth-anything-v2-tiny.onnx");
        let d = describe_model(&bytes, &m, &ModelFacts::default(), 256).unwrap();
        assert_eq!((d.recognised_by, d.family.clone(), d.meaning), (None, None, None));
        assert_eq!(d.missing_facts.len(), 3, "{:?}", d.missing_facts);
        assert!(d.estimate.is_none() && d.input_size.is_none());
        let facts = ModelFacts {
            multiple_of: Some(32),
            fixed_size: None,
            normalisation: Some((1.0 / 255.0, [0.0; 3], [1.0; 3])),
            meaning: Some(OutputMeaning::RelativeDepth),
        };
        let d = describe_model(&bytes, &m, &facts, 250).unwrap();
        assert!(d.missing_facts.is_empty() && d.estimate.is_none());
        assert_eq!((d.meaning, d.input_size), (Some(OutputMeaning::RelativeDepth), Some([256, 256])));
        assert!(describe_model(b"not a model", &m, &facts, 256).is_err());
    }
}
