// End-to-end test of the page's tour, mesh view, stereo render and WebXR entry in headless
// Chromium (playwright-core), on the cross-origin isolated site:
//   node tour.mjs --url http://127.0.0.1:PORT/ --site ../../target/www-site [--out DIR]
// 1. Queues four panoramas at once (two real, a synthetic box room, a corrupt file), reloads
//    while the second runs, and checks that finished items persist, the interrupted one and the
//    rest resume, the corrupt one fails with its code and the others still finish; cancels and
//    retries an item; checks the storage figure; deletes an item.
// 2. Exports the tour zip and parses it here (central directory, CRC-32 of every entry,
//    tour.json, the PNG16 / EXR / GLB / viewer PNG / thumbnails of each panorama).
// 3. Opens the room in the mesh view: not blank, and the fraction of background seen from the
//    camera centre (holes) at four headings is below MAX_HOLES (the point cloud's is printed).
// 4. Renders the stereo views of a head pose offscreen and checks that they are not blank and
//    that their horizontal disparity matches f·b/z of the depth drawn.
// 5. WebXR: the button is hidden without immersive-vr; with a scripted navigator.xr it shows,
//    starts a session through the real code (XRWebGLLayer, reference space, frame loop drawing
//    both eyes), steps to the next panorama on 'select', and a refused session is reported.
import fs from 'node:fs';
import path from 'node:path';
import { chromium } from 'playwright-core';
import { parseArgs } from './args.mjs';
import * as png from './png.mjs';

const args = parseArgs();
const URL_BASE = args.url ?? 'http://127.0.0.1:8360/';
const SITE = path.resolve(args.site ?? '../../target/www-site');
const OUT = path.resolve(args.out ?? 'out');
const TIMEOUT = 600_000;
/** The largest fraction of background (holes) the mesh may show from the camera centre. */
const MAX_HOLES = 0.005;
fs.mkdirSync(OUT, { recursive: true });

let checks = 0;
function check(cond, what, detail = '') {
  checks++;
  if (cond) console.log(`  ok   ${what}${detail ? ` (${detail})` : ''}`);
  else { console.log(`  FAIL ${what}${detail ? `: ${detail}` : ''}`); throw new Error(`check failed: ${what}`); }
}

// ------------------------------------------------------------------ inputs
const W = 512, H = 256;
const sample = png.resize(png.decode(fs.readFileSync(path.join(SITE, 'sample/da2_a0.png'))), W, H);
const shifted = new Uint8Array(sample.data.length); // the sample turned 180° (another panorama)
for (let y = 0; y < H; y++) for (let x = 0; x < W; x++) for (let c = 0; c < 3; c++) shifted[(y * W + x) * 3 + c] = sample.data[(y * W + ((x + W / 2) % W)) * 3 + c];

/** A box room seen from inside (METHOD.md §1's rays), walls checkered 0.5 m, one colour each. */
function boxRoom() {
  const lo = [-2.1, -1.45, -2.9], hi = [2.6, 1.15, 1.9];
  const base = [[200, 90, 80], [90, 170, 90], [80, 110, 200], [210, 200, 120], [150, 150, 150], [120, 200, 210]];
  const out = new Uint8Array(W * H * 3);
  for (let v = 0; v < H; v++) for (let u = 0; u < W; u++) {
    const th = ((u + 0.5) / W) * 2 * Math.PI - Math.PI, ph = Math.PI / 2 - ((v + 0.5) / H) * Math.PI;
    const d = [Math.sin(th) * Math.cos(ph), Math.sin(ph), -Math.cos(th) * Math.cos(ph)];
    let t = Infinity, axis = 0;
    for (let k = 0; k < 3; k++) {
      const tk = d[k] > 0 ? hi[k] / d[k] : d[k] < 0 ? lo[k] / d[k] : Infinity;
      if (tk < t) { t = tk; axis = k; }
    }
    const p = d.map((x) => x * t);
    const [a, b] = [0, 1, 2].filter((k) => k !== axis).map((k) => Math.floor(p[k] / 0.5));
    const shade = (a + b) & 1 ? 1 : 0.6;
    const c = base[axis * 2 + (d[axis] > 0 ? 1 : 0)];
    for (let k = 0; k < 3; k++) out[(v * W + u) * 3 + k] = Math.round(c[k] * shade);
  }
  return out;
}
const files = [
  { name: 'a-sample.png', mimeType: 'image/png', buffer: png.encode(W, H, 3, sample.data) },
  { name: 'b-turned.png', mimeType: 'image/png', buffer: png.encode(W, H, 3, shifted) },
  { name: 'c-broken.png', mimeType: 'image/png', buffer: Buffer.from('this is not a PNG file at all') },
  { name: 'd-room.png', mimeType: 'image/png', buffer: png.encode(W, H, 3, boxRoom()) },
];

// ------------------------------------------------------------------ zip reader (the test's own, not www/zip.js)
const crc32 = png.crc32; // the tests' own, not www/zip.js's
function readZip(buf) {
  const eocd = buf.lastIndexOf(Buffer.from([0x50, 0x4b, 0x05, 0x06]));
  if (eocd < 0) throw new Error('no end of central directory');
  const n = buf.readUInt16LE(eocd + 10), cdAt = buf.readUInt32LE(eocd + 16);
  const entries = new Map();
  for (let i = 0, p = cdAt; i < n; i++) {
    if (buf.readUInt32LE(p) !== 0x02014b50) throw new Error(`bad central header ${i}`);
    const method = buf.readUInt16LE(p + 10), crc = buf.readUInt32LE(p + 16), size = buf.readUInt32LE(p + 24);
    const nameLen = buf.readUInt16LE(p + 28), extra = buf.readUInt16LE(p + 30), comment = buf.readUInt16LE(p + 32), local = buf.readUInt32LE(p + 42);
    const name = buf.toString('utf8', p + 46, p + 46 + nameLen);
    if (buf.readUInt32LE(local) !== 0x04034b50) throw new Error(`${name}: bad local header`);
    const start = local + 30 + buf.readUInt16LE(local + 26) + buf.readUInt16LE(local + 28);
    const data = buf.subarray(start, start + size);
    if (method !== 0) throw new Error(`${name}: method ${method}`);
    if (crc32(data) !== crc) throw new Error(`${name}: CRC-32 mismatch`);
    entries.set(name, data);
    p += 46 + nameLen + extra + comment;
  }
  return entries;
}

// ------------------------------------------------------------------ helpers
const tourItems = (page) => page.$$eval('#tour-items li', (lis) => lis.map((li) => ({ name: li.dataset.name, status: li.dataset.status, text: li.textContent })));
const waitTour = (page, fn, arg) => page.waitForFunction(fn, arg, { timeout: TIMEOUT, polling: 100 });
const CLEAR = [10, 11, 15]; // viewer-base.js CLEAR_RGB in 8 bits
const isClear = (px, i) => Math.abs(px[i] - CLEAR[0]) <= 1 && Math.abs(px[i + 1] - CLEAR[1]) <= 1 && Math.abs(px[i + 2] - CLEAR[2]) <= 1;
const clearFraction = (px, n) => { let k = 0; for (let i = 0; i < n; i++) if (isClear(px, i * 4)) k++; return k / n; };
const b64 = (a) => Buffer.from(a).toString('base64');

async function openItem(page, name) {
  await page.click(`#tour-items li[data-name="${name}"] button[data-action=open]`);
  await page.waitForFunction((n) => document.getElementById('message').textContent.includes(n), name, { timeout: 60_000 });
}

/** The stereo render of the shown result, as plain arrays, and the depth it was drawn from. */
const stereo = (page, opts) => page.evaluate(async (o) => {
  const v = window.rpg360Mesh;
  const s = v.renderStereo(o);
  const enc = (a) => { let t = ''; for (let i = 0; i < a.length; i += 0x8000) t += String.fromCharCode(...a.subarray(i, i + 0x8000)); return btoa(t); };
  return { ...s, left: enc(s.left), right: enc(s.right), depth: enc(new Uint8Array(v.depth.buffer, v.depth.byteOffset, v.depth.byteLength)), depthWidth: v.width, depthHeight: v.height };
}, opts).then((s) => ({ ...s, left: Buffer.from(s.left, 'base64'), right: Buffer.from(s.right, 'base64'), depth: new Float32Array(new Uint8Array(Buffer.from(s.depth, 'base64')).buffer) }));

/** Radial depth of the panorama along a viewer-frame direction (nearest pixel). */
function depthAlong(s, dir) {
  const [x, y, z] = dir, r = Math.hypot(x, y, z);
  const th = Math.atan2(x, -z), ph = Math.asin(y / r);
  const u = Math.min(s.depthWidth - 1, Math.max(0, Math.floor(((th + Math.PI) / (2 * Math.PI)) * s.depthWidth)));
  const v = Math.min(s.depthHeight - 1, Math.max(0, Math.floor(((Math.PI / 2 - ph) / Math.PI) * s.depthHeight)));
  return s.depth[v * s.depthWidth + u];
}

/** Disparity by block matching (SSD, 11×11 grey patches) along rows of the left image. */
function measureDisparity(s, yaw) {
  const { width: w, height: h, focalPx: f, ipd } = s;
  const grey = (img, x, y) => { const i = (y * w + x) * 4; return 0.3 * img[i] + 0.59 * img[i + 1] + 0.11 * img[i + 2]; };
  const R = 5, maxShift = Math.ceil((f * ipd) / 0.4);
  const samples = [];
  for (const y of [0.3, 0.4, 0.5, 0.6, 0.7].map((t) => Math.round(h * t))) {
    for (let x = Math.round(w * 0.2); x < w * 0.92; x += 10) {
      let mean = 0, sq = 0;
      for (let dy = -R; dy <= R; dy++) for (let dx = -R; dx <= R; dx++) { const g = grey(s.left, x + dx, y + dy); mean += g; sq += g * g; }
      const n = (2 * R + 1) ** 2;
      if (Math.sqrt(sq / n - (mean / n) ** 2) < 10) continue; // no texture to match
      const cost = [];
      for (let d = 0; d <= maxShift && x - d - R >= 0; d++) {
        let c = 0;
        for (let dy = -R; dy <= R; dy++) for (let dx = -R; dx <= R; dx++) c += (grey(s.left, x + dx, y + dy) - grey(s.right, x - d + dx, y + dy)) ** 2;
        cost.push(c);
      }
      if (cost.length < 3) continue;
      const best = cost.indexOf(Math.min(...cost));
      const sorted = [...cost].sort((a, b) => a - b);
      if (best === 0 || best === cost.length - 1 || sorted[0] > 0.8 * (cost.filter((_, i) => Math.abs(i - best) > 2).sort((a, b) => a - b)[0] ?? Infinity)) continue;
      const sub = best + (cost[best - 1] - cost[best + 1]) / (2 * (cost[best - 1] - 2 * cost[best] + cost[best + 1]));
      // The surface point's depth along the head's forward axis, seen from between the eyes.
      const xc = x - sub / 2 + 0.5 - w / 2, yc = h / 2 - (y + 0.5);
      const fwd = [Math.sin(yaw), 0, -Math.cos(yaw)], right = [Math.cos(yaw), 0, Math.sin(yaw)];
      const dir = [0, 1, 2].map((k) => right[k] * xc / f + [0, 1, 0][k] * yc / f + fwd[k]);
      const d = depthAlong(s, dir);
      const z = d / Math.hypot(xc / f, yc / f, 1);
      samples.push({ x, y, measured: sub, expected: (f * ipd) / z });
    }
  }
  return samples;
}

// ------------------------------------------------------------------ the test
const browser = await chromium.launch({ executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium', headless: true, args: [
  '--headless=new', '--no-sandbox', '--disable-dev-shm-usage', '--disable-background-networking', '--disable-component-update',
  '--disable-sync', '--no-first-run', '--enable-unsafe-swiftshader', '--use-angle=swiftshader',
] });
const figures = {};
try {
  const context = await browser.newContext({ viewport: { width: 1200, height: 900 }, acceptDownloads: true });
  const page = await context.newPage();
  page.on('pageerror', (e) => console.log(`  page error: ${e.message}`));
  await page.goto(`${URL_BASE}?watchdog=300`);
  await page.waitForFunction(() => document.body.dataset.state === 'idle', null, { timeout: 120_000 });
  console.log('\n== tour: queue, reload, resume');
  await page.waitForTimeout(500); // (setupXR asks navigator.xr once at start)
  check(await page.$eval('#enter-vr', (b) => b.hidden), 'no immersive-vr here: "Enter VR" is hidden');
  await page.fill('#iterations', '40,20,6');
  await page.selectOption('#views', '1');
  await page.setInputFiles('#pano-input', files);
  await waitTour(page, () => document.querySelectorAll('#tour-items li').length === 4);
  check(await page.isVisible('#tour'), 'four dropped panoramas make a tour of four items');
  await waitTour(page, () => document.querySelector('#tour-items li[data-name="a-sample.png"]')?.dataset.status === 'done');
  await waitTour(page, () => document.querySelector('#tour-items li[data-name="b-turned.png"]')?.dataset.status === 'running');
  await page.reload();
  await page.waitForFunction(() => document.querySelectorAll('#tour-items li').length === 4, null, { timeout: 60_000 });
  let items = await tourItems(page);
  check(items[0].status === 'done', 'after a reload mid-tour the finished item is still there', items.map((i) => `${i.name}: ${i.status}`).join(', '));
  check(items.slice(1).every((i) => i.status === 'queued' || i.status === 'running'), 'the interrupted and the waiting items resume');
  // Cancel the room while it waits and the turned panorama while it runs, then retry both.
  const statusOf = (name) => page.evaluate((n) => document.querySelector(`#tour-items li[data-name="${n}"]`)?.dataset.status, name);
  const waitStatus = (name, st) => waitTour(page, ([n, x]) => document.querySelector(`#tour-items li[data-name="${n}"]`)?.dataset.status === x, [name, st]);
  await page.click('#tour-items li[data-name="d-room.png"] button[data-action=cancel]');
  await waitStatus('d-room.png', 'cancelled');
  check(true, 'a queued item can be cancelled');
  await waitStatus('b-turned.png', 'running');
  await page.click('#tour-items li[data-name="b-turned.png"] button[data-action=cancel]');
  await waitStatus('b-turned.png', 'cancelled');
  check(true, 'the running item can be cancelled');
  await waitTour(page, () => document.getElementById('tour').dataset.state === 'idle');
  await page.click('#tour-items li[data-name="d-room.png"] button[data-action=retry]');
  await page.click('#tour-items li[data-name="b-turned.png"] button[data-action=retry]');
  // A single panorama chosen meanwhile runs first; the tour item it interrupts runs again after it.
  await waitTour(page, () => [...document.querySelectorAll('#tour-items li')].some((li) => li.dataset.status === 'running'));
  await page.setInputFiles('#pano-input', [{ ...files[0], name: 'single.png' }]);
  await page.waitForFunction(() => document.body.dataset.state === 'done' && window.rpg360Result, null, { timeout: TIMEOUT, polling: 100 });
  const during = await tourItems(page);
  const yielded = Number(await page.getAttribute('#tour', 'data-yielded'));
  check(yielded === 1 && during.some((i) => i.status === 'queued' || i.status === 'running'), 'a single run during the tour goes first: the running item stepped aside and the tour waited',
    `${yielded} item stepped aside; ${during.map((i) => `${i.name}: ${i.status}`).join(', ')}`);
  await waitTour(page, () => document.getElementById('tour').dataset.state === 'idle' && document.querySelectorAll('#tour-items li[data-status=done]').length === 3);
  check(await statusOf('d-room.png') === 'done' && await statusOf('b-turned.png') === 'done', 'the retried items finish, the interrupted one included');
  items = await tourItems(page);
  check(items.filter((i) => i.status === 'done').length === 3, 'three panoramas finished', items.map((i) => `${i.name}: ${i.status}`).join(', '));
  const broken = items.find((i) => i.name === 'c-broken.png');
  check(broken.status === 'failed' && /BAD_IMAGE/.test(broken.text), 'the corrupt file failed with its code, and the tour went on', broken.text.trim());
  const usage = Number(await page.getAttribute('#tour-summary', 'data-usage'));
  check(usage > 200_000, 'the page says how much is stored', `${(usage / 2 ** 20).toFixed(1)} MB: ${await page.textContent('#tour-summary')}`);
  await page.screenshot({ path: path.join(OUT, 'tour-list.png') });

  console.log('\n== tour: export zip');
  const [download] = await Promise.all([page.waitForEvent('download', { timeout: 120_000 }), page.click('#tour-export')]);
  const zip = fs.readFileSync(await download.path());
  fs.writeFileSync(path.join(OUT, 'rpg360-tour.zip'), zip);
  const entries = readZip(zip);
  check(entries.has('tour.json'), `the zip parses and every CRC-32 matches (${entries.size} entries, ${(zip.length / 2 ** 20).toFixed(1)} MB)`);
  const doc = JSON.parse(entries.get('tour.json').toString('utf8'));
  check(doc.format === 'rpg360-tour' && doc.version === 1 && doc.panoramas.length === 3, 'tour.json: format, version, three panoramas');
  check(doc.failed.length === 1 && doc.failed[0].code === 'BAD_IMAGE', 'tour.json lists the failure with its code');
  for (const p of doc.panoramas) {
    const get = (role) => { const f = entries.get(p.files[role]); if (!f) throw new Error(`${p.name}: ${role} missing`); return f; };
    const d16 = png.decode(get('depth16'));
    const v16 = png.decode(get('viewerDepth16')), v8 = png.decode(get('viewerDepth8'));
    const glb = get('glb');
    const exr = get('depthExr');
    const ok = d16.bitDepth === 16 && d16.width === p.depth.width && v16.bitDepth === 16 && v8.bitDepth === 8 &&
      glb.toString('latin1', 0, 4) === 'glTF' && exr.readUInt32LE(0) === 20000630 &&
      get('thumbnail')[0] === 0xff && get('thumbnail')[1] === 0xd8 && png.decode(get('depthThumbnail')).width === 256 &&
      p.viewerDepthRange.nearM < p.viewerDepthRange.farM && /^[0-9a-f]{64}$/.test(p.model.sha256 ?? '');
    // The PNG16's median (mm) is the depth median tour.json states.
    const mm = Array.from(d16.data).filter((x) => x > 0).sort((a, b) => a - b);
    const medianM = mm[mm.length >> 1] / 1000;
    check(ok && Math.abs(medianM - p.depth.medianM) < 0.02 * p.depth.medianM, `${p.folder}: PNG16 (median ${medianM.toFixed(2)} m), EXR, GLB, viewer PNGs, thumbnails, model sha256`);
  }

  console.log('\n== mesh view');
  await openItem(page, 'd-room.png');
  await page.click('#tabs button[data-view="mesh"]');
  await page.waitForFunction(() => window.rpg360Mesh?.frames > 0, null, { timeout: 60_000 });
  const meshShot = png.decode(await page.locator('#viewmesh').screenshot({ path: path.join(OUT, 'mesh-orbit.png') }));
  const vm = png.variety(meshShot);
  check(vm.std > 15 && vm.colours > 200, 'the mesh view is not blank', `std ${vm.std.toFixed(1)}, ${vm.colours} colours`);
  const holes = [], open = [];
  for (const yaw of [0, Math.PI / 2, Math.PI, -Math.PI / 2]) {
    const s = await stereo(page, { yaw, pitch: 0, ipd: 0, fovDeg: 90, width: 320, height: 240 });
    holes.push(clearFraction(s.left, 320 * 240));
    fs.writeFileSync(path.join(OUT, `mesh-centre-yaw${Math.round((yaw * 180) / Math.PI)}.png`), png.encode(320, 240, 4, s.left));
    const cut = await stereo(page, { yaw, pitch: 0, ipd: 0, fovDeg: 90, width: 320, height: 240, sheets: false });
    open.push(clearFraction(cut.left, 320 * 240));
  }
  const info = await page.evaluate(() => window.rpg360Mesh.meshInfo && { triangles: window.rpg360Mesh.meshInfo.triangles, dropped: window.rpg360Mesh.meshInfo.dropped });
  figures.meshHoles = { drawn: holes, surfaceOnly: open, ...info };
  check(Math.max(...holes) <= MAX_HOLES, `the room's mesh seen from its centre has holes ≤ ${MAX_HOLES * 100} % at 4 headings`,
    `${holes.map((h) => (h * 100).toFixed(3)).join(', ')} %; ${info.triangles} surface triangles, ${info.dropped} across discontinuities; ` +
    `without those: ${open.map((h) => (h * 100).toFixed(2)).join(', ')} %`);
  // The point cloud from the same place, for the mesh-or-cloud decision (printed, not asserted).
  await page.selectOption('#cam-mode', 'look');
  await page.click('#tabs button[data-view="cloud"]');
  await page.waitForFunction(() => window.rpg360Viewer?.frames > 0, null, { timeout: 60_000 });
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
  const cloudLook = png.decode(await page.locator('#view3d').screenshot({ path: path.join(OUT, 'cloud-look.png') }));
  await page.click('#tabs button[data-view="mesh"]');
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
  const meshLook = png.decode(await page.locator('#viewmesh').screenshot({ path: path.join(OUT, 'mesh-look.png') }));
  const bg = (img) => { let k = 0; const n = img.width * img.height; for (let i = 0; i < n; i++) if (isClear(img.data, i * img.channels)) k++; return k / n; };
  figures.lookBackground = { mesh: bg(meshLook), cloud: bg(cloudLook) };
  console.log(`       look-around from the centre, background showing: mesh ${(figures.lookBackground.mesh * 100).toFixed(2)} %, point cloud ${(figures.lookBackground.cloud * 100).toFixed(2)} %`);

  console.log('\n== stereo views');
  await openItem(page, 'a-sample.png');
  await page.click('#tabs button[data-view="mesh"]');
  await page.waitForFunction(() => window.rpg360Mesh?.depth && window.rpg360Mesh.width === 512, null, { timeout: 60_000 });
  const yaw = 0.4;
  const st = await stereo(page, { yaw, pitch: 0, ipd: 0.12, fovDeg: 75, width: 480, height: 360 });
  const varL = png.variety({ width: 480, height: 360, channels: 4, data: st.left }), varR = png.variety({ width: 480, height: 360, channels: 4, data: st.right });
  let differ = 0;
  for (let i = 0; i < st.left.length; i += 4) if (Math.abs(st.left[i] - st.right[i]) > 8) differ++;
  const bgL = clearFraction(st.left, 480 * 360), bgR = clearFraction(st.right, 480 * 360);
  fs.writeFileSync(path.join(OUT, 'stereo-left.png'), png.encode(480, 360, 4, st.left));
  fs.writeFileSync(path.join(OUT, 'stereo-right.png'), png.encode(480, 360, 4, st.right));
  check(varL.std > 15 && varR.std > 15 && bgL < 0.02 && bgR < 0.02, 'both eye views are drawn (not blank, background < 2 %)', `std ${varL.std.toFixed(1)} / ${varR.std.toFixed(1)}, background ${(bgL * 100).toFixed(2)} / ${(bgR * 100).toFixed(2)} %`);
  const cut = await stereo(page, { yaw, pitch: 0, ipd: 0.12, fovDeg: 75, width: 480, height: 360, sheets: false });
  figures.stereoBackgroundWithoutSheets = [clearFraction(cut.left, 480 * 360), clearFraction(cut.right, 480 * 360)];
  console.log(`       without the sheets the eyes would see ${figures.stereoBackgroundWithoutSheets.map((x) => (x * 100).toFixed(2)).join(' / ')} % background (holes)`);
  check(differ > 0.05 * 480 * 360, 'the eyes see different images (parallax)', `${((differ / (480 * 360)) * 100).toFixed(1)} % of pixels differ`);
  const samples = measureDisparity(st, yaw);
  const ratios = samples.map((s) => s.measured / s.expected).sort((a, b) => a - b);
  const median = ratios[ratios.length >> 1];
  const within = ratios.filter((r) => Math.abs(r - 1) < 0.2).length / Math.max(1, ratios.length);
  figures.disparity = { samples: samples.length, median, within20: within, pixels: samples.map((s) => s.measured).sort((a, b) => a - b)[samples.length >> 1] };
  check(samples.length >= 15 && Math.abs(median - 1) < 0.1 && within > 0.7, 'the stereo disparity is f·b/z of the depth drawn',
    `${samples.length} patches, median measured/expected ${median.toFixed(3)}, ${(within * 100).toFixed(0)} % within 20 %, median disparity ${figures.disparity.pixels.toFixed(1)} px at b = 0.12 m`);

  console.log('\n== delete');
  await page.click('#tour-items li[data-name="b-turned.png"] button[data-action=delete]');
  await waitTour(page, () => document.querySelectorAll('#tour-items li').length === 3);
  check(true, 'an item can be deleted');
  await page.close();

  console.log('\n== WebXR (scripted navigator.xr: headless Chromium has no headset)');
  // (the same context: the tour in IndexedDB is there for the new tab)
  await context.addInitScript(() => {
    // A stand-in for the browser's XR device: the page's session code runs as it would with a
    // headset; the stand-in records what it was asked and lets the test drive frames.
    const rec = { requested: [], frames: 0, pixels: null };
    window.__xr = rec;
    class FakeLayer {
      constructor(session, gl) { this.gl = gl; this.framebuffer = null; session.layer = this; gl.canvas.width = 800; gl.canvas.height = 400; }
      getViewport(view) { return { x: view.eye === 'left' ? 0 : 400, y: 0, width: 400, height: 400 }; }
    }
    window.XRWebGLLayer = FakeLayer;
    const perspective = (f) => new Float32Array([f, 0, 0, 0, 0, f, 0, 0, 0, 0, -1.0002, -1, 0, 0, -0.020002, 0]);
    const view = (eye, x) => ({ eye, projectionMatrix: perspective(1), transform: { inverse: { matrix: new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, -x, 0, 0, 1]) } } });
    Object.defineProperty(navigator, 'xr', { configurable: true, value: {
      isSessionSupported: async (mode) => mode === 'immersive-vr',
      requestSession: async (mode, opts) => {
        rec.requested.push({ mode, opts });
        if (rec.refuse) throw new DOMException('the headset is busy (test)', 'InvalidStateError');
        const s = new EventTarget();
        s.updateRenderState = async () => {};
        s.requestReferenceSpace = async (type) => { rec.space = type; return {}; };
        s.requestAnimationFrame = (cb) => { rec.cb = cb; };
        s.end = async () => { s.dispatchEvent(new Event('end')); };
        rec.session = s;
        return s;
      },
    } });
    window.__xrFrame = () => {
      const frame = { getViewerPose: () => ({ transform: { position: { x: 0, y: 0, z: 0 } }, views: [view('left', -0.032), view('right', 0.032)] }) };
      rec.cb(performance.now(), frame);
      rec.frames++;
      const gl = rec.session.layer.gl;
      const px = new Uint8Array(800 * 400 * 4);
      gl.readPixels(0, 0, 800, 400, gl.RGBA, gl.UNSIGNED_BYTE, px);
      // Per eye: the fraction of pixels left at the clear colour, and how much the eyes differ.
      const clear = [0, 0];
      let differ = 0;
      for (let y = 0; y < 400; y += 2) for (let x = 0; x < 400; x += 2) {
        for (const e of [0, 1]) { const i = (y * 800 + x + e * 400) * 4; if (px[i] <= 11 && px[i + 1] <= 12 && px[i + 2] <= 16) clear[e]++; }
        const i = (y * 800 + x) * 4, j = i + 400 * 4;
        if (Math.abs(px[i] - px[j]) + Math.abs(px[i + 1] - px[j + 1]) > 20) differ++;
      }
      const n = 200 * 200;
      return { clearLeft: clear[0] / n, clearRight: clear[1] / n, differ: differ / n, sample: Array.from(px.subarray(400 * 200 * 4, 400 * 200 * 4 + 4000)) };
    };
  });
  const xp = await context.newPage();
  xp.on('pageerror', (e) => console.log(`  page error: ${e.message}`));
  await xp.goto(`${URL_BASE}?watchdog=300`);
  await xp.waitForFunction(() => document.body.dataset.state === 'idle', null, { timeout: 120_000 });
  await xp.waitForFunction(() => document.querySelectorAll('#tour-items li').length === 3, null, { timeout: 60_000 });
  await xp.click('#tour-items li[data-name="a-sample.png"] button[data-action=open]');
  await xp.waitForFunction(() => document.getElementById('message').textContent.includes('a-sample'), null, { timeout: 60_000 });
  check(await xp.isVisible('#enter-vr'), 'with immersive-vr supported, "Enter VR" is shown (and the tour is still there in a new tab)');
  await xp.click('#enter-vr');
  await xp.waitForFunction(() => window.__xr.cb, null, { timeout: 60_000 });
  const rec = await xp.evaluate(() => ({ requested: window.__xr.requested, space: window.__xr.space, button: document.getElementById('enter-vr').textContent }));
  check(rec.requested[0].mode === 'immersive-vr' && rec.space === 'local' && rec.button === 'Exit VR', 'the session starts (immersive-vr, local space) and the button turns into "Exit VR"');
  const f1 = await xp.evaluate(() => window.__xrFrame());
  check(f1.clearLeft < 0.02 && f1.clearRight < 0.02 && f1.differ > 0.02, 'a session frame draws the mesh into both eye viewports, with parallax between them',
    `background ${(f1.clearLeft * 100).toFixed(2)} / ${(f1.clearRight * 100).toFixed(2)} %, ${(f1.differ * 100).toFixed(1)} % of pixels differ`);
  await xp.evaluate(() => window.__xr.session.dispatchEvent(new Event('select')));
  await xp.waitForTimeout(1500);
  const f2 = await xp.evaluate(() => window.__xrFrame());
  check(JSON.stringify(f2.sample) !== JSON.stringify(f1.sample), '"select" steps to the next panorama of the tour');
  await xp.click('#enter-vr');
  await xp.waitForFunction(() => document.getElementById('enter-vr').textContent === 'Enter VR', null, { timeout: 10_000 });
  await xp.evaluate(() => { window.__xr.refuse = true; });
  await xp.click('#enter-vr');
  await xp.waitForFunction(() => document.getElementById('message').dataset.code === 'XR', null, { timeout: 10_000 });
  check(/VR could not start: the headset is busy/.test(await xp.textContent('#message')), 'a refused session is reported in words (code XR)');
  await context.close();
} finally {
  await browser.close();
}
fs.writeFileSync(path.join(OUT, 'tour-summary.json'), JSON.stringify(figures, null, 2));
console.log(`\ntour: ${checks} checks passed`);
