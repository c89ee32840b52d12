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

# Clippy lints rpg360 inside the test builds, not in check builds of their own: cargo clippy's
# own mechanism (clippy-driver as RUSTC_WORKSPACE_WRAPPER, its flags in CLIPPY_ARGS), with cargo
# test instead of cargo check. Dependencies (tract, wgpu) are then compiled once per target instead
# of twice, which saved about 9 minutes of a cold run; the lints are the same, on the same targets
# (--all-targets), with -D warnings. `linted` runs every cargo command below that compiles rpg360,
# so that none of them rebuilds it without the wrapper.
clippy_driver="$(rustc --print sysroot)/bin/clippy-driver"
linted() {
  CLIPPY_ARGS="-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__" RUSTC_WORKSPACE_WRAPPER="$clippy_driver" cargo "$@"
}

step "clippy's lints reach the build (a probe crate with one lint must fail)"
# If clippy-driver ever stopped reading CLIPPY_ARGS this way, the lint steps below would pass
# without linting: refuse that.
probe=$(mktemp -d)
mkdir -p "$probe/src"
printf '[package]\nname = "lint_probe"\nversion = "0.0.0"\nedition = "2021"\n[workspace]\n' >"$probe/Cargo.toml"
printf 'pub fn empty(v: &[u8]) -> bool {\n    v.len() == 0\n}\n' >"$probe/src/lib.rs"
if (cd "$probe" && linted build --quiet --target-dir "$probe/target" 2>"$probe/log"); then
  echo "clippy's len_zero lint did not fail the probe build: the lint steps would lint nothing" >&2
  exit 1
fi
grep -q 'len_zero' "$probe/log" || { cat "$probe/log" >&2; echo "the probe failed, but not on clippy's lint" >&2; exit 1; }
rm -rf "$probe"

step "clippy (native) in the native test build: cargo test --all-targets --no-run"
linted test --locked --all-targets --no-run

step "clippy (wasm32-unknown-unknown) in the wasm32 test build"
linted test --locked --all-targets --no-run --target wasm32-unknown-unknown

step "fetch and verify the default model (scripts/fetch_model.sh; rpg360 setup is tested natively)"
bash scripts/fetch_model.sh fastdepth >/dev/null

# lavapipe and headless Chromium write nothing there, but complain when it is unset.
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"

step "native tests (the GPU solver on lavapipe: a missing adapter fails instead of skipping)"
RPG360_REQUIRE_GPU=1 linted test --locked

step "wasm-bindgen tests in headless Node (CPU path)"
CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUNNER=wasm-bindgen-test-runner \
  linted test --locked --target wasm32-unknown-unknown --test web_node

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
  linted test --locked --target wasm32-unknown-unknown --test web_browser 2>&1 | tee "$log"
# Without the browser switch the runner runs 0 tests and exits 0 (TOOLCHAIN.md): refuse that.
grep -Eq 'test result: ok\. [1-9][0-9]* passed' "$log" || { echo "no browser test ran" >&2; exit 1; }

# The two packages build side by side: each ends in a fat-LTO link with one codegen unit and a
# wasm-opt run, both single-threaded, which left one of the two cores idle for minutes when they
# ran one after the other. They share nothing (own target directories and outputs; the wasm-opt
# cache is written atomically under distinct keys). The threaded build's log follows the plain one.
step "the wasm-pack packages that the app and the npm package import: release and threaded (pinned nightly, atomics, build-std), side by side"
threads_log=$(mktemp)
bash scripts/build_wasm.sh --threads >"$threads_log" 2>&1 &
threads_pid=$!
plain_rc=0
bash scripts/build_wasm.sh || plain_rc=$?
threads_rc=0
wait "$threads_pid" || threads_rc=$?
sed 's/^/[threads] /' "$threads_log" >&2
[ "$plain_rc" = 0 ] || { echo "the release wasm build failed (rc $plain_rc)" >&2; exit 1; }
[ "$threads_rc" = 0 ] || { echo "the threaded wasm build failed (rc $threads_rc)" >&2; exit 1; }

step "the wasm's size budget (scripts/wasm_size.sh: raw, gzip, brotli)"
bash scripts/wasm_size.sh

step "the npm package: pack, install the tarball, Node pipeline, tsc, Vite example in Chromium"
bash scripts/npm_test.sh

step "the browser app: end to end in headless Chromium, with WebGPU and without"
bash scripts/www_test.sh
