//! The FastDepth file that `scripts/fetch_model.sh` and `rpg360 setup` cache (CI fetches it before
//! the tests): $RPG360_MODEL_DIR, else ${XDG_CACHE_HOME:-~/.cache}/rpg360/models.

use std::path::PathBuf;

/// Path and bytes of the cached FastDepth; panics with what to run when it is missing.
pub fn fastdepth() -> (PathBuf, Vec<u8>) {
    let dir = std::env::var_os("RPG360_MODEL_DIR").map(PathBuf::from).unwrap_or_else(|| {
        let base = std::env::var_os("XDG_CACHE_HOME")
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from(std::env::var_os("HOME").unwrap_or_default()).join(".cache"));
        base.join("rpg360/models")
    });
    let path = dir.join("fastdepth.onnx");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| {
        panic!("{}: {e}: run scripts/fetch_model.sh or `rpg360 setup` first (scripts/test.sh does)", path.display())
    });
    (path, bytes)
}
