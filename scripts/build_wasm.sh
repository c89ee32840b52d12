#!/usr/bin/env bash
# Builds the wasm-pack package that www/ and the npm package import (never src/ directly):
# target/wasm-pkg/{rpg360.js, rpg360_bg.wasm, rpg360.d.ts}. ES module (--target web): works in
# browsers, module workers, bundlers (Vite) and Node (init with the .wasm bytes).
set -euo pipefail
cd "$(dirname "$0")/.."
command -v wasm-pack >/dev/null 2>&1 || bash scripts/setup.sh
out=target/wasm-pkg
wasm-pack build --release --target web --out-dir "$out" --out-name rpg360 --no-pack -- --locked --features "${RPG360_WASM_FEATURES:-onnx,gpu}" >&2
ls -l "$out" >&2
