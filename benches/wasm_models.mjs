// Issue 13's wasm measurement: each model family at full size (scripts/models/make_models.py full,
// random weights) through the built wasm package (target/wasm-pkg), in Node and in headless
// Chromium: the model's load time and ms per face at the model's native input. The pipeline is
// estimateDepth itself (CPU path, naive merge), timed from its progress reports and cancelled after
// `--faces` faces, so one face of a 10 s model does not cost six. Each family runs in a process of
// its own (Node: a child process; Chromium: a fresh browser), so that peak memory is its own:
// Node's maxRSS, and in both the wasm linear memory's size at the end (it never shrinks, so it is
// the wasm heap's peak).
//   node benches/wasm_models.mjs [--runtime node|chromium|both] [--faces N] [--dir DIR] [--pkg DIR]
// $RPG360_FULL_MODELS_DIR or ~/.cache/rpg360/models/full holds the exports; a missing one is
// skipped with a message. Prints a line per family and runtime and a final "RESULT" JSON line.
import fs from 'node:fs';
import http from 'node:http';
import os from 'node:os';
import path from 'node:path';
import { spawnSync } from 'node:child_process';
import { createRequire } from 'node:module';
import { fileURLToPath, pathToFileURL } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const repo = path.resolve(here, '..');
const args = process.argv.slice(2);
const opt = (name, dflt) => {
  const i = args.indexOf(name);
  return i >= 0 ? args[i + 1] : dflt;
};
const pkg = path.resolve(opt('--pkg', path.join(repo, 'target/wasm-pkg')));
const dir = path.resolve(opt('--dir', process.env.RPG360_FULL_MODELS_DIR ?? path.join(os.homedir(), '.cache/rpg360/models/full')));
const faces = Number(opt('--faces', '1'));
const runtime = opt('--runtime', 'both');
const image = path.join(repo, 'tests/assets/panoramas/da2_b0.png');

// (file, face size giving the model's native input, facts). Faces of 518 give DAv2 its 518²
// (multiple of 14), 256 MiDaS its fixed 256², 616 Metric3D-like its fixed 616×1064 (padded).
const FAMILIES = [
  { name: 'Depth Anything V2 Small', file: 'depth-anything-v2.onnx', faceSize: 518 },
  { name: 'MiDaS v2.1 Small', file: 'midas-v21-small.onnx', faceSize: 256 },
  { name: 'Metric3D-like (ViT-S)', file: 'metric3d-like.onnx', faceSize: 616 },
];

/** The measurement, as a function that runs in Node or (serialised) in the page. */
async function measure(raw, pano, model, faceSize, faces) {
  const marks = [];
  const t0 = performance.now();
  let loadStart = null;
  let loaded = null;
  let cancelled = false;
  const onProgress = (stage, done) => {
    const t = performance.now() - t0;
    if (stage === 'model' && loadStart === null) loadStart = t;
    if (stage === 'split' && loaded === null) loaded = t;
    if (stage === 'inference') {
      marks.push([done, t]);
      if (done >= faces) { cancelled = true; return false; }
    }
    return true;
  };
  // Random weights: any depth is "valid", the merge is not judged.
  const options = { backend: 'cpu', method: 'naive', faceSize, params: { minDepthM: 1e-9, maxDepthM: 1e9 } };
  let error = null;
  try {
    const out = await raw.estimateDepth(pano, model, options, onProgress);
    out.free?.();
  } catch (e) {
    if (!(cancelled && e.code === 'CANCELLED')) error = `${e.code ?? ''} ${e.message}`;
  }
  const first = marks.find(([d]) => d === 0)?.[1] ?? loaded;
  const last = marks.filter(([d]) => d > 0).pop();
  return {
    error,
    loadMs: loaded != null && loadStart != null ? loaded - loadStart : null,
    msPerFace: last && first != null ? (last[1] - first) / last[0] : null,
    faces: last?.[0] ?? 0,
  };
}

// ---- child: one family in Node
if (args.includes('--child')) {
  const fam = FAMILIES[Number(opt('--child'))];
  const raw = await import(pathToFileURL(path.join(pkg, 'rpg360.js')).href);
  const wasm = await raw.default({ module_or_path: fs.readFileSync(path.join(pkg, 'rpg360_bg.wasm')) });
  const pano = new Uint8Array(fs.readFileSync(image));
  const model = new Uint8Array(fs.readFileSync(path.join(dir, fam.file)));
  const r = await measure(raw, pano, model, fam.faceSize, faces);
  r.wasmMemoryMiB = wasm.memory.buffer.byteLength / 2 ** 20;
  r.maxRssMiB = process.resourceUsage().maxRSS / 1024;
  console.log('CHILD ' + JSON.stringify(r));
  process.exit(0);
}

async function inChromium(fam) {
  const require = createRequire(path.join(repo, 'tests/e2e/package.json'));
  const { chromium } = require('playwright-core');
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
    args: ['--headless=new', '--no-sandbox', '--disable-dev-shm-usage'],
  });
  let server = null;
  try {
    const page = await browser.newPage();
    // A renderer crash (out of memory) closes the page: say so instead of a bare "closed" error.
    let crashed = false;
    page.on('crash', () => { crashed = true; });
    page.on('console', (m) => { if (m.type() === 'error') console.error(`[page] ${m.text()}`); });
    const files = {
      '/': ['text/html', Buffer.from('<!doctype html><title>rpg360 wasm models bench</title>')],
      '/pkg/rpg360.js': ['text/javascript', fs.readFileSync(path.join(pkg, 'rpg360.js'))],
      '/pkg/rpg360_bg.wasm': ['application/wasm', fs.readFileSync(path.join(pkg, 'rpg360_bg.wasm'))],
      '/pano.png': ['image/png', fs.readFileSync(image)],
      '/model.onnx': ['application/octet-stream', fs.readFileSync(path.join(dir, fam.file))],
    };
    // A local HTTP server, not page.route: a fulfilled 100 MB body overflows the DevTools pipe
    // (Chromium: "Too large read data is pending", and the page is detached).
    server = http.createServer((req, res) => {
      const f = files[new URL(req.url, 'http://localhost').pathname];
      if (!f) { res.writeHead(404).end(); return; }
      res.writeHead(200, { 'content-type': f[0], 'content-length': f[1].length }).end(f[1]);
    });
    await new Promise((ok) => server.listen(0, '127.0.0.1', ok));
    await page.goto(`http://127.0.0.1:${server.address().port}/`);
    return await page.evaluate(async ({ src, faceSize, faces }) => {
      const raw = await import('/pkg/rpg360.js');
      const wasm = await raw.default({ module_or_path: '/pkg/rpg360_bg.wasm' });
      const bytes = async (u) => new Uint8Array(await (await fetch(u)).arrayBuffer());
      const measureInPage = new Function(`return (${src})`)();
      const r = await measureInPage(raw, await bytes('/pano.png'), await bytes('/model.onnx'), faceSize, faces);
      r.wasmMemoryMiB = wasm.memory.buffer.byteLength / 2 ** 20;
      return r;
    }, { src: measure.toString(), faceSize: fam.faceSize, faces }).catch((e) => ({ error: crashed ? 'the page crashed (renderer killed)' : e.message }));
  } finally {
    server?.close();
    await browser.close();
  }
}

const runtimes = runtime === 'both' ? ['node', 'chromium'] : [runtime];
const results = [];
const only = opt('--only', null); // a family index, to rerun one
for (const [i, fam] of FAMILIES.entries()) {
  if (only !== null && Number(only) !== i) continue;
  if (!fs.existsSync(path.join(dir, fam.file))) {
    console.log(`${fam.name}: ${path.join(dir, fam.file)} missing (scripts/models/make_models.py full), skipped`);
    continue;
  }
  for (const rt of runtimes) {
    let r;
    if (rt === 'node') {
      const child = spawnSync(process.execPath, [fileURLToPath(import.meta.url), '--child', String(i), '--pkg', pkg, '--dir', dir, '--faces', String(faces)], { encoding: 'utf8', maxBuffer: 1 << 24 });
      const line = child.stdout.split('\n').find((l) => l.startsWith('CHILD '));
      r = line ? JSON.parse(line.slice(6)) : { error: `child exited ${child.status}: ${child.stderr.slice(-400)}` };
    } else {
      r = await inChromium(fam);
    }
    const row = { family: fam.name, runtime: rt, faceSize: fam.faceSize, ...r };
    results.push(row);
    console.log(`${fam.name} (${rt}, faces ${fam.faceSize}): ` + (r.error ? `ERROR ${r.error}` :
      `load ${r.loadMs?.toFixed(0)} ms, ${r.msPerFace?.toFixed(0)} ms per face (${r.faces} face${r.faces === 1 ? '' : 's'}), wasm memory ${r.wasmMemoryMiB.toFixed(0)} MiB` +
      (r.maxRssMiB ? `, peak RSS ${r.maxRssMiB.toFixed(0)} MiB` : '')));
  }
}
console.log('RESULT ' + JSON.stringify(results));
