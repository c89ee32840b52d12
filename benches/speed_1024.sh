#!/usr/bin/env bash
# Issue 14's measurement: one panorama at 1024×512 with FastDepth and the full solver schedule,
# in the same run on the same machine, through every way rpg360 runs on the CPU:
#   native `rpg360 run` (rayon on every core), the page cross-origin isolated (the threaded wasm),
#   the page without isolation (the single-threaded wasm), and Node (the single-threaded wasm).
# Prints a table of wall time, model time per face and solve time (prepare + levels), each with
# its ratio to native. The paths take turns: each of the RUNS rounds runs all four once, and the
# ratios are per round (their median and range), so the VM's drifting speed hits both sides of
# a ratio alike. A measurement, not a test; needs the site (scripts/www_build.sh) and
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

# Round by round: in each round every path runs once, back to back, so that a drift of the VM's
# speed (it wanders by up to 1.6× between phases) hits all four paths of a round alike. The table
# gives each path's median over the rounds and the median of its per-round ratios to native.
: > "$work/rounds"
for i in $(seq "$runs"); do
  "$bin" run --image "$work/pano.png" --model-id fastdepth --backend cpu --working-width 1024 --views 1 --out "$work/native$i" >/dev/null 2>&1
  python3 - "$work/native$i" > "$work/native_row" <<'PY'
import json, sys
r = json.load(open(sys.argv[1] + '/run.json')); l = json.load(open(sys.argv[1] + '/loss.json'))
solve = l['prepare_seconds'] + sum(x['seconds'] for x in l['levels'])
print(json.dumps({'wall': r['total_seconds'], 'inference': r['inference_seconds'], 'native_solve': solve}))
PY
  node benches/page_speed.mjs --url "$iso_url" --image "$work/pano.png" --model "$model" --runs 1 --label threads > "$work/page_threads"
  node benches/page_speed.mjs --url "$plain_url" --image "$work/pano.png" --model "$model" --runs 1 --label single > "$work/page_single"
  node benches/wasm_node.mjs --pkg target/wasm-pkg --image "$work/pano.png" --runs 1 --label node > "$work/node"
  printf '%s\t%s\t%s\t%s\n' "$(cat "$work/native_row")" "$(sed -n 's/^RESULT //p' "$work/page_threads")" \
    "$(sed -n 's/^RESULT //p' "$work/page_single")" "$(sed -n 's/^RESULT //p' "$work/node")" >> "$work/rounds"
  echo "round $i of $runs done" >&2
done

python3 - "$work/rounds" "$runs" "$(nproc)" <<'PY'
import json, statistics, sys
rounds = [[json.loads(c) for c in line.rstrip('\n').split('\t')] for line in open(sys.argv[1])]
runs, cores = sys.argv[2], sys.argv[3]
def solve(r):  # native: prepare + levels; wasm: prepare + align + solve (the solver's share)
    return r['native_solve'] if 'native_solve' in r else r.get('prepare', 0) + r.get('align', 0) + r.get('solve', 0)
med = statistics.median
names = [
    'native `rpg360 run` (rayon, %s threads)' % cores,
    'page, cross-origin isolated (threaded wasm, %d threads)' % rounds[0][1]['threads'],
    'page, not isolated (single-threaded wasm)',
    'Node (single-threaded wasm)',
]
print(f'1024×512, FastDepth (6 faces of 256², one cubemap: views 1 on every path), full schedule; {runs} rounds of all four paths; {cores} cores')
print('Times: median over the rounds; × native: median of the per-round ratios (the range in brackets)\n')
print('| path | total s | × native | model ms / face | × native | solve s | × native |')
print('|---|---|---|---|---|---|---|')
def ratio(k, f):
    r = [f(row[k]) / f(row[0]) for row in rounds]
    return f'{med(r):.2f}' + (f' [{min(r):.2f}–{max(r):.2f}]' if len(r) > 1 else '')
for k, name in enumerate(names):
    wall, inf, sol = (med(f(row[k]) for row in rounds) for f in (lambda r: r['wall'], lambda r: r['inference'], solve))
    print(f"| {name} | {wall:.2f} | {ratio(k, lambda r: r['wall'])} | {inf / 6 * 1000:.0f} | "
          f"{ratio(k, lambda r: r['inference'])} | {sol:.2f} | {ratio(k, solve)} |")
print('\nStages of the wasm paths (median s; what a path spends outside the model and the solver shows here):')
for k, label in ((1, 'page threads'), (2, 'page single'), (3, 'Node')):
    keys = [key for key, v in rounds[0][k].items() if isinstance(v, (int, float)) and key not in ('threads', 'runs', 'wasm_bytes')]
    print(f'- {label}: ' + ', '.join(f'{key} {med(row[k][key] for row in rounds):.2f}' for key in keys))
PY
