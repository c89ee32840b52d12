// The page: inputs, progress, views, exports. All heavy work happens in worker.js, which owns the
// wasm instance; this file only moves bytes and draws. After the page has loaded nothing is
// fetched except what the user asks for (the sample panorama, the bundled model), both from this
// site. Test hooks: document.body.dataset.state (loading | idle | running | done | error) and
// window.rpg360Result (depth statistics of the last result); window.rpg360Viewer (the point cloud).
import { colourise, lut, niceTicks } from './colormap.js';
import { benchmarkWebGPUOffscreen, createViewer } from './viewer.js';

const $ = (id) => document.getElementById(id);
const el = {
  engine: $('engine'), drop: $('drop'), pano: $('pano-input'), sample: $('sample'), panoName: $('pano-name'),
  model: $('model-input'), modelName: $('model-name'), run: $('run'), cancel: $('cancel'), message: $('message'),
  progress: $('progress'), stages: $('stages'), results: $('results'), tabs: $('tabs'), before: $('before'),
  cmap: $('cmap'), cloudOptions: $('cloud-options'), camMode: $('cam-mode'), cloudColour: $('cloud-colour'),
  pointSize: $('point-size'), view2d: $('view2d'), view3d: $('view3d'), legend: $('legend'),
  legendBar: $('legend-bar'), legendTicks: $('legend-ticks'), cloudHelp: $('cloud-help'),
  backendRan: $('backend-ran'), stats: $('stats'), timings: $('timings').tBodies[0], method: $('method'),
  backend: $('backend'),
};

const STAGES = [
  ['decode', 'Decode'], ['model', 'Model + solver'], ['split', 'Cube faces'], ['inference', 'Inference'], ['prepare', 'Merge + graph'],
  ['align', 'Face alignment'], ['solve', 'Optimisation'],
];
const CLOUD_HELP = 'Drag to turn, wheel to zoom (orbit) or change the field of view (look around), arrow keys turn, double-click resets.';
const MAX_FILE_BYTES = 256 * 1024 * 1024;

const state = {
  panorama: null, // { name, bytes: ArrayBuffer }
  modelFile: null, // { name, bytes }
  bundled: null, // Promise<ArrayBuffer> of the verified bundled model
  runId: 0,
  running: null, // { id, started }
  queued: false,
  result: null,
  view: 'input',
  viewer: null,
  viewerError: null,
  exports: new Map(),
};

function setState(s) { document.body.dataset.state = s; }

let errorCount = 0;
function showMessage(text, code = '', info = false) {
  // Every error shown bumps data-errors on <body> (tests wait on it).
  if (text && !info) document.body.dataset.errors = String(++errorCount);
  el.message.hidden = !text;
  el.message.textContent = text ? (code && !info ? `${text} (${code})` : text) : '';
  el.message.dataset.code = code || '';
  el.message.classList.toggle('info', info);
}

// ---------------------------------------------------------------- the worker
let worker = null;
let engineReady = false;

function startWorker() {
  engineReady = false;
  el.run.disabled = true;
  worker = new Worker(new URL('./worker.js', import.meta.url), { type: 'module' });
  worker.onmessage = (ev) => onWorkerMessage(ev.data);
  worker.onerror = (ev) => {
    ev.preventDefault?.();
    if (!engineReady) {
      // The worker could not even start (its script or the engine failed to load): restarting
      // would fail the same way.
      const text = `The engine could not be loaded (${ev.message || 'worker script error'}).`;
      el.engine.textContent = text;
      showMessage(text, 'ENGINE');
      setState('error');
      return;
    }
    failRun(`The engine stopped (${ev.message || 'worker error'}); it has been restarted, try again.`, 'WORKER');
    restartWorker();
  };
}

function restartWorker() {
  worker?.terminate();
  for (const { reject } of state.exports.values()) reject(new Error('the engine restarted'));
  state.exports.clear();
  state.result = state.result ? { ...state.result, exportable: false } : null;
  startWorker();
}

function onWorkerMessage(m) {
  switch (m.type) {
    case 'ready':
      engineReady = true;
      el.engine.textContent = `Engine ${m.version} ready` +
        (m.backendInfo ? ` — solver: ${m.backendInfo.webgpu ? 'WebGPU available' : 'CPU'} (${m.backendInfo.reason})` : '');
      el.run.disabled = false;
      if (document.body.dataset.state === 'loading') setState('idle');
      if (state.queued) { state.queued = false; startRun(); }
      break;
    case 'fatal':
      el.engine.textContent = m.message;
      showMessage(m.message, 'ENGINE');
      setState('error');
      break;
    case 'progress':
      if (state.running?.id === m.id) onProgress(m);
      break;
    case 'result':
      if (state.running?.id !== m.id) break;
      if (state.queued) {
        // Finished before the cancel arrived, but the user has chosen a new input meanwhile.
        state.running = null;
        state.queued = false;
        startRun();
      } else onResult(m);
      break;
    case 'error':
      if (state.running?.id === m.id) {
        const again = state.queued;
        if (m.code === 'CANCELLED' && again) state.running = null;
        else failRun(m.message, m.code ?? 'ERROR');
        if (m.fatal) restartWorker();
        if (again && !m.fatal) { state.queued = false; startRun(); }
      }
      break;
    case 'exported':
    case 'export-error': {
      const p = state.exports.get(m.id);
      state.exports.delete(m.id);
      if (p) m.type === 'exported' ? p.resolve(m.bytes) : p.reject(new Error(m.message));
      break;
    }
  }
}

// ---------------------------------------------------------------- inputs
async function readFile(file) {
  if (file.size > MAX_FILE_BYTES) throw Object.assign(new Error(`${file.name} is ${(file.size / 2 ** 20).toFixed(0)} MB; the limit is ${MAX_FILE_BYTES / 2 ** 20} MB`), { code: 'TOO_LARGE' });
  return file.arrayBuffer();
}

function isModelName(name) { return /\.onnx$/i.test(name); }

async function setPanorama(name, bytes, autoRun = true) {
  state.panorama = { name, bytes };
  // The shown result must belong to the shown input: drop the previous one.
  state.result = null;
  window.rpg360Result = null;
  el.backendRan.textContent = '';
  el.stats.textContent = '';
  el.timings.replaceChildren();
  el.panoName.textContent = `Panorama: ${name} (${(bytes.byteLength / 1024).toFixed(0)} KB)`;
  showPreview(bytes);
  if (autoRun) requestRun();
}

async function showPreview(bytes) {
  // Shows the chosen image at once (the engine decodes it again; if this fails the engine's error
  // message says why).
  try {
    const bmp = await createImageBitmap(new Blob([bytes]));
    if (state.result) return;
    el.results.hidden = false;
    selectView('input');
    el.view2d.width = bmp.width;
    el.view2d.height = bmp.height;
    el.view2d.getContext('2d').drawImage(bmp, 0, 0);
    bmp.close();
  } catch { /* not an image the browser can show: the engine reports it */ }
}

function setModelFile(name, bytes) {
  state.modelFile = { name, bytes };
  document.querySelector('input[name=model][value=file]').checked = true;
  el.modelName.textContent = `Model: ${name} (${(bytes.byteLength / 2 ** 20).toFixed(1)} MB)`;
}

async function takeFiles(files) {
  let pano = null;
  for (const f of files) {
    try {
      if (isModelName(f.name)) setModelFile(f.name, await readFile(f));
      else pano = f;
    } catch (e) { showMessage(e.message, e.code); }
  }
  if (pano) {
    try { await setPanorama(pano.name, await readFile(pano)); } catch (e) { showMessage(e.message, e.code); setState('error'); }
  }
}

el.pano.addEventListener('change', () => { if (el.pano.files.length) takeFiles([...el.pano.files]); el.pano.value = ''; });
el.model.addEventListener('change', async () => {
  const f = el.model.files[0];
  el.model.value = '';
  if (!f) return;
  try { setModelFile(f.name, await readFile(f)); } catch (e) { showMessage(e.message, e.code); }
});
for (const t of ['dragenter', 'dragover']) el.drop.addEventListener(t, (e) => { e.preventDefault(); el.drop.classList.add('over'); });
for (const t of ['dragleave', 'drop']) el.drop.addEventListener(t, () => el.drop.classList.remove('over'));
el.drop.addEventListener('drop', (e) => { e.preventDefault(); takeFiles([...e.dataTransfer.files]); });
// A file dropped anywhere else must not navigate away from the page.
window.addEventListener('dragover', (e) => e.preventDefault());
window.addEventListener('drop', (e) => e.preventDefault());

el.sample.addEventListener('click', async () => {
  el.sample.disabled = true;
  try {
    const r = await fetch('sample/da2_a0.png');
    if (!r.ok) throw new Error(`the sample panorama could not be loaded (HTTP ${r.status})`);
    await setPanorama('sample da2_a0.png', await r.arrayBuffer());
  } catch (e) { showMessage(e.message, 'SAMPLE'); setState('error'); } finally { el.sample.disabled = false; }
});

const hex = (buf) => [...new Uint8Array(buf)].map((b) => b.toString(16).padStart(2, '0')).join('');

/** Fetches the bundled model once, checking its sha256 against models-manifest.json. */
function bundledModel() {
  if (!state.bundled) {
    state.bundled = (async () => {
      const mr = await fetch('models-manifest.json');
      if (!mr.ok) throw new Error(`models-manifest.json could not be loaded (HTTP ${mr.status})`);
      const entry = (await mr.json()).models?.find((m) => m.id === 'fastdepth');
      if (!entry?.sha256) throw new Error('models-manifest.json has no sha256 for fastdepth');
      const r = await fetch('models/fastdepth.onnx');
      if (!r.ok) throw new Error(`the bundled model could not be loaded (HTTP ${r.status})`);
      const bytes = await r.arrayBuffer();
      const got = hex(await crypto.subtle.digest('SHA-256', bytes));
      if (got !== entry.sha256) throw new Error(`the bundled model's sha256 is ${got}, but models-manifest.json says ${entry.sha256}: refusing to use it`);
      return bytes;
    })();
    state.bundled.catch(() => { state.bundled = null; });
  }
  return state.bundled;
}

function factsFromForm() {
  const facts = {};
  const num = (id) => { const v = $(id).value.trim(); return v === '' ? undefined : Number(v); };
  const three = (id) => {
    const v = $(id).value.trim();
    if (!v) return undefined;
    const a = v.split(/[\s,]+/).map(Number);
    if (a.length !== 3 || a.some((x) => !Number.isFinite(x))) throw Object.assign(new Error(`${id.slice(2)} needs three numbers`), { code: 'BAD_OPTION' });
    return a;
  };
  const m = num('f-multiple'); if (m !== undefined) facts.inputMultiple = m;
  const s = num('f-scale'); if (s !== undefined) facts.inputScale = s;
  const mean = three('f-mean'); if (mean) facts.inputMean = mean;
  const std = three('f-std'); if (std) facts.inputStd = std;
  const meaning = $('f-meaning').value; if (meaning) facts.outputMeaning = meaning;
  return Object.keys(facts).length ? facts : undefined;
}

function iterationsFromForm() {
  const v = $('iterations').value.trim();
  if (!v) return undefined;
  const a = v.split(/[\s,]+/).map(Number);
  if (a.length !== 3 || a.some((x) => !Number.isInteger(x) || x < 1)) {
    throw Object.assign(new Error(`Iterations per level needs three whole numbers ≥ 1 (coarse, middle, full size), e.g. 300,150,30; got "${v}"`), { code: 'BAD_OPTION' });
  }
  return a;
}

// ---------------------------------------------------------------- running
function requestRun() {
  if (state.running) {
    state.queued = true;
    worker.postMessage({ type: 'cancel', id: state.running.id });
    return;
  }
  if (!engineReady) { state.queued = true; return; }
  startRun();
}

async function startRun() {
  if (!state.panorama) { showMessage('Choose a panorama first (or try the sample).', 'NO_PANORAMA'); return; }
  const id = ++state.runId;
  const started = performance.now();
  state.running = { id, started, stageStart: started, lastStage: null, seen: {} };
  setState('running');
  showMessage('');
  el.run.disabled = true;
  el.cancel.disabled = false;
  resetProgress();
  try {
    const useFile = document.querySelector('input[name=model]:checked').value === 'file';
    let model;
    if (useFile) {
      if (!state.modelFile) throw Object.assign(new Error('"My own ONNX file" is selected but no model file was chosen'), { code: 'NO_MODEL' });
      model = state.modelFile.bytes;
      markStage('model', `your file ${state.modelFile.name}`, 1);
    } else {
      markStage('model', 'fetching and checking the bundled model…');
      const t = performance.now();
      model = await bundledModel();
      markStage('model', `bundled FastDepth, sha256 checked — ${((performance.now() - t) / 1000).toFixed(2)} s`, 1);
    }
    if (state.running?.id !== id) return; // cancelled meanwhile
    const options = { method: el.method.value, backend: el.backend.value };
    const iterations = iterationsFromForm();
    if (iterations) options.params = { iterations };
    const facts = useFile ? factsFromForm() : undefined;
    if (facts) options.facts = facts;
    state.running.posted = performance.now();
    // Copies (not transfers): the page keeps the bytes for the next try.
    worker.postMessage({ type: 'run', id, image: state.panorama.bytes, model, options });
  } catch (e) {
    failRun(e.message, e.code ?? 'ERROR');
  }
}

el.run.addEventListener('click', () => requestRun());
el.cancel.addEventListener('click', () => {
  if (!state.running) return;
  state.queued = false;
  if (state.running.posted) worker.postMessage({ type: 'cancel', id: state.running.id });
  else failRun('Cancelled.', 'CANCELLED');
  el.cancel.disabled = true;
});

function failRun(message, code) {
  state.running = null;
  el.run.disabled = !engineReady;
  el.cancel.disabled = true;
  if (code === 'CANCELLED') {
    showMessage('Cancelled. The page is ready for the next try.', code, true);
    setState(state.result ? 'done' : 'idle');
  } else {
    showMessage(message, code);
    setState('error');
  }
  el.progress.querySelectorAll('li.active').forEach((li) => { li.classList.remove('active'); li.classList.add('pending'); });
}

// ---------------------------------------------------------------- progress
function resetProgress() {
  el.progress.hidden = false;
  el.stages.replaceChildren();
  for (const [key, label] of [['model', 'Model'], ...STAGES]) {
    const li = document.createElement('li');
    li.dataset.stage = key;
    li.className = 'pending';
    const name = document.createElement('span'); name.textContent = label;
    const bar = document.createElement('progress'); bar.max = 1; bar.value = 0;
    const detail = document.createElement('span'); detail.className = 'detail';
    li.append(name, bar, detail);
    el.stages.append(li);
  }
}

function markStage(key, detail, fraction) {
  const items = [...el.stages.children];
  const idx = items.findIndex((li) => li.dataset.stage === key);
  items.forEach((li, i) => {
    if (i < idx && !li.classList.contains('done')) { li.className = 'done'; li.querySelector('progress').value = 1; }
  });
  const li = items[idx];
  if (!li) return;
  li.className = 'active';
  if (fraction !== undefined) li.querySelector('progress').value = fraction;
  else li.querySelector('progress').removeAttribute('value'); // indeterminate
  if (detail !== undefined) li.querySelector('.detail').textContent = detail;
}

function onProgress({ stage, done, total, info }) {
  const r = state.running;
  const now = performance.now();
  if (stage !== r.lastStage) {
    // Close the previous stage's row with the time it took (as seen by the page).
    const prev = r.lastStage && el.stages.querySelector(`li[data-stage="${r.lastStage}"] .detail`);
    if (prev) prev.textContent = `${prev.textContent ? `${prev.textContent} — ` : ''}${((now - r.stageStart) / 1000).toFixed(2)} s`;
    r.lastStage = stage;
    r.stageStart = now;
  }
  // A summary of what was reported, for the tests: calls, last done/total, solve levels seen.
  const seen = (r.seen[stage] ??= { calls: 0, done: 0, total: 0, levels: [] });
  seen.calls++; seen.done = done; seen.total = total;
  if (stage === 'solve' && info && !seen.levels.includes(info.level)) seen.levels.push(info.level);
  if (stage === 'done') return;
  if (stage === 'inference') markStage(stage, `face ${done} of ${total || 6}`, total ? done / total : undefined);
  else if (stage === 'solve') {
    const lv = info && info.levels ? `level ${info.level + 1}/${info.levels}, ` : '';
    const loss = info && Number.isFinite(info.loss) ? `, loss ${info.loss.toPrecision(4)}` : '';
    markStage(stage, `${lv}iteration ${done}/${total}${loss}`, total ? done / total : undefined);
  } else markStage(stage, total > 1 ? `${done}/${total}` : '', total > 1 ? done / total : undefined);
}

// ---------------------------------------------------------------- results
function onResult(m) {
  const elapsed = performance.now() - state.running.started;
  const progress = state.running.seen;
  state.running = null;
  el.cancel.disabled = true;
  el.run.disabled = false;
  [...el.stages.children].forEach((li) => { li.className = 'done'; li.querySelector('progress').value = 1; });
  state.result = { ...m, elapsedMs: elapsed, cache: new Map(), exportable: true };
  const s = m.stats;
  window.rpg360Result = {
    width: m.width, height: m.height, backend: m.backend, backendReason: m.backendReason, method: m.method,
    min: s.min, median: s.median, max: s.max, mean: s.mean, validPixels: s.count,
    before: m.statsBefore ? { min: m.statsBefore.min, median: m.statsBefore.median, max: m.statsBefore.max } : null,
    timings: m.timings, elapsedMs: elapsed, workerMs: m.workerMs, scalesAligned: m.scalesAligned, scalesFinal: m.scalesFinal,
    invalidFacePixels: m.invalidFacePixels, runId: m.id, progress,
  };
  el.results.hidden = false;
  el.before.disabled = !m.merged;
  el.before.checked = false;
  el.backendRan.textContent = `${m.backend === 'webgpu' ? 'WebGPU' : 'CPU'} solver — ${m.backendReason || 'no reason given'}. Method: ${m.method}.`;
  const f = (x) => (Number.isFinite(x) ? x.toFixed(2) : '—');
  el.stats.textContent = `${m.width}×${m.height}, ${s.count} valid pixels; min ${f(s.min)} m, median ${f(s.median)} m, max ${f(s.max)} m` +
    (m.invalidFacePixels ? `; ${m.invalidFacePixels} face pixels had no usable depth and were filled` : '');
  renderTimings(m.timings, elapsed);
  if (state.viewer) uploadCloud();
  drawView();
  setState('done');
}

function renderTimings(t, elapsed) {
  const rows = [];
  if (t) for (const k of ['decode', 'model', 'split', 'inference', 'prepare', 'align', 'solve', 'total']) if (k in t) rows.push([k, `${(t[k] * 1000).toFixed(0)} ms`]);
  rows.push(['page: input → result', `${elapsed.toFixed(0)} ms`]);
  el.timings.replaceChildren(...rows.map(([k, v]) => {
    const tr = document.createElement('tr');
    const a = document.createElement('td'); a.textContent = k;
    const b = document.createElement('td'); b.textContent = v;
    tr.append(a, b);
    return tr;
  }));
}

function currentDepth() {
  const r = state.result;
  return el.before.checked && r.merged ? r.merged : r.depth;
}

function depthRange() {
  const s = state.result.stats;
  return [s.p02, s.p98 > s.p02 ? s.p98 : s.max];
}

function selectView(view) {
  state.view = view;
  for (const b of el.tabs.querySelectorAll('button')) b.setAttribute('aria-selected', String(b.dataset.view === view));
  drawView();
}

el.tabs.addEventListener('click', (e) => { const v = e.target.closest('button')?.dataset.view; if (v) selectView(v); });
el.before.addEventListener('change', () => { if (state.viewer && state.result) state.viewer.setDepth(currentDepth()); drawView(); });
el.cmap.addEventListener('change', () => { state.viewer?.setColourMap(el.cmap.value); drawView(); });
el.camMode.addEventListener('change', () => state.viewer?.setCamera(el.camMode.value));
el.cloudColour.addEventListener('change', () => state.viewer?.setColourMode(el.cloudColour.value, state.result ? depthRange() : null));
$('cut-ceiling').addEventListener('change', (e) => state.viewer?.setCutCeiling(e.target.checked));
el.pointSize.addEventListener('input', () => state.viewer?.setPointSize(Number(el.pointSize.value)));

function image2d(key, make) {
  const r = state.result;
  if (!r.cache.has(key)) {
    const img = new ImageData(r.width, r.height);
    make(img.data);
    r.cache.set(key, img);
  }
  return r.cache.get(key);
}

function drawView() {
  const view = state.view;
  const is3d = view === 'cloud';
  el.view3d.hidden = !is3d;
  el.view2d.hidden = is3d;
  el.cloudOptions.hidden = !is3d;
  el.cloudHelp.hidden = !is3d;
  el.legend.hidden = !(view === 'depth' || (is3d && el.cloudColour.value === 'depth'));
  const r = state.result;
  if (!r) return;
  if (is3d) { showCloud(); drawLegend(); return; }
  let img;
  if (view === 'input') {
    if (!r.rgba) return;
    img = image2d('input', (d) => d.set(r.rgba));
  } else if (view === 'depth') {
    const [lo, hi] = depthRange();
    const before = el.before.checked && r.merged;
    img = image2d(`depth-${before}-${el.cmap.value}`, (d) => colourise(currentDepth(), lo, hi, el.cmap.value, d));
    drawLegend();
  } else if (view === 'normals') {
    img = image2d('normals', (d) => {
      const n = r.normals;
      for (let i = 0, j = 0; i < d.length; i += 4, j += 3) {
        d[i] = (n[j] * 0.5 + 0.5) * 255; d[i + 1] = (n[j + 1] * 0.5 + 0.5) * 255; d[i + 2] = (n[j + 2] * 0.5 + 0.5) * 255; d[i + 3] = 255;
      }
    });
  } else if (view === 'confidence') {
    img = image2d(`confidence-${el.cmap.value}`, (d) => {
      const c = r.confidence;
      let max = 0;
      for (let i = 0; i < c.length; i++) if (c[i] > max && Number.isFinite(c[i])) max = c[i];
      const table = lut('viridis');
      for (let i = 0; i < c.length; i++) {
        const t = max > 0 && Number.isFinite(c[i]) ? Math.max(0, Math.min(1, c[i] / max)) : 0;
        const k = Math.round(t * 255) * 3;
        d[i * 4] = table[k]; d[i * 4 + 1] = table[k + 1]; d[i * 4 + 2] = table[k + 2]; d[i * 4 + 3] = 255;
      }
    });
  }
  if (!img) return;
  el.view2d.width = img.width;
  el.view2d.height = img.height;
  el.view2d.getContext('2d').putImageData(img, 0, 0);
}

function drawLegend() {
  const [lo, hi] = depthRange();
  const ctx = el.legendBar.getContext('2d');
  const table = lut(el.cmap.value);
  const img = ctx.createImageData(256, 1);
  for (let i = 0; i < 256; i++) { img.data.set([table[i * 3], table[i * 3 + 1], table[i * 3 + 2], 255], i * 4); }
  el.legendBar.height = 1;
  ctx.putImageData(img, 0, 0);
  const spans = [];
  const label = (t, text) => { const s = document.createElement('span'); s.style.left = `${((t - lo) / (hi - lo)) * 100}%`; s.textContent = text; spans.push(s); };
  label(lo, `${lo.toFixed(2)} m`);
  for (const t of niceTicks(lo, hi, 5)) if ((t - lo) / (hi - lo) > 0.12 && (hi - t) / (hi - lo) > 0.12) label(t, `${t} m`);
  label(hi, `${hi.toFixed(2)} m`);
  el.legendTicks.replaceChildren(...spans);
}

function showCloud() {
  if (state.viewerError) { showMessage(state.viewerError, 'VIEWER'); return; }
  if (state.viewer) { state.viewer.requestRender(); return; }
  if (state.viewerStarting) return;
  // WebGPU where available (?renderer=webgl2 forces WebGL2), WebGL2 otherwise.
  const prefer = new URLSearchParams(location.search).get('renderer') ?? 'auto';
  state.viewerStarting = createViewer(el.view3d, prefer).then((v) => {
    state.viewer = v;
    el.view3d = v.canvas; // a fresh element if WebGPU had to give the canvas up
    window.rpg360Viewer = v;
    v.setColourMap(el.cmap.value);
    v.setPointSize(Number(el.pointSize.value));
    v.setCamera(el.camMode.value);
    v.setCutCeiling($('cut-ceiling').checked);
    el.cloudHelp.textContent = `${v.renderer === 'webgpu' ? 'WebGPU' : 'WebGL2'} renderer (${v.why}). ` + CLOUD_HELP;
    if (state.result) uploadCloud();
  }, (e) => {
    state.viewerError = `The point cloud cannot be drawn: ${e.message}`;
    showMessage(state.viewerError, 'VIEWER');
  }).finally(() => { state.viewerStarting = null; });
}

function uploadCloud() {
  const r = state.result;
  state.viewer.setData(r.width, r.height, currentDepth(), r.rgba, r.stats.median);
  state.viewer.setColourMode(el.cloudColour.value, depthRange());
  state.viewer.resetView();
}

/** Test hook: frame time of the WebGPU renderer offscreen with the current result (or null). */
window.rpg360BenchWebGPU = (frames = 3) => {
  const r = state.result;
  if (!r) return Promise.reject(new Error('no result yet'));
  return benchmarkWebGPUOffscreen(r.width, r.height, currentDepth(), r.rgba, r.stats.median, frames);
};

// ---------------------------------------------------------------- exports
const EXPORTS = {
  depthPng16: ['depth16.png', 'image/png'], depthExr: ['depth.exr', 'image/x-exr'], normalsPng: ['normals.png', 'image/png'],
  pointsPly: ['points.ply', 'application/octet-stream'], sceneGlb: ['scene.glb', 'model/gltf-binary'],
};
let exportId = 0;

document.querySelector('.exports').addEventListener('click', async (e) => {
  const button = e.target.closest('button[data-export]');
  if (!button) return;
  const kind = button.dataset.export;
  if (!state.result?.exportable) { showMessage('There is no result to export (run the estimation first).', 'NO_RESULT'); return; }
  button.disabled = true;
  try {
    const id = ++exportId;
    const bytes = await new Promise((resolve, reject) => {
      state.exports.set(id, { resolve, reject });
      worker.postMessage({ type: 'export', id, kind });
    });
    const [suffix, mime] = EXPORTS[kind];
    const base = (state.panorama?.name ?? 'panorama').replace(/^sample /, '').replace(/\.[^.]+$/, '');
    const url = URL.createObjectURL(new Blob([bytes], { type: mime }));
    const a = document.createElement('a');
    a.href = url;
    a.download = `${base}-${suffix}`;
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 60_000);
  } catch (err) {
    showMessage(`Export failed: ${err.message}`, 'EXPORT');
  } finally {
    button.disabled = false;
  }
});

// ---------------------------------------------------------------- start
startWorker();
if ('serviceWorker' in navigator && location.protocol !== 'file:') {
  navigator.serviceWorker.register('sw.js').catch((e) => console.warn('service worker not registered:', e.message));
}
