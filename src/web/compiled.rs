//! The last depth model a run compiled, kept for the next run of the same file (issue 14).
//!
//! Parsing and compiling an ONNX file with tract is most of a small model's cost in wasm: for
//! FastDepth in the threaded page, 0.5 s of a 1024×512 run, against 0.07 s natively; a larger
//! model takes seconds. A page that runs one panorama after another (a tour, a user trying
//! several) sends the same file each time, so the engine keeps the compiled model of the last
//! run and reuses it when the next run names the same file (its sha256, which the run computes
//! anyway to find the manifest entry), the same meaning and normalisation, and the same face
//! size. A run with anything else drops it before compiling the new one, so that two large
//! models never have to fit in memory together. The model is immutable: a reused one predicts
//! exactly what a freshly compiled one does.

use std::cell::RefCell;
use std::rc::Rc;

use crate::model::{DepthModel, ModelError, ModelSpec};

/// What a compiled model was compiled from.
#[derive(Clone, Debug, PartialEq)]
struct Key {
    sha256: String,
    spec: ModelSpec,
    face_size: usize,
}

thread_local! {
    /// The instance is one wasm module in one worker: a run is on the thread that called it.
    static LAST: RefCell<Option<(Key, Rc<DepthModel>)>> = const { RefCell::new(None) };
}

/// The model of `bytes` (whose sha256 is `sha256`) under `spec`, compiled for faces of
/// `face_size` pixels: the last run's when it was compiled from the same, else compiled now
/// (and kept in place of the last one). The flag says whether it was reused. A failed compile
/// leaves nothing kept.
pub(crate) fn compiled_model(
    bytes: &[u8],
    spec: ModelSpec,
    sha256: String,
    face_size: usize,
) -> Result<(Rc<DepthModel>, bool), ModelError> {
    let key = Key { sha256, spec, face_size };
    let kept = LAST.with_borrow(|last| last.as_ref().filter(|(k, _)| *k == key).map(|(_, m)| m.clone()));
    if let Some(model) = kept {
        return Ok((model, true));
    }
    // The old model goes first: the new one may need its memory.
    LAST.with_borrow_mut(|last| *last = None);
    let model = Rc::new(DepthModel::load(bytes, key.spec.clone(), key.sha256.clone(), face_size)?);
    LAST.with_borrow_mut(|last| *last = Some((key, model.clone())));
    Ok((model, false))
}
