// WebXR: "Enter VR" opens the current panorama as the textured depth mesh (mesh.js) in an
// immersive-vr session. The button is shown only where navigator.xr says immersive-vr is
// supported. Each frame draws every XR view through MeshRenderer.draw, the code path the page's
// offscreen stereo render (MeshViewer.renderStereo, tested in Chromium) uses. The head moves
// freely within a box of ±HEAD_BOX_M around where the session started (parallax from depth);
// beyond it the scene moves with the head, so the mesh is never seen from far outside the
// camera's position, where it has holes. Select (trigger, or tap with gaze) steps to the next
// panorama of the tour, squeeze to the previous one.
import { MeshRenderer, meshFromDepth } from './mesh.js';
import { multiply } from './viewer-base.js';

/** How far (m, each axis) the head may move from the session's start before the scene follows. */
export const HEAD_BOX_M = 0.35;

/** Whether this browser can open an immersive-vr session (false where WebXR is absent). */
export async function vrSupported(xr = navigator.xr) {
  if (!xr?.isSessionSupported) return false;
  try { return await xr.isSessionSupported('immersive-vr'); } catch { return false; }
}

/**
 * `view` (column-major world→eye) with the eye moved by −delta: the eye pose becomes
 * T(−delta)·E, so the view is E⁻¹·T(delta) = V·T(delta).
 */
export function shiftedView(view, delta) {
  const out = Float32Array.from(view);
  for (let r = 0; r < 3; r++) out[12 + r] = view[12 + r] + (view[r] * delta[0] + view[4 + r] * delta[1] + view[8 + r] * delta[2]);
  return out;
}

/** How far the head is outside the box (per axis; 0 inside): what the scene is moved by. */
export function outsideBox(p, box = HEAD_BOX_M) {
  return [p.x, p.y, p.z].map((x) => (x > box ? x - box : x < -box ? x + box : 0));
}

/**
 * Wires the button. `source(step)` gives the panorama to show: step 0 the current one, ±1 the
 * next or previous in the tour (a Promise of { width, height, depth, texture: ImageBitmap |
 * { width, height, rgba }, name } or null). `status` shows errors.
 */
export async function setupXR(button, { source, status }) {
  button.hidden = !(await vrSupported());
  if (button.hidden) return;
  const xr = { session: null };
  button.addEventListener('click', async () => {
    if (xr.session) { xr.session.end(); return; }
    try {
      const first = await source(0);
      if (!first) { status.show('There is no result to show in VR yet (run the estimation first).', 'NO_RESULT'); return; }
      xr.session = await navigator.xr.requestSession('immersive-vr', { optionalFeatures: ['local-floor'] });
      button.textContent = 'Exit VR';
      await runSession(xr.session, first, source, status);
    } catch (e) {
      status.show(`VR could not start: ${e.message}`, 'XR');
      xr.session?.end().catch(() => {});
    } finally {
      if (xr.session) xr.session.addEventListener('end', () => { xr.session = null; button.textContent = 'Enter VR'; });
    }
  });
}

async function runSession(session, first, source, status) {
  const canvas = document.createElement('canvas');
  const gl = canvas.getContext('webgl2', { xrCompatible: true, antialias: true });
  if (!gl) throw new Error('WebGL2 is not available for the headset');
  const layer = new XRWebGLLayer(session, gl);
  await session.updateRenderState({ baseLayer: layer });
  const space = await session.requestReferenceSpace('local');
  const renderer = new MeshRenderer(gl);
  const show = (p) => {
    renderer.setMesh(meshFromDepth(p.width, p.height, p.depth));
    renderer.setTexture(p.texture);
  };
  show(first);
  let step = 0;
  const go = async (dir) => {
    try {
      const p = await source(step + dir);
      if (p) { step += dir; show(p); }
    } catch (e) { status.show(`The next panorama could not be shown: ${e.message}`, 'XR'); }
  };
  session.addEventListener('select', () => go(1));
  session.addEventListener('squeeze', () => go(-1));
  const frame = (t, xrFrame) => {
    session.requestAnimationFrame(frame);
    const pose = xrFrame.getViewerPose(space);
    if (!pose) return;
    gl.bindFramebuffer(gl.FRAMEBUFFER, layer.framebuffer);
    renderer.clear();
    const delta = outsideBox(pose.transform.position);
    for (const view of pose.views) {
      const vp = layer.getViewport(view);
      const viewProj = multiply(view.projectionMatrix, shiftedView(view.transform.inverse.matrix, delta));
      renderer.draw(viewProj, [vp.x, vp.y, vp.width, vp.height]);
    }
  };
  session.requestAnimationFrame(frame);
}
