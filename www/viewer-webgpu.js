// The WebGPU renderer of the point cloud. WebGPU has no point size, so every point is an
// instanced screen-aligned quad (6 vertices, instance = ERP pixel) sized like the WebGL2 points
// (viewer.js): at least the pixel's footprint on screen, so surfaces close up without holes.
import { ViewerBase } from './viewer.js';
import { lutRgba } from './colormap.js';

const WGSL = /* wgsl */ `
struct U {
  viewProj: mat4x4f,
  eye: vec4f,        // xyz
  range: vec2f,      // colour-map range (m)
  viewport: vec2f,   // drawing buffer size (px)
  size: vec2u,       // ERP width, height
  mode: u32,         // 0 photo, 1 depth colour map
  pad0: u32,
  pointSize: f32,
  focalPx: f32,
  cutY: f32,
  pad1: f32,
};
@group(0) @binding(0) var<uniform> u: U;
@group(0) @binding(1) var depthTex: texture_2d<f32>;
@group(0) @binding(2) var colourTex: texture_2d<f32>;
@group(0) @binding(3) var mapTex: texture_2d<f32>;

struct VOut { @builtin(position) pos: vec4f, @location(0) colour: vec3f };
const PI = 3.14159265358979;

@vertex fn vs(@builtin(vertex_index) vi: u32, @builtin(instance_index) ii: u32) -> VOut {
  var o: VOut;
  o.pos = vec4f(2.0, 2.0, 2.0, 1.0); // outside the clip volume: dropped
  o.colour = vec3f(0.0);
  let x = ii % u.size.x;
  let y = ii / u.size.x;
  let d = textureLoad(depthTex, vec2u(x, y), 0).r;
  if (!(d > 0.0 && d < 1e30)) { return o; }
  let theta = (f32(x) + 0.5) / f32(u.size.x) * 2.0 * PI - PI;
  let phi = 0.5 * PI - (f32(y) + 0.5) / f32(u.size.y) * PI;
  let p = vec3f(sin(theta) * cos(phi), sin(phi), -cos(theta) * cos(phi)) * d;
  if (p.y > u.cutY) { return o; }
  let clip = u.viewProj * vec4f(p, 1.0);
  let w = max(clip.w, 1e-3);
  let footprint = u.focalPx * d * (2.0 * PI / f32(u.size.x)) * length(p - u.eye.xyz) / (w * w) * 1.3;
  let sizePx = clamp(max(u.pointSize, footprint), 1.0, 12.0);
  var corners = array<vec2f, 6>(vec2f(-1.0, -1.0), vec2f(1.0, -1.0), vec2f(-1.0, 1.0),
                                vec2f(-1.0, 1.0), vec2f(1.0, -1.0), vec2f(1.0, 1.0));
  o.pos = clip + vec4f(corners[vi] * sizePx / u.viewport * clip.w, 0.0, 0.0);
  if (u.mode == 0u) {
    o.colour = textureLoad(colourTex, vec2u(x, y), 0).rgb;
  } else {
    let t = clamp((d - u.range.x) / max(u.range.y - u.range.x, 1e-6), 0.0, 1.0);
    o.colour = textureLoad(mapTex, vec2u(u32(t * 255.0 + 0.5), 0u), 0).rgb;
  }
  return o;
}

@fragment fn fs(i: VOut) -> @location(0) vec4f { return vec4f(i.colour, 1.0); }
`;

export class WebGPUViewer extends ViewerBase {
  /**
   * A viewer, or null when there is no adapter. Throws when the device or the canvas fails (the
   * first frame is drawn and waited for, so a canvas that cannot present is found here).
   * `offscreen: [w, h]` draws into a texture of that size instead of the canvas (benchmarks).
   */
  static async create(canvas, { offscreen = null } = {}) {
    const adapter = await navigator.gpu.requestAdapter({ powerPreference: 'high-performance' });
    if (!adapter) return null;
    const device = await adapter.requestDevice();
    const v = new WebGPUViewer(canvas, device, offscreen);
    v.adapter = adapter;
    v.draw();
    // Can this canvas present WebGPU? Read the first frame back through a 2D canvas in the same
    // task (the clear colour must be there). Headless SwiftShader renders but cannot present; its
    // error arrives later, or not at all on a loaded machine, so an error alone is no proof.
    if (!offscreen && !v.presents()) throw new Error('the canvas does not show what WebGPU draws');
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
    const tex = (binding) => ({ binding, visibility: GPUShaderStage.VERTEX, texture: { sampleType: 'unfilterable-float' } });
    this.layout = device.createBindGroupLayout({
      entries: [{ binding: 0, visibility: GPUShaderStage.VERTEX, buffer: { type: 'uniform' } }, tex(1), tex(2), tex(3)],
    });
    this.pipeline = device.createRenderPipeline({
      layout: device.createPipelineLayout({ bindGroupLayouts: [this.layout] }),
      vertex: { module, entryPoint: 'vs' },
      fragment: { module, entryPoint: 'fs', targets: [{ format: this.format }] },
      primitive: { topology: 'triangle-list' },
      depthStencil: { format: 'depth24plus', depthWriteEnabled: true, depthCompare: 'less' },
    });
    this.uniforms = device.createBuffer({ size: 128, usage: GPUBufferUsage.UNIFORM | GPUBufferUsage.COPY_DST });
    this.mapTex = device.createTexture({ size: [256, 1], format: 'rgba8unorm', usage: GPUTextureUsage.TEXTURE_BINDING | GPUTextureUsage.COPY_DST });
    this.ready = true;
    this.setColourMap('turbo');
  }

  upload(depth, rgba) {
    const d = this.device;
    this.depthTex?.destroy();
    this.colourTex?.destroy();
    const usage = GPUTextureUsage.TEXTURE_BINDING | GPUTextureUsage.COPY_DST;
    this.depthTex = d.createTexture({ size: [this.width, this.height], format: 'r32float', usage });
    this.colourTex = d.createTexture({ size: [this.width, this.height], format: 'rgba8unorm', usage });
    d.queue.writeTexture({ texture: this.colourTex }, rgba, { bytesPerRow: this.width * 4 }, [this.width, this.height]);
    this.uploadDepth(depth);
    this.bindGroup = d.createBindGroup({
      layout: this.layout,
      entries: [
        { binding: 0, resource: { buffer: this.uniforms } },
        { binding: 1, resource: this.depthTex.createView() },
        { binding: 2, resource: this.colourTex.createView() },
        { binding: 3, resource: this.mapTex.createView() },
      ],
    });
  }

  uploadDepth(depth) {
    this.device.queue.writeTexture({ texture: this.depthTex }, depth, { bytesPerRow: this.width * 4 }, [this.width, this.height]);
  }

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
    const pass = enc.beginRenderPass({
      colorAttachments: [{ view: (this.target ?? this.ctx.getCurrentTexture()).createView(), clearValue: { r: 0.04, g: 0.045, b: 0.06, a: 1 }, loadOp: 'clear', storeOp: 'store' }],
      depthStencilAttachment: { view: this.depthBuffer.createView(), depthClearValue: 1, depthLoadOp: 'clear', depthStoreOp: 'discard' },
    });
    if (this.points && this.bindGroup) {
      const buf = new ArrayBuffer(128);
      const f = new Float32Array(buf), u = new Uint32Array(buf);
      f.set(this.viewProj(), 0);
      f.set(this.eye(), 16);
      f[20] = this.range[0]; f[21] = this.range[1];
      f[22] = cw; f[23] = ch;
      u[24] = this.width; u[25] = this.height; u[26] = this.mode;
      f[28] = this.pointSize * this.dpr; f[29] = focal; f[30] = this.cutY();
      d.queue.writeBuffer(this.uniforms, 0, buf);
      pass.setPipeline(this.pipeline);
      pass.setBindGroup(0, this.bindGroup);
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
