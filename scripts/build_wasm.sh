#!/usr/bin/env bash
# Builds the wasm-pack package that www/ and the npm package import (never src/ directly):
# target/wasm-pkg/{rpg360.js, rpg360_bg.wasm, rpg360.d.ts}. ES module (--target web): works in
# browsers, module workers, bundlers (Vite) and Node (init with the .wasm bytes).
#   profile wasm-release (Cargo.toml: opt-level s, fat LTO, one codegen unit, stripped), then
#   wasm-opt from the pinned npm binaryen (scripts/setup.sh) with $RPG360_WASM_OPT (default -Oz).
#   RPG360_WASM_PROFILE=release builds the opt-level 3 profile instead; RPG360_WASM_OPT=none skips
#   wasm-opt; RPG360_WASM_OUT=DIR writes elsewhere (benches compare builds side by side).
set -euo pipefail
cd "$(dirname "$0")/.."
log() { printf '[build_wasm] %s\n' "$*" >&2; }
source scripts/tool_versions.sh
if ! command -v wasm-pack >/dev/null 2>&1 || [ ! -x "$BINARYEN_BIN/wasm-opt" ]; then bash scripts/setup.sh; fi
out=${RPG360_WASM_OUT:-target/wasm-pkg}
profile=${RPG360_WASM_PROFILE:-wasm-release}
wasm_opt=${RPG360_WASM_OPT:--Oz}

t0=$(date +%s)
wasm-pack build --profile "$profile" --target web --out-dir "$out" --out-name rpg360 --no-pack -- \
  --locked --features "${RPG360_WASM_FEATURES:-onnx,gpu}" >&2
t1=$(date +%s)
wasm=$out/rpg360_bg.wasm
before=$(stat -c %s "$wasm")
if [ "$wasm_opt" != none ]; then
  # The features rustc 1.95 targets by default for wasm32-unknown-unknown (LLVM's generic CPU);
  # wasm-opt must accept them all, and adds none.
  "$BINARYEN_BIN/wasm-opt" "$wasm_opt" --strip-debug --strip-producers \
    --enable-bulk-memory --enable-bulk-memory-opt --enable-call-indirect-overlong --enable-multivalue \
    --enable-mutable-globals --enable-nontrapping-float-to-int --enable-reference-types --enable-sign-ext --enable-simd \
    "$wasm" -o "$wasm.opt"
  mv "$wasm.opt" "$wasm"
fi
t2=$(date +%s)
log "cargo + wasm-bindgen ($profile) $((t1 - t0)) s, wasm-opt $wasm_opt $((t2 - t1)) s: $before B → $(stat -c %s "$wasm") B"
ls -l "$out" >&2
