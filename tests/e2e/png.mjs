// A small PNG reader/writer for the tests (8-bit grey/RGB/RGBA and 16-bit, non-interlaced),
// on Node's zlib. Enough to decode Chromium's screenshots, read the exports' headers and make
// test panoramas.
import zlib from 'node:zlib';

const SIGNATURE = Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]);

const CRC_TABLE = (() => {
  const t = new Uint32Array(256);
  for (let n = 0; n < 256; n++) {
    let c = n;
    for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
    t[n] = c >>> 0;
  }
  return t;
})();
/** CRC-32 (ISO 3309, as PNG and ZIP use). */
export function crc32(buf) {
  let c = 0xffffffff;
  for (let i = 0; i < buf.length; i++) c = CRC_TABLE[(c ^ buf[i]) & 255] ^ (c >>> 8);
  return (c ^ 0xffffffff) >>> 0;
}

/** The chunks of a PNG: [{type, data}], after checking the signature. */
export function chunks(buf) {
  if (!SIGNATURE.equals(buf.subarray(0, 8))) throw new Error('not a PNG (bad signature)');
  const out = [];
  let p = 8;
  while (p + 8 <= buf.length) {
    const len = buf.readUInt32BE(p);
    const type = buf.toString('latin1', p + 4, p + 8);
    out.push({ type, data: buf.subarray(p + 8, p + 8 + len) });
    p += 12 + len;
    if (type === 'IEND') break;
  }
  return out;
}

/** IHDR fields. */
export function header(buf) {
  const ihdr = chunks(buf).find((c) => c.type === 'IHDR');
  if (!ihdr) throw new Error('PNG without IHDR');
  const d = ihdr.data;
  return { width: d.readUInt32BE(0), height: d.readUInt32BE(4), bitDepth: d[8], colourType: d[9], interlace: d[12] };
}

/** Decodes to { width, height, channels, bitDepth, data } (Uint8Array or Uint16Array samples). */
export function decode(buf) {
  const h = header(buf);
  if (h.interlace) throw new Error('interlaced PNG not supported');
  const channels = { 0: 1, 2: 3, 4: 2, 6: 4 }[h.colourType];
  if (!channels || (h.bitDepth !== 8 && h.bitDepth !== 16)) throw new Error(`unsupported PNG colour type ${h.colourType} / depth ${h.bitDepth}`);
  const idat = Buffer.concat(chunks(buf).filter((c) => c.type === 'IDAT').map((c) => c.data));
  const raw = zlib.inflateSync(idat);
  const bpp = (channels * h.bitDepth) / 8;
  const stride = h.width * bpp;
  const px = Buffer.alloc(stride * h.height);
  for (let y = 0; y < h.height; y++) {
    const f = raw[y * (stride + 1)];
    const src = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    const row = px.subarray(y * stride, (y + 1) * stride);
    const up = y > 0 ? px.subarray((y - 1) * stride, y * stride) : null;
    for (let i = 0; i < stride; i++) {
      const a = i >= bpp ? row[i - bpp] : 0;
      const b = up ? up[i] : 0;
      const c = up && i >= bpp ? up[i - bpp] : 0;
      let v = src[i];
      if (f === 1) v += a;
      else if (f === 2) v += b;
      else if (f === 3) v += (a + b) >> 1;
      else if (f === 4) {
        const p = a + b - c, pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c);
        v += pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
      } else if (f !== 0) throw new Error(`bad PNG filter ${f}`);
      row[i] = v & 255;
    }
  }
  let data = px;
  if (h.bitDepth === 16) {
    data = new Uint16Array(h.width * h.height * channels);
    for (let i = 0; i < data.length; i++) data[i] = px.readUInt16BE(i * 2);
  }
  return { width: h.width, height: h.height, channels, bitDepth: h.bitDepth, data };
}

function chunk(type, data) {
  const b = Buffer.alloc(12 + data.length);
  b.writeUInt32BE(data.length, 0);
  b.write(type, 4, 'latin1');
  data.copy(b, 8);
  b.writeUInt32BE(crc32(b.subarray(4, 8 + data.length)), 8 + data.length);
  return b;
}

/** Encodes 8-bit RGB (channels 3) or RGBA (4) samples as a PNG. */
export function encode(width, height, channels, data) {
  const stride = width * channels;
  const raw = Buffer.alloc((stride + 1) * height);
  for (let y = 0; y < height; y++) Buffer.from(data.buffer, data.byteOffset + y * stride, stride).copy(raw, y * (stride + 1) + 1);
  const ihdr = Buffer.alloc(13);
  ihdr.writeUInt32BE(width, 0);
  ihdr.writeUInt32BE(height, 4);
  ihdr[8] = 8;
  ihdr[9] = channels === 4 ? 6 : 2;
  return Buffer.concat([SIGNATURE, chunk('IHDR', ihdr), chunk('IDAT', zlib.deflateSync(raw, { level: 3 })), chunk('IEND', Buffer.alloc(0))]);
}

/** The same PNG with its IHDR claiming another size (the CRC redone): a decompression-bomb header. */
export function withSize(buf, width, height) {
  const parts = chunks(buf).map(({ type, data }) => {
    if (type !== 'IHDR') return chunk(type, data);
    const ihdr = Buffer.from(data);
    ihdr.writeUInt32BE(width, 0);
    ihdr.writeUInt32BE(height, 4);
    return chunk(type, ihdr);
  });
  return Buffer.concat([SIGNATURE, ...parts]);
}

/** Bilinear resize of an 8-bit image (pixel centres aligned). */
export function resize(img, width, height) {
  const { channels: ch } = img;
  const out = new Uint8Array(width * height * ch);
  const sx = img.width / width, sy = img.height / height;
  for (let y = 0; y < height; y++) {
    const fy = Math.max(0, (y + 0.5) * sy - 0.5);
    const y0 = Math.min(img.height - 1, Math.floor(fy)), y1 = Math.min(img.height - 1, y0 + 1), ty = fy - y0;
    for (let x = 0; x < width; x++) {
      const fx = Math.max(0, (x + 0.5) * sx - 0.5);
      const x0 = Math.min(img.width - 1, Math.floor(fx)), x1 = Math.min(img.width - 1, x0 + 1), tx = fx - x0;
      for (let c = 0; c < ch; c++) {
        const p = (yy, xx) => img.data[(yy * img.width + xx) * ch + c];
        const v = (p(y0, x0) * (1 - tx) + p(y0, x1) * tx) * (1 - ty) + (p(y1, x0) * (1 - tx) + p(y1, x1) * tx) * ty;
        out[(y * width + x) * ch + c] = Math.round(v);
      }
    }
  }
  return { width, height, channels: ch, bitDepth: 8, data: out };
}

/**
 * Pixel statistics of a decoded 8-bit image: the mean per-channel standard deviation and the
 * number of distinct colours (quantised to 5 bits a channel). A blank view has both near zero.
 */
export function variety(img) {
  const ch = img.channels;
  const n = img.width * img.height;
  const sum = [0, 0, 0], sq = [0, 0, 0];
  const colours = new Set();
  for (let i = 0; i < n; i++) {
    const r = img.data[i * ch], g = img.data[i * ch + (ch >= 3 ? 1 : 0)], b = img.data[i * ch + (ch >= 3 ? 2 : 0)];
    const v = [r, g, b];
    for (let c = 0; c < 3; c++) { sum[c] += v[c]; sq[c] += v[c] * v[c]; }
    colours.add(((r >> 3) << 10) | ((g >> 3) << 5) | (b >> 3));
  }
  const std = [0, 1, 2].map((c) => Math.sqrt(Math.max(0, sq[c] / n - (sum[c] / n) ** 2)));
  return { std: (std[0] + std[1] + std[2]) / 3, colours: colours.size };
}
