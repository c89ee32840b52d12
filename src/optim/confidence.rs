//! Normals from depth and the confidence mask (METHOD.md §2 steps 2 and 4).
//!
//! Confidence m = cos(n̄, normal from D̄), blurred with a 5×5 Gaussian (σ = 1.1, the default of a
//! 5-tap kernel) **[ref]**, clipped to [0.35, 1] **[ref]**, and 0 where D̄ is invalid or outside
//! the valid range. A hard cos > 0.9 test collapses under pixel noise (METHOD.md §3); the blur
//! and the clip do not.

use glam::Vec3;

use crate::geometry::{CubeFace, Image};

/// Unit normals from an ERP radial depth map by summing the cross products of consecutive
/// 8-neighbour offsets (columns wrap; rows do not), oriented toward the camera. Pixels whose
/// depth (or all of whose neighbours) are invalid get −S (facing the camera head on).
pub fn normals_from_erp_depth(depth: &[f32], dirs: &[Vec3], width: usize, height: usize) -> Vec<Vec3> {
    const RING: [(i64, i64); 8] = [(1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1)];
    let ok = |d: f32| d.is_finite() && d > 0.0;
    let mut out = Vec::with_capacity(width * height);
    for v in 0..height as i64 {
        for u in 0..width as i64 {
            let i = v as usize * width + u as usize;
            let s = dirs[i];
            if !ok(depth[i]) {
                out.push(-s);
                continue;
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
            out.push(if n == Vec3::ZERO {
                -s
            } else if n.dot(s) > 0.0 {
                -n
            } else {
                n
            });
        }
    }
    out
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
    let mut tmp = vec![0.0; values.len()];
    for v in 0..height {
        for u in 0..width {
            let mut acc = 0.0;
            for (t, w) in taps.iter().enumerate() {
                let uu = (u as i64 + t as i64 - 2).rem_euclid(width as i64) as usize;
                acc += w * values[v * width + uu];
            }
            tmp[v * width + u] = acc;
        }
    }
    let mut out = vec![0.0; values.len()];
    for v in 0..height {
        for u in 0..width {
            let mut acc = 0.0;
            for (t, w) in taps.iter().enumerate() {
                let vv = (v as i64 + t as i64 - 2).clamp(0, height as i64 - 1) as usize;
                acc += w * tmp[vv * width + u];
            }
            out[v * width + u] = acc;
        }
    }
    out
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
    let blurred = blur5(&cos, width, height);
    blurred
        .iter()
        .enumerate()
        .map(|(i, &c)| {
            let d = depth_bar[i];
            if valid[i] && d >= range_m[0] && d <= range_m[1] {
                c.clamp(clip[0], clip[1])
            } else {
                0.0
            }
        })
        .collect()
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
