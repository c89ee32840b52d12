// End-to-end test of the browser app in Debian's headless Chromium (playwright-core).
//   node run.mjs --url http://127.0.0.1:PORT/ --site ../../target/www-site [--mode webgpu|cpu|both] [--out DIR]
//                [--gpu-iterations 12,6,3] [--cpu-iterations ''] [--only-main]   (only-main: just time the main run)
// Per mode (webgpu: --enable-unsafe-webgpu; cpu: without it) it loads the page, runs FastDepth on a
// 1024×512 panorama through the file inputs, checks the depth statistics, screenshots every view
// and checks it is not blank, downloads and parses every export, cancels a run, tries bad inputs
// (non-image, non-ONNX, 3:1, huge) and checks the page recovers, runs the sample with the bundled
// (sha256-checked) model, reloads offline (service worker), and asserts that no request left the
// page's origin. Prints the figures (input → result, point-cloud frame time) and writes
// OUT/summary.json. Exits non-zero on the first failed check of a mode.
import fs from 'node:fs';
import path from 'node:path';
import http from 'node:http';
import { chromium } from 'playwright-core';
import { parseArgs } from './args.mjs';
import * as png from './png.mjs';

const args = parseArgs();
const URL_BASE = args.url ?? 'http://127.0.0.1:8360/';
const SITE = path.resolve(args.site ?? '../../target/www-site');
const OUT = path.resolve(args.out ?? 'out');
const MODES = args.mode === 'both' || !args.mode ? ['webgpu', 'cpu'] : [args.mode];
// The same site from a server without COOP/COEP (www_server.mjs --no-isolation): the page must run
// single-threaded and say why (mode "plain", run after the others when this is given).
const PLAIN_URL = args['plain-url'];
if (PLAIN_URL) MODES.push('plain');
const RUN_TIMEOUT = Number(args['run-timeout'] ?? 600) * 1000;
// Solver iterations per level typed into the page, per mode ('' = the method's 300,150,30).
// The WebGPU solver on headless Chromium runs on SwiftShader (a CPU emulation of a GPU), about
// 1 s per iteration at 1024×512, so that mode uses a short schedule by default.
const ITERATIONS = { webgpu: args['gpu-iterations'] ?? '12,6,3', cpu: args['cpu-iterations'] ?? '' };
const CSP = "default-src 'self'; script-src 'self' 'wasm-unsafe-eval'; worker-src 'self' blob:; connect-src 'self'; img-src 'self' blob: data:; style-src 'self'";

fs.mkdirSync(OUT, { recursive: true });

let failures = 0;
let checks = 0;
function check(cond, what, detail = '') {
  checks++;
  if (cond) console.log(`  ok   ${what}`);
  else {
    failures++;
    console.log(`  FAIL ${what}${detail ? `: ${detail}` : ''}`);
    throw new Error(`check failed: ${what}`);
  }
}
const log = (...a) => console.log(...a);

// ------------------------------------------------------------------ inputs
const sample = png.decode(fs.readFileSync(path.join(SITE, 'sample/da2_a0.png')));
const pano1024 = png.encode(1024, 512, 3, png.resize(sample, 1024, 512).data);
const pano512 = png.encode(512, 256, 3, png.resize(sample, 512, 256).data);
const pano3to1 = png.encode(768, 256, 3, png.resize(sample, 768, 256).data);
// A camera-size panorama (6000×3000, the sample upscaled), which the page works on at its working
// resolution and exports at full size.
const camera = png.encode(6000, 3000, 3, png.resize(sample, 6000, 3000).data);
// A decompression bomb: a valid PNG header claiming 20000×10000 (beyond 16384×8192) and almost no
// pixel data. It must be refused from the header, before anything is decoded.
const bomb = (() => {
  const small = png.encode(16, 8, 3, new Uint8Array(16 * 8 * 3));
  return png.withSize(small, 20000, 10000);
})();
const modelBytes = fs.readFileSync(path.join(SITE, 'models/fastdepth.onnx'));
const file = (name, mimeType, buffer) => ({ name, mimeType, buffer: Buffer.from(buffer) });

// ------------------------------------------------------------------ export parsers
function parsePly(buf) {
  const end = buf.indexOf('end_header\n');
  if (end < 0) throw new Error('PLY without end_header');
  const head = buf.toString('latin1', 0, end);
  const lines = head.split('\n');
  if (lines[0] !== 'ply') throw new Error('PLY without the "ply" magic line');
  const format = lines.find((l) => l.startsWith('format '))?.split(' ')[1];
  const sizes = { char: 1, uchar: 1, int8: 1, uint8: 1, short: 2, ushort: 2, int16: 2, uint16: 2, int: 4, uint: 4, int32: 4, uint32: 4, float: 4, float32: 4, double: 8, float64: 8 };
  let vertices = 0, stride = 0, inVertex = false;
  const props = [];
  for (const l of lines) {
    const w = l.trim().split(/\s+/);
    if (w[0] === 'element') { inVertex = w[1] === 'vertex'; if (inVertex) vertices = Number(w[2]); }
    else if (w[0] === 'property' && inVertex) { stride += sizes[w[1]] ?? NaN; props.push(w[2]); }
  }
  const body = buf.length - (end + 'end_header\n'.length);
  let first = null;
  if (format === 'binary_little_endian' && vertices > 0) {
    const o = end + 'end_header\n'.length;
    first = [buf.readFloatLE(o), buf.readFloatLE(o + 4), buf.readFloatLE(o + 8)];
  }
  return { format, vertices, stride, props, body, first };
}

function parseGlb(buf) {
  const magic = buf.toString('latin1', 0, 4);
  const version = buf.readUInt32LE(4);
  const length = buf.readUInt32LE(8);
  const jsonLen = buf.readUInt32LE(12);
  const jsonType = buf.toString('latin1', 16, 20);
  const json = JSON.parse(buf.toString('utf8', 20, 20 + jsonLen));
  let binType = null;
  if (20 + jsonLen + 8 <= buf.length) binType = buf.readUInt32LE(20 + jsonLen + 4);
  return { magic, version, length, jsonType, json, binType };
}

function parseExr(buf) {
  const magic = buf.readUInt32LE(0);
  const attrs = {};
  let p = 8;
  const cstr = () => { const e = buf.indexOf(0, p); const s = buf.toString('latin1', p, e); p = e + 1; return s; };
  while (p < buf.length && buf[p] !== 0) {
    const name = cstr();
    const type = cstr();
    const size = buf.readUInt32LE(p);
    p += 4;
    const v = buf.subarray(p, p + size);
    p += size;
    if (type === 'box2i') attrs[name] = [v.readInt32LE(0), v.readInt32LE(4), v.readInt32LE(8), v.readInt32LE(12)];
    else if (type === 'chlist') {
      const chans = [];
      let q = 0;
      while (q < v.length && v[q] !== 0) {
        const e = v.indexOf(0, q);
        chans.push({ name: v.toString('latin1', q, e), pixelType: v.readInt32LE(e + 1) });
        q = e + 1 + 16;
      }
      attrs[name] = chans;
    } else if (type === 'compression') attrs[name] = v[0];
    else attrs[name] = type;
  }
  return { magic, attrs };
}

// ------------------------------------------------------------------ helpers
function httpHead(url, headers = {}) {
  return new Promise((resolve, reject) => {
    http.get(url, { headers }, (res) => {
      let bytes = 0;
      res.on('data', (c) => { bytes += c.length; });
      res.on('end', () => resolve({ status: res.statusCode, headers: res.headers, bytes }));
    }).on('error', reject);
  });
}

async function waitState(page, states, timeout = RUN_TIMEOUT) {
  await page.waitForFunction((s) => s.includes(document.body.dataset.state), states, { timeout, polling: 50 });
  return page.evaluate(() => document.body.dataset.state);
}

/** What to compare with after an action: the last result's run id and the error count. */
const marker = (page) => page.evaluate(() => ({ runId: window.rpg360Result?.runId ?? 0, errors: document.body.dataset.errors ?? '0' }));

/** Waits for a result newer than `mark` (or a new error, which fails). */
async function waitResult(page, mark, timeout = RUN_TIMEOUT) {
  await page.waitForFunction((m) => {
    const s = document.body.dataset.state;
    if (s === 'error' && (document.body.dataset.errors ?? '0') !== m.errors) return true;
    return s === 'done' && window.rpg360Result && window.rpg360Result.runId > m.runId;
  }, mark, { timeout, polling: 50 });
  const state = await page.evaluate(() => document.body.dataset.state);
  if (state !== 'done') {
    const msg = await page.locator('#message').textContent();
    throw new Error(`the page reported an error instead of a result: ${msg}`);
  }
  return page.evaluate(() => window.rpg360Result);
}

const nextFrames = (page) => page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));

async function shot(page, selector, name) {
  const buf = await page.locator(selector).screenshot();
  fs.writeFileSync(path.join(OUT, name), buf);
  return png.decode(buf);
}

function pixelDiff(a, b) {
  if (a.width !== b.width || a.height !== b.height) return Infinity;
  let s = 0;
  for (let i = 0; i < a.data.length; i++) s += Math.abs(a.data[i] - b.data[i]);
  return s / a.data.length;
}

async function badInput(page, what, { pano, model, code }) {
  const prev = await page.evaluate(() => document.body.dataset.errors ?? '0');
  if (model) await page.setInputFiles('#model-input', model);
  await page.setInputFiles('#pano-input', pano);
  await page.waitForFunction((p) => (document.body.dataset.errors ?? '0') !== p && document.body.dataset.state === 'error', prev, { timeout: 120_000, polling: 50 });
  const shown = await page.evaluate(() => {
    const m = document.getElementById('message');
    return { text: m.textContent, code: m.dataset.code, visible: !m.hidden && m.getBoundingClientRect().height > 0 };
  });
  log(`       ${what} → [${shown.code}] ${shown.text}`);
  check(shown.visible && shown.text.length > 15, `${what}: a visible message`, JSON.stringify(shown));
  check(shown.code === code, `${what}: code ${code}`, `got ${shown.code} (before: ${prev})`);
}

// ------------------------------------------------------------------ one mode
/** Drops `name` (PNG bytes) on the page and waits for its result: { res, ms } (input → result). */
async function timedRun(page, name, bytes) {
  const before = await marker(page);
  const t = Date.now();
  await page.setInputFiles('#pano-input', file(name, 'image/png', bytes));
  const res = await waitResult(page, before);
  return { res, ms: Date.now() - t };
}

/** The engine's thread count as the page states it ("… run on N threads" / "… on one thread"). */
async function engineThreads(page) {
  const text = await page.locator('#engine').textContent();
  const m = /run on (\d+) threads/.exec(text);
  return { text, threads: m ? Number(m[1]) : /run on one thread/.test(text) ? 1 : NaN, simd: /with SIMD/.test(text) };
}

// ------------------------------------------------------------------ the page without isolation
async function runPlain() {
  log('\n== mode plain: served without COOP/COEP (single-threaded engine), no service worker');
  const figures = { mode: 'plain' };
  const browser = await chromium.launch({ executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium', headless: true,
    args: ['--headless=new', '--no-sandbox', '--disable-dev-shm-usage', '--disable-background-networking', '--disable-component-update', '--disable-sync', '--no-first-run'] });
  try {
    const context = await browser.newContext({ viewport: { width: 1280, height: 1000 }, serviceWorkers: 'block' });
    const page = await context.newPage();
    const problems = [];
    page.on('pageerror', (e) => problems.push(`pageerror: ${e.message}`));
    page.on('console', (m) => { if (m.type() === 'error') problems.push(`console: ${m.text()}`); });
    const idx = await httpHead(PLAIN_URL);
    check(!idx.headers['cross-origin-embedder-policy'], 'the plain server sends no COEP', JSON.stringify(idx.headers));
    await page.goto(PLAIN_URL);
    await waitState(page, ['idle', 'error'], 120_000);
    check((await page.evaluate(() => document.body.dataset.state)) === 'idle', 'the engine starts without cross-origin isolation');
    check((await page.evaluate(() => globalThis.crossOriginIsolated)) === false, 'the page is not cross-origin isolated');
    const eng = await engineThreads(page);
    log(`       ${eng.text}`);
    check(eng.threads === 1 && /not cross-origin isolated/.test(eng.text) && eng.simd, 'the page says the engine runs on one thread because it is not isolated, with SIMD', eng.text);
    await page.setInputFiles('#model-input', file('fastdepth.onnx', 'application/octet-stream', modelBytes));
    const { res, ms } = await timedRun(page, 'pano1024.png', pano1024);
    figures.inputToResultMs = ms;
    figures.timings = res.timings;
    figures.backend = res.backend;
    figures.depthStats = [res.min, res.median, res.max];
    figures.threads = 1;
    log(`       single-threaded: result ${res.width}×${res.height} in ${figures.inputToResultMs} ms, timings ${JSON.stringify(res.timings)}`);
    check(res.width === 1024 && res.median > 0.3 && res.median < 10 && res.validPixels > 0.9 * 1024 * 512, 'the single-threaded engine gives a good 1024×512 result');
    check(problems.length === 0, 'no page errors or console errors without isolation', problems.join(' | '));
    await context.close();
  } finally {
    await browser.close();
  }
  return figures;
}

async function runMode(mode) {
  if (mode === 'plain') return runPlain();
  log(`\n== mode ${mode}: Chromium ${mode === 'webgpu' ? 'with' : 'without'} --enable-unsafe-webgpu`);
  const dir = path.join(OUT, mode);
  fs.mkdirSync(dir, { recursive: true });
  const figures = { mode };
  const flags = [
    '--headless=new', '--no-sandbox', '--disable-dev-shm-usage',
    '--disable-background-networking', '--disable-component-update', '--disable-sync', '--no-first-run',
    '--enable-unsafe-swiftshader', '--use-angle=swiftshader',
  ];
  if (mode === 'webgpu') flags.push('--enable-unsafe-webgpu');
  const browser = await chromium.launch({ executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium', headless: true, args: flags });
  try {
    const context = await browser.newContext({ acceptDownloads: true, viewport: { width: 1280, height: 1000 }, serviceWorkers: 'allow' });
    const origin = new URL(URL_BASE).origin;
    const requests = [];
    context.on('request', (r) => requests.push({ url: r.url(), t: Date.now() }));
    const page = await context.newPage();
    const problems = [];
    page.on('pageerror', (e) => problems.push(`pageerror: ${e.message}`));
    page.on('console', (m) => { if (m.type() === 'error') problems.push(`console: ${m.text()}`); });
    context.on('weberror', (e) => problems.push(`weberror: ${e.error().message}`));

    // Static server facts.
    const idx = await httpHead(URL_BASE);
    check(idx.headers['content-security-policy'] === CSP, 'the server sends the CSP header', idx.headers['content-security-policy']);
    check(idx.headers['cross-origin-opener-policy'] === 'same-origin' && idx.headers['cross-origin-embedder-policy'] === 'require-corp',
      'the server sends COOP same-origin and COEP require-corp (cross-origin isolation, for threads)', JSON.stringify(idx.headers));
    const wasm = await httpHead(new URL('pkg/rpg360_bg.wasm', URL_BASE).href);
    check(wasm.status === 200 && wasm.headers['content-type'] === 'application/wasm', '.wasm is served as application/wasm', `${wasm.status} ${wasm.headers['content-type']}`);
    // Compressed transfer (precompressed by www_build.sh), still application/wasm so it compiles while streaming.
    for (const enc of ['br', 'gzip']) {
      const r = await httpHead(new URL('pkg/rpg360_bg.wasm', URL_BASE).href, { 'Accept-Encoding': enc });
      check(r.headers['content-encoding'] === enc && r.headers['content-type'] === 'application/wasm' && r.bytes < wasm.bytes,
        `.wasm is served ${enc}-compressed as application/wasm (${r.bytes} of ${wasm.bytes} B)`, JSON.stringify(r.headers));
      figures[`wasmTransfer_${enc}`] = r.bytes;
    }
    figures.wasmBytes = wasm.bytes;
    // The page runs on the npm package's JS core, shipped unchanged in the site's pkg/.
    for (const f of ['core.js', 'index.js']) {
      const shipped = fs.readFileSync(path.join(SITE, 'pkg', f));
      const source = fs.readFileSync(new URL(`../../npm/${f}`, import.meta.url));
      check(shipped.equals(source), `the site serves npm/${f} unchanged as pkg/${f}`);
    }
    const js = await httpHead(new URL('worker.js', URL_BASE).href);
    check(/^text\/javascript/.test(js.headers['content-type']), '.js is served as text/javascript', js.headers['content-type']);

    // ---- load
    const t0 = Date.now();
    await page.goto(URL_BASE);
    await waitState(page, ['idle', 'error'], 120_000);
    figures.loadMs = Date.now() - t0;
    const engine = await page.locator('#engine').textContent();
    log(`       ${engine} (loaded in ${figures.loadMs} ms)`);
    check((await page.evaluate(() => document.body.dataset.state)) === 'idle', 'the engine starts in the worker', engine);
    const hasGpu = await page.evaluate(async () => !!(navigator.gpu && (await navigator.gpu.requestAdapter())));
    figures.webgpuAdapter = hasGpu;
    check(mode === 'webgpu' ? true : !hasGpu, mode === 'cpu' ? 'no WebGPU adapter without the flag' : `WebGPU adapter ${hasGpu ? 'present' : 'absent'}`);
    // Cross-origin isolated: the threaded engine, one thread per core (at most 16).
    const iso = await page.evaluate(() => ({ isolated: globalThis.crossOriginIsolated, cores: navigator.hardwareConcurrency }));
    check(iso.isolated === true, 'the page is cross-origin isolated');
    const eng = await engineThreads(page);
    figures.threads = eng.threads;
    figures.cores = iso.cores;
    const wantThreads = Math.min(16, Math.max(1, iso.cores));
    check(eng.threads === wantThreads && eng.simd, `the page says the engine runs on ${wantThreads} thread(s) (${iso.cores} cores), with SIMD`, eng.text);
    await page.evaluate(() => navigator.serviceWorker.ready); // its install fetches are done before we measure
    const cspMeta = await page.evaluate(() => document.querySelector('meta[http-equiv="Content-Security-Policy"]')?.content);
    check(cspMeta === CSP, 'index.html carries the CSP meta tag');

    // ---- the main run: 1024×512, FastDepth from the file input
    // With an adapter, ask for the WebGPU solver outright (auto may prefer the CPU on a software adapter).
    if (mode === 'webgpu' && hasGpu) await page.selectOption('#backend', 'webgpu');
    figures.iterations = ITERATIONS[mode] || '300,150,30';
    if (ITERATIONS[mode]) await page.fill('#iterations', ITERATIONS[mode]);
    log(`       solver iterations per level: ${figures.iterations}`);
    // ---- a dropped model is described before it runs (issue 13): family, meaning, normals, time
    const modelInfo = async (name, bytes, want) => {
      await page.setInputFiles('#model-input', file(name, 'application/octet-stream', bytes));
      await page.waitForFunction((w) => {
        const el = document.getElementById('model-info');
        return w === null ? /cannot be used/.test(el.textContent) : el.dataset.family === w;
      }, want, { timeout: 60_000 });
      return page.locator('#model-info').textContent();
    };
    // One run of the 512×256 panorama with the model and settings in place.
    const runPano512 = async () => {
      const b = await marker(page);
      await page.setInputFiles('#pano-input', file('pano512.png', 'image/png', pano512));
      return waitResult(page, b);
    };
    // Random weights: only that the run completes with mostly valid, finite depth is judged.
    const checkFixtureRun = (run, label) => check(run.width === 512 && Number.isFinite(run.median) && run.min > 0 && run.validPixels > 0.5 * 512 * 256,
      label, JSON.stringify({ w: run.width, min: run.min, median: run.median, valid: run.validPixels }));
    const dav2 = fs.readFileSync(new URL('../assets/models/depth-anything-v2-tiny.onnx', import.meta.url));
    let described = await modelInfo('dav2.onnx', dav2, 'depth-anything-v2');
    log(`       DAv2 fixture → ${described}`);
    check(/tensor names/.test(described) && /disparity/.test(described) && /No normals/.test(described) && /multiple of 14/.test(described) && /Estimated model time in this page: about/.test(described),
      'a Depth Anything V2 export is recognised by its tensor names, with its meaning, input and an estimated time', described);
    // … and it runs end to end in the page (random weights: only the run is judged)
    const famRun = await runPano512();
    check(famRun.width === 512 && Number.isFinite(famRun.median) && famRun.min > 0, 'the Depth Anything V2 fixture runs end to end in the page', JSON.stringify({ w: famRun.width, min: famRun.min, median: famRun.median }));
    // MiDaS v2.1 Small: recognised by its tensor names too, no facts, runs end to end
    const midas = fs.readFileSync(new URL('../assets/models/midas-v21-small-tiny.onnx', import.meta.url));
    described = await modelInfo('midas.onnx', midas, 'midas-v21-small');
    check(/disparity/.test(described) && /No normals/.test(described) && /Estimated model time/.test(described), 'a MiDaS v2.1 Small export is recognised: disparity, no normals, an estimated time', described);
    checkFixtureRun(await runPano512(), 'the MiDaS v2.1 Small fixture runs end to end in the page');
    const m3d = fs.readFileSync(new URL('../assets/models/metric3d-like-tiny.onnx', import.meta.url));
    described = await modelInfo('m3d.onnx', m3d, 'metric3d-v2');
    check(/metric depth/.test(described) && /also gives surface normals/.test(described) && /fixed 616×1064/.test(described), 'a Metric3D-like export: metric depth with normals, fixed input', described);
    // Its reduced graph is baked at 56×84 (the facts form's fixed input), and random weights give
    // millimetres (the valid depth range widened). A reversed range is refused first.
    // A known model keeps the facts form closed; a user overriding a fact opens it.
    const factsWasOpen = await page.evaluate(() => document.getElementById('facts').open);
    if (!factsWasOpen) await page.click('#facts summary');
    await page.fill('#f-size', '56x84');
    await page.fill('#depth-range', '5,1');
    await badInput(page, 'a valid depth range with min above max', { pano: file('pano512.png', 'image/png', pano512), code: 'BAD_OPTION' });
    await page.fill('#depth-range', '1e-6,1e5');
    checkFixtureRun(await runPano512(), 'the Metric3D-like fixture (depth + normals) runs end to end in the page');
    await page.fill('#f-size', '');
    await page.fill('#depth-range', '');
    if (!factsWasOpen) await page.click('#facts summary');
    described = await modelInfo('junk.onnx', new Uint8Array(4096).fill(7), null);
    check(/not a valid ONNX model/.test(described), 'a file that is not ONNX is said to be unusable before any run', described);
    described = await modelInfo('fastdepth.onnx', modelBytes, 'fastdepth');
    check(/known model/.test(described) && /checksum, verified here/.test(described) && /metric depth/.test(described) && /Estimated model time/.test(described), 'FastDepth is recognised by its checksum', described);
    let before;
    const nReq = requests.length;
    const { res, ms: mainMs } = await timedRun(page, 'pano1024.png', pano1024);
    figures.inputToResultMs = mainMs;
    figures.pageElapsedMs = res.elapsedMs;
    figures.backend = res.backend;
    figures.depthStats = [res.min, res.median, res.max];
    figures.backendReason = res.backendReason;
    figures.timings = res.timings;
    const during = requests.slice(nReq);
    log(`       result ${res.width}×${res.height} in ${figures.inputToResultMs} ms (page: ${res.elapsedMs.toFixed(0)} ms), backend ${res.backend}: ${res.backendReason}`);
    log(`       depth min ${res.min.toFixed(3)} median ${res.median.toFixed(3)} max ${res.max.toFixed(3)} m; timings ${JSON.stringify(res.timings)}`);
    check(during.length === 0, 'no network request at all while processing (model and panorama from files)', during.map((r) => r.url).join(', '));
    check(res.width === 1024 && res.height === 512, 'result is 1024×512');
    check([res.min, res.median, res.max].every(Number.isFinite) && res.min > 0, 'depth statistics are finite and positive');
    check(res.median > 0.3 && res.median < 10, '0.3 m < median depth < 10 m', String(res.median));
    check(res.min <= res.median && res.median <= res.max && res.max < 1000, 'min ≤ median ≤ max < 1000 m');
    check(res.validPixels > 0.9 * 1024 * 512, 'more than 90 % of the pixels have depth', String(res.validPixels));
    check(res.backend === 'cpu' || res.backend === 'webgpu', `backend reported: ${res.backend}`);
    check(typeof res.backendReason === 'string' && res.backendReason.length > 5, 'the page shows why that backend ran', res.backendReason);
    if (mode === 'cpu') check(res.backend === 'cpu', 'without WebGPU the CPU solver ran');
    const info = await page.evaluate(() => document.getElementById('engine').textContent);
    if (mode === 'webgpu' && /WebGPU available/.test(info)) check(res.backend === 'webgpu', 'backendInfo says WebGPU is available, and the WebGPU solver ran');
    if (mode === 'webgpu' && hasGpu) check(res.backend === 'webgpu', 'backend webgpu was asked for and ran', res.backendReason);
    const t = res.timings ?? {};
    check(['decode', 'split', 'inference', 'prepare', 'align', 'solve', 'total'].every((k) => Number.isFinite(t[k]) && t[k] >= 0), 'timings() has every stage');
    const pr = res.progress;
    check(['decode', 'split', 'inference', 'prepare', 'align', 'solve'].every((k) => pr[k]?.calls > 0), 'progress reported for every stage', Object.keys(pr).join(','));
    check(pr.inference.done === 12 && pr.inference.total === 12, 'inference progress counts 12 faces (two cubemaps, the default)', JSON.stringify(pr.inference));
    check(pr.solve.levels.length >= 2 && pr.solve.total > 0, 'solve progress per level with its iteration count', JSON.stringify(pr.solve));
    const want = figures.iterations.split(',').map(Number);
    check(pr.solve.total === want[want.length - 1] && pr.solve.done === pr.solve.total, 'the last level ran its iterations (as set on the page)', JSON.stringify(pr.solve));
    check(res.before && Number.isFinite(res.before.median), 'before-alignment depth (mergedDepthM) is available');
    const bodyText = await page.locator('#backend-ran').textContent();
    check(bodyText.includes(res.backendReason), 'backend and reason are on the page');
    const timingRows = await page.locator('#timings tr').count();
    check(timingRows >= 7, 'timings table shown', String(timingRows));

    await page.screenshot({ path: path.join(OUT, `${mode}-page.png`), fullPage: true });
    if (args['only-main']) { await context.close(); return figures; } // a measurement, not the test

    // ---- views
    const views = {};
    for (const v of ['input', 'depth', 'normals', 'confidence', 'cloud']) {
      await page.click(`#tabs button[data-view="${v}"]`);
      if (v === 'cloud') await page.waitForFunction(() => window.rpg360Viewer?.frames > 0, null, { timeout: 60_000 });
      await nextFrames(page);
      const img = await shot(page, v === 'cloud' ? '#view3d' : '#view2d', `${mode}-${v}.png`);
      const s = png.variety(img);
      views[v] = img;
      check(s.std > 8 && s.colours > 64, `view ${v} is not blank`, `std ${s.std.toFixed(1)}, ${s.colours} colours`);
      if (v === 'depth') {
        const legend = await page.locator('#legend').isVisible();
        const ticks = await page.locator('#legend-ticks').textContent();
        check(legend && / m/.test(ticks), 'depth legend in metres', ticks);
      }
    }
    // look-around view and the depth-coloured cloud
    await page.selectOption('#cam-mode', 'look');
    await nextFrames(page);
    const look = await shot(page, '#view3d', `${mode}-cloud-look.png`);
    check(png.variety(look).std > 8, 'look-around view is not blank');
    check(pixelDiff(look, views.cloud) > 2, 'look-around differs from orbit');
    await page.selectOption('#cloud-colour', 'depth');
    await nextFrames(page);
    const lookDepth = await shot(page, '#view3d', `${mode}-cloud-look-depth.png`);
    check(pixelDiff(look, lookDepth) > 2, 'depth-coloured cloud differs from the photo-coloured one');
    // frame time at ≥ 512k points
    const bench = await page.evaluate(() => window.rpg360Viewer.benchmark(20));
    figures.frame = bench;
    const why = await page.evaluate(() => window.rpg360Viewer.why);
    log(`       point cloud (${bench.renderer}: ${why}): ${bench.points} points, ${bench.msPerFrame.toFixed(1)} ms per frame at ${bench.canvas.join('×')} (20 frames, turning)`);
    if (mode === 'cpu') check(bench.renderer === 'webgl2', 'without WebGPU the point cloud uses WebGL2');
    const softwareGpu = await page.evaluate(async () => {
      const a = navigator.gpu && (await navigator.gpu.requestAdapter());
      if (!a) return null;
      const { softwareAdapter } = await import('./viewer-webgpu.js');
      return softwareAdapter(a);
    });
    if (mode === 'webgpu' && softwareGpu) {
      check(bench.renderer === 'webgl2' && /software rasteriser/.test(why), `a software WebGPU adapter (${softwareGpu}): the visible cloud uses WebGL2 and says why`, why);
    }
    if (mode === 'webgpu' && hasGpu) {
      // Headless SwiftShader cannot present WebGPU to a canvas, so the visible view may be WebGL2;
      // the WebGPU renderer is still drawn and timed offscreen.
      const g = await page.evaluate(() => window.rpg360BenchWebGPU(1));
      figures.frameWebGPUOffscreen = g;
      log(`       point cloud, WebGPU renderer offscreen: ${g.points} points, ${g.msPerFrame.toFixed(1)} ms per frame at ${g.canvas.join('×')} (1 frame after a warm-up)`);
      check(g.renderer === 'webgpu' && g.points >= 512 * 1024 && g.msPerFrame > 0, 'the WebGPU renderer draws ≥ 512k points');
    }
    check(bench.points >= 512 * 1024, 'the point cloud has ≥ 512k points', String(bench.points));
    check(Number.isFinite(bench.msPerFrame) && bench.msPerFrame > 0, 'frame time measured');
    // an idle view draws nothing (redraw only on change)
    const f0 = await page.evaluate(() => window.rpg360Viewer.frames);
    await page.waitForTimeout(300);
    const f1 = await page.evaluate(() => window.rpg360Viewer.frames);
    check(f1 - f0 <= 1, 'an unchanged view is not redrawn', `${f1 - f0} frames in 300 ms`);
    // orbit drag changes the picture
    await page.selectOption('#cam-mode', 'orbit');
    await nextFrames(page);
    const o1 = await shot(page, '#view3d', `${mode}-cloud-orbit-depth.png`);
    const box = await page.locator('#view3d').boundingBox();
    await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
    await page.mouse.down();
    await page.mouse.move(box.x + box.width / 2 + 200, box.y + box.height / 2 + 40, { steps: 5 });
    await page.mouse.up();
    await nextFrames(page);
    const o2 = await shot(page, '#view3d', `${mode}-cloud-orbit-dragged.png`);
    check(pixelDiff(o1, o2) > 2, 'dragging turns the orbit view');
    await page.selectOption('#cloud-colour', 'rgb');
    // before/after alignment toggle on the depth view
    await page.click('#tabs button[data-view="depth"]');
    await nextFrames(page);
    await page.check('#before');
    await nextFrames(page);
    const beforeImg = await shot(page, '#view2d', `${mode}-depth-before.png`);
    check(pixelDiff(beforeImg, views.depth) > 0.5, 'the before-alignment depth view differs from the result', pixelDiff(beforeImg, views.depth).toFixed(2));
    await page.uncheck('#before');

    // ---- exports
    const files = {};
    for (const kind of ['depthPng16', 'depthPng16Full', 'depthExr', 'normalsPng', 'pointsPly', 'sceneGlb', 'viewerDepthPng8', 'viewerDepthPng16']) {
      const [dl] = await Promise.all([page.waitForEvent('download', { timeout: 120_000 }), page.click(`button[data-export="${kind}"]`)]);
      const buf = fs.readFileSync(await dl.path());
      fs.writeFileSync(path.join(dir, dl.suggestedFilename()), buf);
      files[kind] = { name: dl.suggestedFilename(), bytes: buf.length };
      if (kind === 'depthPng16Full') {
        const h = png.header(buf);
        check(h.bitDepth === 16 && h.width === 1024 && h.height === 512, 'PNG16 at the input size: 1024×512 (the input was not downscaled)', JSON.stringify(h));
      } else if (kind === 'depthPng16') {
        const h = png.header(buf);
        check(h.bitDepth === 16 && h.width === 1024 && h.height === 512, 'PNG16: signature, IHDR 16-bit 1024×512', JSON.stringify(h));
        const d = png.decode(buf);
        const vals = Array.from(d.data).filter((x) => x > 0).sort((a, b) => a - b);
        const medMm = vals[Math.floor((vals.length - 1) / 2)];
        check(Math.abs(medMm / 1000 - res.median) < 0.02 * res.median + 0.002, 'PNG16 median (mm) matches the page', `${medMm} mm vs ${res.median} m`);
      } else if (kind === 'depthExr') {
        const e = parseExr(buf);
        check(e.magic === 0x01312f76, 'EXR magic 0x762f3101', e.magic.toString(16));
        const dw = e.attrs.dataWindow;
        check(dw && dw[2] - dw[0] + 1 === 1024 && dw[3] - dw[1] + 1 === 512, 'EXR dataWindow 1024×512', JSON.stringify(dw));
        check(Array.isArray(e.attrs.channels) && e.attrs.channels.length >= 1, 'EXR has channels', JSON.stringify(e.attrs.channels));
      } else if (kind === 'viewerDepthPng8' || kind === 'viewerDepthPng16') {
        const h = png.header(buf);
        const bits = kind === 'viewerDepthPng8' ? 8 : 16;
        check(h.width === 1024 && h.height === 512 && h.bitDepth === bits && h.colourType === 0, `viewer depth PNG: ${bits}-bit grey 1024×512`, JSON.stringify(h));
        check(png.variety(png.decode(buf)).std > 8, 'viewer depth PNG is not blank');
      } else if (kind === 'normalsPng') {
        const h = png.header(buf);
        check(h.width === 1024 && h.height === 512 && h.bitDepth === 8, 'normals PNG: 8-bit 1024×512', JSON.stringify(h));
        check(png.variety(png.decode(buf)).std > 8, 'normals PNG is not blank');
      } else if (kind === 'pointsPly') {
        const p = parsePly(buf);
        check(p.format === 'binary_little_endian' || p.format === 'ascii', 'PLY header', p.format);
        check(p.vertices > 0.9 * 1024 * 512 && p.vertices <= 1024 * 512, 'PLY vertex count ≈ the valid pixels', String(p.vertices));
        if (p.format === 'binary_little_endian') {
          check(p.body === p.vertices * p.stride, 'PLY body size = vertices × stride', `${p.body} vs ${p.vertices}×${p.stride}`);
          check(p.first.every(Number.isFinite), 'PLY first vertex is finite', JSON.stringify(p.first));
        }
      } else if (kind === 'sceneGlb') {
        const g = parseGlb(buf);
        check(g.magic === 'glTF' && g.version === 2 && g.length === buf.length, 'GLB magic glTF, version 2, length', JSON.stringify({ m: g.magic, v: g.version, l: g.length, n: buf.length }));
        check(g.jsonType === 'JSON' && g.json.asset?.version === '2.0' && g.json.meshes?.length > 0, 'GLB JSON chunk with a mesh');
      }
    }
    figures.exports = files;

    // ---- cancel
    before = await marker(page);
    await page.setInputFiles('#pano-input', file('pano1024.png', 'image/png', pano1024));
    await page.waitForFunction(() => [...document.querySelectorAll('#stages li.active')].some((li) => ['prepare', 'align', 'solve'].includes(li.dataset.stage)), null, { timeout: RUN_TIMEOUT, polling: 20 });
    const tCancel = Date.now();
    await page.click('#cancel');
    await page.waitForFunction(() => document.getElementById('message').dataset.code === 'CANCELLED', null, { timeout: 60_000, polling: 20 });
    figures.cancelMs = Date.now() - tCancel;
    check(true, `cancel is honoured (${figures.cancelMs} ms)`);
    const afterCancel = await page.evaluate(() => ({ result: window.rpg360Result, state: document.body.dataset.state, run: !document.getElementById('run').disabled }));
    check(afterCancel.result === null && afterCancel.state === 'idle' && afterCancel.run, 'a cancelled run gives no result and the page is ready again', JSON.stringify({ ...afterCancel, result: !!afterCancel.result }));

    // ---- a camera-size panorama, worked on at the working resolution, exported at full size
    if (mode === 'cpu') {
      await page.selectOption('#working-width', '1024');
      const iterationsBefore = await page.inputValue('#iterations');
      await page.fill('#iterations', '30,15,5'); // the solver's full schedule ran above
      before = await marker(page);
      const tCam = Date.now();
      await page.setInputFiles('#pano-input', file('camera.png', 'image/png', camera));
      const cam = await waitResult(page, before);
      figures.camera6000Ms = Date.now() - tCam;
      check(cam.width === 1024 && cam.inputWidth === 6000 && cam.inputHeight === 3000, `a 6000×3000 panorama runs at the 1024×512 working resolution (${figures.camera6000Ms} ms)`, JSON.stringify({ w: cam.width, iw: cam.inputWidth, ih: cam.inputHeight }));
      const statsText = await page.locator('#stats').textContent();
      check(statsText.includes('6000×3000 input') && statsText.includes('1024×512'), 'the page states the input and the working size', statsText);
      const [dl] = await Promise.all([page.waitForEvent('download', { timeout: 120_000 }), page.click('button[data-export="depthPng16Full"]')]);
      const full = fs.readFileSync(await dl.path());
      const h = png.header(full);
      check(h.width === 6000 && h.height === 3000 && h.bitDepth === 16, 'the full-size depth PNG16 is 6000×3000, 16-bit', JSON.stringify(h));
      await page.selectOption('#working-width', '1536');
      // ---- one cubemap (issue 15; two are the default): six model passes, one result
      await page.selectOption('#views', '1');
      const one = await timedRun(page, 'pano512.png', pano512);
      const inferenceText = await page.locator('#stages li[data-stage="inference"]').textContent();
      check(one.res.width === 512 && inferenceText.includes('6 of 6'), `the page's "Cubemaps: 1" runs the model on 6 faces and gives a result (${one.ms} ms)`, inferenceText);
      figures.views1Ms = one.ms;
      await page.selectOption('#views', '2');
      await page.fill('#iterations', iterationsBefore);
    }

    // ---- bad input; the page keeps working
    await badInput(page, 'a text file as panorama', { pano: file('notes.txt', 'text/plain', Buffer.from('this is not an image\n'.repeat(50))), code: 'BAD_IMAGE' });
    await badInput(page, 'a 3:1 image', { pano: file('wide.png', 'image/png', pano3to1), code: 'BAD_ASPECT' });
    await badInput(page, 'a PNG claiming 20000×10000 (a decompression bomb)', { pano: file('bomb.png', 'image/png', bomb), code: 'TOO_LARGE' });
    if (mode === 'cpu') {
      await page.selectOption('#backend', 'webgpu');
      await badInput(page, 'the WebGPU solver asked for without an adapter', { pano: file('pano512.png', 'image/png', pano512), code: 'GPU_UNAVAILABLE' });
      await page.selectOption('#backend', 'auto');
    }
    await badInput(page, 'a text file as model', {
      model: file('garbage.onnx', 'application/octet-stream', Buffer.from('not an onnx model at all\n'.repeat(100))),
      pano: file('pano512.png', 'image/png', pano512), code: 'BAD_MODEL',
    });
    // The next try arrives by drag and drop: the model and the panorama in one drop.
    before = await marker(page);
    const dt = await page.evaluateHandle(({ model, pano }) => {
      const bytes = (b64) => Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
      const d = new DataTransfer();
      d.items.add(new File([bytes(model)], 'fastdepth.onnx', { type: 'application/octet-stream' }));
      d.items.add(new File([bytes(pano)], 'pano512.png', { type: 'image/png' }));
      return d;
    }, { model: modelBytes.toString('base64'), pano: pano512.toString('base64') });
    await page.dispatchEvent('#drop', 'drop', { dataTransfer: dt });
    const again = await waitResult(page, before);
    check(again.width === 512 && again.median > 0.3 && again.median < 10, 'after the bad inputs the next try (dropped model + panorama, 512×256) works', JSON.stringify({ w: again.width, m: again.median }));
    const modelName = await page.locator('#model-name').textContent();
    check(/fastdepth\.onnx/.test(modelName), 'the dropped .onnx became the model', modelName);
    const msgHidden = await page.locator('#message').isHidden();
    check(msgHidden, 'the error message is cleared by a good run');
    // The same model and panorama once more: the engine reuses the model it compiled (issue 14).
    before = await marker(page);
    await page.setInputFiles('#pano-input', file('pano512.png', 'image/png', pano512));
    const reused = await waitResult(page, before);
    const reusedRow = await page.locator('#timings tr', { hasText: 'model' }).first().textContent();
    check(reused.modelReused && reused.median === again.median && /compiled by the run before/.test(reusedRow),
      'the next run of the same model reuses its compiled model, with the same depth, and the timings say so',
      JSON.stringify({ first: again.modelReused, next: reused.modelReused, medians: [again.median, reused.median], reusedRow }));

    // ---- two runs started at once never mix: the second input cancels the first
    if (mode === 'cpu') {
      before = await marker(page);
      await page.setInputFiles('#pano-input', file('first512.png', 'image/png', pano512));
      await page.setInputFiles('#pano-input', file('second1024.png', 'image/png', pano1024));
      const second = await waitResult(page, before);
      await page.waitForTimeout(1500); // a late result of the first run would land now
      const settled = await page.evaluate(() => ({ w: window.rpg360Result?.width, id: window.rpg360Result?.runId, stats: document.getElementById('stats').textContent }));
      check(second.width === 1024 && settled.w === 1024 && settled.id === second.runId && settled.stats.startsWith('1024×512'),
        'two inputs in a row: only the second one\'s result is shown, and it stays', JSON.stringify({ second: second.width, settled }));
    }

    // ---- the sample with the bundled model (sha256-checked fetch)
    await page.check('input[name=model][value=bundled]');
    before = await marker(page);
    const nReq2 = requests.length;
    const tS = Date.now();
    await page.click('#sample');
    const s = await waitResult(page, before);
    figures.sampleMs = Date.now() - tS;
    const fetched = requests.slice(nReq2).map((r) => new URL(r.url).pathname);
    log(`       sample ${s.width}×${s.height} with the bundled model in ${figures.sampleMs} ms; fetched ${fetched.join(', ')}`);
    check(s.width === 1092 && s.median > 0.3 && s.median < 10, 'sample panorama with the bundled FastDepth');
    check(fetched.includes('/models/fastdepth.onnx') && fetched.includes('/sample/da2_a0.png'), 'the bundled model and the sample are fetched when asked');

    // ---- offline second visit (service worker)
    await page.evaluate(() => navigator.serviceWorker.ready);
    await page.waitForFunction(() => !!navigator.serviceWorker.controller, null, { timeout: 30_000 });
    await context.setOffline(true);
    await page.reload();
    await waitState(page, ['idle', 'error'], 120_000);
    check((await page.evaluate(() => document.body.dataset.state)) === 'idle', 'offline reload: the app and the engine come from the service worker cache');
    const offEng = await engineThreads(page);
    check((await page.evaluate(() => globalThis.crossOriginIsolated)) === true && offEng.threads === wantThreads,
      'offline reload: still cross-origin isolated (the service worker adds COOP/COEP) with the threaded engine from its cache', offEng.text);
    await page.check('input[name=model][value=bundled]');
    await page.selectOption('#method', 'naive'); // the solver ran above; this checks the cached files
    before = await marker(page);
    await page.click('#sample');
    const off = await waitResult(page, before);
    check(off.method === 'naive', 'the method choice reaches the engine', off.method);
    check(off.width === 1092 && off.median > 0.3, 'offline: the sample runs with the cached bundled model');
    await context.setOffline(false);

    // ---- the WebGPU device lost mid-run: the run finishes on the CPU and says so
    if (mode === 'webgpu' && hasGpu) {
      await page.goto(`${URL_BASE}?test-lose-gpu`);
      await waitState(page, ['idle', 'error'], 120_000);
      await page.selectOption('#backend', 'webgpu');
      await page.fill('#iterations', '6,3,2');
      await page.setInputFiles('#model-input', file('fastdepth.onnx', 'application/octet-stream', modelBytes));
      before = await marker(page);
      await page.setInputFiles('#pano-input', file('pano512.png', 'image/png', pano512));
      const lost = await waitResult(page, before);
      const line = await page.locator('#backend-ran').textContent();
      log(`       device destroyed mid-run → ${lost.backend}: ${lost.backendReason}`);
      check(lost.backend === 'cpu' && /failed mid-run/.test(lost.backendReason), 'a WebGPU device destroyed mid-run: the CPU solver finishes the run', JSON.stringify({ b: lost.backend, r: lost.backendReason }));
      check(/GPU stopped during the run/.test(line) && lost.width === 512 && lost.median > 0.3, 'the page says the GPU stopped and the CPU finished, with a good result', line);
    }

    // A run the page must fail: load `query`, drop FastDepth and `pano`, wait for the next error
    // and return the message line { code, text } once the page can run again.
    const failedRun = async (query, name, pano, timeout) => {
      await page.goto(`${URL_BASE}${query}`);
      await waitState(page, ['idle', 'error'], 120_000);
      const prev = await page.evaluate(() => document.body.dataset.errors ?? '0');
      await page.setInputFiles('#model-input', file('fastdepth.onnx', 'application/octet-stream', modelBytes));
      await page.setInputFiles('#pano-input', file(name, 'image/png', pano));
      await page.waitForFunction((p) => (document.body.dataset.errors ?? '0') !== p, prev, { timeout, polling: 20 });
      const message = await page.evaluate(() => ({ code: document.getElementById('message').dataset.code, text: document.getElementById('message').textContent }));
      await page.waitForFunction(() => !document.getElementById('run').disabled, null, { timeout: 120_000 });
      return message;
    };

    // ---- the watchdog: a run that reports nothing for longer than the limit is stopped
    if (mode === 'cpu') {
      const stalled = await failedRun('?watchdog=0.05', 'pano1024.png', pano1024, 120_000);
      log(`       watchdog 0.05 s → [${stalled.code}] ${stalled.text}`);
      check(stalled.code === 'STALLED' && /no progress for 0\.05 s/.test(stalled.text), 'a run with no progress within the watchdog limit fails with STALLED', JSON.stringify(stalled));
      check(true, 'after the watchdog stopped it, the restarted engine is ready again');
    }

    // ---- out of memory: the run says OUT_OF_MEMORY, the worker is re-created, the next run works
    if (mode === 'cpu') {
      const problemsBefore = problems.length;
      const oom = await failedRun('?test-oom', 'pano512.png', pano512, 300_000);
      log(`       a 16384×8192 working size → [${oom.code}] ${oom.text}`);
      check(oom.code === 'OUT_OF_MEMORY' && /could not get \d+ MB more/.test(oom.text), 'a run that cannot fit in wasm memory fails with OUT_OF_MEMORY', JSON.stringify(oom));
      // In the threaded engine the failed allocation may stop a pool thread (a wasm trap in one of
      // its Web Workers, which Chromium reports as an uncaught "unreachable"): that, and only
      // that, is expected here, from the engine that was then terminated.
      const during = problems.splice(problemsBefore);
      check(during.every((p) => /^(pageerror|weberror): (RuntimeError: )?unreachable/.test(p)),
        'the out-of-memory run leaves no error but the stopped thread\'s trap', during.join(' | '));
      before = await marker(page);
      await page.click('#run');
      const again = await waitResult(page, before);
      check(again.width === 512 && again.median > 0.3, 'after OUT_OF_MEMORY the re-created engine runs the same panorama normally', JSON.stringify({ w: again.width, m: again.median }));
    }

    // ---- privacy: every request stayed on the page's origin
    const foreign = requests.filter((r) => {
      if (r.url.startsWith('data:')) return false;
      try { return new URL(r.url).origin !== origin; } catch { return true; }
    });
    check(foreign.length === 0, `no request left ${origin} (${requests.length} requests)`, foreign.map((r) => r.url).join(', '));
    check(problems.length === 0, 'no page errors, CSP violations or console errors', problems.join(' | '));
    figures.requests = requests.length;
    await context.close();
  } finally {
    await browser.close();
  }
  return figures;
}

const summary = { url: URL_BASE, modes: {} };
let ok = true;
for (const mode of MODES) {
  try {
    summary.modes[mode] = await runMode(mode);
  } catch (e) {
    ok = false;
    summary.modes[mode] = { error: e.message };
    console.log(`  ERROR in mode ${mode}: ${e.stack ?? e}`);
  }
}
// The threaded engine (cpu mode, isolated) and the single-threaded one (plain) ran the same
// panorama with the same model and schedule: their results must agree (the solver's sums are in
// chunk order, whatever the thread count).
const [threaded, single] = [summary.modes.cpu, summary.modes.plain];
if (threaded?.depthStats && single?.depthStats) {
  try {
    const rel = Math.max(...threaded.depthStats.map((x, k) => Math.abs(x - single.depthStats[k]) / Math.abs(single.depthStats[k])));
    check(rel < 1e-5, `threaded (${threaded.threads} threads) and single-threaded engines give the same depth (min, median, max within ${rel.toExponential(1)})`,
      JSON.stringify({ threaded: threaded.depthStats, single: single.depthStats }));
  } catch (e) {
    ok = false;
  }
}
fs.writeFileSync(path.join(OUT, 'summary.json'), JSON.stringify(summary, null, 2));
log('\n== figures');
for (const [mode, f] of Object.entries(summary.modes)) {
  if (f.error) { log(`  ${mode}: failed (${f.error})`); continue; }
  log(`  ${mode}: input → result at 1024×512 with FastDepth ${f.inputToResultMs} ms (backend ${f.backend}, ${f.threads} thread(s), iterations ${f.iterations ?? '300,150,30'}; stages ${JSON.stringify(f.timings)})` +
    (f.frame ? `; point cloud ${f.frame.points} points ${f.frame.msPerFrame.toFixed(1)} ms/frame at ${f.frame.canvas.join('×')}; sample with the bundled model ${f.sampleMs} ms` : ''));
}
log(`\n${checks} checks, ${failures} failed${ok ? '' : ' (a mode stopped at its first failure)'}`);
process.exit(ok ? 0 : 1);
