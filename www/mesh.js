// The mesh view: the depth-displaced sphere with the panorama as its texture, as in the GLB
// export (src/export: a grid of at most 1024 columns, columns closed across the u seam,
// triangles whose largest depth exceeds their smallest by more than 1.15× dropped, so a depth
// step is not bridged by a stretched wall; the views near the camera centre draw them, see
// meshFromDepth). Unlike the point cloud, surfaces seen at grazing angles stay closed.
//   MeshRenderer   the WebGL2 program and buffers on a given context; draws one view
//                  (viewProj, viewport). The page's canvas (MeshViewer), the offscreen stereo
//                  render (renderStereo) and the WebXR session (xr.js) all draw through it.
//   MeshViewer     the page's view: ViewerBase's cameras and controls (orbit, look around).
//   headViews      the two eye views of a head pose, as WebXR gives them per frame.
import { lutRgba } from './colormap.js';
import { CLEAR_RGB, ViewerBase, dirFromErpXY, lookAt, multiply, perspective } from './viewer-base.js';

/** The grid of the mesh is at most this many columns wide (the GLB export's default). */
export const MESH_MAX_COLUMNS = 1024;
/** A triangle spanning a larger depth ratio than this is a discontinuity, not a surface. */
export const MAX_DEPTH_RATIO = 1.15;

const valid = (d) => d > 0 && d < Infinity;

/**
 * The mesh of a W×H depth map (radial metres): positions (xyz, viewer frame), uvs and triangle
 * indices: first the surface, then the triangles across depth discontinuities (depth ratio >
 * MAX_DEPTH_RATIO), which are dropped from the surface. Those `dropped` triangles are the
 * "sheets" between a near edge and the wall behind it: seen from the camera centre they are
 * edge-on (invisible), and from a head a few centimetres off it they cover what the panorama
 * never saw (the disocclusion) with the edge's colours instead of a hole. The look-around view
 * and VR draw them; the orbit view, from far outside, does not (there they would be curtains).
 * Triangles without depth are left out (`missing`).
 */
export function meshFromDepth(width, height, depth, maxColumns = MESH_MAX_COLUMNS) {
  const step = Math.ceil(width / Math.max(8, maxColumns));
  const cols = Math.floor(width / step), rows = Math.floor(height / step);
  const n = (cols + 1) * rows;
  const positions = new Float32Array(n * 3), uvs = new Float32Array(n * 2), d = new Float32Array(n);
  for (let r = 0, k = 0; r < rows; r++) {
    const v = Math.min(height - 1, r * step + (step >> 1));
    for (let c = 0; c <= cols; c++, k++) {
      const u = Math.min(width - 1, (c % cols) * step + (step >> 1));
      // Column `cols` is column 0 again one turn on (u + 0.5 + W; the texture repeats in u),
      // so the last cell closes the sphere across the seam.
      const x = c === cols ? width + u + 0.5 : u + 0.5;
      const dk = depth[v * width + u];
      const s = valid(dk) ? dk : 0;
      const ray = dirFromErpXY(x, v + 0.5, width, height);
      positions.set([ray[0] * s, ray[1] * s, ray[2] * s], k * 3);
      uvs.set([x / width, (v + 0.5) / height], k * 2);
      d[k] = dk;
    }
  }
  const cells = Math.max(0, rows - 1) * cols * 2;
  const surface = new Uint32Array(cells * 3), sheets = new Uint32Array(cells * 3);
  let m = 0, q = 0, missing = 0;
  const add = (a, b, c) => {
    const da = d[a], db = d[b], dc = d[c];
    if (!valid(da) || !valid(db) || !valid(dc)) { missing++; return; }
    if (Math.max(da, db, dc) <= Math.min(da, db, dc) * MAX_DEPTH_RATIO) { surface[m++] = a; surface[m++] = b; surface[m++] = c; } else { sheets[q++] = a; sheets[q++] = b; sheets[q++] = c; }
  };
  for (let r = 0; r + 1 < rows; r++) {
    for (let c = 0; c < cols; c++) {
      const a = r * (cols + 1) + c, b = a + 1, cc = a + cols + 1, dd = cc + 1;
      add(a, cc, b);
      add(b, cc, dd);
    }
  }
  const indices = new Uint32Array(m + q);
  indices.set(surface.subarray(0, m));
  indices.set(sheets.subarray(0, q), m);
  return { positions, uvs, indices, triangles: m / 3, dropped: q / 3, missing, cols, rows };
}

const VS = `#version 300 es
precision highp float;
in vec3 aPos;
in vec2 aUv;
uniform mat4 uViewProj;
out vec2 vUv;
out vec3 vPos;
void main() { vUv = aUv; vPos = aPos; gl_Position = uViewProj * vec4(aPos, 1.0); }`;

const FS = `#version 300 es
precision highp float;
in vec2 vUv;
in vec3 vPos;
uniform sampler2D uTex;
uniform lowp sampler2D uMap;
uniform int uMode;     // 0 photo, 1 depth colour map
uniform vec2 uRange;   // colour-map range in metres
uniform float uCutY;   // the dollhouse cut of the orbit view
out vec4 outColour;
void main() {
  if (vPos.y > uCutY) discard;
  if (uMode == 0) { outColour = vec4(texture(uTex, vUv).rgb, 1.0); return; }
  float t = clamp((length(vPos) - uRange.x) / max(uRange.y - uRange.x, 1e-6), 0.0, 1.0);
  outColour = vec4(texelFetch(uMap, ivec2(int(t * 255.0 + 0.5), 0), 0).rgb, 1.0);
}`;

function compile(gl, type, src) {
  const s = gl.createShader(type);
  gl.shaderSource(s, src);
  gl.compileShader(s);
  if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(`mesh shader: ${gl.getShaderInfoLog(s)}`);
  return s;
}

/** `rgba` (W×H×4) reduced by an integer factor until it fits `max` texels a side. */
function fitTexture(width, height, rgba, max) {
  let f = 1;
  while (width / f > max || height / f > max) f++;
  if (f === 1) return { width, height, rgba };
  const w = Math.floor(width / f), h = Math.floor(height / f);
  const out = new Uint8Array(w * h * 4);
  for (let y = 0; y < h; y++) for (let x = 0; x < w; x++) {
    const s = ((y * f) * width + x * f) * 4;
    out.set(rgba.subarray(s, s + 4), (y * w + x) * 4);
  }
  return { width: w, height: h, rgba: out };
}

export class MeshRenderer {
  constructor(gl) {
    this.gl = gl;
    const prog = gl.createProgram();
    gl.attachShader(prog, compile(gl, gl.VERTEX_SHADER, VS));
    gl.attachShader(prog, compile(gl, gl.FRAGMENT_SHADER, FS));
    gl.linkProgram(prog);
    if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error(`mesh program: ${gl.getProgramInfoLog(prog)}`);
    this.prog = prog;
    this.loc = {};
    for (const u of ['uViewProj', 'uTex', 'uMap', 'uMode', 'uRange', 'uCutY']) this.loc[u] = gl.getUniformLocation(prog, u);
    this.vao = gl.createVertexArray();
    gl.bindVertexArray(this.vao);
    const attribute = (name, size) => {
      const buffer = gl.createBuffer();
      const at = gl.getAttribLocation(prog, name);
      gl.bindBuffer(gl.ARRAY_BUFFER, buffer);
      gl.enableVertexAttribArray(at);
      gl.vertexAttribPointer(at, size, gl.FLOAT, false, 0, 0);
      return buffer;
    };
    this.posBuf = attribute('aPos', 3);
    this.uvBuf = attribute('aUv', 2);
    this.idxBuf = gl.createBuffer();
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.idxBuf);
    gl.bindVertexArray(null);
    const texture = (filter, wrapS) => {
      const t = gl.createTexture();
      gl.bindTexture(gl.TEXTURE_2D, t);
      for (const [k, v] of [[gl.TEXTURE_MIN_FILTER, filter], [gl.TEXTURE_MAG_FILTER, filter], [gl.TEXTURE_WRAP_S, wrapS], [gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE]]) gl.texParameteri(gl.TEXTURE_2D, k, v);
      return t;
    };
    this.tex = texture(gl.LINEAR, gl.REPEAT);
    this.map = texture(gl.NEAREST, gl.CLAMP_TO_EDGE);
    this.count = 0;
    this.setColourMap('turbo');
  }

  /** A mesh of meshFromDepth. */
  setMesh(mesh) {
    const gl = this.gl;
    gl.bindVertexArray(this.vao);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.posBuf);
    gl.bufferData(gl.ARRAY_BUFFER, mesh.positions, gl.STATIC_DRAW);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.uvBuf);
    gl.bufferData(gl.ARRAY_BUFFER, mesh.uvs, gl.STATIC_DRAW);
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.idxBuf);
    gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, mesh.indices, gl.STATIC_DRAW);
    gl.bindVertexArray(null);
    this.surfaceCount = mesh.triangles * 3;
    this.count = mesh.indices.length;
  }

  /** The panorama texture: an ImageBitmap, or { width, height, rgba } (W×H×4 bytes). */
  setTexture(source) {
    const gl = this.gl;
    gl.bindTexture(gl.TEXTURE_2D, this.tex);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    if (source.rgba) {
      const t = fitTexture(source.width, source.height, source.rgba, gl.getParameter(gl.MAX_TEXTURE_SIZE));
      gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, t.width, t.height, 0, gl.RGBA, gl.UNSIGNED_BYTE, t.rgba);
    } else {
      gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, gl.RGBA, gl.UNSIGNED_BYTE, source);
    }
  }

  setColourMap(name) {
    const gl = this.gl;
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    gl.bindTexture(gl.TEXTURE_2D, this.map);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, 256, 1, 0, gl.RGBA, gl.UNSIGNED_BYTE, lutRgba(name));
  }

  /**
   * Draws the mesh into the bound framebuffer's `viewport` ([x, y, w, h]); nothing is cleared.
   * `sheets`: also the triangles across discontinuities (for eyes near the camera centre).
   */
  draw(viewProj, viewport, { mode = 0, range = [0, 1], cutY = 1e9, sheets = true } = {}) {
    const gl = this.gl;
    gl.viewport(...viewport);
    if (!this.count) return;
    gl.enable(gl.DEPTH_TEST);
    gl.disable(gl.CULL_FACE);
    gl.useProgram(this.prog);
    gl.bindVertexArray(this.vao);
    gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D, this.tex); gl.uniform1i(this.loc.uTex, 0);
    gl.activeTexture(gl.TEXTURE1); gl.bindTexture(gl.TEXTURE_2D, this.map); gl.uniform1i(this.loc.uMap, 1);
    gl.uniformMatrix4fv(this.loc.uViewProj, false, viewProj);
    gl.uniform1i(this.loc.uMode, mode);
    gl.uniform2f(this.loc.uRange, range[0], range[1]);
    gl.uniform1f(this.loc.uCutY, cutY);
    gl.drawElements(gl.TRIANGLES, sheets ? this.count : this.surfaceCount, gl.UNSIGNED_INT, 0);
    gl.bindVertexArray(null);
  }

  clear(r = CLEAR_RGB) {
    const gl = this.gl;
    gl.clearColor(...r, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
  }
}

/**
 * The two eye views of a head at `position` (m) turned by `yaw` (about +y, 0 = the panorama
 * centre, −z) and `pitch`: each eye ipd/2 to the side along the head's right axis, looking
 * straight ahead (parallel axes, as a headset's). [{ eye, viewProj, view, proj, position }].
 */
export function headViews({ position = [0, 0, 0], yaw = 0, pitch = 0 }, ipd, fovY, aspect, near = 0.02, far = 1000) {
  const cp = Math.cos(pitch);
  const fwd = [Math.sin(yaw) * cp, Math.sin(pitch), -Math.cos(yaw) * cp];
  const right = [Math.cos(yaw), 0, Math.sin(yaw)];
  const proj = perspective(fovY, aspect, near, far);
  return [['left', -0.5], ['right', 0.5]].map(([eye, side]) => {
    const p = position.map((x, i) => x + right[i] * ipd * side);
    const view = lookAt(p, p.map((x, i) => x + fwd[i]), [0, 1, 0]);
    return { eye, view, proj, viewProj: multiply(proj, view), position: p };
  });
}

/** The mesh view of the page (WebGL2): ViewerBase's orbit and look-around cameras. */
export class MeshViewer extends ViewerBase {
  constructor(canvas) {
    super(canvas);
    this.renderer = 'webgl2-mesh';
    const gl = canvas.getContext('webgl2', { antialias: true, preserveDrawingBuffer: false });
    if (!gl) throw new Error('WebGL2 is not available in this browser, so the mesh cannot be drawn');
    this.gl = gl;
    this.mesh = new MeshRenderer(gl);
    this.meshInfo = null;
    this.ready = true;
  }

  get points() { return this.meshInfo ? this.meshInfo.triangles : 0; }

  setData(width, height, depth, rgba, typicalDepth) {
    this.width = width;
    this.height = height;
    this.depth = depth; // (what is drawn: the tests compare the stereo views with it)
    this.meshInfo = meshFromDepth(width, height, depth);
    this.mesh.setMesh(this.meshInfo);
    this.mesh.setTexture({ width, height, rgba: rgba ?? new Uint8Array(width * height * 4).fill(200) });
    if (typicalDepth > 0 && Number.isFinite(typicalDepth)) this.scale = typicalDepth;
    this.requestRender();
  }

  setDepth(depth) {
    this.depth = depth;
    this.meshInfo = meshFromDepth(this.width, this.height, depth);
    this.mesh.setMesh(this.meshInfo);
    this.requestRender();
  }

  setColourMap(name) { this.mesh.setColourMap(name); this.requestRender(); }

  draw() {
    const gl = this.gl;
    this.fitCanvas();
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.viewport(0, 0, this.canvas.width, this.canvas.height);
    this.mesh.clear();
    this.mesh.draw(this.viewProj(), [0, 0, this.canvas.width, this.canvas.height], { mode: this.mode, range: this.range, cutY: this.cutY(), sheets: this.camera === 'look' });
    this.frames++;
  }

  async finish() {
    const gl = this.gl;
    gl.finish();
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
  }

  /**
   * The two eye views of a head pose (headViews) drawn offscreen side by side, through the same
   * MeshRenderer.draw as the WebXR session: { width, height (of one eye), focalPx, left, right
   * (RGBA, top row first) }. `sheets: false` leaves the discontinuity triangles out.
   */
  renderStereo({ position, yaw = 0, pitch = 0, ipd = 0.064, fovDeg = 75, width = 480, height = 360, sheets = true } = {}) {
    const gl = this.gl;
    const fb = gl.createFramebuffer();
    const colour = gl.createRenderbuffer(), depthRb = gl.createRenderbuffer();
    gl.bindRenderbuffer(gl.RENDERBUFFER, colour);
    gl.renderbufferStorage(gl.RENDERBUFFER, gl.RGBA8, 2 * width, height);
    gl.bindRenderbuffer(gl.RENDERBUFFER, depthRb);
    gl.renderbufferStorage(gl.RENDERBUFFER, gl.DEPTH_COMPONENT24, 2 * width, height);
    gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
    gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.RENDERBUFFER, colour);
    gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, depthRb);
    try {
      gl.viewport(0, 0, 2 * width, height);
      this.mesh.clear();
      const fovY = (fovDeg * Math.PI) / 180;
      const views = headViews({ position, yaw, pitch }, ipd, fovY, width / height);
      views.forEach((v, i) => this.mesh.draw(v.viewProj, [i * width, 0, width, height], { sheets }));
      const px = new Uint8Array(2 * width * height * 4);
      gl.readPixels(0, 0, 2 * width, height, gl.RGBA, gl.UNSIGNED_BYTE, px);
      const eye = (i) => {
        const out = new Uint8Array(width * height * 4);
        for (let y = 0; y < height; y++) {
          const src = ((height - 1 - y) * 2 * width + i * width) * 4;
          out.set(px.subarray(src, src + width * 4), y * width * 4);
        }
        return out;
      };
      return { width, height, focalPx: height / (2 * Math.tan(fovY / 2)), ipd, left: eye(0), right: eye(1) };
    } finally {
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      gl.deleteFramebuffer(fb);
      gl.deleteRenderbuffer(colour);
      gl.deleteRenderbuffer(depthRb);
      this.requestRender();
    }
  }
}
