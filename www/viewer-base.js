// What both point-cloud renderers share (viewer.js: WebGL2, viewer-webgpu.js: WebGPU; neither
// imports the other): the points themselves, the camera matrices, the orbit and look-around
// controls, redraw-on-change and the frame-time benchmark.
//
// The points are computed here, once, in JS: every ERP pixel (u, v) with a usable depth d is the
// point d · S(u, v), METHOD.md §1 (θ = (u + 0.5)/W·2π − π, φ = π/2 − (v + 0.5)/H·π), in the
// exports' right-handed y-up frame: (x, y, z) → (x, y, −z), so the panorama's centre column
// looks down −z; its fourth number is the width the pixel covers there, d · 2π / W metres (0: no
// depth, not drawn). The shaders only project, size and colour points; the ERP convention is
// written nowhere else in www/.

/** Floats per point: x, y, z (m, viewer frame) and the pixel's width at that depth (m; 0 = none). */
export const POINT_FLOATS = 4;

const rayCache = new Map();

/** Longitude θ of the ERP column coordinate x (pixel centres at u + 0.5) of a W-wide panorama. */
export const thetaOfErpX = (x, width) => (x / width) * 2 * Math.PI - Math.PI;
/** Latitude φ of the ERP row coordinate y (pixel centres at v + 0.5) of an H-high panorama. */
export const phiOfErpY = (y, height) => Math.PI / 2 - (y / height) * Math.PI;

/** The unit ray of ERP coordinates (x, y) in the viewer frame (x right, y up, centre along −z). */
export function dirFromErpXY(x, y, width, height) {
  const theta = thetaOfErpX(x, width), phi = phiOfErpY(y, height);
  const cp = Math.cos(phi);
  return [Math.sin(theta) * cp, Math.sin(phi), -Math.cos(theta) * cp];
}

/**
 * Unit rays of a W×H panorama, 3 floats per pixel, row-major, in the viewer frame (x right,
 * y up, the centre column along −z). Cached per size.
 */
export function erpRays(width, height) {
  const key = `${width}x${height}`;
  let rays = rayCache.get(key);
  if (rays) return rays;
  rays = new Float32Array(width * height * 3);
  const sinT = new Float64Array(width), cosT = new Float64Array(width);
  for (let u = 0; u < width; u++) {
    const theta = thetaOfErpX(u + 0.5, width);
    sinT[u] = Math.sin(theta);
    cosT[u] = Math.cos(theta);
  }
  for (let v = 0, i = 0; v < height; v++) {
    const phi = phiOfErpY(v + 0.5, height);
    const cp = Math.cos(phi), sp = Math.sin(phi);
    for (let u = 0; u < width; u++, i += 3) {
      rays[i] = sinT[u] * cp;
      rays[i + 1] = sp;
      rays[i + 2] = -cosT[u] * cp;
    }
  }
  rayCache.clear(); // one size at a time: 6 MB at 1024×512
  rayCache.set(key, rays);
  return rays;
}

/**
 * The point of every pixel (POINT_FLOATS each) into `out`: depth (radial metres, W×H) times its
 * ray, and the width d · 2π / W the pixel covers there. Depth that is not finite and positive
 * gives zeros (not drawn).
 */
export function pointsFromDepth(width, height, depth, out = new Float32Array(width * height * POINT_FLOATS)) {
  const rays = erpRays(width, height);
  const pixelAngle = (2 * Math.PI) / width;
  for (let i = 0, r = 0, j = 0; i < width * height; i++, r += 3, j += POINT_FLOATS) {
    const d = depth[i];
    const k = d > 0 && d < Infinity ? d : 0;
    out[j] = rays[r] * k;
    out[j + 1] = rays[r + 1] * k;
    out[j + 2] = rays[r + 2] * k;
    out[j + 3] = k * pixelAngle;
  }
  return out;
}

// Column-major 4×4 matrices.
export function perspective(fovY, aspect, near, far) {
  const f = 1 / Math.tan(fovY / 2);
  const nf = 1 / (near - far);
  return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0]);
}
export function lookAt(eye, target, up) {
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const norm = (a) => { const l = Math.hypot(...a) || 1; return a.map((x) => x / l); };
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const z = norm(sub(eye, target));
  const x = norm(cross(up, z));
  const y = cross(z, x);
  return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0, -dot(x, eye), -dot(y, eye), -dot(z, eye), 1]);
}
export function multiply(a, b) {
  const out = new Float32Array(16);
  for (let c = 0; c < 4; c++) for (let r = 0; r < 4; r++) {
    let s = 0;
    for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
    out[c * 4 + r] = s;
  }
  return out;
}

/** The clear colour of both renderers (WebGPU's canvas probe looks for it). */
export const CLEAR_RGB = [0.04, 0.045, 0.06];

/**
 * Camera, controls and redraw-on-change. A renderer extends it with `uploadPoints(points)`,
 * `uploadColours(rgba)`, `setColourMap(name)`, `draw()` and `finish()`, and sets `ready`.
 */
export class ViewerBase {
  constructor(canvas) {
    this.canvas = canvas;
    this.width = 0;
    this.height = 0;
    this.mode = 0;
    this.range = [0, 1];
    this.pointSize = 1;
    this.camera = 'orbit';
    this.cutCeiling = true;
    this.scale = 3; // a typical distance (m), set from the depth
    this.pending = false;
    this.frames = 0;
    this.resetView();
    this.attachControls();
    this.resizeObserver = new ResizeObserver(() => this.requestRender());
    this.resizeObserver.observe(canvas);
  }

  get points() { return this.width * this.height; }

  resetView() {
    this.yaw = 0;
    this.pitch = this.camera === 'orbit' ? 0.7 : 0;
    this.distance = this.scale * 2.2;
    this.fov = (75 * Math.PI) / 180;
    this.requestRender();
  }

  setCamera(mode) { this.camera = mode === 'look' ? 'look' : 'orbit'; this.resetView(); }
  setColourMode(mode, range) { this.mode = mode === 'depth' ? 1 : 0; if (range) this.range = range; this.requestRender(); }
  setCutCeiling(on) { this.cutCeiling = !!on; this.requestRender(); }
  setPointSize(px) { this.pointSize = px; this.requestRender(); }

  /** depth: Float32Array W×H radial metres; rgba: Uint8Array W×H×4 (or null: grey). */
  setData(width, height, depth, rgba, typicalDepth) {
    this.width = width;
    this.height = height;
    this.pointBuffer = pointsFromDepth(width, height, depth);
    this.uploadPoints(this.pointBuffer);
    this.uploadColours(rgba ?? new Uint8Array(width * height * 4).fill(200));
    if (typicalDepth > 0 && Number.isFinite(typicalDepth)) this.scale = typicalDepth;
    this.requestRender();
  }

  /** Replaces only the depth (before/after toggle): the points move, the colours stay. */
  setDepth(depth) {
    this.uploadPoints(pointsFromDepth(this.width, this.height, depth, this.pointBuffer));
    this.requestRender();
  }

  requestRender() {
    if (this.pending || !this.ready) return;
    this.pending = true;
    requestAnimationFrame(() => { this.pending = false; this.draw(); });
  }

  fovY() { return this.camera === 'look' ? this.fov : (55 * Math.PI) / 180; }
  cutY() { return this.camera === 'orbit' && this.cutCeiling ? 0.3 * this.scale : 1e9; }

  eye() {
    if (this.camera === 'look') return [0, 0, 0];
    const cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
    return [-Math.sin(this.yaw) * cp * this.distance, sp * this.distance, Math.cos(this.yaw) * cp * this.distance];
  }

  aspect() { return this.canvas.width / Math.max(1, this.canvas.height); }

  viewProj() {
    const proj = perspective(this.fovY(), this.aspect(), 0.02, 1000);
    if (this.camera === 'look') {
      // The forward direction for yaw 0 is −z (the panorama centre).
      const cp = Math.cos(this.pitch);
      const fwd = [Math.sin(this.yaw) * cp, Math.sin(this.pitch), -Math.cos(this.yaw) * cp];
      return multiply(proj, lookAt([0, 0, 0], fwd, [0, 1, 0]));
    }
    // Orbit: the eye sits above (pitch > 0) and behind the centre, looking at it.
    return multiply(proj, lookAt(this.eye(), [0, 0, 0], [0, 1, 0]));
  }

  /** Resizes the drawing buffer to the element; returns the focal length in pixels. */
  fitCanvas() {
    const c = this.canvas;
    const dpr = Math.min(window.devicePixelRatio || 1, 2);
    const w = Math.max(1, Math.round(c.clientWidth * dpr)), h = Math.max(1, Math.round(c.clientHeight * dpr));
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
    this.dpr = dpr;
    return c.height / (2 * Math.tan(this.fovY() / 2));
  }

  attachControls() {
    const c = this.canvas;
    let drag = null;
    c.addEventListener('pointerdown', (e) => { drag = { x: e.clientX, y: e.clientY }; c.setPointerCapture(e.pointerId); });
    c.addEventListener('pointermove', (e) => {
      if (!drag) return;
      const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      drag = { x: e.clientX, y: e.clientY };
      const k = this.camera === 'look' ? this.fov / Math.max(1, c.clientHeight) : 0.008;
      this.yaw += (this.camera === 'look' ? -dx : dx) * k;
      this.pitch = Math.max(-1.55, Math.min(1.55, this.pitch + dy * k));
      this.requestRender();
    });
    const end = () => { drag = null; };
    c.addEventListener('pointerup', end);
    c.addEventListener('pointercancel', end);
    c.addEventListener('wheel', (e) => {
      e.preventDefault();
      const f = Math.exp(e.deltaY * 0.001);
      if (this.camera === 'look') this.fov = Math.max(0.35, Math.min(2.2, this.fov * f));
      else this.distance = Math.max(0.05, Math.min(this.scale * 20, this.distance * f));
      this.requestRender();
    }, { passive: false });
    c.addEventListener('dblclick', () => this.resetView());
    c.addEventListener('keydown', (e) => {
      const step = 0.05;
      const keys = { ArrowLeft: [-step, 0], ArrowRight: [step, 0], ArrowUp: [0, step], ArrowDown: [0, -step] };
      if (!keys[e.key]) return;
      e.preventDefault();
      this.yaw += keys[e.key][0];
      this.pitch = Math.max(-1.55, Math.min(1.55, this.pitch + keys[e.key][1]));
      this.requestRender();
    });
  }

  /**
   * Draws `frames` frames while turning the camera, waiting for the GPU after each, and returns
   * the mean milliseconds per frame (a Promise).
   */
  async benchmark(frames = 30) {
    const yaw0 = this.yaw;
    this.draw();
    await this.finish();
    const t0 = performance.now();
    for (let i = 0; i < frames; i++) {
      this.yaw = yaw0 + ((i + 1) * 2 * Math.PI) / frames;
      this.draw();
      await this.finish();
    }
    const ms = (performance.now() - t0) / frames;
    this.yaw = yaw0;
    this.requestRender();
    return { renderer: this.renderer, msPerFrame: ms, frames, points: this.points, canvas: [this.canvas.width, this.canvas.height] };
  }
}
