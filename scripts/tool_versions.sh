# Pinned tool versions, sourced by setup.sh and build_wasm.sh (one place to change them).
WASM_BINDGEN_VERSION=0.2.130 # must equal the wasm-bindgen crate version pinned in Cargo.toml
BINARYEN_VERSION=132.0.0     # wasm-opt for the release wasm; Debian's binaryen 108 breaks it (TOOLCHAIN.md)
BINARYEN_BIN=${XDG_CACHE_HOME:-$HOME/.cache}/rpg360/tools/binaryen-$BINARYEN_VERSION/node_modules/.bin
