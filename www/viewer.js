// The point-cloud view. Every ERP pixel is one point: the vertex shader computes its ray from the
// vertex/instance index (METHOD.md §1) and reads its depth and colour from textures, so a
// 1024×512 result is 524,288 points with no vertex buffer, and switching before/after alignment
// or the colour mode is a texture upload. Two renderers with one interface: WebGPU
// (viewer-webgpu.js, instanced quads) where an adapter exists, WebGL2 (gl.POINTS) everywhere else. Right-handed y-up frame as in the exports: (x, y, z) → (x, y, −z),
// the panorama's centre column looks down −z.
// Two cameras: 'orbit' (around the camera centre, from outside) and 'look' (from the camera
// centre, turning the head). Frames are drawn only when something changed.
import { lutRgba } from './colormap.js';

const VS = `#version 300 es
precision highp float;
precision highp int;
uniform highp sampler2D uDepth;
uniform lowp sampler2D uColour;
uniform lowp sampler2D uMap;
uniform mat4 uViewProj;
uniform ivec2 uSize;
uniform float uPointSize;
uniform float uFocalPx;  // focal length in pixels (canvas height / (2 tan(fov / 2)))
uniform vec3 uEye;       // camera position
uniform float uCutY;     // points above this height are not drawn (the dollhouse cut of the orbit view)
uniform int uMode;      // 0 photo, 1 depth colour map
uniform vec2 uRange;    // colour-map range in metres
out vec3 vColour;
const float PI = 3.14159265358979;
void main() {
  int u = gl_VertexID % uSize.x;
  int v = gl_VertexID / uSize.x;
  float d = texelFetch(uDepth, ivec2(u, v), 0).r;
  if (!(d > 0.0) || isinf(d) || isnan(d)) {
    gl_Position = vec4(2.0, 2.0, 2.0, 1.0); // outside the clip volume: dropped
    gl_PointSize = 0.0;
    vColour = vec3(0.0);
    return;
  }
  float theta = (float(u) + 0.5) / float(uSize.x) * 2.0 * PI - PI;
  float phi = 0.5 * PI - (float(v) + 0.5) / float(uSize.y) * PI;
  vec3 ray = vec3(sin(theta) * cos(phi), sin(phi), -cos(theta) * cos(phi));
  vec3 p = ray * d;
  if (p.y > uCutY) {
    gl_Position = vec4(2.0, 2.0, 2.0, 1.0);
    gl_PointSize = 0.0;
    vColour = vec3(0.0);
    return;
  }
  gl_Position = uViewProj * vec4(p, 1.0);
  // A point stands for one ERP pixel: s = d · 2π / W metres wide. Draw it at least as large as
  // that on screen (f · s · r / w², r its distance, w its view depth: the off-axis stretch of a
  // perspective image) so surfaces close up without holes, and at least uPointSize pixels.
  float w = max(gl_Position.w, 1e-3);
  float footprint = uFocalPx * d * (2.0 * PI / float(uSize.x)) * length(p - uEye) / (w * w) * 1.3;
  gl_PointSize = clamp(max(uPointSize, footprint), 1.0, 12.0);
  if (uMode == 0) {
    vColour = texelFetch(uColour, ivec2(u, v), 0).rgb;
  } else {
    float t = clamp((d - uRange.x) / max(uRange.y - uRange.x, 1e-6), 0.0, 1.0);
    vColour = texelFetch(uMap, ivec2(int(t * 255.0 + 0.5), 0), 0).rgb;
  }
}`;

const FS = `#version 300 es
precision mediump float;
in vec3 vColour;
out vec4 outColour;
void main() { outColour = vec4(vColour, 1.0); }`;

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

function compile(gl, type, src) {
  const s = gl.createShader(type);
  gl.shaderSource(s, src);
  gl.compileShader(s);
  if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(`shader: ${gl.getShaderInfoLog(s)}`);
  return s;
}

/** Camera, controls and redraw-on-change, shared by both renderers. */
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
    this.upload(depth, rgba ?? new Uint8Array(width * height * 4).fill(200));
    if (typicalDepth > 0 && Number.isFinite(typicalDepth)) this.scale = typicalDepth;
    this.requestRender();
  }

  /** Replaces only the depth (before/after toggle). */
  setDepth(depth) { this.uploadDepth(depth); this.requestRender(); }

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

/** The WebGL2 renderer: gl.POINTS with attribute-less vertices. */
export class WebGL2Viewer extends ViewerBase {
  /** Throws if WebGL2 is not available (the caller shows why). */
  constructor(canvas) {
    super(canvas);
    this.renderer = 'webgl2';
    const gl = canvas.getContext('webgl2', { antialias: false, preserveDrawingBuffer: false, powerPreference: 'high-performance' });
    if (!gl) throw new Error('WebGL2 is not available in this browser, so the point cloud cannot be drawn');
    this.gl = gl;
    const prog = gl.createProgram();
    gl.attachShader(prog, compile(gl, gl.VERTEX_SHADER, VS));
    gl.attachShader(prog, compile(gl, gl.FRAGMENT_SHADER, FS));
    gl.linkProgram(prog);
    if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error(`program: ${gl.getProgramInfoLog(prog)}`);
    this.prog = prog;
    this.loc = {};
    for (const n of ['uDepth', 'uColour', 'uMap', 'uViewProj', 'uSize', 'uPointSize', 'uFocalPx', 'uEye', 'uCutY', 'uMode', 'uRange']) this.loc[n] = gl.getUniformLocation(prog, n);
    this.vao = gl.createVertexArray();
    const tex = () => {
      const t = gl.createTexture();
      gl.bindTexture(gl.TEXTURE_2D, t);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
      return t;
    };
    this.texDepth = tex();
    this.texColour = tex();
    this.texMap = tex();
    this.ready = true;
    this.setColourMap('turbo');
  }

  upload(depth, rgba) {
    const gl = this.gl;
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    this.uploadDepth(depth);
    gl.bindTexture(gl.TEXTURE_2D, this.texColour);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, this.width, this.height, 0, gl.RGBA, gl.UNSIGNED_BYTE, rgba);
  }

  uploadDepth(depth) {
    const gl = this.gl;
    gl.bindTexture(gl.TEXTURE_2D, this.texDepth);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.R32F, this.width, this.height, 0, gl.RED, gl.FLOAT, depth);
  }

  setColourMap(name) {
    const gl = this.gl;
    gl.bindTexture(gl.TEXTURE_2D, this.texMap);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, 256, 1, 0, gl.RGBA, gl.UNSIGNED_BYTE, lutRgba(name));
    this.requestRender();
  }

  draw() {
    const gl = this.gl;
    const focal = this.fitCanvas();
    gl.viewport(0, 0, this.canvas.width, this.canvas.height);
    gl.clearColor(0.04, 0.045, 0.06, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    if (!this.points) return;
    gl.enable(gl.DEPTH_TEST);
    gl.useProgram(this.prog);
    gl.bindVertexArray(this.vao);
    gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D, this.texDepth); gl.uniform1i(this.loc.uDepth, 0);
    gl.activeTexture(gl.TEXTURE1); gl.bindTexture(gl.TEXTURE_2D, this.texColour); gl.uniform1i(this.loc.uColour, 1);
    gl.activeTexture(gl.TEXTURE2); gl.bindTexture(gl.TEXTURE_2D, this.texMap); gl.uniform1i(this.loc.uMap, 2);
    gl.uniformMatrix4fv(this.loc.uViewProj, false, this.viewProj());
    gl.uniform2i(this.loc.uSize, this.width, this.height);
    gl.uniform1f(this.loc.uPointSize, this.pointSize * this.dpr);
    gl.uniform3fv(this.loc.uEye, this.eye());
    gl.uniform1f(this.loc.uCutY, this.cutY());
    gl.uniform1f(this.loc.uFocalPx, focal);
    gl.uniform1i(this.loc.uMode, this.mode);
    gl.uniform2f(this.loc.uRange, this.range[0], this.range[1]);
    gl.drawArrays(gl.POINTS, 0, this.points);
    this.frames++;
  }

  /** Waits for the GPU: gl.finish plus a one-pixel readPixels (a full round trip). */
  async finish() {
    const gl = this.gl;
    gl.finish();
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
  }
}

/**
 * The best renderer here: WebGPU where an adapter and device exist (unless `prefer` is
 * 'webgl2'), WebGL2 otherwise. When WebGPU starts but cannot draw into the canvas, the canvas is
 * replaced by a fresh one for WebGL2 (the viewer's .canvas is the one in use).
 */
export async function createViewer(canvas, prefer = 'auto') {
  let why = prefer === 'webgl2' ? 'WebGL2 requested' : 'no WebGPU in this browser (navigator.gpu is undefined)';
  if (prefer !== 'webgl2' && navigator.gpu) {
    try {
      const { WebGPUViewer } = await import('./viewer-webgpu.js');
      const v = await WebGPUViewer.create(canvas);
      if (v) { v.why = 'WebGPU adapter available'; return v; }
      why = 'navigator.gpu gave no adapter';
    } catch (e) {
      why = `WebGPU could not draw here (${e.message})`;
      // The canvas may hold a WebGPU context now: WebGL2 needs a fresh one.
      const fresh = canvas.cloneNode(false);
      canvas.replaceWith(fresh);
      canvas = fresh;
    }
  }
  const v = new WebGL2Viewer(canvas);
  v.why = why;
  return v;
}

/**
 * Frame time of the WebGPU renderer drawing into an offscreen texture of `size` (no
 * presentation): for environments whose canvas cannot present WebGPU (headless SwiftShader).
 * Null without an adapter.
 */
export async function benchmarkWebGPUOffscreen(width, height, depth, rgba, typicalDepth, frames = 30, size = [1200, 600]) {
  if (!navigator.gpu) return null;
  const { WebGPUViewer } = await import('./viewer-webgpu.js');
  const v = await WebGPUViewer.create(document.createElement('canvas'), { offscreen: size });
  if (!v) return null;
  v.setData(width, height, depth, rgba, typicalDepth);
  const r = await v.benchmark(frames);
  v.ready = false;
  v.device.destroy();
  return { ...r, canvas: size, offscreen: true };
}
