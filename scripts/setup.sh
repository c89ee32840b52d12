#!/usr/bin/env bash
# Installs what building and testing rpg360 needs on a fresh Debian machine. Idempotent: each
# step is skipped when what it installs is already there, so warm runs take seconds.
set -euo pipefail

# shellcheck source=tool_versions.sh
source "$(dirname "$0")/tool_versions.sh"

log() { printf '[setup] %s\n' "$*" >&2; }

need_apt=()
command -v node >/dev/null 2>&1 || need_apt+=(nodejs)
command -v npm >/dev/null 2>&1 || need_apt+=(npm)
command -v tar >/dev/null 2>&1 || need_apt+=(tar)
command -v cc >/dev/null 2>&1 || need_apt+=(build-essential)
# tests/e2e/modules.mjs reads the tour zip (with and without ZIP64) back with Python's zipfile.
command -v python3 >/dev/null 2>&1 || need_apt+=(python3)
# Software Vulkan (lavapipe) for the native GPU-solver tests; Chromium + chromedriver for the
# browser tests (WebGPU through SwiftShader, which ships inside Chromium).
[ -e /usr/share/vulkan/icd.d/lvp_icd.x86_64.json ] || [ -n "$(ls /usr/share/vulkan/icd.d/lvp_icd* 2>/dev/null)" ] || need_apt+=(mesa-vulkan-drivers libvulkan1)
command -v chromium >/dev/null 2>&1 || need_apt+=(chromium)
command -v chromedriver >/dev/null 2>&1 || need_apt+=(chromium-driver)
if [ ${#need_apt[@]} -gt 0 ]; then
  log "apt-get install ${need_apt[*]}"
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_apt[@]}"
fi

rustup component list --installed 2>/dev/null | grep -q '^rustfmt' || rustup component add rustfmt
rustup component list --installed 2>/dev/null | grep -q '^clippy' || rustup component add clippy
rustup target list --installed | grep -q '^wasm32-unknown-unknown$' || rustup target add wasm32-unknown-unknown

have_wb=$(wasm-bindgen --version 2>/dev/null | awk '{print $2}' || true)
if [ "$have_wb" != "$WASM_BINDGEN_VERSION" ] || ! command -v wasm-bindgen-test-runner >/dev/null 2>&1; then
  log "cargo install wasm-bindgen-cli $WASM_BINDGEN_VERSION (a few minutes, once)"
  # Not --locked: the registry mirror lacks a pinned transitive version (shared/TOOLCHAIN.md).
  cargo install wasm-bindgen-cli --version "$WASM_BINDGEN_VERSION"
fi
if ! command -v wasm-pack >/dev/null 2>&1; then
  log "cargo install wasm-pack (about 2.5 minutes, once)"
  cargo install wasm-pack --locked
fi
binaryen=${BINARYEN_BIN%/node_modules/.bin}
if [ ! -x "$BINARYEN_BIN/wasm-opt" ]; then
  log "npm install binaryen@$BINARYEN_VERSION into $binaryen (wasm-opt)"
  mkdir -p "$binaryen"
  (cd "$binaryen" && echo '{"private":true}' >package.json &&
    npm install --no-audit --no-fund --loglevel=error "binaryen@$BINARYEN_VERSION" >&2)
fi
log "ready: $(rustc --version), wasm-bindgen $(wasm-bindgen --version | awk '{print $2}'), wasm-opt $("$BINARYEN_BIN/wasm-opt" --version | awk '{print $3}'), node $(node --version)"
