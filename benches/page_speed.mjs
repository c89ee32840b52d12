// The page's input → result on one panorama (issue 14): headless Chromium, CPU path (no WebGPU
// flag), FastDepth dropped through the file inputs with the full solver schedule, on the site
// served by scripts/www_server.mjs. Run against a cross-origin isolated server (threads) and one
// with --no-isolation (single-threaded). Prints one line per run and a final "RESULT" line (JSON:
// medians of the page's wall time and of each stage, seconds). A measurement, not a test.
//   node benches/page_speed.mjs --url URL --image PNG --model ONNX [--runs N] [--label TEXT]
// (run from the repository root after scripts/www_build.sh; playwright-core from tests/e2e)
import fs from 'node:fs';
import { createRequire } from 'node:module';

const require = createRequire(new URL('../tests/e2e/package.json', import.meta.url));
const { chromium } = require('playwright-core');
const args = Object.fromEntries(process.argv.slice(2).reduce((acc, a, i, all) => {
  if (a.startsWith('--')) acc.push([a.slice(2), all[i + 1]]);
  return acc;
}, []));
const runs = Number(args.runs ?? 1);
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
  headless: true,
  args: ['--headless=new', '--no-sandbox', '--disable-dev-shm-usage', '--disable-background-networking', '--disable-component-update', '--disable-sync', '--no-first-run'],
});
const rows = [];
let engineText = '';
try {
  const context = await browser.newContext({ serviceWorkers: 'block' });
  const page = await context.newPage();
  await page.goto(args.url);
  await page.waitForFunction(() => document.body.dataset.state === 'idle', null, { timeout: 120_000 });
  engineText = await page.locator('#engine').textContent();
  await page.selectOption('#views', '1'); // one cubemap, as the native and Node figures (issue 14)
  await page.setInputFiles('#model-input', { name: 'model.onnx', mimeType: 'application/octet-stream', buffer: fs.readFileSync(args.model) });
  for (let i = 0; i < runs; i++) {
    const before = await page.evaluate(() => window.rpg360Result?.runId ?? 0);
    const t = Date.now();
    await page.setInputFiles('#pano-input', { name: `pano${i}.png`, mimeType: 'image/png', buffer: fs.readFileSync(args.image) });
    await page.waitForFunction((b) => document.body.dataset.state === 'error' || (document.body.dataset.state === 'done' && (window.rpg360Result?.runId ?? 0) > b), before, { timeout: 600_000, polling: 50 });
    if ((await page.evaluate(() => document.body.dataset.state)) !== 'done') throw new Error(await page.locator('#message').textContent());
    const res = await page.evaluate(() => window.rpg360Result);
    const row = { wall: (Date.now() - t) / 1000, ...res.timings };
    rows.push(row);
    console.log(`run ${i + 1}/${runs}: ${res.width}×${res.height} ` + Object.entries(row).map(([k, v]) => `${k} ${v.toFixed(3)}`).join(' '));
  }
} finally {
  await browser.close();
}
const threads = Number(/run on (\d+) threads/.exec(engineText)?.[1] ?? 1);
const median = (xs) => [...xs].sort((a, b) => a - b)[Math.floor(xs.length / 2)];
const result = { label: args.label ?? args.url, threads, runs };
for (const k of Object.keys(rows[0])) result[k] = Number(median(rows.map((r) => r[k])).toFixed(4));
console.log('RESULT ' + JSON.stringify(result));
