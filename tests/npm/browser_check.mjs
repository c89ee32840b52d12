// Serves a built web app (the Vite example's dist/) from a tiny static server on 127.0.0.1 and
// opens it in headless Chromium (playwright-core, the system Chromium): waits until the depth
// canvas is drawn, checks its pixels, and checks that no request left the origin.
//   node browser_check.mjs DIST_DIR 'QUERY' [SCREENSHOT.png]
import { createServer } from 'node:http';
import { readFile, stat, writeFile } from 'node:fs/promises';
import { extname, join, normalize, resolve } from 'node:path';
import { chromium } from 'playwright-core';

const [distArg, query = '?auto=1', shot] = process.argv.slice(2);
if (!distArg) throw new Error("usage: node browser_check.mjs DIST_DIR 'QUERY' [SCREENSHOT.png]");
const dist = resolve(distArg);
const timeoutMs = Number(process.env.RPG360_BROWSER_TIMEOUT_S || 300) * 1000;

const TYPES = {
  '.html': 'text/html; charset=utf-8',
  '.js': 'text/javascript; charset=utf-8',
  '.mjs': 'text/javascript; charset=utf-8',
  '.css': 'text/css; charset=utf-8',
  '.wasm': 'application/wasm',
  '.json': 'application/json',
  '.png': 'image/png',
  '.jpg': 'image/jpeg',
  '.svg': 'image/svg+xml',
  '.onnx': 'application/octet-stream',
};
const served = [];
const server = createServer(async (req, res) => {
  const path = decodeURIComponent(new URL(req.url, 'http://x').pathname);
  const file = normalize(join(dist, path.endsWith('/') ? path + 'index.html' : path));
  try {
    if (!file.startsWith(dist)) throw new Error('outside');
    if (!(await stat(file)).isFile()) throw new Error('not a file');
    const body = await readFile(file);
    res.writeHead(200, { 'content-type': TYPES[extname(file)] || 'application/octet-stream', 'content-length': body.length });
    res.end(body);
    served.push(`200 ${path}`);
  } catch {
    res.writeHead(404, { 'content-type': 'text/plain' });
    res.end('not found');
    served.push(`404 ${path}`);
  }
});
await new Promise((r) => server.listen(0, '127.0.0.1', r));
const origin = `http://127.0.0.1:${server.address().port}`;

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  headless: true,
  // (playwright gives the browser a fresh temporary profile of its own)
  args: [
    '--no-sandbox',
    '--disable-dev-shm-usage',
    '--disable-background-networking',
    '--disable-component-update',
    '--disable-sync',
    '--no-first-run',
    '--disable-default-apps',
    // RPG360_WEBGPU=1: WebGPU (SwiftShader, inside Chromium) so that backend 'auto' can pick it
    ...(process.env.RPG360_WEBGPU === '1' ? ['--enable-unsafe-webgpu', '--enable-features=Vulkan', '--use-angle=swiftshader'] : []),
  ],
});
let failed = false;
try {
  const context = await browser.newContext();
  const foreign = [];
  // every request of the page and of its workers goes through here; others are refused
  await context.route('**/*', (route) => {
    const url = route.request().url();
    if (url.startsWith(origin + '/') || url.startsWith('data:') || url.startsWith('blob:')) return route.continue();
    foreign.push(url);
    return route.abort('blockedbyclient');
  });
  const page = await context.newPage();
  const requests = [];
  page.on('request', (r) => requests.push(r.url()));
  page.on('console', (m) => console.log(`[page ${m.type()}] ${m.text()}`));
  const errors = [];
  page.on('pageerror', (e) => errors.push(e.message));
  page.on('worker', (w) => console.log(`[browser_check] worker started: ${w.url().replace(origin, '')}`));

  const t0 = Date.now();
  await page.goto(`${origin}/${query}`);
  const handle = await page.waitForFunction(
    () => {
      const s = document.getElementById('depth')?.dataset.state;
      return s === 'done' || s === 'error' || s === 'cancelled' ? s : null;
    },
    undefined,
    { timeout: timeoutMs, polling: 500 },
  );
  const state = await handle.jsonValue();
  const seconds = ((Date.now() - t0) / 1000).toFixed(1);
  const statusText = await page.textContent('#status');
  console.log(`[browser_check] state ${state} after ${seconds} s:\n${statusText}`);
  const problems = [];
  if (foreign.length) problems.push(`requests left the origin: ${foreign.join(', ')}`);
  if (state !== 'done') throw new Error([`the example did not draw a depth map: ${statusText}`, ...problems].join('; '));

  // the canvas: the panorama's size, and a real picture (many colours, few blank pixels)
  const px = await page.evaluate(() => {
    const c = document.getElementById('depth');
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let blank = 0;
    const colours = new Set();
    for (let i = 0; i < d.length; i += 4) {
      if (d[i + 3] === 0 || (d[i] === 0 && d[i + 1] === 0 && d[i + 2] === 0)) blank++;
      colours.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]);
    }
    return { width: c.width, height: c.height, blank, colours: colours.size, median: Number(c.dataset.median), backend: c.dataset.backend };
  });
  console.log(`[browser_check] canvas ${px.width}×${px.height}, ${px.colours} colours, ${px.blank} blank pixels, median ${px.median.toFixed(2)} m, backend ${px.backend}`);
  if (shot) await writeFile(shot, await page.screenshot({ fullPage: true }));
  const want = Number(new URLSearchParams(query).get('width') || 1024);
  if (px.width !== want || px.height !== want / 2) problems.push(`canvas is ${px.width}×${px.height}, expected ${want}×${want / 2}`);
  if (px.blank > 0.01 * px.width * px.height) problems.push(`${px.blank} blank pixels`);
  if (px.colours < 50) problems.push(`only ${px.colours} colours: not a depth map`);
  if (!(px.median > 0.3 && px.median < 10)) problems.push(`median depth ${px.median} m is not within 0.3–10 m`);
  if (errors.length) problems.push(`page errors: ${errors.join(' | ')}`);
  const offOrigin = requests.filter((u) => !(u.startsWith(origin + '/') || u.startsWith('data:') || u.startsWith('blob:')));
  if (offOrigin.length) problems.push(`requests left the origin: ${offOrigin.join(', ')}`);
  if (!served.some((s) => s.startsWith('200 ') && s.endsWith('.wasm'))) problems.push(`no .wasm was served: ${served.join(', ')}`);
  console.log(`[browser_check] served: ${served.join(', ')}`);
  if (problems.length) throw new Error(problems.join('; '));
  console.log(`[browser_check] ok: depth map drawn, ${requests.length} requests, all to ${origin}`);
} catch (e) {
  failed = true;
  console.error(`[browser_check] FAILED: ${e.message}`);
} finally {
  await browser.close();
  server.close();
}
process.exit(failed ? 1 : 0);
