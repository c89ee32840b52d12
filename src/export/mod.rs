//! Exports shared by the CLI and the web page: depth (uint16 PNG mm, float EXR, and 8/16-bit
//! viewer depth images for three.js / A-Frame-style panorama-with-depth viewers), normals PNG,
//! the point cloud as binary PLY with colour, and a GLB mesh (the depth-displaced sphere with the
//! panorama as its texture).
//!
//! Every 3D export is in a right-handed y-up frame (glTF / three.js / Blender's glTF importer:
//! x right, y up, the camera looking down −z): `point_in_export = (x, y, −z)` of the method's
//! world frame (METHOD.md §1). So the panorama's centre lies along −z and what is on the right
//! of the panorama is at +x.

use glam::Vec3;

use crate::geometry::scale::{downscale_area_rgb8, upsample_depth_guided, ColourRgb8, MAX_TEXTURE_WIDTH};
use crate::geometry::{ErpGrid, Image};
use crate::io::IoError;

/// The method's world frame → the export frame (right-handed, y up, forward −z).
#[inline]
pub fn point_in_export(p_world: Vec3) -> Vec3 {
    Vec3::new(p_world.x, p_world.y, -p_world.z)
}

fn valid(d: f32) -> bool {
    d.is_finite() && d > 0.0
}

/// The depth range a viewer depth image spans: the 1st and 99th percentiles of the valid depth
/// (a few flying pixels or one window to the sky must not flatten the rest).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ViewerDepthRange {
    /// Depth (metres) at the near end of the scale.
    pub near_m: f32,
    /// Depth (metres) at the far end of the scale.
    pub far_m: f32,
}

/// Near = white (1) for three.js's `webxr_vr_panorama_depth` example, which displaces a sphere of
/// radius 6 by −4 × value along its outward normal (white = radius 2, black = radius 6), and for
/// most panorama-with-depth viewers; near = dark for the ones that read depth as brightness.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NearIs {
    /// Near is white, far is black.
    White,
    /// Near is black, far is white.
    Dark,
}

/// The [`ViewerDepthRange`] of a depth map (`None` without any valid depth).
pub fn viewer_depth_range(depth_m: &Image<f32>) -> Option<ViewerDepthRange> {
    let mut d: Vec<f32> = depth_m.pixels.iter().copied().filter(|&x| valid(x)).collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f32::total_cmp);
    let at = |q: f32| d[((d.len() - 1) as f32 * q).round() as usize];
    let (near_m, far_m) = (at(0.01), at(0.99));
    Some(ViewerDepthRange { near_m, far_m: if far_m > near_m { far_m } else { near_m * 1.001 + 1e-6 } })
}

/// An equirectangular depth image that panorama-with-depth viewers read directly: grey, 8 or 16
/// bits, linear in depth between the range's near and far ends, v = (far − d)/(far − near) for
/// [`NearIs::White`] (clamped to [0, 1]; invalid depth is far). Returns the PNG and the range,
/// which a viewer needs to put metres back (d = far − v·(far − near)).
pub fn viewer_depth_png(depth_m: &Image<f32>, bits: u8, near: NearIs) -> Result<(Vec<u8>, ViewerDepthRange), IoError> {
    use image::ImageEncoder;
    let range = viewer_depth_range(depth_m)
        .ok_or(IoError::Encode { what: "viewer depth PNG", reason: "the depth map has no valid depth".into() })?;
    let span = range.far_m - range.near_m;
    let value = |d: f32| -> f32 {
        let far_fraction = if valid(d) { ((d - range.near_m) / span).clamp(0.0, 1.0) } else { 1.0 };
        match near {
            NearIs::White => 1.0 - far_fraction,
            NearIs::Dark => far_fraction,
        }
    };
    let (w, h) = (depth_m.width as u32, depth_m.height as u32);
    let mut out = Vec::new();
    let encoder = image::codecs::png::PngEncoder::new(&mut out);
    let result = match bits {
        8 => {
            let bytes: Vec<u8> = depth_m.pixels.iter().map(|&d| (value(d) * 255.0).round() as u8).collect();
            encoder.write_image(&bytes, w, h, image::ExtendedColorType::L8)
        }
        16 => {
            // `image` takes 16-bit samples in native byte order (it writes PNG's big-endian).
            let bytes: Vec<u8> =
                depth_m.pixels.iter().flat_map(|&d| ((value(d) * 65535.0).round() as u16).to_ne_bytes()).collect();
            encoder.write_image(&bytes, w, h, image::ExtendedColorType::L16)
        }
        other => {
            return Err(IoError::Encode { what: "viewer depth PNG", reason: format!("{other} bits: use 8 or 16") })
        }
    };
    result.map_err(|e| IoError::Encode { what: "viewer depth PNG", reason: e.to_string() })?;
    Ok((out, range))
}

/// Depth (metres) as a float EXR; the depth is in channel 0 (R), and copied to G and B so that
/// viewers show it as grey. Invalid depth is 0.
///
/// Written here rather than by `image`'s OpenEXR codec, which alone was 0.25 MB of the wasm
/// (issue 11's size budget): single part, scan lines, FLOAT channels B, G, R, no compression,
/// one line per chunk (OpenEXR file layout, version 2). `image` reads it back in the tests.
pub fn depth_exr(depth_m: &Image<f32>) -> Result<Vec<u8>, IoError> {
    let (w, h) = (depth_m.width, depth_m.height);
    if w == 0 || h == 0 || depth_m.pixels.len() != w * h || w > i32::MAX as usize / 12 || h > i32::MAX as usize {
        return Err(IoError::Encode { what: "EXR", reason: format!("cannot write a {w}×{h} image") });
    }
    let mut out = Vec::with_capacity(400 + h * (16 + 12 * w));
    out.extend_from_slice(&20000630i32.to_le_bytes());
    out.extend_from_slice(&[2, 0, 0, 0]);
    let attr = |out: &mut Vec<u8>, name: &str, kind: &str, value: &[u8]| {
        for s in [name, kind] {
            out.extend_from_slice(s.as_bytes());
            out.push(0);
        }
        out.extend_from_slice(&(value.len() as i32).to_le_bytes());
        out.extend_from_slice(value);
    };
    let mut chlist = Vec::new();
    for name in ["B", "G", "R"] {
        chlist.extend_from_slice(name.as_bytes());
        chlist.push(0);
        chlist.extend_from_slice(&2i32.to_le_bytes()); // FLOAT
        chlist.extend_from_slice(&[0, 0, 0, 0]); // pLinear, reserved
        chlist.extend_from_slice(&1i32.to_le_bytes()); // x sampling
        chlist.extend_from_slice(&1i32.to_le_bytes()); // y sampling
    }
    chlist.push(0);
    let window: Vec<u8> = [0i32, 0, w as i32 - 1, h as i32 - 1].iter().flat_map(|v| v.to_le_bytes()).collect();
    attr(&mut out, "channels", "chlist", &chlist);
    attr(&mut out, "compression", "compression", &[0]);
    attr(&mut out, "dataWindow", "box2i", &window);
    attr(&mut out, "displayWindow", "box2i", &window);
    attr(&mut out, "lineOrder", "lineOrder", &[0]);
    attr(&mut out, "pixelAspectRatio", "float", &1f32.to_le_bytes());
    attr(&mut out, "screenWindowCenter", "v2f", &[0u8; 8]);
    attr(&mut out, "screenWindowWidth", "float", &1f32.to_le_bytes());
    out.push(0);
    let line_bytes = 3 * 4 * w;
    let table_start = out.len();
    let first_chunk = table_start + 8 * h;
    for y in 0..h {
        out.extend_from_slice(&((first_chunk + y * (8 + line_bytes)) as u64).to_le_bytes());
    }
    for (y, row) in depth_m.pixels.chunks_exact(w).enumerate() {
        out.extend_from_slice(&(y as i32).to_le_bytes());
        out.extend_from_slice(&(line_bytes as i32).to_le_bytes());
        for _channel in 0..3 {
            for &d in row {
                out.extend_from_slice(&(if valid(d) { d } else { 0.0 }).to_le_bytes());
            }
        }
    }
    Ok(out)
}

/// Normals as an 8-bit PNG, (n + 1)/2 per channel, in the export frame.
pub fn normals_png(normals_world: &Image<Vec3>) -> Result<Vec<u8>, IoError> {
    let img = normals_world.map(|n| {
        let e = point_in_export(*n);
        [(e.x + 1.0) * 0.5, (e.y + 1.0) * 0.5, (e.z + 1.0) * 0.5]
    });
    crate::io::encode_png_rgb(&img)
}

/// The point cloud as binary little-endian PLY: x y z (metres, export frame), nx ny nz, red
/// green blue. Pixels with invalid depth are left out.
pub fn point_cloud_ply(
    depth_m: &Image<f32>,
    rgb: &Image<[f32; 3]>,
    normals_world: Option<&Image<Vec3>>,
) -> Result<Vec<u8>, IoError> {
    let grid = ErpGrid::new(depth_m.width, depth_m.height)?;
    if rgb.width != depth_m.width || rgb.height != depth_m.height {
        return Err(IoError::Encode {
            what: "PLY",
            reason: format!("colour is {}×{} but depth is {}×{}", rgb.width, rgb.height, depth_m.width, depth_m.height),
        });
    }
    let count = depth_m.pixels.iter().filter(|d| valid(**d)).count();
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment rpg360 point cloud: metres, right-handed y-up, panorama centre along -z\nelement vertex {count}\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    .into_bytes();
    out.reserve(count * 27);
    let rays = grid.rays();
    for v in 0..grid.height() {
        for u in 0..grid.width() {
            let k = v * grid.width() + u;
            let d = depth_m.pixels[k];
            if !valid(d) {
                continue;
            }
            let s = rays.dir(u, v);
            let p = point_in_export(s * d);
            let n = point_in_export(normals_world.map(|n| n.pixels[k]).unwrap_or(-s));
            for x in [p.x, p.y, p.z, n.x, n.y, n.z] {
                out.extend_from_slice(&x.to_le_bytes());
            }
            out.extend(rgb.pixels[k].map(|c| (c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8));
        }
    }
    Ok(out)
}

/// Options of [`scene_glb`].
#[derive(Clone, Copy, Debug)]
pub struct MeshOptions {
    /// At most this many vertex columns (the panorama is subsampled above it).
    pub max_columns: usize,
    /// A triangle is dropped when its largest depth exceeds its smallest by this ratio (a depth
    /// discontinuity, not a surface).
    pub max_depth_ratio: f32,
}

impl Default for MeshOptions {
    fn default() -> Self {
        Self { max_columns: 1024, max_depth_ratio: 1.15 }
    }
}

fn pad4(v: &mut Vec<u8>, byte: u8) {
    while v.len() % 4 != 0 {
        v.push(byte);
    }
}

/// The GLB texture of a panorama: a PNG of the working colour when that is all there is, else
/// the full-resolution colour (area-downscaled to at most [`MAX_TEXTURE_WIDTH`] wide, the largest
/// texture every WebGL2/WebGPU device takes) as a quality-90 JPEG.
pub fn panorama_texture(working: &Image<[f32; 3]>, full: Option<&ColourRgb8>) -> Result<Vec<u8>, IoError> {
    panorama_texture_at_most(working, full, MAX_TEXTURE_WIDTH)
}

/// [`panorama_texture`] with the width cap given.
pub fn panorama_texture_at_most(
    working: &Image<[f32; 3]>,
    full: Option<&ColourRgb8>,
    max_width: usize,
) -> Result<Vec<u8>, IoError> {
    let Some(full) = full else { return crate::io::encode_png_rgb(working) };
    if full.width <= max_width {
        return crate::io::encode_jpeg_rgb8(full, 90);
    }
    let (w, h) = (max_width, max_width * full.height / full.width);
    crate::io::encode_jpeg_rgb8(&downscale_area_rgb8(full, w, h), 90)
}

/// Depth at the input's full resolution as a uint16 millimetre PNG: the working depth upsampled
/// edge-aware, guided by the full-resolution colour ([`upsample_depth_guided`]). Without a
/// larger input (`full` None) it is the plain depth PNG.
pub fn depth_png16_full(
    depth_m: &Image<f32>,
    working: &Image<[f32; 3]>,
    full: Option<&ColourRgb8>,
) -> Result<Vec<u8>, IoError> {
    let mut out = Vec::new();
    write_depth_png16_full(&mut out, depth_m, working, full)?;
    Ok(out)
}

/// [`depth_png16_full`] streamed into `w`: each upsampled row is encoded as it is made, so a
/// 12K depth map never exists in memory (neither as floats nor as 16-bit values).
pub fn write_depth_png16_full<W: std::io::Write>(
    w: W,
    depth_m: &Image<f32>,
    working: &Image<[f32; 3]>,
    full: Option<&ColourRgb8>,
) -> Result<(), IoError> {
    let enc_err = |e: png::EncodingError| IoError::Encode { what: "depth PNG", reason: e.to_string() };
    let Some(full) = full else {
        let mut w = w;
        let bytes = crate::io::encode_depth_png16_mm(depth_m)?;
        return w.write_all(&bytes).map_err(|e| IoError::Encode { what: "depth PNG", reason: e.to_string() });
    };
    let mut encoder = png::Encoder::new(w, full.width as u32, full.height as u32);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Sixteen);
    let mut writer = encoder.write_header().map_err(enc_err)?;
    let mut stream = writer.stream_writer().map_err(enc_err)?;
    let mut bytes = vec![0u8; 2 * full.width];
    let mut failed = None;
    upsample_depth_guided(depth_m, working, full, |_, row| {
        if failed.is_some() {
            return;
        }
        for (o, &d) in bytes.chunks_exact_mut(2).zip(row) {
            o.copy_from_slice(&crate::io::depth_mm_u16(d).to_be_bytes());
        }
        if let Err(e) = std::io::Write::write_all(&mut stream, &bytes) {
            failed = Some(e);
        }
    })?;
    if let Some(e) = failed {
        return Err(IoError::Encode { what: "depth PNG", reason: e.to_string() });
    }
    stream.finish().map_err(enc_err)?;
    writer.finish().map_err(enc_err)
}

/// The MIME type of an image a GLB embeds, from its magic bytes (PNG or JPEG only).
fn texture_mime(bytes: &[u8]) -> Result<&'static str, IoError> {
    if bytes.starts_with(b"\x89PNG") {
        Ok("image/png")
    } else if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        Ok("image/jpeg")
    } else {
        Err(IoError::Encode { what: "GLB", reason: "the texture must be a PNG or a JPEG".into() })
    }
}

/// A GLB: the depth-displaced sphere (one vertex per sampled pixel, columns closed across the
/// u seam), the panorama as its unlit texture, triangles across depth discontinuities dropped.
pub fn scene_glb(depth_m: &Image<f32>, panorama_png: &[u8], opts: &MeshOptions) -> Result<Vec<u8>, IoError> {
    let mime = texture_mime(panorama_png)?;
    let grid = ErpGrid::new(depth_m.width, depth_m.height)?;
    let step = grid.width().div_ceil(opts.max_columns.max(8));
    let cols = grid.width() / step;
    let rows = grid.height() / step;
    let (w, h) = (grid.width(), grid.height());
    // Vertex (r, c) for c in 0..=cols: column `cols` repeats column 0 with u + 1 (texture seam).
    let mut positions: Vec<f32> = Vec::with_capacity((cols + 1) * rows * 3);
    let mut uvs: Vec<f32> = Vec::with_capacity((cols + 1) * rows * 2);
    let mut depth_at = Vec::with_capacity((cols + 1) * rows);
    let (mut min, mut max) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for r in 0..rows {
        for c in 0..=cols {
            let (u, v) = ((c % cols) * step + step / 2, r * step + step / 2);
            let (u, v) = (u.min(w - 1), v.min(h - 1));
            let d = *depth_m.at(u, v);
            // Column `cols` is column 0 one turn on (x + W; the sampler repeats in u), so the
            // last cell closes the sphere across the seam without a half-pixel gap.
            let x = if c == cols { w as f64 + u as f64 + 0.5 } else { u as f64 + 0.5 };
            let s = crate::geometry::dir_from_erp_xy(x, v as f64 + 0.5, w, h);
            let p = point_in_export(s * if valid(d) { d } else { 0.0 });
            min = min.min(p);
            max = max.max(p);
            positions.extend([p.x, p.y, p.z]);
            uvs.extend([(x / w as f64) as f32, ((v as f64 + 0.5) / h as f64) as f32]);
            depth_at.push(d);
        }
    }
    let idx = |r: usize, c: usize| (r * (cols + 1) + c) as u32;
    let mut indices: Vec<u32> = Vec::new();
    let keep = |a: u32, b: u32, c: u32| {
        let ds = [depth_at[a as usize], depth_at[b as usize], depth_at[c as usize]];
        if !ds.iter().all(|d| valid(*d)) {
            return false;
        }
        let lo = ds.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = ds.iter().copied().fold(0.0, f32::max);
        hi <= lo * opts.max_depth_ratio
    };
    for r in 0..rows.saturating_sub(1) {
        for c in 0..cols {
            let (a, b, cc, d) = (idx(r, c), idx(r, c + 1), idx(r + 1, c), idx(r + 1, c + 1));
            // Counter-clockwise seen from the camera (inside the sphere) in the export frame.
            if keep(a, cc, b) {
                indices.extend([a, cc, b]);
            }
            if keep(b, cc, d) {
                indices.extend([b, cc, d]);
            }
        }
    }
    let mut bin: Vec<u8> = Vec::new();
    let pos_off = bin.len();
    positions.iter().for_each(|x| bin.extend_from_slice(&x.to_le_bytes()));
    let uv_off = bin.len();
    uvs.iter().for_each(|x| bin.extend_from_slice(&x.to_le_bytes()));
    let idx_off = bin.len();
    indices.iter().for_each(|x| bin.extend_from_slice(&x.to_le_bytes()));
    let img_off = bin.len();
    bin.extend_from_slice(panorama_png);
    let img_len = panorama_png.len();
    pad4(&mut bin, 0);
    let n_vert = positions.len() / 3;
    let json = serde_json::json!({
        "asset": { "version": "2.0", "generator": concat!("rpg360 ", env!("CARGO_PKG_VERSION")) },
        "extensionsUsed": ["KHR_materials_unlit"],
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0, "name": "rpg360 panorama" }],
        "meshes": [{ "primitives": [{ "attributes": { "POSITION": 0, "TEXCOORD_0": 1 }, "indices": 2, "material": 0, "mode": 4 }] }],
        "materials": [{
            "pbrMetallicRoughness": { "baseColorTexture": { "index": 0 }, "metallicFactor": 0.0, "roughnessFactor": 1.0 },
            "doubleSided": true,
            "extensions": { "KHR_materials_unlit": {} }
        }],
        "textures": [{ "source": 0, "sampler": 0 }],
        "samplers": [{ "magFilter": 9729, "minFilter": 9729, "wrapS": 10497, "wrapT": 33071 }],
        "images": [{ "bufferView": 3, "mimeType": mime }],
        "accessors": [
            { "bufferView": 0, "componentType": 5126, "count": n_vert, "type": "VEC3", "min": min.to_array(), "max": max.to_array() },
            { "bufferView": 1, "componentType": 5126, "count": n_vert, "type": "VEC2" },
            { "bufferView": 2, "componentType": 5125, "count": indices.len(), "type": "SCALAR" }
        ],
        "bufferViews": [
            { "buffer": 0, "byteOffset": pos_off, "byteLength": uv_off - pos_off, "target": 34962 },
            { "buffer": 0, "byteOffset": uv_off, "byteLength": idx_off - uv_off, "target": 34962 },
            { "buffer": 0, "byteOffset": idx_off, "byteLength": img_off - idx_off, "target": 34963 },
            { "buffer": 0, "byteOffset": img_off, "byteLength": img_len }
        ],
        "buffers": [{ "byteLength": bin.len() }]
    });
    let mut json_bytes =
        serde_json::to_vec(&json).map_err(|e| IoError::Encode { what: "GLB", reason: e.to_string() })?;
    pad4(&mut json_bytes, b' ');
    let total = 12 + 8 + json_bytes.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(&0x4654_6C67u32.to_le_bytes()); // "glTF"
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(&0x4E4F_534Au32.to_le_bytes()); // "JSON"
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(&0x004E_4942u32.to_le_bytes()); // "BIN\0"
    out.extend_from_slice(&bin);
    Ok(out)
}

#[cfg(test)]
mod viewer_tests {
    use super::*;

    #[test]
    fn viewer_depth_is_linear_between_near_and_far_and_reads_back() {
        // A ramp 1 … 5 m along each row, one invalid pixel.
        let (w, h) = (200, 100);
        let mut depth = Image::filled(w, h, 0.0f32);
        for v in 0..h {
            for u in 0..w {
                depth.pixels[v * w + u] = 1.0 + 4.0 * u as f32 / (w - 1) as f32;
            }
        }
        depth.pixels[0] = f32::NAN;
        let (png8, range) = viewer_depth_png(&depth, 8, NearIs::White).unwrap();
        assert!((range.near_m - 1.04).abs() < 0.03 && (range.far_m - 4.96).abs() < 0.03, "{range:?}");
        let img = image::load_from_memory(&png8).unwrap().to_luma8();
        assert_eq!(img.dimensions(), (w as u32, h as u32));
        assert_eq!(img.get_pixel(1, 5).0[0], 255, "near is white");
        assert_eq!(img.get_pixel(w as u32 - 1, 5).0[0], 0, "far is black");
        assert_eq!(img.get_pixel(0, 0).0[0], 0, "invalid depth is far");
        let (png16, range16) = viewer_depth_png(&depth, 16, NearIs::Dark).unwrap();
        assert_eq!(range, range16);
        let img = image::load_from_memory(&png16).unwrap().to_luma16();
        for u in [20usize, 100, 180] {
            let v = img.get_pixel(u as u32, 7).0[0] as f32 / 65535.0;
            let back = range.near_m + v * (range.far_m - range.near_m);
            assert!((back - depth.pixels[7 * w + u]).abs() < 1e-3, "u {u}: {back}");
        }
        assert!(viewer_depth_png(&depth, 12, NearIs::White).is_err());
        assert!(viewer_depth_png(&Image::filled(4, 2, f32::NAN), 8, NearIs::White).is_err());
    }
}
