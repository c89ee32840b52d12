//! Seam blending of depth-only faces (issue 12): a smooth per-face correction that closes the
//! steps where faces meet, spread over each face as a harmonic (membrane) field.
//!
//! A perspective model's error per face is mostly low-frequency: a scale, an offset (removed by
//! [`super::affine`]) and a warp that no per-face constant can undo. What the seams show of that
//! warp is the mismatch of the two faces along each edge. Per face, that mismatch (half of it:
//! each side of a seam moves half way) is the boundary value of a correction c(x, y) of ln depth,
//! and the interior takes the harmonic interpolation (Δc = 0): the smoothest field with those
//! boundary values, as in gradient-domain image stitching. The faces' detail and noise are left
//! as they are, so the optimisation that follows starts from faces that already agree at the
//! seams.
//!
//! The mismatch at a border pixel is measured along the line across the edge: ln r (radial
//! depth) on [`SIDE`] pixels inside the face and [`SIDE`] samples of the neighbouring face along
//! the continuation of the same image line, each side extrapolated to the edge by a least-squares
//! line (the last pixel alone carries all its noise). Along each edge the mismatches are then
//! smoothed by a running median over ±F/[`EDGE_WINDOW_DIV`] pixels, so that a depth edge crossing
//! the seam does not read as a mismatch. The harmonic field is solved on a coarse
//! [`GRID`]×[`GRID`] lattice over the face (its boundary data is already smooth) and
//! interpolated bilinearly.

use glam::Vec3;

use crate::geometry::{face_size_of, CubeFace, Face, FaceSet, Image};

use super::linalg::median;
use super::SolveError;

/// Pixels per side of a seam in the line fits.
pub const SIDE: usize = 8;
/// The along-edge median window is ±F / this.
pub const EDGE_WINDOW_DIV: usize = 16;
/// Nodes per side of the lattice the harmonic field is solved on.
pub const GRID: usize = 33;
/// A mismatch beyond this (|Δ ln r|) is a depth edge, not a seam error, and is left out.
pub const MAX_MISMATCH: f32 = 0.3;
/// Added to 3× the median line-fit RMS in the test of a fit (ln r units).
pub const RMS_FLOOR: f32 = 0.002;

/// The per-face corrections: c (ln depth) per face pixel, and the median |mismatch| at the seams
/// before the correction.
#[derive(Clone, Debug)]
pub struct SeamBlend {
    /// ln of the factor applied to each face pixel.
    pub log_correction: FaceSet<f32>,
    /// Median |Δ ln r| over the border pixels with a usable mismatch, before blending.
    pub median_mismatch: f32,
}

/// ln r of `face` along direction `dir`: its z-depth interpolated bilinearly (the nearest pixel
/// where a neighbour is invalid), over the cosine to the face axis. NaN where the depth is not
/// finite or ≤ 0, or the direction points away from the face.
fn ln_radial(faces: &FaceSet<f32>, cam: CubeFace, face: Face, dir: Vec3) -> f32 {
    let Some((x, y)) = cam.face_xy_from_dir(face, dir) else {
        return f32::NAN;
    };
    let img = &faces[face.index()];
    let max = (cam.size() - 1) as f64;
    let (px, py) = ((x - 0.5).clamp(0.0, max), (y - 0.5).clamp(0.0, max));
    let (i0, j0) = (px.floor() as usize, py.floor() as usize);
    let (i1, j1) = ((i0 + 1).min(cam.size() - 1), (j0 + 1).min(cam.size() - 1));
    let (fx, fy) = ((px - i0 as f64) as f32, (py - j0 as f64) as f32);
    let corners = [*img.at(i0, j0), *img.at(i1, j0), *img.at(i0, j1), *img.at(i1, j1)];
    let z = if corners.iter().all(|z| z.is_finite() && *z > 0.0) {
        (1.0 - fy) * ((1.0 - fx) * corners[0] + fx * corners[1]) + fy * ((1.0 - fx) * corners[2] + fx * corners[3])
    } else {
        let (i, j) = cam.pixel_from_xy(x, y);
        *img.at(i, j)
    };
    let forward = face.world_from_cam().z_axis;
    let cos = dir.dot(forward);
    if !(z.is_finite() && z > 0.0 && cos > 1e-3) {
        return f32::NAN;
    }
    (z / cos).ln()
}

/// Least-squares line through (t_k, y_k) (NaN skipped): its value at t = 0 and the RMS of its
/// residuals; NaN with fewer than half the samples.
fn extrapolate_to_zero(t: &[f64], y: &[f32]) -> (f32, f32) {
    let pts: Vec<(f64, f64)> = t.iter().zip(y).filter(|(_, v)| v.is_finite()).map(|(&a, &b)| (a, b as f64)).collect();
    if pts.len() * 2 < t.len() {
        return (f32::NAN, f32::NAN);
    }
    let n = pts.len() as f64;
    let (mt, my) = (pts.iter().map(|p| p.0).sum::<f64>() / n, pts.iter().map(|p| p.1).sum::<f64>() / n);
    let stt: f64 = pts.iter().map(|p| (p.0 - mt) * (p.0 - mt)).sum();
    let sty: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - my)).sum();
    let slope = if stt > 0.0 { sty / stt } else { 0.0 };
    let intercept = my - mt * slope;
    let rss: f64 = pts.iter().map(|p| (p.1 - intercept - slope * p.0).powi(2)).sum();
    (intercept as f32, (rss / n).sqrt() as f32)
}

/// The four edges of a face: for border position k (0..F), the face xy of the pixel row that
/// runs inward from the edge at distance d (d < 0: beyond the edge, on the neighbouring face).
fn edge_xy(edge: usize, f: f64, k: usize, d: f64) -> (f64, f64) {
    let s = k as f64 + 0.5;
    match edge {
        0 => (d, s),     // left: x = 0
        1 => (f - d, s), // right: x = F
        2 => (s, d),     // top: y = 0
        _ => (s, f - d), // bottom: y = F
    }
}

/// The seam-blend correction of each face ([`SeamBlend`]). Errors only on faces of unequal
/// size.
pub fn seam_blend(faces: &FaceSet<f32>) -> Result<SeamBlend, SolveError> {
    let size = face_size_of(faces)?;
    let cam = CubeFace::new(size)?;
    let f = size as f64;
    // Positions along the line across the edge: inside at 0.5 … SIDE − 0.5, outside mirrored.
    let t_in: Vec<f64> = (0..SIDE).map(|k| k as f64 + 0.5).collect();
    let t_out: Vec<f64> = t_in.iter().map(|t| -t).collect();
    let window = (size / EDGE_WINDOW_DIV).max(1);
    // Per face, edge and border position: the mismatch and the worse of the two line fits' RMS.
    // The faces one per task (in parallel).
    let measured: Vec<[Vec<(f32, f32)>; 4]> = super::par::map_range(6, |fi| {
        let face = Face::ALL[fi];
        std::array::from_fn(|e| {
            (0..size)
                .map(|k| {
                    let side = |t: &[f64], outward: bool| {
                        let y: Vec<f32> = t
                            .iter()
                            .map(|&d| {
                                let (x, y) = edge_xy(e, f, k, d);
                                let dir = cam.dir_from_face_xy(face, x, y);
                                ln_radial(faces, cam, if outward { Face::from_dir(dir) } else { face }, dir)
                            })
                            .collect();
                        extrapolate_to_zero(t, &y)
                    };
                    let ((inside, rms_in), (outside, rms_out)) = (side(&t_in, false), side(&t_out, true));
                    (outside - inside, rms_in.max(rms_out))
                })
                .collect()
        })
    });
    // A line fit that does not fit (a depth edge within SIDE pixels of the seam) is left out:
    // beyond 3× the median RMS (the noise), plus a floor for exact faces.
    let mut rms: Vec<f32> = measured.iter().flatten().flatten().map(|m| m.1).filter(|r| r.is_finite()).collect();
    let rms_limit = if rms.is_empty() { 0.0 } else { 3.0 * median(&mut rms, f32::total_cmp) + RMS_FLOOR };
    let usable = |(m, r): (f32, f32)| m.is_finite() && m.abs() < MAX_MISMATCH && r <= rms_limit;
    let mut all_mismatch: Vec<f32> =
        measured.iter().flatten().flatten().filter(|m| usable(**m)).map(|m| m.0.abs()).collect();
    let log_correction: Vec<Image<f32>> = super::par::map_range(6, |fi| {
        let edges = &measured[fi];
        // Running median along each edge; the boundary value is half the mismatch.
        let boundary: Vec<Vec<f32>> = edges
            .iter()
            .map(|m| {
                (0..size)
                    .map(|k| {
                        let mut w: Vec<f32> = m[k.saturating_sub(window)..(k + window + 1).min(size)]
                            .iter()
                            .filter(|m| usable(**m))
                            .map(|m| m.0)
                            .collect();
                        if w.is_empty() {
                            0.0
                        } else {
                            0.5 * median(&mut w, f32::total_cmp)
                        }
                    })
                    .collect()
            })
            .collect();
        let lattice = harmonic_lattice(&boundary, size);
        Image::from_fn(size, size, |i, j| {
            bilinear(&lattice, (i as f64 + 0.5) / f * (GRID - 1) as f64, (j as f64 + 0.5) / f * (GRID - 1) as f64)
        })
    });
    let median_mismatch = if all_mismatch.is_empty() { 0.0 } else { median(&mut all_mismatch, f32::total_cmp) };
    let log_correction: FaceSet<f32> =
        log_correction.try_into().map_err(|_| SolveError::Internal("seam blend: a face set without six faces"))?;
    Ok(SeamBlend { log_correction, median_mismatch })
}

/// The harmonic field on a GRID×GRID lattice over the face with the boundary values of the four
/// edges (`boundary[e][k]`, k along the edge in pixels), by Gauss–Seidel with over-relaxation.
fn harmonic_lattice(boundary: &[Vec<f32>], size: usize) -> Vec<f32> {
    let g = GRID;
    let at = |e: usize, s: f64| -> f32 {
        // Node position s ∈ [0, 1] along the edge → the nearest border pixel.
        let k = ((s * size as f64).floor() as usize).min(size - 1);
        boundary[e][k]
    };
    let mut c = vec![0f32; g * g];
    // c[b·g + a] for x node a, y node b: the top and bottom rows, then the left and right columns.
    for a in 0..g {
        let s = a as f64 / (g - 1) as f64;
        c[a] = at(2, s);
        c[(g - 1) * g + a] = at(3, s);
    }
    for b in 0..g {
        let s = b as f64 / (g - 1) as f64;
        let (l, r) = (at(0, s), at(1, s));
        if b == 0 || b == g - 1 {
            // Corners: the mean of the two edges that meet there.
            c[b * g] = 0.5 * (c[b * g] + l);
            c[b * g + g - 1] = 0.5 * (c[b * g + g - 1] + r);
        } else {
            c[b * g] = l;
            c[b * g + g - 1] = r;
        }
    }
    let omega = 2.0 / (1.0 + (std::f32::consts::PI / g as f32).sin());
    for _ in 0..4 * g * g {
        let mut change = 0f32;
        for b in 1..g - 1 {
            for a in 1..g - 1 {
                let i = b * g + a;
                let target = 0.25 * (c[i - 1] + c[i + 1] + c[i - g] + c[i + g]);
                let d = omega * (target - c[i]);
                c[i] += d;
                change = change.max(d.abs());
            }
        }
        if change < 1e-7 {
            break;
        }
    }
    c
}

/// Bilinear interpolation of the lattice at node coordinates (x, y) ∈ [0, GRID − 1]².
fn bilinear(c: &[f32], x: f64, y: f64) -> f32 {
    let g = GRID;
    let (x, y) = (x.clamp(0.0, (g - 1) as f64), y.clamp(0.0, (g - 1) as f64));
    let (a0, b0) = ((x.floor() as usize).min(g - 2), (y.floor() as usize).min(g - 2));
    let (fx, fy) = ((x - a0 as f64) as f32, (y - b0 as f64) as f32);
    let v = |a: usize, b: usize| c[b * g + a];
    (1.0 - fy) * ((1.0 - fx) * v(a0, b0) + fx * v(a0 + 1, b0))
        + fy * ((1.0 - fx) * v(a0, b0 + 1) + fx * v(a0 + 1, b0 + 1))
}

/// Applies a [`SeamBlend`] in place: z · exp(c) per pixel (non-finite depth stays as it is).
pub fn apply(mut faces: FaceSet<f32>, blend: &SeamBlend) -> FaceSet<f32> {
    for (z, lc) in faces.iter_mut().zip(&blend.log_correction) {
        z.pixels.iter_mut().zip(&lc.pixels).for_each(|(z, l)| *z *= l.exp());
    }
    faces
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::RoomScene;

    fn room_faces(seed: u64, size: usize) -> FaceSet<f32> {
        RoomScene::random(seed).render_faces(CubeFace::new(size).unwrap()).z_depth_m
    }

    /// Median |Δ ln r| at the seams, as measured by the blend itself.
    fn mismatch(faces: &FaceSet<f32>) -> f32 {
        seam_blend(faces).unwrap().median_mismatch
    }

    #[test]
    fn exact_faces_get_no_correction() {
        let faces = room_faces(2, 64);
        let b = seam_blend(&faces).unwrap();
        eprintln!("exact faces: median seam mismatch {}", b.median_mismatch);
        assert!(b.median_mismatch < 2e-3, "exact faces: median seam mismatch {}", b.median_mismatch);
        let mut all: Vec<f32> = b.log_correction.iter().flat_map(|f| f.pixels.iter().map(|c| c.abs())).collect();
        let med = median(&mut all, f32::total_cmp);
        let max = all.iter().copied().fold(0f32, f32::max);
        eprintln!("exact faces: median |correction| {med}, max {max}");
        assert!(med < 1e-3 && max < 1e-2, "exact faces: median |correction| {med}, max {max}");
    }

    #[test]
    fn a_warp_per_face_is_closed_at_the_seams_and_the_detail_is_kept() {
        let exact = room_faces(4, 64);
        // A different smooth ramp per face (±4 %) and a fine checker of ±0.5 % (the "detail").
        let warped: FaceSet<f32> = std::array::from_fn(|c| {
            let (gx, gy) = (0.04 * ((c as f32) - 2.5) / 2.5, 0.03 * if c % 2 == 0 { 1.0 } else { -1.0 });
            Image::from_fn(64, 64, |i, j| {
                let (x, y) = (i as f32 / 63.0 - 0.5, j as f32 / 63.0 - 0.5);
                let detail = if (i + j) % 2 == 0 { 1.005 } else { 0.995 };
                exact[c].at(i, j) * (gx * x + gy * y).exp() * detail
            })
        });
        let before = mismatch(&warped);
        let b = seam_blend(&warped).unwrap();
        let blended = apply(warped.clone(), &b);
        let after = mismatch(&blended);
        assert!(before > 0.01, "the warp shows at the seams: {before}");
        assert!(after < 0.35 * before, "seam mismatch {before} → {after}");
        // The correction is smooth: the checker survives (neighbouring pixels keep their ratio).
        for c in 0..6 {
            for (i, j) in [(10, 10), (31, 40), (50, 20)] {
                let ratio = |f: &FaceSet<f32>| f[c].at(i + 1, j) / f[c].at(i, j);
                let (r0, r1) = (ratio(&warped), ratio(&blended));
                assert!((r1 / r0 - 1.0).abs() < 2e-3, "face {c} ({i}, {j}): neighbour ratio {r0} → {r1}");
            }
        }
    }

    #[test]
    fn invalid_pixels_give_a_finite_correction() {
        let mut faces = room_faces(1, 32);
        for (c, f) in faces.iter_mut().enumerate() {
            for (k, z) in f.pixels.iter_mut().enumerate() {
                if (k + c) % 7 == 0 {
                    *z = f32::NAN;
                }
            }
        }
        faces[3].pixels.iter_mut().for_each(|z| *z = f32::NAN);
        let b = seam_blend(&faces).unwrap();
        assert!(b.log_correction.iter().all(|f| f.pixels.iter().all(|c| c.is_finite())));
        let out = apply(faces, &b);
        assert!(out[3].pixels.iter().all(|z| z.is_nan()), "an invalid face stays invalid");
    }
}
