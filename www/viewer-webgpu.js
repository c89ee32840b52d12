// The WebGPU renderer of the point cloud. WebGPU has no point size, so every point is an
// instanced screen-aligned quad (6 vertices, instance = ERP pixel, reading its point and colour
// from per-instance vertex buffers) sized like the WebGL2 points (viewer.js): at least the
// pixel's footprint on screen, so surfaces close up without holes. The points come from
// viewer-base.js, like WebGL2's.
import { lutRgba } from './colormap.js';
import { CLEAR_RGB, POINT_FLOATS, ViewerBase } from './viewer-base.js';

const WGSL = /* wgsl */ `
struct U {
  viewProj: mat4x4f,
  eye: vec4f,        // xyz
  range: vec2f,      // colour-map range (m)
  viewport: vec2f,   // drawing buffer size (px)
  mode: u32,         // 0 photo, 1 depth colour map
  pointSize: f32,
  focalPx: f32,
  cutY: f32,
};
@group(0) @binding(0) var<uniform> u: U;
@group(0) @binding(1) var mapTex: texture_2d<f32>;

struct VOut { @builtin(position) pos: vec4f, @location(0) colour: vec3f };

// point: xyz in metres, w the width the ERP pixel covers there (0: no depth), from viewer-base.js
@vertex fn vs(@builtin(vertex_index) vi: u32, @location(0) point: vec4f, @location(1) photo: vec4f) -> VOut {
  var o: VOut;
  o.pos = vec4f(2.0, 2.0, 2.0, 1.0); // outside the clip volume: dropped
  o.colour = vec3f(0.0);
  let p = point.xyz;
  if (point.w == 0.0 || p.y > u.cutY) { return o; }
  let clip = u.viewProj * vec4f(p, 1.0);
  let w = max(clip.w, 1e-3);
  let footprint = u.focalPx * point.w * length(p - u.eye.xyz) / (w * w) * 1.3;
  let sizePx = clamp(max(u.pointSize, footprint), 1.0, 12.0);
  var corners = array<vec2f, 6>(vec2f(-1.0, -1.0), vec2f(1.0, -1.0), vec2f(-1.0, 1.0),
                                vec2f(-1.0, 1.0), vec2f(1.0, -1.0), vec2f(1.0, 1.0));
  o.pos = clip + vec4f(corners[vi] * sizePx / u.viewport * clip.w, 0.0, 0.0);
  if (u.mode == 0u) {
    o.colour = photo.rgb;
  } else {
    let t = clamp((length(p) - u.range.x) / max(u.range.y - u.range.x, 1e-6), 0.0, 1.0);
    o.colour = textureLoad(mapTex, vec2u(u32(t * 255.0 + 0.5), 0u), 0).rgb;
  }
  return o;
}

@fragment fn fs(i: VOut) -> @location(0) vec4f { return vec4f(i.colour, 1.0); }
`;
const UNIFORM_BYTES = 112; // struct U above (a multiple of 16)

/**
 * A name for the adapter when it is a software rasteriser (SwiftShader, llvmpipe/lavapipe, WARP,
 * or what the browser marks as a fallback adapter), else null. Headless Chromium's SwiftShader
 * draws the 512k-point cloud at 9–16 s per frame, against 120–190 ms for WebGL2 on the same
 * machine (tests/e2e), so the visible view does not use such an adapter.
 */
export function softwareAdapter(adapter) {
  const info = adapter.info ?? {};
  const text = [info.vendor, info.architecture, info.device, info.description].filter(Boolean).join(' ');
  const named = /swiftshader|llvmpipe|lavapipe|softpipe|software|microsoft basic render|warp/i.exec(text);
  if (named) return named[0];
  if (info.isFallbackAdapter || adapter.isFallbackAdapter) return 'a fallback adapter';
  return null;
}

/** The only WebGPU adapter is a software rasteriser: WebGL2 draws faster. */
export class SoftwareAdapterError extends Error {
  constructor(name) {
    super(`the only WebGPU adapter is a software rasteriser (${name}), slower than WebGL2 here`);
    this.name = 'SoftwareAdapterError';
  }
}

export class WebGPUViewer extends ViewerBase {
  /**
   * A viewer, or null when there is no adapter. Throws when the device or the canvas fails (the
   * first frame is drawn and waited for, so a canvas that cannot present is found here).
   * `offscreen: [w, h]` draws into a texture of that size instead of the canvas (benchmarks).
   */
  static async create(canvas, { offscreen = null, allowSoftware = false } = {}) {
    const adapter = await navigator.gpu.requestAdapter({ powerPreference: 'high-performance' });
    if (!adapter) return null;
    const software = softwareAdapter(adapter);
    if (software && !allowSoftware) throw new SoftwareAdapterError(software);
    const device = await adapter.requestDevice();
    // A shader or pipeline the device refuses is only a console warning in WebGPU: catch it.
    device.pushErrorScope('validation');
    const v = new WebGPUViewer(canvas, device, offscreen);
    v.adapter = adapter;
    v.draw();
    // Can this canvas present WebGPU? Read the first frame back through a 2D canvas in the same
    // task (the clear colour must be there). Headless SwiftShader renders but cannot present; its
    // error arrives later, or not at all on a loaded machine, so an error alone is no proof.
    if (!offscreen && !v.presents()) {
      device.popErrorScope().catch(() => {}); // (a canvas that cannot present may drop the instance)
      throw new Error('the canvas does not show what WebGPU draws');
    }
    const invalid = await device.popErrorScope();
    if (invalid) throw new Error(`the renderer is invalid: ${invalid.message}`);
    await v.finish();
    if (v.lost) throw new Error(`the device was lost on the first frame (${v.lost})`);
    return v;
  }

  constructor(canvas, device, offscreen) {
    super(canvas);
    this.renderer = 'webgpu';
    this.device = device;
    this.format = offscreen ? 'rgba8unorm' : navigator.gpu.getPreferredCanvasFormat();
    this.offscreen = offscreen;
    device.lost.then((info) => { this.ready = false; this.lost = info.message || 'lost'; });
    if (offscreen) {
      this.target = device.createTexture({ size: offscreen, format: this.format, usage: GPUTextureUsage.RENDER_ATTACHMENT });
    } else {
      const ctx = canvas.getContext('webgpu');
      if (!ctx) throw new Error('the canvas gave no WebGPU context');
      this.ctx = ctx;
      ctx.configure({ device, format: this.format, alphaMode: 'opaque' });
    }
    const module = device.createShaderModule({ code: WGSL });
    this.layout = device.createBindGroupLayout({
      entries: [
        { binding: 0, visibility: GPUShaderStage.VERTEX, buffer: { type: 'uniform' } },
        { binding: 1, visibility: GPUShaderStage.VERTEX, texture: { sampleType: 'unfilterable-float' } },
      ],
    });
    const perInstance = (shaderLocation, format, arrayStride) => ({ arrayStride, stepMode: 'instance', attributes: [{ shaderLocation, offset: 0, format }] });
    this.pipeline = device.createRenderPipeline({
      layout: device.createPipelineLayout({ bindGroupLayouts: [this.layout] }),
      vertex: { module, entryPoint: 'vs', buffers: [perInstance(0, `float32x${POINT_FLOATS}`, POINT_FLOATS * 4), perInstance(1, 'unorm8x4', 4)] },
      fragment: { module, entryPoint: 'fs', targets: [{ format: this.format }] },
      primitive: { topology: 'triangle-list' },
      depthStencil: { format: 'depth24plus', depthWriteEnabled: true, depthCompare: 'less' },
    });
    this.uniforms = device.createBuffer({ size: UNIFORM_BYTES, usage: GPUBufferUsage.UNIFORM | GPUBufferUsage.COPY_DST });
    this.mapTex = device.createTexture({ size: [256, 1], format: 'rgba8unorm', usage: GPUTextureUsage.TEXTURE_BINDING | GPUTextureUsage.COPY_DST });
    this.bindGroup = device.createBindGroup({
      layout: this.layout,
      entries: [{ binding: 0, resource: { buffer: this.uniforms } }, { binding: 1, resource: this.mapTex.createView() }],
    });
    this.ready = true;
    this.setColourMap('turbo');
  }

  /** A vertex buffer holding `data`, replacing `old` unless it has the same size. */
  vertexBuffer(old, data) {
    if (old && old.size === data.byteLength) {
      this.device.queue.writeBuffer(old, 0, data);
      return old;
    }
    old?.destroy();
    const b = this.device.createBuffer({ size: data.byteLength, usage: GPUBufferUsage.VERTEX | GPUBufferUsage.COPY_DST });
    this.device.queue.writeBuffer(b, 0, data);
    return b;
  }

  uploadPoints(points) { this.pointsBuf = this.vertexBuffer(this.pointsBuf, points); }
  uploadColours(rgba) { this.coloursBuf = this.vertexBuffer(this.coloursBuf, rgba); }

  setColourMap(name) {
    this.device.queue.writeTexture({ texture: this.mapTex }, lutRgba(name), { bytesPerRow: 256 * 4 }, [256, 1]);
    this.requestRender();
  }

  fitCanvas() {
    if (!this.offscreen) return super.fitCanvas();
    this.dpr = 1;
    return this.offscreen[1] / (2 * Math.tan(this.fovY() / 2));
  }

  draw() {
    if (!this.ready) return;
    const d = this.device;
    const focal = this.fitCanvas();
    const [cw, ch] = this.offscreen ?? [this.canvas.width, this.canvas.height];
    if (!this.depthBuffer || this.depthBuffer.width !== cw || this.depthBuffer.height !== ch) {
      this.depthBuffer?.destroy();
      this.depthBuffer = d.createTexture({ size: [cw, ch], format: 'depth24plus', usage: GPUTextureUsage.RENDER_ATTACHMENT });
    }
    const enc = d.createCommandEncoder();
    const [r, g, b] = CLEAR_RGB;
    const pass = enc.beginRenderPass({
      colorAttachments: [{ view: (this.target ?? this.ctx.getCurrentTexture()).createView(), clearValue: { r, g, b, a: 1 }, loadOp: 'clear', storeOp: 'store' }],
      depthStencilAttachment: { view: this.depthBuffer.createView(), depthClearValue: 1, depthLoadOp: 'clear', depthStoreOp: 'discard' },
    });
    if (this.points && this.pointsBuf && this.coloursBuf) {
      const buf = new ArrayBuffer(UNIFORM_BYTES);
      const f = new Float32Array(buf), u = new Uint32Array(buf);
      f.set(this.viewProj(), 0);
      f.set(this.eye(), 16);
      f[20] = this.range[0]; f[21] = this.range[1];
      f[22] = cw; f[23] = ch;
      u[24] = this.mode;
      f[25] = this.pointSize * this.dpr; f[26] = focal; f[27] = this.cutY();
      d.queue.writeBuffer(this.uniforms, 0, buf);
      pass.setPipeline(this.pipeline);
      pass.setBindGroup(0, this.bindGroup);
      pass.setVertexBuffer(0, this.pointsBuf);
      pass.setVertexBuffer(1, this.coloursBuf);
      pass.draw(6, this.points);
    }
    pass.end();
    d.queue.submit([enc.finish()]);
    this.frames++;
  }

  /** True when the canvas shows the clear colour that draw() just rendered. */
  presents() {
    try {
      const probe = document.createElement('canvas');
      probe.width = probe.height = 1;
      const c2 = probe.getContext('2d', { willReadFrequently: true });
      c2.drawImage(this.canvas, 0, 0, 1, 1);
      const [r, g, b, a] = c2.getImageData(0, 0, 1, 1).data;
      // Clear colour (0.04, 0.045, 0.06) in sRGB or linear 8-bit, opaque; black/transparent = not shown.
      return a === 255 && r + g + b > 12 && r < 80 && g < 80 && b < 90;
    } catch {
      return false;
    }
  }

  async finish() {
    await this.device.queue.onSubmittedWorkDone();
    if (this.lost) throw new Error(`WebGPU device lost: ${this.lost}`);
  }

  aspect() { return this.offscreen ? this.offscreen[0] / this.offscreen[1] : super.aspect(); }
}
