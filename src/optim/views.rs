//! Several cubemaps fused into one optimisation (issue 15, beyond the paper).
//!
//! A perspective model answers differently for the same wall depending on where the face
//! boundary falls, so one cubemap leaves face-shaped errors that no per-face scale removes. With
//! `views` > 1 the panorama is also split into turned cubemaps ([`CubeView::set`]), each face of
//! each view is predicted, and:
//! 1. **Joint alignment.** One λ per face of every view (6·V), from the seams inside each view
//!    and from the overlaps between views: every ERP pixel that two views see gives
//!    ln λ_a D̄_a = ln λ_b D̄_b, weighted by how central the pixel is in both faces and robustly
//!    reweighted ([`super::align::fit_scales_weighted`]). Overlaps outnumber seam pairs by far.
//! 2. **Fusion before the graph optimisation.** The views' aligned depths are averaged per pixel
//!    in log space, and their normals as vectors, each weighted by its validity and by
//!    cos^[`CENTRE_WEIGHT_POWER`] of the angle from its face's optical axis (where the model is
//!    best; the weight falls smoothly to the face edges, so no view's seam survives as a step).
//!    The optimisation then runs unchanged (CPU or GPU) on the fused D̄, n̄, with λ starting at 1
//!    on view 0's faces. Not inside the optimisation as one L1 data term per view: two weighted
//!    L1 terms are minimised per pixel by the view with the larger weight, so the data term would
//!    switch views abruptly where their weights cross, a new seam on every face (README,
//!    "Several cubemaps"; that variant was not built to be measured).

use glam::Vec3;

use crate::geometry::CubeView;

use super::align::{seam_pairs, WeightedPair};
use super::FacePredictions;

/// Fusion weight exponent: a view's sample counts cos^k θ, θ the angle between the ray and its
/// face's optical axis (so 1 at the face centre, 0.25 at an edge midpoint for k = 4, 0.11 at a
/// corner). Chosen with `cargo bench --bench yaw_consistency` (README, issue 15).
pub const CENTRE_WEIGHT_POWER: i32 = 4;

/// Overlap samples per pair of views in the joint alignment (a regular subsample of the grid).
const OVERLAP_SAMPLES: usize = 1 << 17;

/// One view's face predictions.
#[derive(Clone, Copy, Debug)]
pub struct ViewFaces<'a> {
    /// Which cubemap the faces belong to.
    pub view: CubeView,
    /// Its six faces.
    pub faces: &'a FacePredictions,
}

impl<'a> ViewFaces<'a> {
    /// The paper's cubemap.
    pub fn front(faces: &'a FacePredictions) -> Self {
        Self { view: CubeView::FRONT, faces }
    }

    /// Each cubemap of `views` with its faces, in order (view 0 first); the shorter list decides
    /// the count, and the callers check that the counts match.
    pub fn pair(views: &[CubeView], faces: impl IntoIterator<Item = &'a FacePredictions>) -> Vec<Self> {
        views.iter().zip(faces).map(|(view, faces)| Self { view: *view, faces }).collect()
    }
}

/// One view merged onto an ERP grid, before filling.
#[derive(Clone, Debug)]
pub struct MergedView {
    /// Radial depth (metres), NaN where invalid.
    pub depth: Vec<f32>,
    /// Whether the depth came from a valid face pixel.
    pub valid: Vec<bool>,
    /// World normals toward the camera (zero where missing).
    pub normals: Vec<Vec3>,
    /// Face (0..6, of this view) per pixel.
    pub face: Vec<u8>,
    /// ρ of the face pixel used (1/ρ = cosine from the face's axis).
    pub rho: Vec<f32>,
}

impl MergedView {
    /// The fusion weight of pixel `i` (0 where invalid).
    #[inline]
    pub fn weight(&self, i: usize) -> f32 {
        if self.valid[i] {
            self.rho[i].powi(-CENTRE_WEIGHT_POWER)
        } else {
            0.0
        }
    }
}

/// The joint λ of every face of every view (issue 15 step 1), geometric mean 1 over all.
pub fn joint_scales(views: &[MergedView], width: usize, height: usize) -> Vec<[f32; 6]> {
    let mut pairs: Vec<WeightedPair> = Vec::new();
    for (v, m) in views.iter().enumerate() {
        let offset = (6 * v) as u8;
        pairs.extend(seam_pairs(&m.depth, &m.face, &m.valid, width, height).iter().map(|p| WeightedPair {
            a: p.a + offset,
            b: p.b + offset,
            log_ratio: p.log_ratio,
            weight: 1.0,
        }));
    }
    let len = width * height;
    let stride = ((len as f64 / OVERLAP_SAMPLES as f64).sqrt().ceil() as usize).max(1);
    for a in 0..views.len() {
        for b in a + 1..views.len() {
            let (ma, mb) = (&views[a], &views[b]);
            for y in (stride / 2..height).step_by(stride) {
                for x in (stride / 2..width).step_by(stride) {
                    let i = y * width + x;
                    let (wa, wb) = (ma.weight(i), mb.weight(i));
                    if wa > 0.0 && wb > 0.0 && ma.depth[i] > 0.0 && mb.depth[i] > 0.0 {
                        pairs.push(WeightedPair {
                            a: (6 * a) as u8 + ma.face[i],
                            b: (6 * b) as u8 + mb.face[i],
                            log_ratio: ma.depth[i].ln() - mb.depth[i].ln(),
                            weight: wa * wb,
                        });
                    }
                }
            }
        }
    }
    let s = super::align::fit_scales_weighted(&pairs, 6 * views.len());
    (0..views.len()).map(|v| std::array::from_fn(|c| s[6 * v + c])).collect()
}

/// The views fused into one merged map (issue 15 step 2): depth (log-space weighted mean of
/// λ·D̄, NaN where no view is valid), validity, and normals (weighted mean, zero where no view
/// has one).
pub fn fuse(views: &[MergedView], scales: &[[f32; 6]]) -> (Vec<f32>, Vec<bool>, Vec<Vec3>) {
    let len = views.first().map_or(0, |m| m.depth.len());
    let mut depth = Vec::with_capacity(len);
    let mut valid = Vec::with_capacity(len);
    let mut normals = Vec::with_capacity(len);
    for i in 0..len {
        let (mut sum_w, mut sum_log) = (0.0f64, 0.0f64);
        let mut n = Vec3::ZERO;
        for (m, s) in views.iter().zip(scales) {
            let w = m.weight(i);
            if w > 0.0 && m.depth[i] > 0.0 {
                sum_w += w as f64;
                sum_log += w as f64 * ((s[m.face[i] as usize] * m.depth[i]) as f64).ln();
            }
            if w > 0.0 {
                n += w * m.normals[i];
            }
        }
        if sum_w > 0.0 {
            depth.push((sum_log / sum_w).exp() as f32);
            valid.push(true);
        } else {
            depth.push(f32::NAN);
            valid.push(false);
        }
        normals.push(n.try_normalize().unwrap_or(Vec3::ZERO));
    }
    (depth, valid, normals)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{faces_from_erp_depth_in_view, ErpFaceMap, ErpGrid, Image};

    fn merged(view: CubeView, erp: &Image<f32>, face: usize, scales: [f32; 6]) -> MergedView {
        let grid = ErpGrid::new(erp.width, erp.height).unwrap();
        let mut faces = faces_from_erp_depth_in_view(erp, face, &view).unwrap();
        for (c, f) in faces.iter_mut().enumerate() {
            f.pixels.iter_mut().for_each(|z| *z *= scales[c]);
        }
        let map = ErpFaceMap::new_in_view(grid, face, view).unwrap();
        let depth = map.radial_depth_from_faces(&faces).unwrap().pixels;
        MergedView {
            valid: depth.iter().map(|d| d.is_finite() && *d > 0.0).collect(),
            normals: vec![Vec3::ZERO; depth.len()],
            face: map.face_index().pixels,
            rho: map.rho().to_vec(),
            depth,
        }
    }

    #[test]
    fn joint_alignment_undoes_per_face_scales_of_every_view() {
        let (w, h, f) = (256, 128, 64);
        let grid = ErpGrid::new(w, h).unwrap();
        let scene = crate::synth::RoomScene::random(3);
        let truth = scene.render_erp(grid).radial_depth_m;
        let errors =
            [[1.2f32, 0.8, 1.05, 0.9, 1.1, 0.95], [0.85, 1.15, 1.0, 1.3, 0.9, 1.1], [1.0, 1.1, 0.9, 1.2, 0.8, 1.05]];
        let views = CubeView::set(3).unwrap();
        let m: Vec<MergedView> = views.iter().zip(errors).map(|(v, e)| merged(*v, &truth, f, e)).collect();
        let scales = joint_scales(&m, w, h);
        // λ·error is one constant (the gauge) over all 18 faces.
        let k: Vec<f32> =
            (0..3).flat_map(|v| (0..6).map(move |c| (v, c))).map(|(v, c)| scales[v][c] * errors[v][c]).collect();
        for (i, x) in k.iter().enumerate() {
            assert!((x / k[0] - 1.0).abs() < 0.01, "face {i}: {k:?}");
        }
        // Fused with those scales, the depth is the truth up to that constant, at every pixel.
        let (d, valid, _) = fuse(&m, &scales);
        assert!(valid.iter().all(|&v| v));
        // (Away from depth edges: there each view's nearest face pixel may lie on another surface.)
        let mut rel: Vec<f32> = d.iter().zip(&truth.pixels).map(|(a, b)| (a / (k[0] * b) - 1.0).abs()).collect();
        rel.sort_by(f32::total_cmp);
        let (median, p95) = (rel[rel.len() / 2], rel[rel.len() * 95 / 100]);
        assert!(median < 1e-3 && p95 < 0.01, "relative error median {median}, p95 {p95}");
    }

    #[test]
    fn fusion_prefers_the_view_whose_face_centre_sees_the_pixel() {
        let (w, h, f) = (128, 64, 32);
        let erp = Image::filled(w, h, 2.0f32);
        let views = CubeView::set(2).unwrap();
        // View 1 is 10 % too far everywhere (and not corrected: scales 1).
        let m = vec![merged(views[0], &erp, f, [1.0; 6]), merged(views[1], &erp, f, [1.1; 6])];
        let (d, _, _) = fuse(&m, &[[1.0; 6], [1.0; 6]]);
        let grid = ErpGrid::new(w, h).unwrap();
        let at = |dir: Vec3| {
            let (x, y) = crate::geometry::erp_xy_from_dir(dir, w, h);
            d[(y as usize).min(h - 1) * w + (x as usize).min(w - 1)]
        };
        // On view 0's front axis view 0 dominates; on its +z/+x seam (view 1's axis) view 1 does.
        assert!(at(Vec3::Z) < 2.06, "{}", at(Vec3::Z));
        assert!(at(Vec3::new(1.0, 0.0, 1.0).normalize()) > 2.14);
        // Smooth in between: no step larger than a few tenths of a percent between neighbours.
        let worst = (0..grid.len() - 1)
            .filter(|i| (i + 1) % w != 0)
            .map(|i| (d[i + 1] / d[i] - 1.0).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 0.02, "largest step {worst}");
    }
}
