// The page's side of the engine worker (worker.js): starts it, restarts it when it dies, sends
// the messages of messages.js and routes the replies to the handlers given at creation.
// Exports are request/response: `exportFile(kind)` resolves with { bytes, file, mime }.
import { checkMessage, fromWorker, toWorker } from './messages.js';

export class EngineClient {
  /**
   * handlers: ready(msg), fatal(text), progress(msg), result(msg), error(msg),
   * crashed(text) (the worker died mid-run; it has been restarted).
   * stallSeconds: the watchdog. A run that reports nothing (no progress, no result) for this
   * long is stopped: the worker is restarted and the run fails with code STALLED.
   */
  constructor(handlers, { stallSeconds = 120 } = {}) {
    this.handlers = handlers;
    this.stallMs = stallSeconds * 1000;
    this.watched = null; // { id, last, stage } of the run the watchdog follows
    this.watchTimer = null;
    this.worker = null;
    this.starts = 0;
    this.ready = false;
    this.memoryWatch = null; // the threaded engine's shared memory and failed-allocation index
    this.exports = new Map(); // request id → { resolve, reject }
    this.exportId = 0;
  }

  start() {
    this.ready = false;
    // The page's test switches (?test-lose-gpu) reach the worker as its name: a query on the
    // script URL would be lost when the service worker serves the cached script.
    // ?test-oom holds for the first worker only: the restarted one must run normally.
    const search = this.starts++ ? location.search.replace(/([?&])test-oom(&|$)/, '$1') : location.search;
    const worker = new Worker(new URL('./worker.js', import.meta.url), { type: 'module', name: `rpg360 engine ${search}` });
    this.worker = worker;
    worker.onmessage = (ev) => this.receive(ev.data);
    worker.onerror = (ev) => {
      ev.preventDefault?.();
      if (!this.ready) {
        // The worker could not even start (its script or the engine failed to load):
        // restarting would fail the same way.
        this.handlers.fatal(`The engine could not be loaded (${ev.message || 'worker script error'}).`);
        return;
      }
      this.restart();
      this.handlers.crashed(`The engine stopped (${ev.message || 'worker error'}); it has been restarted, try again.`);
    };
  }

  restart() {
    this.unwatch();
    this.memoryWatch = null;
    this.worker?.terminate();
    for (const { reject } of this.exports.values()) reject(new Error('the engine restarted'));
    this.exports.clear();
    this.start();
  }

  /** The watchdog: follows run `id` until its result or error. */
  watch(id) {
    this.watched = { id, last: performance.now(), stage: 'start' };
    clearInterval(this.watchTimer);
    this.watchTimer = setInterval(() => this.checkStall(), Math.max(20, Math.min(1000, this.stallMs / 4)));
  }

  unwatch() {
    this.watched = null;
    clearInterval(this.watchTimer);
    this.watchTimer = null;
  }

  /** Bytes of an allocation that failed in the threaded engine (0: none, or not threaded). */
  failedAllocation() {
    const mw = this.memoryWatch;
    return mw ? Atomics.load(new Uint32Array(mw.memory.buffer), mw.index) : 0;
  }

  checkStall() {
    const w = this.watched;
    if (!w) return;
    // A pool thread that ran out of memory has stopped, and the worker waits for it forever:
    // after a second with no progress and a failed allocation on record, say so at once.
    const failed = performance.now() - w.last > 1000 ? this.failedAllocation() : 0;
    if (failed > 0) {
      this.unwatch();
      this.restart();
      const mb = (failed / 2 ** 20).toFixed(0);
      this.handlers.error({
        id: w.id,
        code: 'OUT_OF_MEMORY',
        fatal: true,
        message: `out of memory: the engine could not get ${mb} MB more (wasm has at most 4 GB) during '${w.stage}'; ` +
          'it has been restarted. Try a smaller working resolution.',
      });
      return;
    }
    if (performance.now() - w.last < this.stallMs) return;
    this.unwatch();
    this.restart();
    const secs = this.stallMs >= 10_000 ? (this.stallMs / 1000).toFixed(0) : (this.stallMs / 1000).toFixed(2);
    this.handlers.error({
      id: w.id,
      code: 'STALLED',
      fatal: true,
      message: `The engine made no progress for ${secs} s (during '${w.stage}') and was stopped; it has been restarted. ` +
        'Try a smaller working resolution, or another model.',
    });
  }

  receive(data) {
    const m = checkMessage(data, fromWorker.kinds);
    if (this.watched && m.id === this.watched.id) {
      if (m.type === 'progress') {
        this.watched.last = performance.now();
        this.watched.stage = m.stage;
      } else if (m.type === 'result' || m.type === 'error') this.unwatch();
    }
    switch (m.type) {
      case 'ready':
        this.ready = true;
        this.memoryWatch = m.memoryWatch;
        this.handlers.ready(m);
        break;
      case 'fatal':
        this.handlers.fatal(m.message);
        break;
      case 'progress':
        this.handlers.progress(m);
        break;
      case 'result':
        this.handlers.result(m);
        break;
      case 'error':
        if (m.fatal) this.restart();
        this.handlers.error(m);
        break;
      case 'inspected': {
        const p = this.exports.get(m.id);
        this.exports.delete(m.id);
        if (p) m.description ? p.resolve(m.description) : p.reject(new Error(m.message));
        break;
      }
      case 'exported':
      case 'export-error': {
        const p = this.exports.get(m.id);
        this.exports.delete(m.id);
        if (p) m.type === 'exported' ? p.resolve({ bytes: m.bytes, file: m.file, mime: m.mime }) : p.reject(new Error(m.message));
        break;
      }
    }
  }

  /**
   * Starts run `id`; the image and model bytes are copied (the page keeps them for the next try).
   * `exports`: export kinds written at once and returned with the result (the tour's runs).
   */
  run(id, image, model, options, exports = []) {
    this.worker.postMessage(toWorker.run({ id, image, model, options, exports }));
    this.watch(id);
  }

  cancel(id) {
    this.worker.postMessage(toWorker.cancel({ id }));
  }

  /** What a model file is (the npm core's inspectModel, run in the worker): Promise<description>. */
  inspectModel(bytes, faceSize) {
    const id = ++this.exportId;
    return new Promise((resolve, reject) => {
      this.exports.set(id, { resolve, reject });
      this.worker.postMessage(toWorker.inspect({ id, bytes: bytes.slice(0), faceSize }));
    });
  }

  /** The file of export `kind` for the last result: Promise<{ bytes, file, mime }>. */
  exportFile(kind) {
    const id = ++this.exportId;
    return new Promise((resolve, reject) => {
      this.exports.set(id, { resolve, reject });
      this.worker.postMessage(toWorker.export({ id, kind }));
    });
  }
}
