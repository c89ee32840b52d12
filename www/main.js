// The page: wires the modules together and owns the life of a run (start, queue a new input
// behind the running one, cancel, result, failure). All heavy work happens in worker.js, which
// owns the wasm instance through the npm package's core; the page only moves bytes and draws.
// After load nothing is fetched except what the user asks for (the sample panorama; the bundled
// model, fetched and sha256-checked by the worker), both from this site.
//   store.js      the state (one object passed around) and its events
//   status.js     the message line and data-state / data-errors (test hooks)
//   inputs.js     file pickers, drag and drop, the sample, the model choice, the settings form
//   worker-client.js + messages.js   the worker and the typed messages to and from it
//   progress.js   the stage list;  views.js, summary.js   the result;  exports.js   downloads
// Test hook: window.rpg360Result (depth statistics, backend, timings, progress of the last result).
import { setupExports } from './exports.js';
import { cpuEngineInWords, solverInWords } from './friendly.js';
import { setupInputs } from './inputs.js';
import { modelInWords } from './model-info.js';
import { createProgress } from './progress.js';
import { createStatus } from './status.js';
import { createStore } from './store.js';
import { setupSummary } from './summary.js';
import { setupTour } from './tour.js';
import { setupViews } from './views.js';
import { setupXR } from './xr.js';
import { EngineClient } from './worker-client.js';

const store = createStore();
const status = createStatus();
const progress = createProgress();
const runButton = document.getElementById('run');
const cancelButton = document.getElementById('cancel');

// The watchdog's limit: 120 s without any progress (`?watchdog=SECONDS` changes it; the tests
// use a tiny one to prove that a stalled run is stopped and the page recovers).
const stallSeconds = Number(new URLSearchParams(location.search).get('watchdog')) || 120;
const engine = new EngineClient({
  ready(m) {
    const b = m.backendInfo;
    store.engine = b;
    store.engineVersion = m.version;
    const words = b ? ` ${solverInWords(b.reason, { webgpu: b.webgpu, threads: b.threads })} ${cpuEngineInWords(b)}` : '';
    status.engine(`Engine ${m.version} ready.${words}`, b ? `${b.reason}; CPU engine: ${b.threadsReason}` : '');
    exportsUi.setFormats(m.exports);
    runButton.disabled = false;
    if (status.state === 'loading') status.state = 'idle';
    if (store.queued) { store.queued = false; startRun(); } else tour.pump();
  },
  fatal(text) {
    status.engine(text);
    status.show(text, 'ENGINE');
    status.state = 'error';
  },
  progress(m) {
    if (tour.owns(m.id)) tour.progress(m);
    else if (store.running?.id === m.id) store.running.tracker.report(m);
  },
  result(m) {
    if (tour.owns(m.id)) { tour.result(m); return; }
    if (store.running?.id !== m.id) return;
    if (store.queued) {
      // Finished before the cancel arrived, but the user has chosen a new input meanwhile.
      store.running = null;
      store.queued = false;
      startRun();
    } else finish(m);
  },
  error(m) {
    if (m.fatal && store.result) store.result.exportable = false; // the worker was restarted
    if (tour.owns(m.id)) { tour.error(m); return; }
    if (store.running?.id !== m.id) return;
    const again = store.queued;
    if (m.code === 'CANCELLED' && again) store.running = null;
    else fail(m.message, m.code ?? 'ERROR');
    // (after a restart the queued run starts when the new worker is ready)
    if (again && engine.ready) { store.queued = false; startRun(); }
  },
  crashed(text) {
    if (store.result) store.result.exportable = false;
    if (tour.busy()) tour.crashed(text);
    else fail(text, 'WORKER');
  },
}, { stallSeconds });

const inputs = setupInputs(store, status);
setupViews(store, status);
setupSummary(store);
const exportsUi = setupExports(store, engine, status);
const tour = setupTour(store, status, engine, inputs);
store.on('tour-add', (files) => tour.add(files));
setupXR(document.getElementById('enter-vr'), { status, source: (step) => xrSource(step) });

function requestRun() {
  if (tour.busy()) {
    // The page's own run goes first: the tour's item stops and runs again after it.
    store.queued = true;
    tour.yieldEngine(() => { store.queued = false; if (engine.ready) startRun(); });
    return;
  }
  if (store.running) {
    store.queued = true;
    engine.cancel(store.running.id);
    return;
  }
  if (!engine.ready) { store.queued = true; return; }
  startRun();
}

function startRun() {
  if (!store.panorama) { status.show('Choose a panorama first (or try the sample).', 'NO_PANORAMA'); return; }
  const id = ++store.runId;
  store.running = { id, started: performance.now(), tracker: progress.start() };
  status.state = 'running';
  status.show('');
  runButton.disabled = true;
  cancelButton.disabled = false;
  try {
    const { model, options } = inputs.runSettings();
    engine.run(id, store.panorama.bytes, model, options);
  } catch (e) {
    fail(e.message, e.code ?? 'ERROR');
  }
}

function finish(m) {
  const elapsedMs = performance.now() - store.running.started;
  const seen = store.running.tracker.seen;
  store.running = null;
  cancelButton.disabled = true;
  runButton.disabled = false;
  progress.finish();
  store.result = { ...m, elapsedMs, cache: new Map(), exportable: true };
  const s = m.stats;
  window.rpg360Result = {
    width: m.width, height: m.height, inputWidth: m.inputWidth, inputHeight: m.inputHeight, backend: m.backend, backendReason: m.backendReason, method: m.method,
    min: s.min, median: s.median, max: s.max, mean: s.mean, validPixels: s.count,
    before: m.statsBefore ? { min: m.statsBefore.min, median: m.statsBefore.median, max: m.statsBefore.max } : null,
    timings: m.timings, elapsedMs, workerMs: m.workerMs, scalesAligned: m.scalesAligned, scalesFinal: m.scalesFinal,
    invalidFacePixels: m.invalidFacePixels, modelReused: m.modelReused, runId: m.id, progress: seen,
  };
  store.emit('result', store.result);
  status.state = 'done';
  tour.pump();
}

function fail(message, code) {
  store.running = null;
  runButton.disabled = !engine.ready;
  cancelButton.disabled = true;
  if (code === 'CANCELLED') {
    status.show('Cancelled. The page is ready for the next try.', code, true);
    status.state = store.result ? 'done' : 'idle';
  } else {
    status.show(message, code);
    status.state = 'error';
  }
  progress.stop();
  tour.pump();
}

/**
 * What VR shows (xr.js): step 0 the shown result; ±k the tour's finished item k after or before
 * it (the first finished item when the shown result is not a tour item).
 */
async function xrSource(step) {
  const r = store.result;
  if (step === 0) return r ? { width: r.width, height: r.height, depth: r.depth, texture: { width: r.width, height: r.height, rgba: r.rgba } } : null;
  const done = tour.doneItems();
  if (!done.length) return null;
  const at = done.findIndex((it) => it.id === r?.tour?.id);
  const k = (((at < 0 ? (step > 0 ? step - 1 : step) : at + step) % done.length) + done.length) % done.length;
  const x = await tour.load(done[k]);
  return { width: x.width, height: x.height, depth: x.depth, texture: { width: x.width, height: x.height, rgba: x.rgba } };
}

// A dropped model is described before it runs: family, output meaning, normals, input, time.
store.on('model-file', async (file) => {
  const info = document.getElementById('model-info');
  const faceSize = Math.round(Math.min(Number(document.getElementById('working-width').value) || 1536, 16384) / 4);
  info.textContent = 'Looking at the model…';
  delete info.dataset.family;
  try {
    const d = await engine.inspectModel(file.bytes, faceSize);
    if (store.modelFile !== file) return; // another model was dropped meanwhile
    info.replaceChildren(...modelInWords(d, faceSize).map((t) => Object.assign(document.createElement('div'), { textContent: t })));
    info.dataset.family = d.family ?? 'unknown';
    info.dataset.meaning = d.meaning ?? 'unknown';
    if (d.missingFacts.length) document.getElementById('facts').open = true;
  } catch (e) {
    if (store.modelFile === file) info.textContent = `This file cannot be used as a model: ${e.message}`;
  }
});

store.on('panorama', () => {
  // The shown result must belong to the shown input: drop the previous one.
  store.result = null;
  window.rpg360Result = null;
  store.emit('cleared');
  requestRun();
});
runButton.addEventListener('click', () => requestRun());
cancelButton.addEventListener('click', () => {
  if (!store.running) return;
  store.queued = false;
  engine.cancel(store.running.id);
  cancelButton.disabled = true;
});

engine.start();
if ('serviceWorker' in navigator && location.protocol !== 'file:') {
  navigator.serviceWorker.register('sw.js').catch((e) => console.warn('service worker not registered:', e.message));
}
