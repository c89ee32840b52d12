// The module Web Worker that owns the wasm instance (DESIGN.md §7). It is a client of the npm
// package's JS core, which www_build.sh puts in pkg/ next to the wasm-pack build: the yield to
// the event loop (so a cancel arrives), the model's sha256 check, the option checks, the result
// extraction and the export formats all come from there. This file only turns messages
// (messages.js) into calls of that API and back.
import init, { backendInfo, estimateDepth, inspectModel, listModels, loadModel, version } from './pkg/index.js';
import { EXPORT_FORMATS, exportAs, memoryWatch } from './pkg/core.js';
import { LOAD_STAGE, checkMessage, fromWorker, toWorker } from './messages.js';

/** The model the site ships (scripts/www_build.sh), checked against the manifest's sha256. */
const BUNDLED_MODEL = { id: 'fastdepth', url: new URL('./models/fastdepth.onnx', import.meta.url) };

const state = {
  kept: null, // the result of the last successful run (its wasm memory serves the exports)
  current: null, // { id, controller } of the run in progress
  modelShas: new Map(), // 'name:size' of a user's model → its sha256 (inspectModel's)
};

/** The sha256 of the model a run used: the manifest's for the bundled one, else inspectModel's. */
async function modelSha256(model, bytes) {
  if (model.bundled) return listModels().find((m) => m.id === BUNDLED_MODEL.id)?.sha256 ?? null;
  const key = `${model.name}:${bytes.byteLength}`;
  if (!state.modelShas.has(key)) state.modelShas.set(key, (await inspectModel(new Uint8Array(bytes))).sha256 ?? null);
  return state.modelShas.get(key);
}

const post = (msg, transfer = []) => self.postMessage(msg, transfer);

// Test hook (tests/e2e/run.mjs): with `?test-lose-gpu` in the page's address (worker-client.js
// passes it as the worker's name), every WebGPU device
// the engine opens is destroyed at the run's first solver progress, as a driver reset or a
// sleeping laptop would: the run must finish on the CPU and say so.
const LOSE_GPU = /[?&]test-lose-gpu\b/.test(self.name);
const openedDevices = [];
if (LOSE_GPU && self.GPUAdapter) {
  const requestDevice = GPUAdapter.prototype.requestDevice;
  GPUAdapter.prototype.requestDevice = async function (...args) {
    const device = await requestDevice.apply(this, args);
    openedDevices.push(device);
    return device;
  };
}

// Test hook: with `?test-oom`, the first worker's runs take a 16384×8192 panorama at full working
// size (its merged maps alone need more than 4 GB), so wasm runs out of memory: the page must say
// OUT_OF_MEMORY and restart its worker, whose runs are normal again (worker-client.js drops the
// switch from the new worker's name).
const TEST_OOM = /[?&]test-oom\b/.test(self.name);

const ready = (async () => {
  await init();
  let info = null;
  try { info = await backendInfo(); } catch (e) { info = { webgpu: false, reason: String(e?.message ?? e), threads: 1, simd: false, threadsReason: '' }; }
  const { webgpu, reason, threads, simd, threadsReason } = info;
  return { version: version(), backendInfo: { webgpu, reason, threads, simd, threadsReason }, memoryWatch: memoryWatch(), exports: EXPORT_FORMATS.map(({ kind, label, file }) => ({ kind, label, file })) };
})();

ready.then(
  (info) => post(fromWorker.ready(info)),
  (e) => post(fromWorker.fatal({ message: `the engine could not start: ${e?.message ?? e}` })),
);

/** Depth statistics for the page (its colour-map range and the test hooks). */
function statistics(depth) {
  const v = new Float32Array(depth.length);
  let n = 0;
  for (let i = 0; i < depth.length; i++) {
    const d = depth[i];
    if (d > 0 && Number.isFinite(d)) v[n++] = d;
  }
  if (n === 0) return { count: 0, min: NaN, max: NaN, median: NaN, p02: NaN, p98: NaN, mean: NaN };
  const s = v.subarray(0, n).sort();
  let sum = 0;
  for (let i = 0; i < n; i++) sum += s[i];
  const q = (p) => s[Math.min(n - 1, Math.floor(p * (n - 1)))];
  return { count: n, min: s[0], max: s[n - 1], median: q(0.5), p02: q(0.02), p98: q(0.98), mean: sum / n };
}

async function modelBytes(model, signal, progress) {
  if (!model.bundled) {
    progress(LOAD_STAGE, 1, 1, { detail: `your file ${model.name}` });
    return model.bytes;
  }
  progress(LOAD_STAGE, 0, 1, { detail: 'fetching and checking the bundled model…' });
  const t = performance.now();
  const bytes = await loadModel(BUNDLED_MODEL.id, { url: BUNDLED_MODEL.url, signal });
  progress(LOAD_STAGE, 1, 1, { detail: `bundled FastDepth, sha256 checked — ${((performance.now() - t) / 1000).toFixed(2)} s` });
  return bytes;
}

async function run({ id, image, model, options, exports }, controller) {
  await ready;
  const started = performance.now();
  const progress = (stage, done, total, info) => {
    if (LOSE_GPU && stage === 'solve') for (const d of openedDevices.splice(0)) d.destroy();
    post(fromWorker.progress({ id, stage, done, total, info: info ?? null }));
  };
  try {
    const bytes = await modelBytes(model, controller.signal, progress);
    const huge = TEST_OOM ? { width: 16384, height: 8192, data: new Uint8ClampedArray(16384 * 8192 * 4).fill(150) } : null;
    const r = await estimateDepth(huge ?? image, { ...options, ...(huge ? { workingWidth: 16384, faceSize: 64 } : {}), model: bytes, signal: controller.signal, onProgress: progress });
    let files = [];
    let sha = null;
    try {
      files = exports.map((kind) => {
        const { file, mime } = EXPORT_FORMATS.find((f) => f.kind === kind);
        return { kind, file, mime, bytes: exportAs(r, kind) };
      });
      sha = await modelSha256(model, bytes);
    } catch (e) {
      r.free();
      throw e;
    }
    const msg = fromWorker.result({
      id,
      width: r.width,
      height: r.height,
      inputWidth: r.inputWidth,
      inputHeight: r.inputHeight,
      backend: r.backend,
      backendReason: r.backendReason,
      method: r.method,
      invalidFacePixels: r.invalidFacePixels,
      timings: { ...r.timings },
      modelReused: r.modelReused,
      scalesAligned: r.scales.aligned,
      scalesFinal: r.scales.final,
      viewerDepthRange: r.viewerDepthRange,
      files,
      modelSha256: sha,
      workerMs: performance.now() - started,
      stats: statistics(r.depth),
      statsBefore: statistics(r.mergedDepth),
      depth: r.depth,
      merged: r.mergedDepth,
      aligned: r.alignedDepth,
      normals: r.normals,
      confidence: r.confidence,
      rgba: r.rgba,
    });
    // A tour's run returns its files and is freed; the page's own run is kept for its exports.
    if (exports.length) r.free();
    else {
      state.kept?.free();
      state.kept = r;
    }
    // The arrays are the core's copies: hand them over (the worker keeps only the wasm side).
    post(msg, [msg.depth, msg.merged, msg.aligned, msg.normals, msg.confidence, msg.rgba, ...files.map((f) => f.bytes)].map((a) => a.buffer));
  } finally {
    if (state.current?.id === id) state.current = null;
  }
}

function exportFile({ id, kind }) {
  try {
    if (!state.kept) throw new Error('there is no result to export yet');
    const bytes = exportAs(state.kept, kind);
    const { file, mime } = EXPORT_FORMATS.find((f) => f.kind === kind);
    post(fromWorker.exported({ id, kind, file, mime, bytes }), [bytes.buffer]);
  } catch (e) {
    post(fromWorker.exportError({ id, kind, message: e?.message ?? String(e) }));
  }
}

self.onmessage = (ev) => {
  const msg = checkMessage(ev.data, toWorker.kinds);
  if (msg.type === 'cancel') {
    if (state.current?.id === msg.id) state.current.controller.abort(new Error('cancelled on the page'));
  } else if (msg.type === 'export') {
    exportFile(msg);
  } else if (msg.type === 'inspect') {
    ready
      .then(() => inspectModel(new Uint8Array(msg.bytes), { faceSize: msg.faceSize }))
      .then(
        (description) => post(fromWorker.inspected({ id: msg.id, description, message: null })),
        (e) => post(fromWorker.inspected({ id: msg.id, description: null, message: e?.message ?? String(e) })),
      );
  } else if (msg.type === 'run') {
    const controller = new AbortController(); // before anything is awaited: a cancel may follow at once
    state.current = { id: msg.id, controller };
    run(msg, controller).catch((e) => {
      // A wasm trap (the core reports it as INTERNAL with the RuntimeError as its cause) leaves
      // the instance unusable: the page re-creates the worker. Coded errors stay recoverable.
      const fatal = e?.cause instanceof WebAssembly.RuntimeError || !(e instanceof Error);
      post(fromWorker.error({ id: msg.id, code: e?.code ?? null, message: e?.message ?? String(e), fatal }));
    });
  }
};
