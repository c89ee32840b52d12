#!/usr/bin/env bash
# Every test of rpg360: formatting, clippy (native and wasm32), native tests, and the
# wasm-bindgen tests of the JS API in headless Node. Sets itself up first (scripts/setup.sh).
set -euo pipefail
cd "$(dirname "$0")/.."

# Each step prints its start; the end prints how long every step took (the README's figures).
t0=$(date +%s)
last_t=$t0
last_name=
times=()
step() {
  local now
  now=$(date +%s)
  [ -n "$last_name" ] && times+=("$(printf '%5d s  %s' $((now - last_t)) "$last_name")")
  last_t=$now
  last_name=$*
  printf '\n==> [%d s] %s\n' $((now - t0)) "$*" >&2
}
report() {
  step done
  printf '\n==> step times (total %d s)\n' $(($(date +%s) - t0)) >&2
  printf '%s\n' "${times[@]}" >&2
}
trap report EXIT

step "setup (scripts/setup.sh: apt, rustup, wasm-bindgen-cli, wasm-pack, binaryen)"
bash scripts/setup.sh

step "cargo fmt --check"
cargo fmt --check

step "clippy (native)"
cargo clippy --locked --all-targets -- -D warnings

step "clippy (wasm32-unknown-unknown)"
cargo clippy --locked --all-targets --target wasm32-unknown-unknown -- -D warnings

step "fetch and verify the default model (scripts/fetch_model.sh; rpg360 setup is tested natively)"
bash scripts/fetch_model.sh fastdepth >/dev/null

# lavapipe and headless Chromium write nothing there, but complain when it is unset.
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"

step "native tests (the GPU solver on lavapipe: a missing adapter fails instead of skipping)"
RPG360_REQUIRE_GPU=1 cargo test --locked

step "wasm-bindgen tests in headless Node (CPU path)"
CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUNNER=wasm-bindgen-test-runner \
  cargo test --locked --target wasm32-unknown-unknown --test web_node

# tests/bad_inputs.rs (the tests/bad corpus, the truncation test through the CLI) ran with the
# native tests, and their Node half with web_node; here libFuzzer runs the fuzz targets briefly.
# All but onnx_load: an instrumented tract build takes over half an hour on 2 cores (`bash
# scripts/fuzz.sh` runs all five). Builds are cached in $CARGO_TARGET_DIR/fuzz.
step "fuzz smoke (scripts/fuzz.sh --cheap: pinned nightly + cargo-fuzz, 4 targets × 15 s)"
bash scripts/fuzz.sh --cheap --time 15

step "wasm-bindgen tests in headless Chromium (WebGPU on SwiftShader, webdriver.json)"
log=$(mktemp)
WASM_BINDGEN_USE_BROWSER=1 WASM_BINDGEN_TEST_TIMEOUT=300 \
  CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUNNER=wasm-bindgen-test-runner \
  cargo test --locked --target wasm32-unknown-unknown --test web_browser 2>&1 | tee "$log"
# Without the browser switch the runner runs 0 tests and exits 0 (TOOLCHAIN.md): refuse that.
grep -Eq 'test result: ok\. [1-9][0-9]* passed' "$log" || { echo "no browser test ran" >&2; exit 1; }

step "the wasm-pack package (release) that the app and the npm package import"
bash scripts/build_wasm.sh

step "the threaded wasm package (build_wasm.sh --threads: pinned nightly, atomics, build-std)"
bash scripts/build_wasm.sh --threads

step "the wasm's size budget (scripts/wasm_size.sh: raw, gzip, brotli)"
bash scripts/wasm_size.sh

step "the npm package: pack, install the tarball, Node pipeline, tsc, Vite example in Chromium"
bash scripts/npm_test.sh

step "the browser app: end to end in headless Chromium, with WebGPU and without"
bash scripts/www_test.sh
