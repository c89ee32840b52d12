// Checks of www/'s structure that need no browser (scripts/www_test.sh runs it first):
//   - no import cycles among the page's modules (static and dynamic imports);
//   - every module is at most 400 lines;
//   - the page does not re-implement the npm core: no wasm-bindgen import, no sha256, no
//     MessageChannel yield, no raw RefineOutput method calls outside the core;
//   - messages.js refuses unknown kinds, missing and unknown fields;
//   - viewer-base.js puts ERP pixels where METHOD.md §1 says (in the viewer's y-up, −z frame);
//   - no mutable module-level variables.
//   node modules.mjs [--www ../../www]
import fs from 'node:fs';
import path from 'node:path';
import assert from 'node:assert/strict';
import { fileURLToPath, pathToFileURL } from 'node:url';

const args = process.argv.slice(2);
const at = args.indexOf('--www');
const WWW = path.resolve(at >= 0 ? args[at + 1] : fileURLToPath(new URL('../../www', import.meta.url)));
let checks = 0;
const ok = (what) => { checks++; console.log(`  ok   ${what}`); };

const files = fs.readdirSync(WWW).filter((f) => f.endsWith('.js'));
const source = Object.fromEntries(files.map((f) => [f, fs.readFileSync(path.join(WWW, f), 'utf8')]));

// ---- imports: a graph of www/ modules (imports of pkg/ are the npm core, outside www/)
const graph = {};
for (const [f, src] of Object.entries(source)) {
  const deps = new Set();
  for (const m of src.matchAll(/(?:^|\n)\s*import\s[^'"]*?from\s*['"]\.\/([^'"]+)['"]|import\(\s*['"]\.\/([^'"]+)['"]\s*\)/g)) {
    const dep = m[1] ?? m[2];
    if (!dep.startsWith('pkg/')) deps.add(dep);
  }
  graph[f] = [...deps];
  for (const d of deps) assert.ok(files.includes(d), `${f} imports ./${d}, which is not in www/`);
}
function cycleFrom(start) {
  const stack = [[start, [start]]];
  while (stack.length) {
    const [node, trail] = stack.pop();
    for (const next of graph[node] ?? []) {
      if (next === start) return [...trail, next];
      if (!trail.includes(next)) stack.push([next, [...trail, next]]);
    }
  }
  return null;
}
for (const f of files) {
  const c = cycleFrom(f);
  assert.equal(c, null, `import cycle: ${c?.join(' → ')}`);
}
ok(`no import cycles among ${files.length} modules (${Object.entries(graph).filter(([, d]) => d.length).map(([f, d]) => `${f} → ${d.join(', ')}`).join('; ')})`);

for (const [f, src] of Object.entries(source)) {
  const lines = src.split('\n').length;
  assert.ok(lines <= 400, `${f} has ${lines} lines (at most 400)`);
}
for (const [f, src] of Object.entries(source)) {
  const globals = [...src.matchAll(/^(?:let|var)\s+([\w$]+)/gm)].map((m) => m[1]);
  assert.deepEqual(globals, [], `${f} has mutable module-level state (${globals.join(', ')}): keep it in an object that is passed around`);
}
ok('no mutable module-level variables (state lives in objects passed around)');
ok(`every module ≤ 400 lines (largest: ${Object.entries(source).map(([f, s]) => [f, s.split('\n').length]).sort((a, b) => b[1] - a[1]).slice(0, 3).map(([f, n]) => `${f} ${n}`).join(', ')})`);

// ---- one JS core: what the npm core does is not written again here
const forbidden = [
  [/from\s*['"]\.\/pkg\/rpg360\.js['"]/, 'imports the raw wasm-bindgen module (use the npm core in pkg/index.js)'],
  [/crypto\.subtle|sha256Hex|digest\(/, 'computes a sha256 (the core\'s loadModel checks models)'],
  [/MessageChannel|setImmediate/, 'has its own yield (the core yields for a cancel)'],
  [/\.(depthM|mergedDepthM|alignedDepthM|scalesAligned|scalesFinal|pointsPly|sceneGlb|depthPng16|depthExr|normalsPng|viewerDepthPng8|viewerDepthPng16|viewerDepthRange)\(\)/, 'calls RefineOutput methods (the core extracts results and writes exports)'],
];
for (const [f, src] of Object.entries(source)) {
  for (const [re, why] of forbidden) assert.ok(!re.test(src), `${f} ${why}`);
}
ok('no module re-implements the core (raw module, sha256, yield, result extraction, export writers)');
assert.ok(/from '\.\/pkg\/index\.js'/.test(source['worker.js']), 'worker.js runs on the npm core (pkg/index.js)');
ok('worker.js imports the npm core from pkg/');

// ---- messages
const { checkMessage, fromWorker, toWorker } = await import(pathToFileURL(path.join(WWW, 'messages.js')).href);
assert.deepEqual(toWorker.cancel({ id: 3 }), { type: 'cancel', id: 3 });
assert.throws(() => toWorker.run({ id: 1, image: null, model: null }), /missing options/);
assert.throws(() => toWorker.cancel({ id: 1, why: 'x' }), /unknown why/);
assert.throws(() => checkMessage({ type: 'progres', id: 1 }, fromWorker.kinds), /unknown message kind 'progres'/);
assert.throws(() => checkMessage({ type: 'run', id: 1, image: 0, model: 0, options: {} }, fromWorker.kinds), /unknown message kind 'run'/);
for (const k of toWorker.kinds) assert.ok(!fromWorker.kinds.includes(k), `${k} goes one way only`);
ok('messages.js: constructors refuse missing and unknown fields; receivers refuse unknown kinds');
// every kind the worker sends is handled by the client, and every kind the page sends by the worker
for (const k of fromWorker.kinds) assert.ok(source['worker-client.js'].includes(`'${k}'`), `worker-client.js handles '${k}'`);
for (const k of toWorker.kinds) assert.ok(source['worker.js'].includes(`'${k}'`), `worker.js handles '${k}'`);
ok('each message kind has its handler on the receiving side');

// ---- the points (viewer-base.js has no DOM at import time)
const { erpRays, pointsFromDepth, POINT_FLOATS: N } = await import(pathToFileURL(path.join(WWW, 'viewer-base.js')).href);
{
  const W = 256, H = 128;
  const depth = new Float32Array(W * H).fill(2);
  depth[0] = NaN; depth[1] = -1; depth[2] = 0; depth[3] = Infinity;
  const p = pointsFromDepth(W, H, depth);
  assert.equal(p.length, W * H * N);
  for (let i = 0; i < 4; i++) assert.deepEqual([...p.subarray(N * i, N * i + N)].map(Math.abs), Array(N).fill(0), `pixel ${i} without depth is all zeros (not drawn)`);
  const at = (u, v) => [...p.subarray(N * (v * W + u), N * (v * W + u) + 3)];
  const close = (a, b, what) => a.forEach((x, i) => assert.ok(Math.abs(x - b[i]) < 0.06, `${what}: ${a} vs ${b}`));
  // θ = (u + 0.5)/W·2π − π: the column right of the centre looks (almost) down −z, a quarter turn right is +x.
  close(at(W / 2, H / 2), [0, 0, -2], 'the panorama centre is along −z');
  close(at((3 * W) / 4, H / 2), [2, 0, 0], 'a quarter turn right is +x');
  close(at(0, H / 2), [0, 0, 2], 'the left edge looks back (+z)');
  close(at(5, 0), [0, 2, 0], 'the top row looks up');
  const rays = erpRays(W, H);
  for (let i = 0; i < W * H; i++) assert.ok(Math.abs(Math.hypot(rays[3 * i], rays[3 * i + 1], rays[3 * i + 2]) - 1) < 1e-6);
  for (let i = 4; i < W * H; i++) {
    assert.ok(Math.abs(Math.hypot(p[N * i], p[N * i + 1], p[N * i + 2]) - 2) < 1e-5, 'a point is its depth away');
    assert.ok(Math.abs(p[N * i + 3] - (2 * 2 * Math.PI) / W) < 1e-6, 'the fourth number is the pixel width d·2π/W');
  }
}
ok('viewer-base.js: ERP pixel + depth → point and pixel width (METHOD.md §1, right-handed y-up), no depth → zeros');

// ---- the solver lines speak to a person (friendly.js has no DOM at import time)
const { solverInWords } = await import(pathToFileURL(path.join(WWW, 'friendly.js')).href);
{
  // The reasons the engine gives (src/backend.rs, src/gpu), and the line a person reads.
  const cases = [
    ['auto: no WebGPU here (navigator.gpu is undefined)', {}, /^WebGPU is not available in this browser; the solver will use the CPU \(single-threaded\)\.$/],
    ['auto: the only GPU adapter is a software rasteriser (SwiftShader Device (Subzero)); the CPU solver is faster', {}, /software WebGPU adapter.*CPU/],
    ['the WebGPU solver failed mid-run (device lost); the CPU solver ran instead — CPU', { ran: 'cpu' }, /GPU stopped during the run.*CPU/],
    ['the CPU solver was asked for — CPU, 1 thread', { ran: 'cpu' }, /ran on the CPU.*as chosen in the settings/],
    ['auto: WebGPU solver on NVIDIA H100 (Vulkan)', { webgpu: true }, /^WebGPU available: the solver will run on your GPU \(NVIDIA H100\)\.$/],
    ['auto: WebGPU solver on Apple M2; 3 levels', { ran: 'webgpu' }, /ran on your GPU with WebGPU \(Apple M2\)/],
    ['auto: requestAdapter returned null', { threads: 4 }, /No usable GPU.*CPU \(4 threads\)/],
  ];
  for (const [reason, opts, want] of cases) {
    const line = solverInWords(reason, opts);
    assert.ok(want.test(line), `"${reason}" → "${line}"`);
    assert.ok(!/navigator|adapter dump|Subzero|wgpu/.test(line), `no jargon in "${line}"`);
  }
}
ok('friendly.js: every solver reason becomes a plain sentence (the technical one goes behind a toggle)');

// ---- the mesh (mesh.js): the sphere closes across the seam, a depth step is a sheet, not surface
const { meshFromDepth, MAX_DEPTH_RATIO } = await import(pathToFileURL(path.join(WWW, 'mesh.js')).href);
{
  const W = 64, H = 32;
  const flat = meshFromDepth(W, H, new Float32Array(W * H).fill(2));
  assert.equal(flat.cols, W);
  assert.equal(flat.triangles, 2 * W * (H - 1));
  assert.equal(flat.dropped + flat.missing, 0);
  for (let r = 0; r < H; r++) {
    const a = r * (W + 1), b = a + W;
    for (let k = 0; k < 3; k++) assert.ok(Math.abs(flat.positions[a * 3 + k] - flat.positions[b * 3 + k]) < 1e-5, `row ${r}: the seam vertex is column 0's point`);
    assert.ok(Math.abs(flat.uvs[b * 2] - flat.uvs[a * 2] - 1) < 1e-6, `row ${r}: the seam's u is column 0's + 1`);
  }
  const step = new Float32Array(W * H).fill(3);
  for (let v = 10; v < 20; v++) for (let u = 20; u < 30; u++) step[v * W + u] = 1; // a near box
  step[5 * W + 5] = NaN;
  const m = meshFromDepth(W, H, step);
  // The box's outline crosses 2 × 10 cells horizontally and vertically, two triangles a cell,
  // with the corners shared: every dropped triangle spans the 1 m / 3 m step.
  assert.ok(m.dropped >= 70 && m.dropped <= 84, `dropped ${m.dropped}`);
  assert.equal(m.missing, 6, 'the 6 triangles touching the NaN pixel have no depth');
  const len = (i) => Math.hypot(m.positions[i * 3], m.positions[i * 3 + 1], m.positions[i * 3 + 2]);
  for (let t = 0; t < m.triangles; t++) {
    const r = [0, 1, 2].map((j) => len(m.indices[t * 3 + j]));
    assert.ok(Math.max(...r) <= Math.min(...r) * MAX_DEPTH_RATIO + 1e-6, 'a surface triangle spans no step');
  }
  assert.equal(m.indices.length, 3 * (m.triangles + m.dropped), 'the sheets follow the surface');
  const wide = meshFromDepth(4096, 2048, new Float32Array(4096 * 2048).fill(1));
  assert.equal(wide.cols, 1024, 'at most 1024 columns');
}
ok('mesh.js: closed across the seam, depth steps are sheets (not surface), no depth → no triangle, ≤ 1024 columns');

// ---- the head box of VR (xr.js)
const { shiftedView, outsideBox, HEAD_BOX_M } = await import(pathToFileURL(path.join(WWW, 'xr.js')).href);
{
  const { lookAt } = await import(pathToFileURL(path.join(WWW, 'viewer-base.js')).href);
  assert.deepEqual(outsideBox({ x: 0.1, y: -0.2, z: 0.3 }), [0, 0, 0]);
  const o = outsideBox({ x: HEAD_BOX_M + 0.5, y: 0, z: -HEAD_BOX_M - 0.25 });
  assert.ok(Math.abs(o[0] - 0.5) < 1e-9 && o[1] === 0 && Math.abs(o[2] + 0.25) < 1e-9);
  // Moving the eye by −delta equals looking from eye − delta.
  const eye = [0.8, 0.1, -0.3], target = [1, 0.2, -2], delta = [0.45, 0, -0.2];
  const a = shiftedView(lookAt(eye, target, [0, 1, 0]), delta);
  const b = lookAt(eye.map((x, i) => x - delta[i]), target.map((x, i) => x - delta[i]), [0, 1, 0]);
  a.forEach((x, i) => assert.ok(Math.abs(x - b[i]) < 1e-5, `view matrix element ${i}: ${x} vs ${b[i]}`));
}
ok('xr.js: the head box and the shifted view (the scene follows a head outside the box)');

// ---- the tour zip (zip.js): Python's zipfile reads it, with and without the ZIP64 records
const { zipBlob, crc32 } = await import(pathToFileURL(path.join(WWW, 'zip.js')).href);
{
  const { spawnSync } = await import('node:child_process');
  const os = await import('node:os');
  assert.equal(crc32(new TextEncoder().encode('123456789')), 0xcbf43926, 'CRC-32 check value');
  const files = [['tour.json', '{"a":1}'], ['0001-x/depth16.png', 'x'.repeat(5000)], ['0001-x/empty', '']];
  const entries = files.map(([name, text]) => { const b = new TextEncoder().encode(text); return { name, blob: new Blob([b]), crc32: crc32(b), size: b.length }; });
  for (const zip64At of [0xffffffff, 16]) {
    const f = path.join(os.tmpdir(), `rpg360-zip-${process.pid}-${zip64At}.zip`);
    fs.writeFileSync(f, Buffer.from(await zipBlob(entries, { zip64At }).arrayBuffer()));
    const py = spawnSync('python3', ['-c', 'import sys, zipfile, json; z = zipfile.ZipFile(sys.argv[1]); assert z.testzip() is None; print(json.dumps([[i.filename, i.file_size, z.read(i).decode()] for i in z.infolist()]))', f], { encoding: 'utf8' });
    fs.rmSync(f);
    assert.equal(py.status, 0, `python3 zipfile: ${py.stderr}`);
    assert.deepEqual(JSON.parse(py.stdout), files.map(([n, t]) => [n, t.length, t]));
  }
  assert.throws(() => zipBlob([entries[0], entries[0]]), /two files named tour.json/);
}
ok('zip.js: CRC-32, stored entries, ZIP64 records (read back by Python\'s zipfile), no duplicate names');

console.log(`${checks} module checks passed`);
