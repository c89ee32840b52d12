#!/usr/bin/env bash
# Every test of rpg360: formatting, clippy (native and wasm32), native tests, and the
# wasm-bindgen tests of the JS API in headless Node. Sets itself up first (scripts/setup.sh).
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/setup.sh

step() { printf '\n==> %s\n' "$*" >&2; }

step "cargo fmt --check"
cargo fmt --check

step "clippy (native)"
cargo clippy --locked --all-targets -- -D warnings

step "clippy (wasm32-unknown-unknown)"
cargo clippy --locked --all-targets --target wasm32-unknown-unknown -- -D warnings

step "fetch and verify the default model (rpg360 setup)"
cargo run --locked --quiet -- setup

step "native tests"
cargo test --locked

step "wasm-bindgen tests in headless Node"
CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUNNER=wasm-bindgen-test-runner \
  cargo test --locked --target wasm32-unknown-unknown --test web_node
