// "Export tour": a zip (zip.js, stored entries) of every finished item's files, read from the
// tour's IndexedDB as Blobs (not into memory), and a tour.json that says what each file is.
// The schema (version 1) is in the README, "Tours in the page".
import { crc32, zipBlob } from './zip.js';

/** What each stored file of an item is, for tour.json (the name in the item's folder → role). */
export const TOUR_FILES = Object.freeze({
  'depth16.png': 'depth16',
  'depth.exr': 'depthExr',
  'scene.glb': 'glb',
  'depth_viewer16.png': 'viewerDepth16',
  'depth_viewer8.png': 'viewerDepth8',
  'normals.png': 'normals',
  'thumb.jpg': 'thumbnail',
  'depth_thumb.png': 'depthThumbnail',
});

/** The folder of item number `k` (1-based) in the zip: 0001-name (name made safe for any OS). */
export function itemFolder(k, name) {
  const base = name.replace(/^.*[\\/]/, '').replace(/\.[^.]+$/, '').replace(/[^\w.-]+/g, '_').slice(0, 80) || 'panorama';
  return `${String(k).padStart(4, '0')}-${base}`;
}

/** The tour.json document of `items` (the tour's items, in order). */
export function tourJson(items, { version, exported = new Date() }) {
  const done = items.filter((it) => it.status === 'done');
  return {
    format: 'rpg360-tour',
    version: 1,
    generator: `rpg360 ${version}`,
    exported: exported.toISOString(),
    conventions: {
      depth: 'radial distance from the camera centre in metres (not z-depth), equirectangular, row 0 = up',
      depth16: 'PNG, 16-bit grey, millimetres (0 = no depth)',
      depthExr: 'OpenEXR, float channels R, G, B (each the depth), metres, no compression',
      viewerDepth: 'PNG grey, near = white: d = farM - v * (farM - nearM), v = value / (2^bits - 1); the range spans the 1st to 99th percentile of the depth',
      glb: 'glTF 2.0 binary: the depth-displaced sphere, y up, the panorama centre along -z, the panorama as its unlit texture',
      normals: 'PNG RGB, n = rgb / 127.5 - 1, in the GLB frame',
    },
    panoramas: done.map((it, i) => {
      const folder = itemFolder(i + 1, it.name);
      const files = {};
      for (const f of it.files) if (TOUR_FILES[f.name]) files[TOUR_FILES[f.name]] = `${folder}/${f.name}`;
      const s = it.summary;
      return {
        id: it.id,
        name: it.name,
        folder,
        input: { width: s.inputWidth, height: s.inputHeight, bytes: it.bytes },
        depth: { width: s.width, height: s.height, medianM: s.stats.median, minM: s.stats.min, maxM: s.stats.max, validPixels: s.stats.count },
        viewerDepthRange: s.viewerDepthRange,
        files,
        model: it.settings.model.bundled ? { id: 'fastdepth', sha256: it.modelSha256 } : { name: it.settings.model.name, sha256: it.modelSha256 },
        settings: it.settings.options,
        method: s.method,
        backend: s.backend,
        scales: { aligned: s.scalesAligned, final: s.scalesFinal },
        seconds: it.seconds,
        finished: it.finished,
      };
    }),
    failed: items.filter((it) => it.status === 'failed').map((it) => ({ name: it.name, code: it.error?.code ?? null, message: it.error?.message ?? null })),
    notRun: items.filter((it) => it.status === 'queued' || it.status === 'running' || it.status === 'cancelled').map((it) => ({ name: it.name, status: it.status })),
  };
}

/** The zip of the tour (a Blob whose parts are the stored Blobs). */
export async function exportTour(db, items, { version }) {
  const doc = tourJson(items, { version });
  const entries = [];
  const byId = new Map(items.map((it) => [it.id, it]));
  for (const { id, folder } of doc.panoramas) {
    const it = byId.get(id);
    for (const f of it.files) {
      if (!TOUR_FILES[f.name]) continue; // depth.f32 and texture.jpg serve the page only
      const blob = await db.file(it.id, f.name);
      if (!blob) throw new Error(`${it.name}: its stored ${f.name} is missing (retry the item)`);
      entries.push({ name: `${folder}/${f.name}`, blob, crc32: f.crc32, size: f.size });
    }
  }
  const json = new TextEncoder().encode(JSON.stringify(doc, null, 2));
  entries.unshift({ name: 'tour.json', blob: new Blob([json], { type: 'application/json' }), crc32: crc32(json), size: json.length });
  return zipBlob(entries);
}
