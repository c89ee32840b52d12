//! Depth models: load a user-supplied ONNX file with tract (pure Rust, on the user's machine),
//! identify it against `models-manifest.json`, and run it on one cube face.
//!
//! tract's errors are wrapped once, here, into [`ModelError`] with the model's name.
//! Legacy ONNX: `Upsample` (deprecated since opset 10, which tract does not implement) is
//! rewritten to an equivalent nearest `Resize` on load, and baked input shapes are overridden
//! with the size the face needs.
//!
//! Without the `onnx` feature only the pure part is compiled: the manifest, the spec, the facts
//! and the errors (so the manifest fuzz target builds without tract).

pub mod describe;
pub mod manifest;
#[cfg(feature = "onnx")]
mod onnx_fix;

use sha2::{Digest, Sha256};
#[cfg(feature = "onnx")]
use tract_onnx::prelude::*;

use crate::geometry::Image;
pub use manifest::{BenchFigure, Manifest, ModelEntry, OutputMeaning};
#[cfg(feature = "onnx")]
pub use onnx_fix::rewrite_legacy_ops;

/// Errors of loading or running a depth model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The bytes are not an ONNX model.
    #[error("the model file is not a valid ONNX model ({0}); rpg360 needs a .onnx file")]
    NotOnnx(String),
    /// A model the manifest does not know, without the facts needed to run it.
    #[error("unknown model (sha256 {sha256}): it is not in models-manifest.json, so rpg360 needs {}", missing.join(", "))]
    Unknown { sha256: String, missing: Vec<&'static str> },
    /// The model cannot be used for depth.
    #[error("model '{model}': {why}")]
    Unsupported { model: String, why: String },
    /// The graph uses an operator that tract does not implement (found before tract is asked, so
    /// the message names the operator and the first node that uses it).
    #[error("model '{model}': operator '{op}' (node '{node}') is not supported by tract, the ONNX runtime rpg360 uses in the browser; re-export the model without it, or with an older opset")]
    UnsupportedOperator { model: String, op: String, node: String },
    /// tract could not load or run it.
    #[error("model '{model}': {stage} failed: {detail}")]
    Tract { model: String, stage: &'static str, detail: String },
    /// The graph's shapes do not work out at the input size it was given: typically a model
    /// exported at one fixed size (its reshapes baked for it) run at another.
    ///
    /// `op` and `detail` are boxed strings to keep [`crate::Error`] small (clippy's
    /// `result_large_err`: every fallible function returns it).
    #[error("model '{model}' cannot run at the input size {h}×{w}: its node '{node}' ({op}) cannot take the shapes that size gives; a model exported at a fixed size needs exactly that size (facts.inputSize, --input-size, or the page's fixed input). tract: {detail}")]
    InputShape { model: String, h: u32, w: u32, node: String, op: Box<str>, detail: Box<str> },
    /// The output is not a depth map.
    #[error("model '{model}' gave an output of shape {shape:?}, which is not a depth map (expected 1×1×H×W, 1×H×W or H×W); is it a depth model?")]
    BadOutput { model: String, shape: Vec<usize> },
    /// The output has no usable value.
    #[error("model '{model}' produced {bad} unusable values (NaN, infinite or ≤ 0) out of {total}: its output cannot be depth")]
    BadValues { model: String, bad: usize, total: usize },
    /// A parameter out of range.
    #[error("model input size {0} is not usable")]
    BadInputSize(usize),
    /// A models manifest that does not parse or has an unsupported schema.
    #[error("models manifest: {0}")]
    BadManifest(String),
}

impl ModelError {
    /// The error's [`crate::error::ErrorCode`].
    pub fn code(&self) -> crate::error::ErrorCode {
        match self {
            ModelError::BadValues { .. } => crate::error::ErrorCode::ModelOutput,
            _ => crate::error::ErrorCode::BadModel,
        }
    }
}

/// Everything needed to run a model (from its manifest entry, or given by the caller).
#[derive(Clone, Debug, PartialEq)]
pub struct ModelSpec {
    /// Display name.
    pub name: String,
    /// Input (H, W) is derived from the face size by this policy.
    pub multiple_of: Option<usize>,
    /// A fixed input (H, W).
    pub fixed_size: Option<[usize; 2]>,
    /// Multiplier on 0..255 values.
    pub scale: f32,
    /// Mean per channel (after scale).
    pub mean: [f32; 3],
    /// Std per channel.
    pub std: [f32; 3],
    /// BGR instead of RGB.
    pub bgr: bool,
    /// What output 0 means.
    pub meaning: OutputMeaning,
    /// Index of a normals output, if any.
    pub normals_output: Option<usize>,
    /// Focal/width of the training camera, for metric rescaling.
    pub canonical_focal_over_width: Option<f32>,
}

impl ModelSpec {
    /// The spec of a manifest entry.
    pub fn from_entry(e: &ModelEntry) -> Self {
        let depth_out = e.outputs.iter().position(|o| o.meaning != OutputMeaning::Normals).unwrap_or(0);
        Self {
            name: e.name.clone(),
            multiple_of: e.input.size.multiple_of,
            fixed_size: e.input.size.fixed,
            scale: e.input.scale,
            mean: e.input.mean,
            std: e.input.std,
            bgr: e.input.colour.eq_ignore_ascii_case("BGR"),
            meaning: e.outputs.get(depth_out).map(|o| o.meaning).unwrap_or(OutputMeaning::MetricDepth),
            normals_output: e.outputs.iter().position(|o| o.meaning == OutputMeaning::Normals),
            canonical_focal_over_width: e.camera.canonical_focal_over_width,
        }
    }

    /// The model input (H, W) for a face of `face_size` pixels.
    pub fn input_size(&self, face_size: usize) -> [usize; 2] {
        if let Some(f) = self.fixed_size {
            return f;
        }
        let m = self.multiple_of.unwrap_or(1).max(1);
        // Saturating: a face size (or a multiple) near usize::MAX gives a size that
        // DepthModel::load refuses, not an overflow (`rpg360 run --face-size 18446744073709551615`
        // panicked here in debug builds).
        let s = ((face_size as f64 / m as f64).round() as usize).max(1).saturating_mul(m);
        [s, s]
    }
}

/// Facts a caller gives for a model that the manifest does not know.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ModelFacts {
    /// Input size policy: multiple of N.
    pub multiple_of: Option<usize>,
    /// Or a fixed (H, W).
    pub fixed_size: Option<[usize; 2]>,
    /// Normalisation: scale, mean, std.
    pub normalisation: Option<(f32, [f32; 3], [f32; 3])>,
    /// Output meaning.
    pub meaning: Option<OutputMeaning>,
}

/// Native builds: how many threads run tract's matrix products of models loaded from now on.
/// 0 (the default): rayon's global pool, the one the solver runs on after the model (its size is
/// `RAYON_NUM_THREADS` or the number of cores); 1: single-threaded; n: a pool of n threads of its
/// own. Each model keeps the setting it was loaded under. Returns rayon's error when a pool of n
/// threads cannot be started (the setting is then unchanged).
#[cfg(all(feature = "onnx", not(target_arch = "wasm32")))]
pub fn set_inference_threads(threads: usize) -> Result<(), rayon::ThreadPoolBuildError> {
    use tract_linalg::multithread::Executor;
    let executor = match threads {
        0 => Executor::RayonGlobal,
        1 => Executor::SingleThread,
        n => {
            let pool = rayon::ThreadPoolBuilder::new()
                .thread_name(|k| format!("rpg360-inference-{k}"))
                .num_threads(n)
                .build()?;
            Executor::MultiThread(std::sync::Arc::new(pool))
        }
    };
    *INFERENCE_EXECUTOR.lock().unwrap_or_else(|e| e.into_inner()) = executor;
    Ok(())
}

/// [`set_inference_threads`]'s choice, which each model copies when it is loaded.
#[cfg(all(feature = "onnx", not(target_arch = "wasm32")))]
static INFERENCE_EXECUTOR: std::sync::Mutex<tract_linalg::multithread::Executor> =
    std::sync::Mutex::new(tract_linalg::multithread::Executor::RayonGlobal);

/// sha256 of bytes, lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// How a model file was recognised against the manifest.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Recognised {
    /// Its sha256 is a manifest entry's: exactly that file.
    Sha256,
    /// Its tensor names are a manifest entry's: another export or a fine-tune of that graph.
    TensorNames,
}

impl Recognised {
    /// As the JS API spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            Recognised::Sha256 => "sha256",
            Recognised::TensorNames => "tensor names",
        }
    }
}

/// A manifest entry and how a file was matched to it.
pub type KnownEntry<'m> = (&'m ModelEntry, Recognised);

#[cfg(feature = "onnx")]
/// The manifest entry of a model file, and how it was found: by sha256, else by its tensor
/// names; None for a model the manifest does not know. Bytes that are not ONNX are `NotOnnx`.
/// Returns the file's sha256 too.
pub fn recognise<'m>(bytes: &[u8], manifest: &'m Manifest) -> Result<(String, Option<KnownEntry<'m>>), ModelError> {
    let sha = sha256_hex(bytes);
    if let Some(e) = manifest.by_sha256(&sha) {
        return Ok((sha, Some((e, Recognised::Sha256))));
    }
    // Not in the manifest: say first whether it is an ONNX model at all.
    let graph = match tract_onnx::onnx().proto_model_for_read(&mut &bytes[..]) {
        Ok(proto) => proto.graph.ok_or_else(|| ModelError::NotOnnx("it has no graph".into()))?,
        Err(e) => return Err(ModelError::NotOnnx(format!("{e}"))),
    };
    let initializers: std::collections::HashSet<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
    let inputs: Vec<&str> = graph.input.iter().map(|v| v.name.as_str()).filter(|n| !initializers.contains(n)).collect();
    let outputs: Vec<&str> = graph.output.iter().map(|v| v.name.as_str()).collect();
    let by_names = match inputs.as_slice() {
        [input] => manifest.by_io_names(input, &outputs),
        _ => None,
    };
    Ok((sha, by_names.map(|e| (e, Recognised::TensorNames))))
}

#[cfg(feature = "onnx")]
/// Resolves the spec of a model file: by sha256 in the manifest, else by its tensor names (a
/// known family's export that the manifest does not list), else from the caller's facts.
pub fn resolve_spec(bytes: &[u8], manifest: &Manifest, facts: &ModelFacts) -> Result<(ModelSpec, String), ModelError> {
    let (sha, known) = recognise(bytes, manifest)?;
    spec_of_recognised(sha, known, facts)
}

/// The spec from what [`recognise`] found (so a caller that also needs the recognition, such as
/// `describe_model`, hashes and parses the file once): the entry's facts with the caller's
/// overrides, else the caller's facts alone.
pub fn spec_of_recognised(
    sha: String,
    known: Option<KnownEntry<'_>>,
    facts: &ModelFacts,
) -> Result<(ModelSpec, String), ModelError> {
    if let Some((e, Recognised::Sha256)) = known {
        let mut spec = ModelSpec::from_entry(e);
        if let Some(m) = facts.meaning {
            spec.meaning = m;
        }
        return Ok((spec, sha));
    }
    // A known family by its tensor names: its facts, with the caller's where given.
    if let Some((e, _)) = known {
        let mut spec = ModelSpec::from_entry(e);
        spec.name =
            format!("{} (recognised by its tensor names; sha256 {} is not in the manifest)", e.name, &sha[..12]);
        if facts.multiple_of.is_some() || facts.fixed_size.is_some() {
            spec.multiple_of = facts.multiple_of;
            spec.fixed_size = facts.fixed_size;
        }
        if let Some((scale, mean, std)) = facts.normalisation {
            (spec.scale, spec.mean, spec.std) = (scale, mean, std);
        }
        if let Some(m) = facts.meaning {
            spec.meaning = m;
        }
        return Ok((spec, sha));
    }
    let mut missing = Vec::new();
    if facts.multiple_of.is_none() && facts.fixed_size.is_none() {
        missing.push("the input size (a fixed HxW, or 'multiple of N')");
    }
    if facts.normalisation.is_none() {
        missing.push("the input normalisation (scale, mean, std)");
    }
    if facts.meaning.is_none() {
        missing.push("what the output means (metric_depth, relative_depth, disparity)");
    }
    if !missing.is_empty() {
        return Err(ModelError::Unknown { sha256: sha, missing });
    }
    let (scale, mean, std) = facts.normalisation.unwrap_or((1.0 / 255.0, [0.0; 3], [1.0; 3]));
    Ok((
        ModelSpec {
            name: format!("user model {}", &sha[..12]),
            multiple_of: facts.multiple_of,
            fixed_size: facts.fixed_size,
            scale,
            mean,
            std,
            bgr: false,
            meaning: facts.meaning.unwrap_or(OutputMeaning::MetricDepth),
            normals_output: None,
            canonical_focal_over_width: None,
        },
        sha,
    ))
}

#[cfg(feature = "onnx")]
type Plan = std::sync::Arc<TypedSimplePlan>;

/// One raw model output: its shape and its values (row-major).
pub type RawOutput = (Vec<usize>, Vec<f32>);

#[cfg(feature = "onnx")]
/// A loaded model, compiled for one input size.
pub struct DepthModel {
    spec: ModelSpec,
    plan: Plan,
    input_hw: [usize; 2],
    sha256: String,
    /// The ONNX file's size, which [`DepthModel::faces_at_once`] goes by.
    file_bytes: usize,
    /// Natively, where its matrix products run ([`set_inference_threads`] at load time). In wasm
    /// the threaded build's JS puts every model on the worker pool (`useThreadsForInference`).
    #[cfg(not(target_arch = "wasm32"))]
    executor: tract_linalg::multithread::Executor,
}

#[cfg(feature = "onnx")]
impl std::fmt::Debug for DepthModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DepthModel").field("spec", &self.spec).field("input_hw", &self.input_hw).finish()
    }
}

/// The largest ONNX file whose faces may run side by side ([`side_by_side_faces`]): FastDepth
/// (5.8 MB) and models of its class. Depth Anything V2 Small (99 MB), MiDaS and Metric3D run one
/// face at a time.
pub const CONCURRENT_FACES_MAX_BYTES: usize = 32 << 20;

/// The model input pixels that faces side by side may have in flight together: two 256² faces
/// (FastDepth at the 1024×512 working size). A second face in flight cost 78 MB of peak RSS
/// natively at 256² (345 → 423 MB) and 196 MB at 384² (a 5.7K panorama at the default working
/// size: 704 → 900 MB), so larger inputs run one face at a time.
pub const SIDE_BY_SIDE_INPUT_PIXELS: usize = 2 * 256 * 256;

/// How many faces of a model with input `input_hw` and an ONNX file of `file_bytes` may run side
/// by side on `threads` threads: at most one per thread and six, within
/// [`SIDE_BY_SIDE_INPUT_PIXELS`] and [`CONCURRENT_FACES_MAX_BYTES`]; 1 when the budget holds one
/// face only.
pub fn side_by_side_faces(input_hw: [usize; 2], file_bytes: usize, threads: usize) -> usize {
    if file_bytes > CONCURRENT_FACES_MAX_BYTES {
        return 1;
    }
    let pixels = (input_hw[0] * input_hw[1]).max(1);
    (SIDE_BY_SIDE_INPUT_PIXELS / pixels).clamp(1, threads.clamp(1, 6))
}

/// One face's prediction.
#[derive(Clone, Debug)]
pub struct FaceDepth {
    /// z-depth at face resolution (metres for metric models; relative units otherwise).
    pub z_depth: Image<f32>,
    /// Normals in the face camera frame, when the model gives them.
    pub normals_cam: Option<Image<glam::Vec3>>,
}

#[cfg(feature = "onnx")]
fn tract_err<'a>(model: &'a str, stage: &'static str) -> impl Fn(TractError) -> ModelError + 'a {
    move |e| ModelError::Tract { model: model.to_string(), stage, detail: short_detail(&format!("{e:#}"), 400) }
}

/// tract's failure to optimise a graph at `[h, w]`: [`ModelError::InputShape`] when its analysis
/// names the node whose shapes failed ("Failed analyse for node #583 \"/neck/Reshape\" Reshape"),
/// else the generic [`ModelError::Tract`]. tract's own detail (a symbolic shape dump that can run to
/// kilobytes) is cut to its first 160 characters.
#[cfg(feature = "onnx")]
fn shape_error(model: &str, [h, w]: [usize; 2], e: TractError) -> ModelError {
    let full = format!("{e:#}");
    match failed_node(&full) {
        Some((node, op)) => ModelError::InputShape {
            model: model.to_string(),
            h: h as u32,
            w: w as u32,
            node,
            op: op.into(),
            detail: short_detail(&full, 160).into(),
        },
        None => tract_err(model, "optimising the graph (unsupported operator or shape?)")(e),
    }
}

/// The node name and operator of tract's "Failed analyse for node #N \"NAME\" OP" (or "Failed
/// analysing node …"), if the message has one.
#[cfg(feature = "onnx")]
fn failed_node(message: &str) -> Option<(String, String)> {
    let at = message.find("Failed analys")?;
    let rest = &message[at..];
    let open = rest.find('"')?;
    let close = open + 1 + rest[open + 1..].find('"')?;
    let node = rest[open + 1..close].to_string();
    let op: String = rest[close + 1..].trim_start().chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
    (!node.is_empty()).then_some((node, if op.is_empty() { "?".into() } else { op }))
}

/// At most `max` characters of `s`, with "…" when cut.
#[cfg(feature = "onnx")]
fn short_detail(s: &str, max: usize) -> String {
    if s.chars().count() <= max {
        return s.to_string();
    }
    let mut out: String = s.chars().take(max).collect();
    out.push('…');
    out
}

#[cfg(feature = "onnx")]
impl DepthModel {
    /// Loads a model from bytes and compiles it for faces of `face_size` pixels.
    pub fn load(bytes: &[u8], spec: ModelSpec, sha256: String, face_size: usize) -> Result<Self, ModelError> {
        if spec.meaning == OutputMeaning::Normals {
            return Err(ModelError::Unsupported {
                model: spec.name.clone(),
                why: "its first output is normals, not depth".into(),
            });
        }
        let onnx = tract_onnx::onnx();
        let mut proto = onnx.proto_model_for_read(&mut &bytes[..]).map_err(|e| ModelError::NotOnnx(format!("{e}")))?;
        if proto.graph.is_none() {
            return Err(ModelError::NotOnnx("it has no graph".into()));
        }
        rewrite_legacy_ops(&mut proto);
        let name = spec.name.clone();
        if let Some((op, node)) = onnx_fix::first_unsupported_op(&onnx, &proto) {
            return Err(ModelError::UnsupportedOperator { model: name, op, node });
        }
        if let Some(why) = onnx_fix::structural_problem(&proto) {
            return Err(ModelError::Unsupported { model: name, why });
        }
        if let Some((node, why)) = onnx_fix::first_axis_out_of_range(&proto) {
            return Err(ModelError::Unsupported { model: name, why: format!("node '{node}': {why} (not valid ONNX)") });
        }
        let mut model = onnx.model_for_proto_model(&proto).map_err(tract_err(&name, "parsing the ONNX graph"))?;
        let [h, w] = spec.input_size(face_size);
        if h == 0 || w == 0 || h > 4096 || w > 4096 {
            return Err(ModelError::BadInputSize(h.max(w)));
        }
        model = model
            .with_input_fact(0, f32::fact([1, 3, h, w]).into())
            .map_err(tract_err(&name, "setting the input shape"))?;
        // Baked output shapes (e.g. 224×224) would contradict the new input size.
        let outputs = model.output_outlets().map_err(tract_err(&name, "reading the outputs"))?.len();
        for o in 0..outputs {
            model = model
                .with_output_fact(o, InferenceFact::default())
                .map_err(tract_err(&name, "resetting output shapes"))?;
        }
        let plan = model
            .into_optimized()
            .map_err(|e| shape_error(&name, [h, w], e))?
            .into_runnable()
            .map_err(tract_err(&name, "preparing the graph"))?;
        Ok(Self {
            spec,
            plan,
            input_hw: [h, w],
            sha256,
            file_bytes: bytes.len(),
            #[cfg(not(target_arch = "wasm32"))]
            executor: INFERENCE_EXECUTOR.lock().unwrap_or_else(|e| e.into_inner()).clone(),
        })
    }

    /// The spec in use.
    pub fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    /// The model input (H, W).
    pub fn input_size(&self) -> [usize; 2] {
        self.input_hw
    }

    /// The file's sha256.
    pub fn sha256(&self) -> &str {
        &self.sha256
    }

    /// How many faces the pipeline runs through the model at once. In the threaded wasm build,
    /// [`side_by_side_faces`] on the worker pool: there tract splits a product over the workers
    /// only above 64 panels and each split costs ~50 µs, so faces side by side (each with its
    /// products on one worker) took the page's FastDepth stage from 0.75 to 0.535 s at 1024×512.
    /// Natively one: tract's own split already halves a face's time on two threads, and a face
    /// side by side gained nothing measurable for its memory (see [`SIDE_BY_SIDE_INPUT_PIXELS`]).
    pub fn faces_at_once(&self) -> usize {
        if cfg!(all(target_arch = "wasm32", feature = "threads")) {
            side_by_side_faces(self.input_hw, self.file_bytes, crate::par::threads())
        } else {
            1
        }
    }

    fn run(&self, nchw: Vec<f32>) -> Result<TVec<TValue>, ModelError> {
        self.run_with(nchw, false)
    }

    /// [`Self::run`]; `alone_on_its_thread`: the products stay on the calling thread (the faces
    /// running side by side are then the parallelism, [`Self::predict_faces`]).
    fn run_with(&self, nchw: Vec<f32>, alone_on_its_thread: bool) -> Result<TVec<TValue>, ModelError> {
        let [h, w] = self.input_hw;
        let name = &self.spec.name;
        let input = tract_ndarray::Array4::from_shape_vec((1, 3, h, w), nchw).map_err(|e| ModelError::Tract {
            model: name.clone(),
            stage: "building the input",
            detail: e.to_string(),
        })?;
        let run = || self.plan.run(tvec!(Tensor::from(input).into()));
        use tract_linalg::multithread::{multithread_tract_scope, Executor};
        #[cfg(not(target_arch = "wasm32"))]
        let executor = if alone_on_its_thread { Executor::SingleThread } else { self.executor.clone() };
        #[cfg(not(target_arch = "wasm32"))]
        let outputs = multithread_tract_scope(executor, run);
        #[cfg(target_arch = "wasm32")]
        let outputs = if alone_on_its_thread { multithread_tract_scope(Executor::SingleThread, run) } else { run() };
        outputs.map_err(tract_err(name, "running the model"))
    }

    /// Runs the model on an input that is already normalised (1×3×H×W at [`Self::input_size`],
    /// row-major) and returns every output as it is, (shape, values): for golden checks against
    /// another runtime and for benchmarks that time the model alone.
    pub fn run_nchw(&self, nchw: Vec<f32>) -> Result<Vec<RawOutput>, ModelError> {
        let outputs = self.run(nchw)?;
        let name = &self.spec.name;
        outputs
            .iter()
            .map(|t| {
                let bad = || ModelError::BadOutput { model: name.clone(), shape: t.shape().to_vec() };
                let t = t.cast_to::<f32>().map_err(|_| bad())?;
                let v = t.to_plain_array_view::<f32>().map_err(|_| bad())?.iter().copied().collect();
                Ok((t.shape().to_vec(), v))
            })
            .collect()
    }

    /// Runs the model on one colour face and returns its z-depth at face resolution.
    pub fn predict_face(&self, face_rgb: &Image<[f32; 3]>) -> Result<FaceDepth, ModelError> {
        self.predict_face_with(face_rgb, false)
    }

    /// [`Self::predict_face`] of every face: side by side when `side_by_side` (each on one
    /// thread of the pool with its products on that thread), else one after another. One result
    /// per face, in order, and the same bits either way (tract computes each output tile with the
    /// same kernel on any thread). The pipeline passes groups of [`Self::faces_at_once`] faces.
    pub fn predict_faces(&self, faces: &[Image<[f32; 3]>], side_by_side: bool) -> Vec<Result<FaceDepth, ModelError>> {
        if !side_by_side || faces.len() <= 1 {
            return faces.iter().map(|f| self.predict_face(f)).collect();
        }
        crate::par::map_range(faces.len(), |k| self.predict_face_with(&faces[k], true))
    }

    fn predict_face_with(
        &self,
        face_rgb: &Image<[f32; 3]>,
        alone_on_its_thread: bool,
    ) -> Result<FaceDepth, ModelError> {
        let [h, w] = self.input_hw;
        let s = &self.spec;
        let resized = resize_bilinear(face_rgb, w, h);
        let mut data = vec![0f32; 3 * h * w];
        for (k, px) in resized.pixels.iter().enumerate() {
            for c in 0..3 {
                let src = if s.bgr { 2 - c } else { c };
                data[c * h * w + k] = (px[src] * 255.0 * s.scale - s.mean[c]) / s.std[c];
            }
        }
        let outputs = self.run_with(data, alone_on_its_thread)?;
        let depth_t = outputs.first().ok_or(ModelError::BadOutput { model: s.name.clone(), shape: vec![] })?;
        let (oh, ow, values) = depth_map(&s.name, depth_t)?;
        let total = values.len();
        // Metric depth must be positive; relative depth and disparity are affine in the truth, so
        // any finite value can be right (optim::affine brings them to depth).
        let usable = |v: f32| v.is_finite() && (v > 0.0 || s.meaning != OutputMeaning::MetricDepth);
        let bad = values.iter().filter(|v| !usable(**v)).count();
        if bad * 2 > total {
            return Err(ModelError::BadValues { model: s.name.clone(), bad, total });
        }
        let f = face_rgb.width;
        let mut z = resize_scalar(&Image { width: ow, height: oh, pixels: values }, f, f);
        if let (OutputMeaning::MetricDepth, Some(canonical)) = (s.meaning, s.canonical_focal_over_width) {
            // A face's focal length is half its width; the model assumed `canonical` × width.
            let k = 0.5 / canonical;
            z.pixels.iter_mut().for_each(|d| *d *= k);
        }
        let normals_cam = match s.normals_output.and_then(|i| outputs.get(i)) {
            Some(t) => Some(normals_map(&s.name, t, f)?),
            None => None,
        };
        Ok(FaceDepth { z_depth: z, normals_cam })
    }
}

#[cfg(feature = "onnx")]
fn depth_map(model: &str, t: &TValue) -> Result<(usize, usize, Vec<f32>), ModelError> {
    let shape = t.shape().to_vec();
    let bad = || ModelError::BadOutput { model: model.to_string(), shape: shape.clone() };
    let (h, w) = match shape.as_slice() {
        [1, 1, h, w] | [1, h, w] | [h, w] if *h > 1 && *w > 1 => (*h, *w),
        _ => return Err(bad()),
    };
    let t = t.cast_to::<f32>().map_err(|_| bad())?;
    let v: Vec<f32> = t.to_plain_array_view::<f32>().map_err(|_| bad())?.iter().copied().collect();
    Ok((h, w, v))
}

#[cfg(feature = "onnx")]
fn normals_map(model: &str, t: &TValue, f: usize) -> Result<Image<glam::Vec3>, ModelError> {
    let shape = t.shape().to_vec();
    let bad = || ModelError::BadOutput { model: model.to_string(), shape: shape.clone() };
    let (h, w) = match shape.as_slice() {
        [1, 3, h, w] => (*h, *w),
        _ => return Err(bad()),
    };
    let t = t.cast_to::<f32>().map_err(|_| bad())?;
    let v: Vec<f32> = t.to_plain_array_view::<f32>().map_err(|_| bad())?.iter().copied().collect();
    let plane = |c: usize| Image { width: w, height: h, pixels: v[c * h * w..(c + 1) * h * w].to_vec() };
    let [x, y, z] = [0, 1, 2].map(|c| resize_scalar(&plane(c), f, f));
    Ok(Image::from_fn(f, f, |i, j| glam::Vec3::new(*x.at(i, j), *y.at(i, j), *z.at(i, j)).normalize_or_zero()))
}

/// Bilinear resize (pixel centres aligned, edges clamped).
pub fn resize_scalar(img: &Image<f32>, width: usize, height: usize) -> Image<f32> {
    if img.width == width && img.height == height {
        return img.clone();
    }
    let (sx, sy) = (img.width as f32 / width as f32, img.height as f32 / height as f32);
    Image::from_fn(width, height, |u, v| {
        let x = ((u as f32 + 0.5) * sx - 0.5).clamp(0.0, (img.width - 1) as f32);
        let y = ((v as f32 + 0.5) * sy - 0.5).clamp(0.0, (img.height - 1) as f32);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(img.width - 1), (y0 + 1).min(img.height - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let top = img.at(x0, y0) * (1.0 - fx) + img.at(x1, y0) * fx;
        let bottom = img.at(x0, y1) * (1.0 - fx) + img.at(x1, y1) * fx;
        top * (1.0 - fy) + bottom * fy
    })
}

#[cfg(feature = "onnx")]
fn resize_bilinear(img: &Image<[f32; 3]>, width: usize, height: usize) -> Image<[f32; 3]> {
    if img.width == width && img.height == height {
        return img.clone();
    }
    let planes: Vec<Image<f32>> = (0..3).map(|c| resize_scalar(&img.map(|p| p[c]), width, height)).collect();
    Image::from_fn(width, height, |u, v| [*planes[0].at(u, v), *planes[1].at(u, v), *planes[2].at(u, v)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_size_saturates_instead_of_overflowing() {
        let e = Manifest::bundled();
        let spec = ModelSpec::from_entry(e.by_id("fastdepth").unwrap());
        assert_eq!(spec.input_size(100), [96, 96]);
        assert_eq!(spec.input_size(0), [32, 32]);
        let [h, w] = spec.input_size(usize::MAX);
        assert!(h > 4096 && w > 4096, "{h}×{w} must be refused by DepthModel::load");
        let odd = ModelSpec { multiple_of: Some(usize::MAX / 2 + 1), ..spec };
        assert!(odd.input_size(usize::MAX)[0] > 4096);
    }
}
