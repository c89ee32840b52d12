// The module Web Worker that owns the wasm instance (DESIGN.md §7). The page talks to it only by
// messages:
//   page → worker  {type:'run', id, image: ArrayBuffer, model: ArrayBuffer, options}
//                  {type:'cancel', id}
//                  {type:'export', id, kind}   kind: depthPng16 | depthExr | normalsPng | pointsPly | sceneGlb
//   worker → page  {type:'ready', version, backendInfo} | {type:'fatal', message}
//                  {type:'progress', id, stage, done, total, info}
//                  {type:'result', id, ...arrays and facts}
//                  {type:'error', id, code, message, fatal}
//                  {type:'exported', id, kind, bytes} | {type:'export-error', id, kind, message}
import init, * as raw from './pkg/rpg360.js';

let output = null; // the RefineOutput of the last successful run (kept for exports)
let cancelled = new Set();
let running = null;

// A macrotask yield that is not clamped like nested setTimeout: a MessageChannel round trip.
const channel = new MessageChannel();
const waiting = [];
channel.port1.onmessage = () => waiting.shift()?.();
const nextTask = () => new Promise((resolve) => { waiting.push(resolve); channel.port2.postMessage(0); });

const ready = (async () => {
  await init();
  let backendInfo = null;
  if (typeof raw.backendInfo === 'function') {
    try { backendInfo = await raw.backendInfo(); } catch (e) { backendInfo = { webgpu: false, reason: String(e?.message ?? e) }; }
  }
  return { version: raw.version(), backendInfo };
})();

ready.then(
  (info) => self.postMessage({ type: 'ready', ...info }),
  (e) => self.postMessage({ type: 'fatal', message: `the engine could not start: ${e?.message ?? e}` }),
);

function call(out, name, ...args) {
  return typeof out[name] === 'function' ? out[name](...args) : undefined;
}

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

async function run({ id, image, model, options }) {
  await ready;
  const started = performance.now();
  const onProgress = (stage, done, total, info) => {
    self.postMessage({ type: 'progress', id, stage, done, total, info: info ?? null });
    // Yield one macrotask so that a 'cancel' message can be handled, then tell the engine.
    return nextTask().then(() => !cancelled.has(id));
  };
  let out;
  try {
    if (typeof raw.estimateDepth !== 'function') {
      throw Object.assign(new Error('this engine build has no estimateDepth export; rebuild target/wasm-pkg'), { code: 'INTERNAL' });
    }
    out = await raw.estimateDepth(new Uint8Array(image), new Uint8Array(model), options, onProgress);
  } finally {
    cancelled.delete(id);
  }
  const width = out.width;
  const height = out.height ?? width / 2;
  const depth = out.depthM();
  const merged = call(out, 'mergedDepthM') ?? null;
  const aligned = call(out, 'alignedDepthM') ?? null;
  const normals = out.normals();
  const confidence = out.confidence();
  const rgba = call(out, 'rgba') ?? null;
  const timings = call(out, 'timings') ?? null;
  const result = {
    type: 'result',
    id,
    width,
    height,
    backend: out.backend,
    backendReason: out.backendReason ?? '',
    method: out.method ?? options?.method ?? 'rpg360',
    invalidFacePixels: out.invalidFacePixels,
    timings: timings ? { ...timings } : null,
    scalesAligned: Array.from(out.scalesAligned()),
    scalesFinal: Array.from(out.scalesFinal()),
    workerMs: performance.now() - started,
    stats: statistics(depth),
    statsBefore: merged ? statistics(merged) : null,
    depth,
    merged,
    aligned,
    normals,
    confidence,
    rgba,
  };
  output?.free();
  output = out;
  const transfer = [depth, merged, aligned, normals, confidence, rgba].filter(Boolean).map((a) => a.buffer);
  self.postMessage(result, transfer);
}

function exportFile({ id, kind }) {
  const allowed = ['depthPng16', 'depthExr', 'normalsPng', 'pointsPly', 'sceneGlb'];
  try {
    if (!output) throw new Error('there is no result to export yet');
    if (!allowed.includes(kind) || typeof output[kind] !== 'function') throw new Error(`this engine cannot export ${kind}`);
    const bytes = output[kind]();
    self.postMessage({ type: 'exported', id, kind, bytes }, [bytes.buffer]);
  } catch (e) {
    self.postMessage({ type: 'export-error', id, kind, message: e?.message ?? String(e) });
  }
}

self.onmessage = (ev) => {
  const msg = ev.data;
  if (msg.type === 'cancel') {
    if (running === msg.id) cancelled.add(msg.id);
  } else if (msg.type === 'export') {
    exportFile(msg);
  } else if (msg.type === 'run') {
    running = msg.id;
    run(msg).catch((e) => {
      // A wasm trap (RuntimeError: unreachable, out of memory) leaves the instance unusable:
      // the page re-creates the worker. Errors from the engine carry a code and stay recoverable.
      const fatal = e instanceof WebAssembly.RuntimeError || !(e instanceof Error);
      self.postMessage({
        type: 'error',
        id: msg.id,
        code: e?.code ?? null,
        message: e?.message ?? String(e),
        fatal,
      });
    }).finally(() => { if (running === msg.id) running = null; });
  }
};
