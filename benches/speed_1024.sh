#!/usr/bin/env bash
# Issue 14's measurement: one panorama at 1024×512 with FastDepth and the full solver schedule,
# in the same run on the same machine, through every way rpg360 runs on the CPU:
#   native `rpg360 run` (rayon on every core), the page cross-origin isolated (the threaded wasm),
#   the page without isolation (the single-threaded wasm), and Node (the single-threaded wasm).
# Prints a table of wall time, model time per face and solve time (prepare + levels), each with
# its ratio to native. A measurement, not a test; needs the site (scripts/www_build.sh) and
# Chromium + playwright-core (scripts/www_test.sh installs them).
#   [RUNS=3] [IMAGE=tests/assets/panoramas/da2_a0.png] bash benches/speed_1024.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/rpg360/target}"
runs=${RUNS:-3}
src=${IMAGE:-tests/assets/panoramas/da2_a0.png}
work=$(mktemp -d)
servers=()
trap 'kill "${servers[@]}" 2>/dev/null || true; rm -rf "$work"' EXIT
cargo build --release --quiet --bin rpg360
bin="$CARGO_TARGET_DIR/release/rpg360"
"$bin" setup --model-id fastdepth >/dev/null
model=${RPG360_MODEL_DIR:-$HOME/.cache/rpg360/models}/fastdepth.onnx
[ -f target/www-site/index.html ] || bash scripts/www_build.sh
# The panorama at exactly 1024×512, so that every path works on the same pixels.
node --input-type=module -e '
  const png = await import(process.argv[1]); const fs = await import("node:fs");
  const s = png.decode(fs.readFileSync(process.argv[2]));
  fs.writeFileSync(process.argv[3], png.encode(1024, 512, 3, png.resize(s, 1024, 512).data));
' "$(pwd)/tests/e2e/png.mjs" "$src" "$work/pano.png"

# Two servers of the same site: cross-origin isolated (threads) and without isolation.
node scripts/www_server.mjs target/www-site --port 0 > "$work/iso.log" 2>&1 &
servers+=($!)
node scripts/www_server.mjs target/www-site --port 0 --no-isolation > "$work/plain.log" 2>&1 &
servers+=($!)
url_of() {
  for _ in $(seq 100); do u=$(sed -n 's/^rpg360 app: //p' "$1"); [ -n "$u" ] && { echo "$u"; return; }; sleep 0.1; done
  echo "the server did not start: $(cat "$1")" >&2; exit 1
}
iso_url=$(url_of "$work/iso.log")
plain_url=$(url_of "$work/plain.log")

median() { sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
# native: total, inference, prepare + levels from run.json / loss.json
: > "$work/native"
for i in $(seq "$runs"); do
  "$bin" run --image "$work/pano.png" --model-id fastdepth --backend cpu --working-width 1024 --views 1 --out "$work/native$i" >/dev/null 2>&1
  python3 - "$work/native$i" >> "$work/native" <<'PY'
import json, sys
r = json.load(open(sys.argv[1] + '/run.json')); l = json.load(open(sys.argv[1] + '/loss.json'))
solve = l['prepare_seconds'] + sum(x['seconds'] for x in l['levels'])
print(r['total_seconds'], r['inference_seconds'], solve)
PY
done
nat_total=$(cut -d' ' -f1 "$work/native" | median)
nat_inf=$(cut -d' ' -f2 "$work/native" | median)
nat_solve=$(cut -d' ' -f3 "$work/native" | median)

result() { sed -n 's/^RESULT //p' "$1"; }
node benches/page_speed.mjs --url "$iso_url" --image "$work/pano.png" --model "$model" --runs "$runs" --label threads > "$work/page_threads" 
node benches/page_speed.mjs --url "$plain_url" --image "$work/pano.png" --model "$model" --runs "$runs" --label single > "$work/page_single"
node benches/wasm_node.mjs --pkg target/wasm-pkg --image "$work/pano.png" --runs "$runs" --label node > "$work/node"

python3 - "$nat_total" "$nat_inf" "$nat_solve" "$(result "$work/page_threads")" "$(result "$work/page_single")" "$(result "$work/node")" "$runs" "$(nproc)" <<'PY'
import json, sys
nt, ni, ns = map(float, sys.argv[1:4])
pt, ps, nd = (json.loads(a) for a in sys.argv[4:7])
runs, cores = sys.argv[7], sys.argv[8]
def solve(r):  # the wasm timings: prepare + align + solve (the solver's share of the run)
    return r.get('prepare', 0) + r.get('align', 0) + r.get('solve', 0)
rows = [
    ('native `rpg360 run` (rayon, %s threads)' % cores, nt, ni, ns),
    ('page, cross-origin isolated (threaded wasm, %d threads)' % pt['threads'], pt['wall'], pt['inference'], solve(pt)),
    ('page, not isolated (single-threaded wasm)', ps['wall'], ps['inference'], solve(ps)),
    ('Node (single-threaded wasm)', nd['wall'], nd['inference'], solve(nd)),
]
print(f'1024×512, FastDepth (6 faces of 256², one cubemap: views 1 on every path), full schedule; median of {runs} runs; {cores} cores\n')
print('| path | total s | × native | model ms / face | × native | solve s | × native |')
print('|---|---|---|---|---|---|---|')
for name, t, inf, s in rows:
    print(f'| {name} | {t:.2f} | {t / nt:.2f} | {inf / 6 * 1000:.0f} | {inf / ni:.2f} | {s:.2f} | {s / ns:.2f} |')
print('\nStages of the wasm paths (median s; what a path spends outside the model and the solver shows here):')
for label, r in (('page threads', pt), ('page single', ps), ('Node', nd)):
    print(f'- {label}: ' + ', '.join(f'{k} {v:.2f}' for k, v in r.items() if isinstance(v, (int, float)) and k not in ('threads', 'runs', 'wasm_bytes')))
PY
