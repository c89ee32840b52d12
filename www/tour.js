// The tour: several panoramas (dropped together, or a folder) queued and run one after another
// in the engine worker, each result stored in IndexedDB (tour-db.js) as it completes. A reload,
// a crash or a closed tab loses nothing: the list comes back, and the unfinished items run again
// (an item that was running starts over). Items can be cancelled, retried, opened in the views
// and deleted; "Export tour" writes a zip (tour-export.js). The single-panorama run of the page
// has precedence: while it runs or waits, the tour waits (an item it interrupts runs again).
// Test hooks: #tour[data-state] (idle | running | paused), li[data-status] per item.
import { colourise } from './colormap.js';
import { exportTour } from './tour-export.js';
import { openTourDb, storageEstimate } from './tour-db.js';
import { crc32 } from './zip.js';

/** The engine's export formats stored for every finished item (EXPORT_FORMATS kinds). */
export const TOUR_EXPORTS = ['depthPng16', 'depthExr', 'sceneGlb', 'viewerDepthPng16', 'viewerDepthPng8', 'normalsPng'];
const THUMB = [256, 128];
const MB = (b) => `${(b / 2 ** 20).toFixed(b < 10 * 2 ** 20 ? 1 : 0)} MB`;
const IMAGE_NAME = /\.(png|jpe?g)$/i;

async function canvasBlob(width, height, rgba, type, outSize = null) {
  const src = new OffscreenCanvas(width, height);
  src.getContext('2d').putImageData(new ImageData(new Uint8ClampedArray(rgba.buffer, rgba.byteOffset, rgba.byteLength), width, height), 0, 0);
  if (!outSize) return src.convertToBlob({ type, quality: 0.9 });
  const dst = new OffscreenCanvas(...outSize);
  dst.getContext('2d').drawImage(src, 0, 0, ...outSize);
  return dst.convertToBlob({ type, quality: 0.85 });
}

/** A file to store, with its CRC-32 (from `bytes` when the caller has them, else read back). */
async function withCrc(name, blob, bytes = null) {
  return { name, blob, size: blob.size, crc32: crc32(bytes ?? new Uint8Array(await blob.arrayBuffer())) };
}

export function setupTour(store, status, engine, inputs) {
  const $ = (id) => document.getElementById(id);
  const el = { box: $('tour'), list: $('tour-items'), summary: $('tour-summary'), bar: $('tour-progress'), exportBtn: $('tour-export'), clear: $('tour-clear') };
  const tour = { db: null, items: [], running: null, progress: new Map(), urls: new Map(), error: null, onIdle: null };
  const opened = openTourDb().then(async (db) => {
    tour.db = db;
    tour.items = await db.items();
    // Items that were running when the page went away run again.
    for (const it of tour.items) if (it.status === 'running') { it.status = 'queued'; await db.putItem(it); }
    render();
  }, (e) => { tour.error = `The tour cannot be kept here: ${e.message}`; });

  const byId = (id) => tour.items.find((it) => it.id === id);
  const save = (it) => tour.db.putItem(it);

  async function add(files) {
    await opened;
    if (!tour.db) { status.show(tour.error, 'TOUR'); return; }
    const panos = files.filter((f) => IMAGE_NAME.test(f.name));
    if (!panos.length) { status.show('No .png or .jpg panorama among the dropped files.', 'TOUR'); return; }
    let settings;
    try { settings = inputs.runSettings(); } catch (e) { status.show(e.message, e.code); return; }
    let modelKey = null;
    if (!settings.model.bundled) {
      modelKey = `${settings.model.name}:${settings.model.bytes.byteLength}`;
      if (!(await tour.db.model(modelKey))) await tour.db.putModel(modelKey, settings.model.name, new Blob([settings.model.bytes]));
    }
    navigator.storage?.persist?.().catch(() => {});
    let order = tour.items.reduce((m, it) => Math.max(m, it.order), 0);
    for (const f of panos) {
      const id = `${Date.now().toString(36)}-${Math.random().toString(36).slice(2, 8)}`;
      const it = { id, order: ++order, name: f.webkitRelativePath || f.name, status: 'queued', error: null, bytes: f.size,
        settings: { options: settings.options, model: settings.model.bundled ? { bundled: true } : { name: settings.model.name } },
        modelKey, modelSha256: null, added: new Date().toISOString(), finished: null, seconds: null, summary: null, files: [] };
      try {
        await tour.db.putItemWithFiles(it, [{ name: 'input', blob: f }]);
      } catch (e) { status.show(`${f.name} could not be stored: ${e.message}`, 'STORAGE'); break; }
      tour.items.push(it);
    }
    render();
    pump();
  }

  /** Starts the next queued item when the engine is free. */
  async function pump() {
    await opened;
    if (!tour.db || tour.running || store.running || store.queued || !engine.ready) return;
    const it = tour.items.find((x) => x.status === 'queued');
    if (!it) { render(); return; }
    const runId = ++store.runId;
    tour.running = { itemId: it.id, runId, started: performance.now(), requeue: false };
    it.status = 'running';
    it.error = null;
    try {
      await save(it);
      const input = await tour.db.file(it.id, 'input');
      if (!input) throw Object.assign(new Error('its panorama is no longer stored'), { code: 'STORAGE' });
      let model = { bundled: true };
      if (it.modelKey) {
        const m = await tour.db.model(it.modelKey);
        if (!m) throw Object.assign(new Error(`its model ${it.settings.model.name} is no longer stored`), { code: 'STORAGE' });
        model = { name: m.name, bytes: await m.blob.arrayBuffer() };
      }
      engine.run(runId, await input.arrayBuffer(), model, it.settings.options, TOUR_EXPORTS);
    } catch (e) {
      await ended(it, 'failed', { code: e.code ?? 'ERROR', message: e.message });
    }
    render();
  }

  async function ended(it, state, error = null) {
    tour.running = null;
    tour.progress.delete(it.id);
    if (it.deleting) { await remove(it.id); } else {
      it.status = state;
      it.error = error;
      await save(it).catch(() => {});
    }
    render();
    next();
  }

  /** After an item: the page's waiting run first (it asked for the engine), else the next item. */
  function next() {
    const f = tour.onIdle;
    tour.onIdle = null;
    if (f) f(); else pump();
  }

  async function finished(m) {
    const it = byId(tour.running.itemId);
    const seconds = (performance.now() - tour.running.started) / 1000;
    try {
      const files = [];
      for (const f of m.files) files.push(await withCrc(f.file, new Blob([f.bytes], { type: f.mime }), f.bytes));
      files.push(await withCrc('depth.f32', new Blob([m.depth]), new Uint8Array(m.depth.buffer, m.depth.byteOffset, m.depth.byteLength)));
      files.push(await withCrc('texture.jpg', await canvasBlob(m.width, m.height, m.rgba, 'image/jpeg')));
      files.push(await withCrc('thumb.jpg', await canvasBlob(m.width, m.height, m.rgba, 'image/jpeg', THUMB)));
      const lo = m.stats.p02, hi = m.stats.p98 > lo ? m.stats.p98 : m.stats.max;
      const coloured = colourise(m.depth, lo, hi, 'turbo', new Uint8ClampedArray(m.width * m.height * 4));
      files.push(await withCrc('depth_thumb.png', await canvasBlob(m.width, m.height, coloured, 'image/png', THUMB)));
      it.files = files.map(({ name, size, crc32: c, blob }) => ({ name, size, crc32: c, mime: blob.type || 'application/octet-stream' }));
      it.summary = {
        width: m.width, height: m.height, inputWidth: m.inputWidth, inputHeight: m.inputHeight, backend: m.backend, backendReason: m.backendReason,
        method: m.method, stats: m.stats, scalesAligned: m.scalesAligned, scalesFinal: m.scalesFinal, timings: m.timings,
        viewerDepthRange: m.viewerDepthRange, invalidFacePixels: m.invalidFacePixels, elapsedMs: seconds * 1000,
      };
      it.modelSha256 = m.modelSha256;
      it.status = 'done';
      it.finished = new Date().toISOString();
      it.seconds = seconds;
      await tour.db.putItemWithFiles(it, files);
      tour.running = null;
      tour.progress.delete(it.id);
      if (it.deleting) await remove(it.id);
      render();
      next();
    } catch (e) {
      const full = e?.name === 'QuotaExceededError';
      await ended(it, 'failed', { code: 'STORAGE', message: full ? 'the browser\'s storage for this site is full: delete finished items or export and clear the tour' : `its result could not be stored: ${e.message}` });
    }
  }

  async function remove(id) {
    await tour.db.deleteItem(id);
    URL.revokeObjectURL(tour.urls.get(id));
    tour.urls.delete(id);
    tour.items = tour.items.filter((x) => x.id !== id);
    await tour.db.pruneModels(new Set(tour.items.map((x) => x.modelKey).filter(Boolean)));
    if (store.result?.tour?.id === id) { store.result = null; store.emit('cleared'); }
    render();
  }

  /** The stored result of a finished item, shaped like a result message (for the views). */
  async function load(it) {
    const [depthBlob, texture, normalsPng] = await Promise.all(['depth.f32', 'texture.jpg', 'normals.png'].map((n) => tour.db.file(it.id, n)));
    if (!depthBlob || !texture) throw new Error(`the stored result of ${it.name} is incomplete; retry it`);
    const { width, height } = it.summary;
    const depth = new Float32Array(await depthBlob.arrayBuffer());
    const pixels = async (blob) => {
      const bmp = await createImageBitmap(blob);
      const c = new OffscreenCanvas(width, height);
      c.getContext('2d').drawImage(bmp, 0, 0, width, height);
      bmp.close();
      return new Uint8Array(c.getContext('2d').getImageData(0, 0, width, height).data.buffer);
    };
    const rgba = await pixels(texture);
    let normals = null;
    if (normalsPng) {
      const n8 = await pixels(normalsPng);
      normals = new Float32Array(width * height * 3);
      // normals.png is in the export frame (x, y, −z): back to the engine's frame.
      for (let i = 0; i < width * height; i++) for (let k = 0; k < 3; k++) normals[i * 3 + k] = (n8[i * 4 + k] / 127.5 - 1) * (k === 2 ? -1 : 1);
    }
    return { ...it.summary, depth, rgba, normals, confidence: null, merged: null, aligned: null, statsBefore: null, id: `tour-${it.id}` };
  }

  async function open(it) {
    try {
      const r = await load(it);
      store.panorama = null;
      store.result = { ...r, cache: new Map(), exportable: false, tour: { id: it.id, name: it.name, files: it.files, file: (n) => tour.db.file(it.id, n) } };
      store.emit('result', store.result);
      status.show(`Showing ${it.name} from the tour (stored ${it.finished}).`, '', true);
    } catch (e) { status.show(`${it.name} cannot be shown: ${e.message}`, 'TOUR'); }
  }

  function act(it, what) {
    if (what === 'open') open(it);
    else if (what === 'cancel') {
      if (tour.running?.itemId === it.id) engine.cancel(tour.running.runId);
      else { it.status = 'cancelled'; save(it).then(render); }
    } else if (what === 'retry') {
      it.status = 'queued';
      it.error = null;
      it.files = [];
      it.summary = null;
      tour.db.deleteResults(it.id).then(() => save(it)).then(() => { render(); pump(); });
    } else if (what === 'delete') {
      if (tour.running?.itemId === it.id) { it.deleting = true; engine.cancel(tour.running.runId); } else remove(it.id);
    }
  }

  function itemRow(it) {
    const li = document.createElement('li');
    li.dataset.status = it.status;
    li.dataset.name = it.name;
    li.dataset.id = it.id;
    if (it.status === 'done' && it.files.some((f) => f.name === 'thumb.jpg')) {
      const img = document.createElement('img');
      img.alt = '';
      img.width = THUMB[0] / 2;
      img.height = THUMB[1] / 2;
      if (!tour.urls.has(it.id)) tour.urls.set(it.id, tour.db.file(it.id, 'thumb.jpg').then((b) => (b ? URL.createObjectURL(b) : '')));
      Promise.resolve(tour.urls.get(it.id)).then((u) => { img.src = u; });
      li.append(img);
    }
    const p = tour.progress.get(it.id);
    const what = {
      queued: 'queued', running: p ? `running: ${p}` : 'running', cancelled: 'cancelled',
      done: `done in ${it.seconds?.toFixed(1)} s, median ${it.summary?.stats.median.toFixed(2)} m`,
      failed: `failed: ${it.error?.message ?? 'unknown error'}${it.error?.code ? ` (${it.error.code})` : ''}`,
    }[it.status];
    li.append(Object.assign(document.createElement('span'), { className: 'tour-name', textContent: it.name }),
      Object.assign(document.createElement('span'), { className: 'tour-status', textContent: ` — ${what} ` }));
    const actions = { done: ['open', 'delete'], failed: ['retry', 'delete'], cancelled: ['retry', 'delete'], queued: ['cancel', 'delete'], running: ['cancel', 'delete'] }[it.status];
    for (const a of actions) {
      const b = Object.assign(document.createElement('button'), { type: 'button', textContent: a[0].toUpperCase() + a.slice(1) });
      b.dataset.action = a;
      b.addEventListener('click', () => act(it, a));
      li.append(b);
    }
    return li;
  }

  async function render() {
    el.box.hidden = tour.items.length === 0;
    el.box.dataset.state = tour.running ? 'running' : tour.items.some((x) => x.status === 'queued') ? 'paused' : 'idle';
    el.list.replaceChildren(...tour.items.map(itemRow));
    const count = (s) => tour.items.filter((x) => x.status === s).length;
    const finishedCount = count('done') + count('failed') + count('cancelled');
    const running = tour.running ? tour.progressFraction ?? 0 : 0;
    el.bar.max = Math.max(1, tour.items.length);
    el.bar.value = finishedCount + running;
    el.exportBtn.disabled = count('done') === 0;
    const est = await storageEstimate();
    el.summary.textContent = `${tour.items.length} panoramas: ${count('done')} done, ${count('running')} running, ${count('queued')} queued, ` +
      `${count('failed')} failed, ${count('cancelled')} cancelled.` + (est ? ` Stored on this device: ${MB(est.usage)} (this site may use up to ${MB(est.quota)}).` : '');
    el.summary.dataset.usage = est ? String(est.usage) : '';
  }

  el.exportBtn.addEventListener('click', async () => {
    el.exportBtn.disabled = true;
    try {
      const blob = await exportTour(tour.db, tour.items, { version: store.engineVersion ?? 'unknown' });
      const url = URL.createObjectURL(blob);
      const a = Object.assign(document.createElement('a'), { href: url, download: 'rpg360-tour.zip' });
      document.body.append(a);
      a.click();
      a.remove();
      setTimeout(() => URL.revokeObjectURL(url), 120_000);
    } catch (e) { status.show(`The tour could not be exported: ${e.message}`, 'EXPORT'); } finally { el.exportBtn.disabled = false; }
  });
  el.clear.addEventListener('click', async () => {
    for (const it of [...tour.items]) act(it, 'delete');
  });

  return {
    add,
    pump,
    /** Whether run `id` is the tour's. */
    owns: (id) => tour.running?.runId === id,
    busy: () => !!tour.running,
    /** The page wants the engine: the running item stops and runs again later. */
    yieldEngine(onIdle) {
      if (!tour.running) { onIdle(); return; }
      tour.onIdle = onIdle;
      tour.running.requeue = true;
      el.box.dataset.yielded = String(Number(el.box.dataset.yielded ?? 0) + 1); // (a test hook)
      engine.cancel(tour.running.runId);
    },
    /** The worker died during the tour's run (it has been restarted). */
    crashed(text) {
      const it = tour.running && byId(tour.running.itemId);
      if (it) ended(it, 'failed', { code: 'WORKER', message: text });
    },
    progress(m) {
      const it = tour.running && byId(tour.running.itemId);
      if (!it) return;
      tour.progress.set(it.id, `${m.stage} ${m.done}/${m.total}`);
      tour.progressFraction = m.total ? Math.min(0.99, m.done / m.total) : 0;
      const row = el.list.querySelector(`li[data-id="${it.id}"] .tour-status`);
      if (row) row.textContent = ` — running: ${m.stage} ${m.done}/${m.total} `;
    },
    result(m) { if (tour.running) finished(m); },
    error(m) {
      const it = tour.running && byId(tour.running.itemId);
      if (!it) return;
      if (m.code === 'CANCELLED') ended(it, tour.running.requeue ? 'queued' : 'cancelled');
      else ended(it, 'failed', { code: m.code ?? 'ERROR', message: m.message });
    },
    /** Finished items in order, for VR stepping: Promise of the stored result of the k-th. */
    doneItems: () => tour.items.filter((x) => x.status === 'done'),
    load,
  };
}
