// The point-cloud view: one point per ERP pixel (524,288 at 1024×512), drawn only when something
// changed. The points come from viewer-base.js (computed once in JS from the depth); this file
// is the WebGL2 renderer (gl.POINTS from a position and a colour buffer) and `createViewer`,
// which picks WebGPU (viewer-webgpu.js, loaded on demand) where it can draw and WebGL2
// otherwise. Both renderers extend ViewerBase, so they share the cameras ('orbit' around the
// camera centre from outside, 'look' from the camera centre) and the controls.
import { lutRgba } from './colormap.js';
import { CLEAR_RGB, POINT_FLOATS, ViewerBase } from './viewer-base.js';

const VS = `#version 300 es
precision highp float;
in vec4 aPoint;          // the pixel's point (xyz, m) and its width there (w, m; 0 = no depth): viewer-base.js
in vec4 aColour;         // the pixel's photo colour
uniform lowp sampler2D uMap;
uniform mat4 uViewProj;
uniform float uPointSize;
uniform float uFocalPx;  // focal length in pixels (canvas height / (2 tan(fov / 2)))
uniform vec3 uEye;       // camera position
uniform float uCutY;     // points above this height are not drawn (the dollhouse cut of the orbit view)
uniform int uMode;      // 0 photo, 1 depth colour map
uniform vec2 uRange;    // colour-map range in metres
out vec3 vColour;
void main() {
  vec3 p = aPoint.xyz;
  if (aPoint.w == 0.0 || p.y > uCutY) {
    gl_Position = vec4(2.0, 2.0, 2.0, 1.0); // outside the clip volume: dropped
    gl_PointSize = 0.0;
    vColour = vec3(0.0);
    return;
  }
  gl_Position = uViewProj * vec4(p, 1.0);
  // A point stands for one ERP pixel, aPoint.w metres wide. Draw it at least as large as that on
  // screen (f · s · r / w², r its distance, w its view depth: the off-axis stretch of a
  // perspective image) so surfaces close up without holes, and at least uPointSize pixels.
  float w = max(gl_Position.w, 1e-3);
  float footprint = uFocalPx * aPoint.w * length(p - uEye) / (w * w) * 1.3;
  gl_PointSize = clamp(max(uPointSize, footprint), 1.0, 12.0);
  if (uMode == 0) {
    vColour = aColour.rgb;
  } else {
    float t = clamp((length(p) - uRange.x) / max(uRange.y - uRange.x, 1e-6), 0.0, 1.0);
    vColour = texelFetch(uMap, ivec2(int(t * 255.0 + 0.5), 0), 0).rgb;
  }
}`;

const FS = `#version 300 es
precision mediump float;
in vec3 vColour;
out vec4 outColour;
void main() { outColour = vec4(vColour, 1.0); }`;

function compile(gl, type, src) {
  const s = gl.createShader(type);
  gl.shaderSource(s, src);
  gl.compileShader(s);
  if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(`shader: ${gl.getShaderInfoLog(s)}`);
  return s;
}

/** The WebGL2 renderer: gl.POINTS, one vertex per ERP pixel. */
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
    for (const n of ['uMap', 'uViewProj', 'uPointSize', 'uFocalPx', 'uEye', 'uCutY', 'uMode', 'uRange']) this.loc[n] = gl.getUniformLocation(prog, n);
    this.vao = gl.createVertexArray();
    gl.bindVertexArray(this.vao);
    const attribute = (name, size, type, normalised) => {
      const buffer = gl.createBuffer();
      const at = gl.getAttribLocation(prog, name);
      gl.bindBuffer(gl.ARRAY_BUFFER, buffer);
      gl.enableVertexAttribArray(at);
      gl.vertexAttribPointer(at, size, type, normalised, 0, 0);
      return buffer;
    };
    this.pointsBuf = attribute('aPoint', POINT_FLOATS, gl.FLOAT, false);
    this.coloursBuf = attribute('aColour', 4, gl.UNSIGNED_BYTE, true);
    gl.bindVertexArray(null);
    this.texMap = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, this.texMap);
    for (const [k, v] of [[gl.TEXTURE_MIN_FILTER, gl.NEAREST], [gl.TEXTURE_MAG_FILTER, gl.NEAREST], [gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE], [gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE]]) gl.texParameteri(gl.TEXTURE_2D, k, v);
    this.ready = true;
    this.setColourMap('turbo');
  }

  uploadPoints(points) {
    const gl = this.gl;
    gl.bindBuffer(gl.ARRAY_BUFFER, this.pointsBuf);
    gl.bufferData(gl.ARRAY_BUFFER, points, gl.DYNAMIC_DRAW);
  }

  uploadColours(rgba) {
    const gl = this.gl;
    gl.bindBuffer(gl.ARRAY_BUFFER, this.coloursBuf);
    gl.bufferData(gl.ARRAY_BUFFER, rgba, gl.STATIC_DRAW);
  }

  setColourMap(name) {
    const gl = this.gl;
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    gl.bindTexture(gl.TEXTURE_2D, this.texMap);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, 256, 1, 0, gl.RGBA, gl.UNSIGNED_BYTE, lutRgba(name));
    this.requestRender();
  }

  draw() {
    const gl = this.gl;
    const focal = this.fitCanvas();
    gl.viewport(0, 0, this.canvas.width, this.canvas.height);
    gl.clearColor(...CLEAR_RGB, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    if (!this.points) return;
    gl.enable(gl.DEPTH_TEST);
    gl.useProgram(this.prog);
    gl.bindVertexArray(this.vao);
    gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D, this.texMap); gl.uniform1i(this.loc.uMap, 0);
    gl.uniformMatrix4fv(this.loc.uViewProj, false, this.viewProj());
    gl.uniform1f(this.loc.uPointSize, this.pointSize * this.dpr);
    gl.uniform3fv(this.loc.uEye, this.eye());
    gl.uniform1f(this.loc.uCutY, this.cutY());
    gl.uniform1f(this.loc.uFocalPx, focal);
    gl.uniform1i(this.loc.uMode, this.mode);
    gl.uniform2f(this.loc.uRange, this.range[0], this.range[1]);
    gl.drawArrays(gl.POINTS, 0, this.points);
    gl.bindVertexArray(null);
    this.frames++;
  }

  /** Waits for the GPU: gl.finish plus a one-pixel readPixels (a full round trip). */
  async finish() {
    const gl = this.gl;
    gl.finish();
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
  }
}

/** How long WebGPU may take to start and draw its first frame before WebGL2 draws instead. */
export const WEBGPU_FIRST_FRAME_MS = 10_000;

/**
 * `starting` (a WebGPU viewer being created), or an Error after `ms`. Some WebGPU stacks (headless
 * SwiftShader on an idle machine) never settle the first frame of a canvas they cannot present;
 * the view must not wait on them forever. A viewer that arrives late is given back (its device
 * destroyed).
 */
function firstFrameWithin(starting, ms) {
  let timer;
  const late = new Promise((_, reject) => {
    timer = setTimeout(() => {
      starting.then((v) => v?.device?.destroy(), () => {});
      reject(new Error(`it did not draw its first frame within ${ms / 1000} s`));
    }, ms);
  });
  return Promise.race([starting, late]).finally(() => clearTimeout(timer));
}

/**
 * The best renderer here: WebGPU where a hardware adapter and device exist (unless `prefer` is
 * 'webgl2'; 'webgpu' also takes a software adapter), WebGL2 otherwise. When WebGPU starts but cannot draw into the canvas, the canvas is
 * replaced by a fresh one for WebGL2 (the viewer's .canvas is the one in use).
 */
export async function createViewer(canvas, prefer = 'auto') {
  let why = prefer === 'webgl2' ? 'WebGL2 requested' : 'no WebGPU in this browser (navigator.gpu is undefined)';
  if (prefer !== 'webgl2' && navigator.gpu) {
    try {
      const { WebGPUViewer } = await import('./viewer-webgpu.js');
      // ?renderer=webgpu draws with WebGPU even on a software adapter.
      const starting = WebGPUViewer.create(canvas, { allowSoftware: prefer === 'webgpu' });
      const v = await firstFrameWithin(starting, WEBGPU_FIRST_FRAME_MS);
      if (v) { v.why = 'WebGPU adapter available'; return v; }
      why = 'navigator.gpu gave no adapter';
    } catch (e) {
      if (e.name === 'SoftwareAdapterError') {
        why = e.message; // no WebGPU context was taken: the canvas stays
      } else {
        why = `WebGPU could not draw here (${e.message})`;
        // The canvas may hold a WebGPU context now: WebGL2 needs a fresh one.
        const fresh = canvas.cloneNode(false);
        canvas.replaceWith(fresh);
        canvas = fresh;
      }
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
  const v = await WebGPUViewer.create(document.createElement('canvas'), { offscreen: size, allowSoftware: true });
  if (!v) return null;
  v.setData(width, height, depth, rgba, typicalDepth);
  const r = await v.benchmark(frames);
  v.ready = false;
  v.device.destroy();
  return { ...r, canvas: size, offscreen: true };
}
