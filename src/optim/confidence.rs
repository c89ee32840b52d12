//! Normals from depth and the confidence mask (METHOD.md §2 steps 2 and 4).
//!
//! Confidence m = cos(n̄, normal from D̄), blurred with a 5×5 Gaussian (σ = 1.1, the default of a
//! 5-tap kernel) **[ref]**, clipped to [0.35, 1] **[ref]**, and 0 where D̄ is invalid or outside
//! the valid range. A hard cos > 0.9 test collapses under pixel noise (METHOD.md §3); the blur
//! and the clip do not.

use glam::Vec3;

use crate::geometry::{CubeFace, Image};

use super::par;

/// Unit normals from an ERP radial depth map by summing the cross products of consecutive
/// 8-neighbour offsets (columns wrap; rows do not), oriented toward the camera. Pixels whose
/// depth (or all of whose neighbours) are invalid get −S (facing the camera head on).
pub fn normals_from_erp_depth(depth: &[f32], dirs: &[Vec3], width: usize, height: usize) -> Vec<Vec3> {
    const RING: [(i64, i64); 8] = [(1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1)];
    let ok = |d: f32| d.is_finite() && d > 0.0;
    // Each pixel on its own: in parallel.
    par::map_range(width * height, |i| {
        let (u, v) = ((i % width) as i64, (i / width) as i64);
        let s = dirs[i];
        if !ok(depth[i]) {
            return -s;
        }
        let p = s * depth[i];
        let offset = |(du, dv): (i64, i64)| -> Option<Vec3> {
            let vv = v + dv;
            if vv < 0 || vv >= height as i64 {
                return None;
            }
            let j = vv as usize * width + (u + du).rem_euclid(width as i64) as usize;
            ok(depth[j]).then(|| dirs[j] * depth[j] - p)
        };
        let mut n = Vec3::ZERO;
        for k in 0..8 {
            if let (Some(a), Some(b)) = (offset(RING[k]), offset(RING[(k + 1) % 8])) {
                n += a.cross(b);
            }
        }
        let n = n.normalize_or_zero();
        if n == Vec3::ZERO {
            -s
        } else if n.dot(s) > 0.0 {
            -n
        } else {
            n
        }
    })
}

/// Unit normals in the face camera frame (x right, y down, z forward) from face z-depth, by
/// central differences of the back-projected points (one-sided at the border), toward the camera.
pub fn normals_from_face_depth(z_depth: &Image<f32>, cam: CubeFace) -> Image<Vec3> {
    let f = z_depth.width;
    let ok = |z: f32| z.is_finite() && z > 0.0;
    let point = |i: usize, j: usize| -> Option<Vec3> {
        let z = *z_depth.at(i, j);
        ok(z).then(|| cam.cam_ray_from_xy(i as f64 + 0.5, j as f64 + 0.5) * z)
    };
    Image::from_fn(f, f, |i, j| {
        let ray = cam.cam_ray_from_xy(i as f64 + 0.5, j as f64 + 0.5).normalize();
        let Some(p) = point(i, j) else { return -ray };
        let diff = |a: Option<Vec3>, b: Option<Vec3>| match (a, b) {
            (Some(a), Some(b)) => Some(a - b),
            (Some(a), None) => Some(a - p),
            (None, Some(b)) => Some(p - b),
            (None, None) => None,
        };
        let right = if i + 1 < f { point(i + 1, j) } else { None };
        let left = if i > 0 { point(i - 1, j) } else { None };
        let down = if j + 1 < f { point(i, j + 1) } else { None };
        let up = if j > 0 { point(i, j - 1) } else { None };
        match (diff(right, left), diff(down, up)) {
            (Some(dx), Some(dy)) => {
                let n = dx.cross(dy).normalize_or_zero();
                if n == Vec3::ZERO {
                    -ray
                } else if n.dot(ray) > 0.0 {
                    -n
                } else {
                    n
                }
            }
            _ => -ray,
        }
    })
}

/// 5×5 Gaussian blur (σ = 1.1), columns wrapping, rows clamped, separable.
pub fn blur5(values: &[f32], width: usize, height: usize) -> Vec<f32> {
    let sigma = 1.1f32;
    let taps: Vec<f32> = (-2i32..=2).map(|t| (-(t * t) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let norm: f32 = taps.iter().sum();
    let taps: Vec<f32> = taps.iter().map(|t| t / norm).collect();
    // Rows, then columns; each output pixel on its own (in parallel).
    let tmp = par::map_range(values.len(), |i| {
        let (u, v) = (i % width, i / width);
        let mut acc = 0.0;
        for (t, w) in taps.iter().enumerate() {
            let uu = (u as i64 + t as i64 - 2).rem_euclid(width as i64) as usize;
            acc += w * values[v * width + uu];
        }
        acc
    });
    par::map_range(values.len(), |i| {
        let (u, v) = (i % width, i / width);
        let mut acc = 0.0;
        for (t, w) in taps.iter().enumerate() {
            let vv = (v as i64 + t as i64 - 2).clamp(0, height as i64 - 1) as usize;
            acc += w * tmp[vv * width + u];
        }
        acc
    })
}

/// The confidence m per pixel (see the module docs).
pub fn confidence(
    normals_bar: &[Vec3],
    normals_from_depth: &[Vec3],
    depth_bar: &[f32],
    valid: &[bool],
    width: usize,
    height: usize,
    range_m: [f32; 2],
    clip: [f32; 2],
) -> Vec<f32> {
    let cos: Vec<f32> = (0..depth_bar.len())
        .map(|i| if valid[i] { normals_bar[i].dot(normals_from_depth[i]).max(0.0) } else { 0.0 })
        .collect();
    blur_clip_mask(&cos, depth_bar, valid, width, height, range_m, clip)
}

/// The confidence of a level whose faces came without model normals, before
/// [`plane_fit_normals`] and [`planarity_confidence`] give it one: `clip[1]` where the depth is
/// valid and in range, 0 elsewhere (the mask that [`blur_clip_mask`] applies).
pub fn range_mask(depth_bar: &[f32], valid: &[bool], range_m: [f32; 2], clip: [f32; 2]) -> Vec<f32> {
    depth_bar.iter().zip(valid).map(|(&d, &ok)| if in_range(ok, d, range_m) { clip[1] } else { 0.0 }).collect()
}

/// Whether a pixel takes part in a confidence at all: its depth is valid and within `range_m`.
fn in_range(valid: bool, depth_m: f32, range_m: [f32; 2]) -> bool {
    valid && depth_m >= range_m[0] && depth_m <= range_m[1]
}

/// The common end of both confidences: 5×5 blur, clip, 0 where depth is invalid or out of range.
fn blur_clip_mask(
    raw: &[f32],
    depth_bar: &[f32],
    valid: &[bool],
    width: usize,
    height: usize,
    range_m: [f32; 2],
    clip: [f32; 2],
) -> Vec<f32> {
    let blurred = blur5(raw, width, height);
    blurred
        .iter()
        .enumerate()
        .map(|(i, &c)| if in_range(valid[i], depth_bar[i], range_m) { c.clamp(clip[0], clip[1]) } else { 0.0 })
        .collect()
}

/// Normals and a planarity-based confidence for faces that came **without model normals**
/// (issue 12): a plane fitted to the back-projected points of a (2r+1)² window of the aligned
/// radial depth, columns wrapping, leaving out neighbours more than `edge_rel` (relative) away in
/// depth so that planes do not bleed across depth edges.
///
/// Differentiating noisy face depth pixel by pixel gives normals as noisy as the depth (28° median
/// error at 2 % noise), and comparing them with normals of the same depth gives a confidence of 1
/// everywhere; fed to L_n as if a model had predicted them, they pull the solution toward the
/// noise. A plane fit averages the noise over the window, and its residual says where the surface
/// is not planar (edges, creases, clutter), which is what the confidence must say.
///
/// Returns (unit normals toward the camera, RMS point-to-plane residual relative to the depth);
/// invalid pixels get −S and residual ∞.
pub fn plane_fit_normals(
    depth: &[f32],
    valid: &[bool],
    dirs: &[Vec3],
    width: usize,
    height: usize,
    radius: usize,
    edge_rel: f32,
) -> (Vec<Vec3>, Vec<f32>) {
    let r = radius as i64;
    // One pixel's fit: its normal (toward the camera) and its residual (∞ where it has none).
    let fit = |u: i64, v: i64| -> (Vec3, f32) {
        let i = v as usize * width + u as usize;
        let s = dirs[i];
        if !valid[i] {
            return (-s, f32::INFINITY);
        }
        let d = depth[i];
        // Centred on P_i (f64: tiny windows of nearly coplanar points).
        let p0 = (s * d).as_dvec3();
        let mut sum = glam::DVec3::ZERO;
        let mut outer = [0.0f64; 6];
        let mut n = 0.0f64;
        for dv in -r..=r {
            let vv = v + dv;
            if vv < 0 || vv >= height as i64 {
                continue;
            }
            for du in -r..=r {
                let j = vv as usize * width + (u + du).rem_euclid(width as i64) as usize;
                if !valid[j] || (depth[j] - d).abs() > edge_rel * d {
                    continue;
                }
                let q = (dirs[j] * depth[j]).as_dvec3() - p0;
                sum += q;
                outer[0] += q.x * q.x;
                outer[1] += q.x * q.y;
                outer[2] += q.x * q.z;
                outer[3] += q.y * q.y;
                outer[4] += q.y * q.z;
                outer[5] += q.z * q.z;
                n += 1.0;
            }
        }
        if n < 4.0 {
            return (-s, f32::INFINITY);
        }
        let c = sum / n;
        let cov = [
            outer[0] / n - c.x * c.x,
            outer[1] / n - c.x * c.y,
            outer[2] / n - c.x * c.z,
            outer[3] / n - c.y * c.y,
            outer[4] / n - c.y * c.z,
            outer[5] / n - c.z * c.z,
        ];
        let (normal, lambda_min) = smallest_eigenvector(cov);
        let nrm = normal.as_vec3();
        let toward_camera = if nrm == Vec3::ZERO {
            -s
        } else if nrm.dot(s) > 0.0 {
            -nrm
        } else {
            nrm
        };
        (toward_camera, (lambda_min.max(0.0).sqrt() / d as f64) as f32)
    };
    // Pixels are independent: computed in parallel (the same values on any thread count).
    let fits = par::map_range(depth.len(), |i| fit((i % width) as i64, (i / width) as i64));
    let (normals, residual) = fits.into_iter().unzip();
    (normals, residual)
}

/// The smallest eigenvalue of a symmetric 3×3 matrix (xx, xy, xz, yy, yz, zz) by the
/// trigonometric formula, and a unit eigenvector for it (the largest cross product of two rows
/// of C − λI). A zero vector when the matrix is degenerate.
fn smallest_eigenvector(c: [f64; 6]) -> (glam::DVec3, f64) {
    let [a, b, d, e, f, g] = c; // [[a b d] [b e f] [d f g]]
    let p1 = b * b + d * d + f * f;
    let q = (a + e + g) / 3.0;
    let p2 = (a - q).powi(2) + (e - q).powi(2) + (g - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p < 1e-300 {
        return (glam::DVec3::ZERO, 0.0);
    }
    let m = [[a - q, b, d], [b, e - q, f], [d, f, g - q]];
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    let half_det = (det / (p * p * p) / 2.0).clamp(-1.0, 1.0);
    let phi = half_det.acos() / 3.0;
    // Eigenvalues q + 2p cos(φ + 2πk/3); the smallest is k = 1.
    let lambda = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    let rows =
        [glam::DVec3::new(a - lambda, b, d), glam::DVec3::new(b, e - lambda, f), glam::DVec3::new(d, f, g - lambda)];
    let crosses = [rows[0].cross(rows[1]), rows[0].cross(rows[2]), rows[1].cross(rows[2])];
    let best = crosses.into_iter().max_by(|x, y| x.length_squared().total_cmp(&y.length_squared())).unwrap_or_default();
    (best.normalize_or_zero(), lambda)
}

/// Confidence from plane-fit residuals (see [`plane_fit_normals`]): exp(−½ (r / 2r̃)²) with r̃ the
/// median residual of the valid pixels (so the noise level of the model sets the scale, not a
/// constant), blurred and clipped like [`confidence`], 0 where depth is invalid or out of range.
pub fn planarity_confidence(
    residual_rel: &[f32],
    depth_bar: &[f32],
    valid: &[bool],
    width: usize,
    height: usize,
    range_m: [f32; 2],
    clip: [f32; 2],
) -> Vec<f32> {
    let mut finite: Vec<f32> =
        residual_rel.iter().zip(valid).filter(|(r, &ok)| ok && r.is_finite()).map(|(&r, _)| r).collect();
    let median = if finite.is_empty() {
        1.0
    } else {
        let mid = finite.len() / 2;
        *finite.select_nth_unstable_by(mid, f32::total_cmp).1
    }
    .max(1e-6);
    let raw: Vec<f32> = par::map_range(residual_rel.len(), |i| {
        let r = residual_rel[i];
        if valid[i] && r.is_finite() {
            (-0.5 * (r / (2.0 * median)).powi(2)).exp()
        } else {
            0.0
        }
    });
    blur_clip_mask(&raw, depth_bar, valid, width, height, range_m, clip)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::ErpGrid;

    #[test]
    fn normals_of_a_room_match_the_ray_traced_ones() {
        let grid = ErpGrid::new(256, 128).unwrap();
        let r = crate::synth::RoomScene::random(2).render_erp(grid);
        let dirs = grid.dirs();
        let n = normals_from_erp_depth(&r.radial_depth_m.pixels, &dirs, 256, 128);
        let good = n.iter().zip(&r.normals_world.pixels).filter(|(a, b)| a.dot(**b) > 0.98).count();
        // Everywhere except at depth edges and creases.
        assert!(good as f32 > 0.85 * n.len() as f32, "{good} of {}", n.len());
    }

    #[test]
    fn face_normals_of_a_tilted_plane() {
        // Plane z = 2 + 0.5 x in camera coordinates: normal ∝ (0.5, 0, −1), toward the camera.
        let cam = CubeFace::new(32).unwrap();
        let z = Image::from_fn(32, 32, |i, j| {
            let ray = cam.cam_ray_from_xy(i as f64 + 0.5, j as f64 + 0.5);
            2.0 / (1.0 - 0.5 * ray.x)
        });
        let n = normals_from_face_depth(&z, cam);
        let expect = Vec3::new(0.5, 0.0, -1.0).normalize();
        for px in &n.pixels {
            assert!(px.dot(expect) > 0.999, "{px}");
        }
    }

    #[test]
    fn plane_fit_normals_are_exact_on_a_clean_room_and_robust_to_noise() {
        let grid = ErpGrid::new(256, 128).unwrap();
        let r = crate::synth::RoomScene::random(4).render_erp(grid);
        let dirs = grid.dirs();
        let valid = vec![true; dirs.len()];
        let mut rng = crate::synth::SplitMix64::new(9);
        let noisy: Vec<f32> = r.radial_depth_m.pixels.iter().map(|d| d * (1.0 + 0.02 * rng.gaussian())).collect();
        let cos_median = |n: &[Vec3]| {
            let mut c: Vec<f32> = n.iter().zip(&r.normals_world.pixels).map(|(a, b)| a.dot(*b)).collect();
            let mid = c.len() / 2;
            *c.select_nth_unstable_by(mid, f32::total_cmp).1
        };
        let (clean, res) = plane_fit_normals(&r.radial_depth_m.pixels, &valid, &dirs, 256, 128, 2, 0.05);
        assert!(cos_median(&clean) > 0.9999, "{}", cos_median(&clean));
        let planar = res.iter().filter(|&&x| x < 1e-4).count();
        assert!(planar as f32 > 0.7 * res.len() as f32, "{planar}");
        // 2 % noise at this resolution is a pixel spacing's worth of depth: 8-neighbour cross
        // products are ~23° off (median), the 5×5 fit ~15°.
        let (fit, _) = plane_fit_normals(&noisy, &valid, &dirs, 256, 128, 2, 0.05);
        let diff = normals_from_erp_depth(&noisy, &dirs, 256, 128);
        let (a, b) = (cos_median(&fit).acos().to_degrees(), cos_median(&diff).acos().to_degrees());
        assert!(a < 0.75 * b && a < 18.0, "plane fit {a}°, differences {b}°");
    }

    #[test]
    fn smallest_eigenvector_of_a_flat_cloud_is_its_normal() {
        // Points spread in x and z, flat in y: covariance diag(4, 1e-6, 1) plus a small xy term.
        let (n, l) = smallest_eigenvector([4.0, 0.001, 0.0, 1e-6, 0.0, 1.0]);
        assert!(n.y.abs() > 0.9999 && l < 1e-5, "{n} {l}");
        assert_eq!(smallest_eigenvector([0.0; 6]).0, glam::DVec3::ZERO);
    }

    #[test]
    fn planarity_confidence_follows_the_residual() {
        let (w, h) = (32, 16);
        let mut res = vec![0.01f32; w * h];
        for v in 0..h {
            res[v * w + 20] = 0.2; // a crease column
        }
        let depth = vec![2.0; w * h];
        let valid = vec![true; w * h];
        let m = planarity_confidence(&res, &depth, &valid, w, h, [0.01, 10.0], [0.35, 1.0]);
        assert!(m[8 * w + 5] > 0.85, "{}", m[8 * w + 5]);
        assert!(m[8 * w + 20] < m[8 * w + 5] - 0.2, "{} vs {}", m[8 * w + 20], m[8 * w + 5]);
        assert!(m.iter().all(|&x| (0.35..=1.0).contains(&x)));
    }

    #[test]
    fn confidence_is_clipped_and_masked() {
        let (w, h) = (32, 16);
        let nb = vec![Vec3::Z; w * h];
        let mut nd = vec![Vec3::Z; w * h];
        nd[5 * w + 5] = Vec3::X; // one disagreeing pixel: blurred, still ≥ clip
        let mut depth = vec![2.0; w * h];
        depth[0] = 20.0; // out of range
        let mut valid = vec![true; w * h];
        valid[1] = false;
        let m = confidence(&nb, &nd, &depth, &valid, w, h, [0.01, 10.0], [0.35, 1.0]);
        assert_eq!(m[0], 0.0);
        assert_eq!(m[1], 0.0);
        assert!(m[5 * w + 5] >= 0.35 && m[5 * w + 5] < 1.0);
        assert!((m[10 * w + 20] - 1.0).abs() < 1e-6);
    }
}
