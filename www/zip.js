// A ZIP writer for the tour export: entries are stored (no compression: PNG, JPEG, GLB and EXR
// are compressed already), their CRC-32 computed once when the file is made, so the archive is a
// Blob made of the stored Blobs and small headers. Nothing is read back or copied into memory:
// the browser streams the parts from disk when the Blob is saved. Sizes and offsets past 4 GiB
// (or more than 65,535 entries) use the ZIP64 records (APPNOTE 6.3.x, §4.3.14–4.3.16, §4.5.3).

const CRC_TABLE = (() => {
  const t = new Uint32Array(256);
  for (let n = 0; n < 256; n++) {
    let c = n;
    for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
    t[n] = c >>> 0;
  }
  return t;
})();

/** CRC-32 (ISO 3309, as ZIP and PNG use) of `bytes`, continuing from `crc` (0 to start). */
export function crc32(bytes, crc = 0) {
  let c = ~crc >>> 0;
  for (let i = 0; i < bytes.length; i++) c = CRC_TABLE[(c ^ bytes[i]) & 0xff] ^ (c >>> 8);
  return ~c >>> 0;
}

function dosTime(date) {
  const time = (date.getHours() << 11) | (date.getMinutes() << 5) | (date.getSeconds() >> 1);
  const day = ((Math.max(1980, date.getFullYear()) - 1980) << 9) | ((date.getMonth() + 1) << 5) | date.getDate();
  return { time, day };
}

const U32 = 0xffffffff;

class Bytes {
  constructor(n) { this.view = new DataView(new ArrayBuffer(n)); this.at = 0; }
  u16(v) { this.view.setUint16(this.at, v, true); this.at += 2; return this; }
  u32(v) { this.view.setUint32(this.at, v >>> 0, true); this.at += 4; return this; }
  u64(v) { this.view.setBigUint64(this.at, BigInt(v), true); this.at += 8; return this; }
  raw(a) { new Uint8Array(this.view.buffer, this.at, a.length).set(a); this.at += a.length; return this; }
  get bytes() { return new Uint8Array(this.view.buffer); }
}

/**
 * The archive of `entries` ([{ name, blob, crc32, size }], name with '/' for folders) as a Blob.
 * `zip64At` is where the ZIP64 records start (4 GiB − 1; lower only to test them).
 */
export function zipBlob(entries, { date = new Date(), zip64At = U32 } = {}) {
  const enc = new TextEncoder();
  const { time, day } = dosTime(date);
  const parts = [];
  const central = [];
  let offset = 0;
  const seen = new Set();
  for (const e of entries) {
    if (seen.has(e.name)) throw new Error(`the archive has two files named ${e.name}`);
    seen.add(e.name);
    if (e.blob.size !== e.size) throw new Error(`${e.name}: the stored file is ${e.blob.size} bytes, its record says ${e.size}`);
    const name = enc.encode(e.name);
    const big = e.size >= zip64At || offset >= zip64At;
    // Local header: with ZIP64, sizes are 0xFFFFFFFF and an extra field holds both sizes.
    const local = new Bytes(30 + name.length + (big ? 20 : 0))
      .u32(0x04034b50).u16(big ? 45 : 20).u16(0x0800).u16(0).u16(time).u16(day)
      .u32(e.crc32).u32(big ? U32 : e.size).u32(big ? U32 : e.size).u16(name.length).u16(big ? 20 : 0).raw(name);
    if (big) local.u16(0x0001).u16(16).u64(e.size).u64(e.size);
    parts.push(local.bytes, e.blob);
    central.push({ name, crc: e.crc32, size: e.size, offset, big });
    offset += local.bytes.length + e.size;
  }
  const cdStart = offset;
  for (const c of central) {
    const extra = c.big ? 28 : 0;
    const h = new Bytes(46 + c.name.length + extra)
      .u32(0x02014b50).u16(c.big ? 45 : 20).u16(c.big ? 45 : 20).u16(0x0800).u16(0).u16(time).u16(day)
      .u32(c.crc).u32(c.big ? U32 : c.size).u32(c.big ? U32 : c.size).u16(c.name.length).u16(extra).u16(0).u16(0).u16(0).u32(0)
      .u32(c.big ? U32 : c.offset).raw(c.name);
    if (c.big) h.u16(0x0001).u16(24).u64(c.size).u64(c.size).u64(c.offset);
    parts.push(h.bytes);
    offset += h.bytes.length;
  }
  const cdSize = offset - cdStart;
  const n = central.length;
  const needs64 = n >= 0xffff || cdStart >= zip64At || cdSize >= zip64At || central.some((c) => c.big);
  if (needs64) {
    parts.push(new Bytes(56).u32(0x06064b50).u64(44).u16(45).u16(45).u32(0).u32(0).u64(n).u64(n).u64(cdSize).u64(cdStart).bytes);
    parts.push(new Bytes(20).u32(0x07064b50).u32(0).u64(offset).u32(1).bytes);
  }
  parts.push(new Bytes(22).u32(0x06054b50).u16(0).u16(0).u16(needs64 ? 0xffff : n).u16(needs64 ? 0xffff : n)
    .u32(needs64 ? U32 : cdSize).u32(needs64 ? U32 : cdStart).u16(0).bytes);
  return new Blob(parts, { type: 'application/zip' });
}
