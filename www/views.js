// The result views: the input, depth (after or before alignment, with a legend), normals,
// confidence (2D canvases, each image made once per result and option), and the point cloud
// (viewer.js) and the mesh (mesh.js), each created on first use. Test hooks: window.rpg360Viewer
// (the point-cloud viewer), window.rpg360Mesh (the mesh viewer) and window.rpg360BenchWebGPU(frames)
// (the WebGPU renderer timed offscreen).
import { colourise, lut, niceTicks } from './colormap.js';
import { MeshViewer } from './mesh.js';
import { benchmarkWebGPUOffscreen, createViewer } from './viewer.js';

const CLOUD_HELP = 'Drag to turn, wheel to zoom (orbit) or change the field of view (look around), arrow keys turn, double-click resets.';

export function setupViews(store, status) {
  const $ = (id) => document.getElementById(id);
  const el = {
    results: $('results'), tabs: $('tabs'), before: $('before'), cmap: $('cmap'), cloudOptions: $('cloud-options'),
    camMode: $('cam-mode'), cloudColour: $('cloud-colour'), cutCeiling: $('cut-ceiling'), pointSize: $('point-size'),
    view2d: $('view2d'), view3d: $('view3d'), legend: $('legend'), legendBar: $('legend-bar'), legendTicks: $('legend-ticks'),
    cloudHelp: $('cloud-help'), viewMesh: $('viewmesh'),
  };
  const cloud = { viewer: null, starting: null, error: null };
  const mesh = { viewer: null, error: null };
  let view = 'input';

  const currentDepth = () => (el.before.checked && store.result.merged ? store.result.merged : store.result.depth);
  function depthRange() {
    const s = store.result.stats;
    return [s.p02, s.p98 > s.p02 ? s.p98 : s.max];
  }

  function selectView(v) {
    view = v;
    for (const b of el.tabs.querySelectorAll('button')) b.setAttribute('aria-selected', String(b.dataset.view === v));
    draw();
  }

  function image2d(key, make) {
    const r = store.result;
    if (!r.cache.has(key)) {
      const img = new ImageData(r.width, r.height);
      make(img.data);
      r.cache.set(key, img);
    }
    return r.cache.get(key);
  }

  function normalsImage(n, d) {
    for (let i = 0, j = 0; i < d.length; i += 4, j += 3) {
      d[i] = (n[j] * 0.5 + 0.5) * 255; d[i + 1] = (n[j + 1] * 0.5 + 0.5) * 255; d[i + 2] = (n[j + 2] * 0.5 + 0.5) * 255; d[i + 3] = 255;
    }
  }

  function confidenceImage(c, d) {
    let max = 0;
    for (let i = 0; i < c.length; i++) if (c[i] > max && Number.isFinite(c[i])) max = c[i];
    const table = lut('viridis');
    for (let i = 0; i < c.length; i++) {
      const t = max > 0 && Number.isFinite(c[i]) ? Math.max(0, Math.min(1, c[i] / max)) : 0;
      const k = Math.round(t * 255) * 3;
      d[i * 4] = table[k]; d[i * 4 + 1] = table[k + 1]; d[i * 4 + 2] = table[k + 2]; d[i * 4 + 3] = 255;
    }
  }

  function draw() {
    const is3d = view === 'cloud' || view === 'mesh';
    el.view3d.hidden = view !== 'cloud';
    el.viewMesh.hidden = view !== 'mesh';
    el.view2d.hidden = is3d;
    el.cloudOptions.hidden = !is3d;
    el.cloudHelp.hidden = !is3d;
    el.legend.hidden = !(view === 'depth' || (is3d && el.cloudColour.value === 'depth'));
    const r = store.result;
    if (!r) return;
    if (view === 'cloud') { showCloud(); drawLegend(); return; }
    if (view === 'mesh') { showMesh(); drawLegend(); return; }
    let img;
    if (view === 'input') {
      if (!r.rgba) return;
      img = image2d('input', (d) => d.set(r.rgba));
    } else if (view === 'depth') {
      const [lo, hi] = depthRange();
      const before = el.before.checked && !!r.merged;
      img = image2d(`depth-${before}-${el.cmap.value}`, (d) => colourise(currentDepth(), lo, hi, el.cmap.value, d));
      drawLegend();
    } else if (view === 'normals' && r.normals) {
      img = image2d('normals', (d) => normalsImage(r.normals, d));
    } else if (view === 'confidence' && r.confidence) {
      img = image2d('confidence', (d) => confidenceImage(r.confidence, d));
    }
    if (!img) {
      // (a tour item keeps no confidence map)
      el.view2d.getContext('2d').clearRect(0, 0, el.view2d.width, el.view2d.height);
      return;
    }
    el.view2d.width = img.width;
    el.view2d.height = img.height;
    el.view2d.getContext('2d').putImageData(img, 0, 0);
  }

  function drawLegend() {
    const [lo, hi] = depthRange();
    const ctx = el.legendBar.getContext('2d');
    const table = lut(el.cmap.value);
    const img = ctx.createImageData(256, 1);
    for (let i = 0; i < 256; i++) img.data.set([table[i * 3], table[i * 3 + 1], table[i * 3 + 2], 255], i * 4);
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
    if (cloud.error) { status.show(cloud.error, 'VIEWER'); return; }
    if (cloud.viewer) { cloud.viewer.requestRender(); return; }
    if (cloud.starting) return;
    // WebGPU on a hardware adapter, WebGL2 otherwise (?renderer=webgl2 forces WebGL2,
    // ?renderer=webgpu takes WebGPU even on a software adapter).
    const prefer = new URLSearchParams(location.search).get('renderer') ?? 'auto';
    cloud.starting = createViewer(el.view3d, prefer).then((v) => {
      cloud.viewer = v;
      el.view3d = v.canvas; // a fresh element if WebGPU had to give the canvas up
      window.rpg360Viewer = v;
      v.setColourMap(el.cmap.value);
      v.setPointSize(Number(el.pointSize.value));
      v.setCamera(el.camMode.value);
      v.setCutCeiling(el.cutCeiling.checked);
      el.cloudHelp.textContent = `${v.renderer === 'webgpu' ? 'WebGPU' : 'WebGL2'} renderer (${v.why}). ${CLOUD_HELP}`;
      if (store.result) uploadCloud();
    }, (e) => {
      cloud.error = `The point cloud cannot be drawn: ${e.message}`;
      status.show(cloud.error, 'VIEWER');
    }).finally(() => { cloud.starting = null; });
  }

  function showMesh() {
    if (mesh.error) { status.show(mesh.error, 'VIEWER'); return; }
    if (!mesh.viewer) {
      try {
        mesh.viewer = new MeshViewer(el.viewMesh);
      } catch (e) {
        mesh.error = `The mesh cannot be drawn: ${e.message}`;
        status.show(mesh.error, 'VIEWER');
        return;
      }
      window.rpg360Mesh = mesh.viewer;
      mesh.viewer.setColourMap(el.cmap.value);
      mesh.viewer.setCamera(el.camMode.value);
      mesh.viewer.setCutCeiling(el.cutCeiling.checked);
      mesh.uploaded = null;
    }
    if (mesh.uploaded !== store.result) uploadMesh();
    el.cloudHelp.textContent = `Mesh: the depth-displaced sphere with the panorama as its texture (${mesh.viewer.meshInfo?.triangles ?? 0} triangles). ${CLOUD_HELP}`;
    mesh.viewer.requestRender();
  }

  function uploadMesh() {
    const r = store.result;
    mesh.uploaded = r;
    mesh.viewer.setData(r.width, r.height, currentDepth(), r.rgba, r.stats.median);
    mesh.viewer.setColourMode(el.cloudColour.value, depthRange());
    mesh.viewer.resetView();
  }

  function uploadCloud() {
    const r = store.result;
    cloud.viewer.setData(r.width, r.height, currentDepth(), r.rgba, r.stats.median);
    cloud.viewer.setColourMode(el.cloudColour.value, depthRange());
    cloud.viewer.resetView();
  }

  /**
   * Shows the chosen image at once (the engine decodes it again and reports what is wrong with
   * it), decoded 2048 wide: a 12K camera panorama at full size would hold about 290 MB twice
   * (the bitmap and the canvas) in the page just for a preview.
   */
  async function showPreview(bytes) {
    try {
      const bmp = await createImageBitmap(new Blob([bytes]), { resizeWidth: 2048, resizeQuality: 'medium' });
      if (store.result) return;
      el.results.hidden = false;
      selectView('input');
      el.view2d.width = bmp.width;
      el.view2d.height = bmp.height;
      el.view2d.getContext('2d').drawImage(bmp, 0, 0);
      bmp.close();
    } catch { /* not an image the browser can show: the engine reports it */ }
  }

  el.tabs.addEventListener('click', (e) => { const v = e.target.closest('button')?.dataset.view; if (v) selectView(v); });
  el.before.addEventListener('change', () => {
    if (store.result) for (const v of [cloud.viewer, mesh.viewer]) v?.setDepth(currentDepth());
    draw();
  });
  const both = (fn) => { for (const v of [cloud.viewer, mesh.viewer]) if (v) fn(v); };
  el.cmap.addEventListener('change', () => { both((v) => v.setColourMap(el.cmap.value)); draw(); });
  el.camMode.addEventListener('change', () => both((v) => v.setCamera(el.camMode.value)));
  el.cloudColour.addEventListener('change', () => both((v) => v.setColourMode(el.cloudColour.value, store.result ? depthRange() : null)));
  el.cutCeiling.addEventListener('change', () => both((v) => v.setCutCeiling(el.cutCeiling.checked)));
  el.pointSize.addEventListener('input', () => cloud.viewer?.setPointSize(Number(el.pointSize.value)));

  store.on('panorama', ({ bytes }) => showPreview(bytes));
  store.on('result', () => {
    el.results.hidden = false;
    el.before.disabled = !store.result.merged;
    el.before.checked = false;
    if (cloud.viewer) uploadCloud();
    if (mesh.viewer) uploadMesh();
    draw();
  });

  window.rpg360BenchWebGPU = (frames = 3) => {
    const r = store.result;
    if (!r) return Promise.reject(new Error('no result yet'));
    return benchmarkWebGPUOffscreen(r.width, r.height, currentDepth(), r.rgba, r.stats.median, frames);
  };
}
