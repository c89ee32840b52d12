#!/usr/bin/env bash
# The wasm size budget, checked on the package the app and the npm package ship
# (target/wasm-pkg/rpg360_bg.wasm from scripts/build_wasm.sh): prints the raw, gzip (-9) and
# brotli (q11) sizes, and fails when the raw size is over the budget, so that it cannot creep back.
#   bash scripts/wasm_size.sh [WASM]        RPG360_WASM_BUDGET_BYTES (default 8000000 = 8 MB)
set -euo pipefail
cd "$(dirname "$0")/.."
wasm=${1:-target/wasm-pkg/rpg360_bg.wasm}
budget=${RPG360_WASM_BUDGET_BYTES:-8000000}
[ -f "$wasm" ] || { echo "wasm_size: $wasm does not exist (run scripts/build_wasm.sh)" >&2; exit 1; }
node -e '
  const fs = require("fs"), zlib = require("zlib");
  const [file, budget] = [process.argv[1], Number(process.argv[2])];
  const raw = fs.readFileSync(file);
  const gz = zlib.gzipSync(raw, { level: 9 }).length;
  const br = zlib.brotliCompressSync(raw, { params: { [zlib.constants.BROTLI_PARAM_QUALITY]: 11, [zlib.constants.BROTLI_PARAM_SIZE_HINT]: raw.length } }).length;
  const mb = (n) => (n / 1e6).toFixed(2) + " MB";
  console.log(`wasm_size: ${file}: raw ${raw.length} B (${mb(raw.length)}), gzip ${gz} B (${mb(gz)}), brotli ${br} B (${mb(br)}); budget ${mb(budget)} raw`);
  if (!WebAssembly.validate(raw)) { console.error("wasm_size: the module does not validate"); process.exit(1); }
  if (raw.length > budget) {
    console.error(`wasm_size: ${mb(raw.length)} is over the ${mb(budget)} budget (issue 11); find what grew before raising it`);
    process.exit(1);
  }
' "$wasm" "$budget"
