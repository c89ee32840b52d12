#!/usr/bin/env bash
# Builds the wasm-pack package that www/ and the npm package import (never src/ directly):
# target/wasm-pkg/{rpg360.js, rpg360_bg.wasm, rpg360.d.ts}. ES module (--target web): works in
# browsers, module workers, bundlers (Vite) and Node (init with the .wasm bytes).
#   profile wasm-release (Cargo.toml: opt-level z, the crate itself 3, fat LTO, one codegen unit), then
#   wasm-opt from the pinned npm binaryen (scripts/setup.sh) with $RPG360_WASM_OPT (default -Oz;
#   -O1 for --threads, see below).
#   RPG360_WASM_PROFILE=release builds the opt-level 3 profile instead; RPG360_WASM_OPT=none skips
#   wasm-opt; RPG360_WASM_OUT=DIR writes elsewhere (benches compare builds side by side).
# --if-stale builds only when the package is missing or older than src/, shaders/ or Cargo.*.
# --threads builds the threaded variant instead (default out: target/wasm-pkg-threads): feature
#   `threads` (wasm-bindgen-rayon) on the pinned nightly with atomics and build-std, in a target
#   directory of its own. The page and the npm package load it only where the page is cross-origin
#   isolated (npm/core.js); everything else runs the plain build above.
set -euo pipefail
cd "$(dirname "$0")/.."
log() { printf '[build_wasm] %s\n' "$*" >&2; }
source scripts/tool_versions.sh
if ! command -v wasm-pack >/dev/null 2>&1 || [ ! -x "$BINARYEN_BIN/wasm-opt" ]; then bash scripts/setup.sh; fi
threads=0
if_stale=0
for arg in "$@"; do
  case "$arg" in
    --threads) threads=1 ;;
    --if-stale) if_stale=1 ;;
    *) log "unknown argument $arg (known: --threads, --if-stale)"; exit 2 ;;
  esac
done
if [ $threads = 1 ]; then out=${RPG360_WASM_OUT:-target/wasm-pkg-threads}; else out=${RPG360_WASM_OUT:-target/wasm-pkg}; fi
# --if-stale: nothing to do when the package is there and newer than every source it is built from.
if [ $if_stale = 1 ] && [ -f "$out/rpg360_bg.wasm" ] && [ -f "$out/rpg360.js" ] &&
   [ -z "$(find src shaders Cargo.toml Cargo.lock -newer "$out/rpg360_bg.wasm" -type f -print -quit 2>/dev/null)" ]; then
  log "$out is up to date"
  exit 0
fi
# The threaded build has a profile of its own (Cargo.toml: tract at opt-level 3 as well).
if [ $threads = 1 ]; then profile=${RPG360_WASM_PROFILE:-wasm-threads}; else profile=${RPG360_WASM_PROFILE:-wasm-release}; fi
# The threaded build (no raw-size budget: it is the fast path where the page is isolated) uses
# -O1: measured at 1024×512 on the threaded page, as fast as -Oz (10.2–10.4 s both), smaller
# over the wire (1.76 MB brotli against 1.83; 11.6 MB raw against 10.5) and 51 s of wasm-opt
# instead of 243 s in a cold CI run. The plain build keeps -Oz for its 8 MB raw budget.
if [ $threads = 1 ]; then wasm_opt=${RPG360_WASM_OPT:--O1}; else wasm_opt=${RPG360_WASM_OPT:--Oz}; fi

t0=$(date +%s)
if [ $threads = 1 ]; then
  rustup toolchain list | grep -q "^$THREADS_NIGHTLY" ||
    rustup toolchain install "$THREADS_NIGHTLY" --profile minimal >&2
  rustup +"$THREADS_NIGHTLY" component list --installed | grep -q '^rust-src' ||
    rustup +"$THREADS_NIGHTLY" component add rust-src >&2
  # Atomics and a shared, imported memory (since nightly-2025-10-03 rustc no longer adds the
  # linker flags itself); the TLS exports are what wasm-bindgen's thread transform needs. RUSTFLAGS
  # replaces .cargo/config.toml's, hence +simd128 again. 4 GiB is wasm32's whole address space.
  threads_target=${CARGO_TARGET_DIR:-target}/wasm-threads
  RUSTFLAGS="-C target-feature=+atomics,+bulk-memory,+simd128 -C link-arg=--shared-memory \
-C link-arg=--import-memory -C link-arg=--max-memory=4294967296 -C link-arg=--export=__wasm_init_tls \
-C link-arg=--export=__tls_size -C link-arg=--export=__tls_align -C link-arg=--export=__tls_base" \
    cargo +"$THREADS_NIGHTLY" build --locked --lib --profile "$profile" --target wasm32-unknown-unknown \
      -Z build-std=panic_abort,std --target-dir "$threads_target" --features "${RPG360_WASM_FEATURES:-onnx,gpu},threads" >&2
  rm -rf "$out"
  wasm-bindgen --target web --out-dir "$out" --out-name rpg360 \
    "$threads_target/wasm32-unknown-unknown/$profile/rpg360.wasm" >&2
else
  wasm-pack build --profile "$profile" --target web --out-dir "$out" --out-name rpg360 --no-pack -- \
    --locked --features "${RPG360_WASM_FEATURES:-onnx,gpu}" >&2
fi
t1=$(date +%s)
wasm=$out/rpg360_bg.wasm
before=$(stat -c %s "$wasm")
if [ "$wasm_opt" != none ]; then
  # The features rustc 1.95 targets by default for wasm32-unknown-unknown (LLVM's generic CPU);
  # wasm-opt must accept them all, and adds none.
  # --no-inline first: the plain build's per-chunk functions (src/par.rs, `serial`) must
  # stay calls of their own, or V8 runs a level's whole graph build or plane fit on its baseline
  # code (it swaps in optimised code only between calls); -Oz inlines a function with one caller.
  opt_flags=(--no-inline='*par::serial::*' "$wasm_opt" --strip-debug --strip-producers
    --enable-bulk-memory --enable-bulk-memory-opt --enable-call-indirect-overlong --enable-multivalue
    --enable-mutable-globals --enable-nontrapping-float-to-int --enable-reference-types --enable-sign-ext --enable-simd)
  if [ $threads = 1 ]; then opt_flags+=(--enable-threads); fi
  # wasm-opt is deterministic and takes minutes (-Oz ~4 min on 2 cores): its output is kept in the
  # target directory, keyed by the input's sha256, the flags and wasm-opt's version, so a rebuild
  # whose cargo output did not change (a warm CI run) reuses it. A changed input misses the cache.
  cache_dir=${CARGO_TARGET_DIR:-target}/wasm-opt-cache
  key=$( (sha256sum <"$wasm"; echo "${opt_flags[*]}"; "$BINARYEN_BIN/wasm-opt" --version) | sha256sum | cut -c1-32)
  if [ -f "$cache_dir/$key.wasm" ]; then
    log "wasm-opt: same input as a previous build, reusing $cache_dir/$key.wasm"
    cp "$cache_dir/$key.wasm" "$wasm"
  else
    "$BINARYEN_BIN/wasm-opt" "${opt_flags[@]}" "$wasm" -o "$wasm.opt"
    mkdir -p "$cache_dir"
    cp "$wasm.opt" "$cache_dir/$key.wasm.part" && mv "$cache_dir/$key.wasm.part" "$cache_dir/$key.wasm"
    mv "$wasm.opt" "$wasm"
    # Keep the six newest entries (7 MB each).
    find "$cache_dir" -name '*.wasm' -printf '%T@ %p\n' | sort -rn | tail -n +7 | cut -d' ' -f2- | xargs -r rm -f
  fi
fi
t2=$(date +%s)
log "cargo + wasm-bindgen ($profile) $((t1 - t0)) s, wasm-opt $wasm_opt $((t2 - t1)) s: $before B → $(stat -c %s "$wasm") B"
ls -l "$out" >&2
