// Bench of the built wasm package (target/wasm-pkg, scripts/build_wasm.sh) in Node: the full
// pipeline (decode, FastDepth on six faces, prepare, align, solve) on the CPU path, repeated, with
// the median of each stage. Used to compare release profiles (opt-level, LTO, wasm-opt): the issue's
// rule is that a leaner wasm may not be more than 5 % slower at inference or solve.
//   node benches/wasm_node.mjs [--pkg DIR] [--image PNG] [--width W] [--working-width W] [--face-size F] [--runs N] [--label TEXT]
// --width W refuses a panorama over W×W/2 pixels (maxPixels); --working-width W resizes it to
// W wide first (the page's "working width"); --face-size F sets the cube faces' size (default: the
// working width / 4). A small working width with --face-size 256 makes a run mostly inference.
// Prints one line per run and a final "RESULT" line (JSON) with the medians in seconds.
import fs from 'node:fs';
import path from 'node:path';
import os from 'node:os';
import { pathToFileURL } from 'node:url';

const args = process.argv.slice(2);
const opt = (name, dflt) => {
  const i = args.indexOf(name);
  return i >= 0 ? args[i + 1] : dflt;
};
const pkg = path.resolve(opt('--pkg', 'target/wasm-pkg'));
const image = path.resolve(opt('--image', 'tests/assets/panoramas/da2_b0.png'));
const runs = Number(opt('--runs', '3'));
const label = opt('--label', path.basename(pkg));
const modelDir = process.env.RPG360_MODEL_DIR ?? path.join(process.env.XDG_CACHE_HOME ?? path.join(os.homedir(), '.cache'), 'rpg360', 'models');
const modelPath = path.join(modelDir, 'fastdepth.onnx');
if (!fs.existsSync(modelPath)) {
  console.error(`${modelPath} missing: run scripts/fetch_model.sh first`);
  process.exit(2);
}

const wasmPath = path.join(pkg, 'rpg360_bg.wasm');
const raw = await import(pathToFileURL(path.join(pkg, 'rpg360.js')).href);
const t0 = performance.now();
await raw.default({ module_or_path: fs.readFileSync(wasmPath) });
const initS = (performance.now() - t0) / 1000;

const pano = new Uint8Array(fs.readFileSync(image));
const model = new Uint8Array(fs.readFileSync(modelPath));
const width = opt('--width', null);
// One cubemap unless --views says otherwise (issue 14's figures are for the paper's cubemap).
const options = { backend: 'cpu', method: 'rpg360', views: Number(opt('--views', '1')) };
if (width) options.maxPixels = Number(width) * Number(width) / 2;
const workingWidth = opt('--working-width', null);
if (workingWidth) options.workingWidth = Number(workingWidth);
const faceSize = opt('--face-size', null);
if (faceSize) options.faceSize = Number(faceSize);

const stages = {};
for (let i = 0; i < runs; i++) {
  const t = performance.now();
  const out = await raw.estimateDepth(pano, model, options, null);
  const total = (performance.now() - t) / 1000;
  const timings = out.timings();
  const row = { ...Object.fromEntries(timings instanceof Map ? timings : Object.entries(timings)), wall: total };
  for (const [k, v] of Object.entries(row)) (stages[k] ??= []).push(v);
  console.log(`run ${i + 1}/${runs}: ${out.width}×${out.height} ` + Object.entries(row).map(([k, v]) => `${k} ${v.toFixed(3)}`).join(' '));
  out.free?.();
}
const median = (xs) => [...xs].sort((a, b) => a - b)[Math.floor(xs.length / 2)];
const result = { label, wasm_bytes: fs.statSync(wasmPath).size, init_s: initS, runs };
for (const [k, v] of Object.entries(stages)) result[k] = Number(median(v).toFixed(4));
console.log('RESULT ' + JSON.stringify(result));
