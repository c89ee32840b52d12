// Colour maps as 256-entry RGB lookup tables, built by piecewise-linear interpolation between
// evenly spaced anchor colours (sRGB). The anchors follow the published look of each map closely
// enough for a depth display; they are not a bit-exact reproduction.

const ANCHORS = {
  // Dark blue → cyan → green → yellow → red → dark red (a rainbow with dark ends).
  turbo: [
    0x30123b, 0x4145ab, 0x4675ed, 0x39a2fc, 0x1bcfd4, 0x24eca6, 0x61fc6c, 0xa4fc3b,
    0xd1e834, 0xf3c63a, 0xfe9b2d, 0xf36315, 0xd93806, 0xb11901, 0x7a0402,
  ],
  // Perceptually uniform dark purple → teal → yellow.
  viridis: [0x440154, 0x482878, 0x3e4989, 0x31688e, 0x26828e, 0x1f9e89, 0x35b779, 0x6ece58, 0xb5de2b, 0xfde725],
};

const cache = new Map();

/** A Uint8Array of 256 × 3 bytes (RGB) for the map `name`. */
export function lut(name) {
  const key = ANCHORS[name] ? name : 'turbo';
  if (cache.has(key)) return cache.get(key);
  const anchors = ANCHORS[key];
  const out = new Uint8Array(256 * 3);
  const n = anchors.length - 1;
  for (let i = 0; i < 256; i++) {
    const t = (i / 255) * n;
    const k = Math.min(Math.floor(t), n - 1);
    const f = t - k;
    const a = anchors[k], b = anchors[k + 1];
    for (let c = 0; c < 3; c++) {
      const sh = 16 - 8 * c;
      const va = (a >> sh) & 255, vb = (b >> sh) & 255;
      out[i * 3 + c] = Math.round(va + (vb - va) * f);
    }
  }
  cache.set(key, out);
  return out;
}

/** The same table as RGBA (256 × 4 bytes), for a WebGL texture. */
export function lutRgba(name) {
  const rgb = lut(name);
  const out = new Uint8Array(256 * 4);
  for (let i = 0; i < 256; i++) {
    out[i * 4] = rgb[i * 3];
    out[i * 4 + 1] = rgb[i * 3 + 1];
    out[i * 4 + 2] = rgb[i * 3 + 2];
    out[i * 4 + 3] = 255;
  }
  return out;
}

/**
 * Colours `values` (Float32Array) into `rgba` (Uint8ClampedArray of 4 × length) with the map
 * `name` over [lo, hi]. Values that are not finite or not positive are drawn black.
 */
export function colourise(values, lo, hi, name, rgba) {
  const table = lut(name);
  const span = hi > lo ? hi - lo : 1;
  for (let i = 0; i < values.length; i++) {
    const v = values[i];
    const o = i * 4;
    if (!(v > 0) || !Number.isFinite(v)) {
      rgba[o] = rgba[o + 1] = rgba[o + 2] = 0;
    } else {
      let t = (v - lo) / span;
      t = t < 0 ? 0 : t > 1 ? 1 : t;
      const j = Math.round(t * 255) * 3;
      rgba[o] = table[j];
      rgba[o + 1] = table[j + 1];
      rgba[o + 2] = table[j + 2];
    }
    rgba[o + 3] = 255;
  }
  return rgba;
}

/** "Nice" tick values (1, 2, 5 × 10^k steps) covering [lo, hi], about `count` of them. */
export function niceTicks(lo, hi, count = 5) {
  if (!(hi > lo)) return [lo];
  const raw = (hi - lo) / Math.max(1, count - 1);
  const mag = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((s) => s >= raw) ?? 10 * mag;
  const ticks = [];
  for (let t = Math.ceil(lo / step) * step; t <= hi + step * 1e-9; t += step) ticks.push(+t.toFixed(6));
  return ticks;
}
