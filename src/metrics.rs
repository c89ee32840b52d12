//! Depth metrics exactly as the 360-depth literature computes them (METHOD.md §4). Pure.
//!
//! - Valid pixels: ground truth finite and in (0, `max_depth_m`], optionally without the top and
//!   bottom `crop_fraction` of rows (Stanford2D3D: 0.15). Ground truth is clamped to
//!   [`min_depth_m`, `max_depth_m`] (0.1, 10 by default).
//! - Median alignment (on by default): pred ← pred · median(gt)/median(pred) over valid pixels.
//!   A prediction that is not finite or ≤ 0 at a valid pixel is replaced by `min_depth_m` after
//!   alignment, so it counts as a (large) error instead of poisoning the means.
//! - 2D: AbsRel, SqRel, RMSE, RMSElog (log10), δ1..3 at 1.25^k.
//! - 3D: both depth maps back-projected along the ERP rays (P = D·S); Chamfer is the sum of the
//!   two mean nearest-neighbour distances (metres); precision/recall at τ give F and IoU (×100),
//!   at τ = 0.1 m and 0.2 m. Nearest neighbours come from a k-d tree (kiddo).

use glam::Vec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use serde::Serialize;

use crate::geometry::{ErpGrid, GeometryError, Image};

/// Errors of the metrics module.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MetricsError {
    /// The two maps differ in size.
    #[error("the prediction is {pred_w}×{pred_h} but the ground truth is {gt_w}×{gt_h}; they must match")]
    SizeMismatch { pred_w: usize, pred_h: usize, gt_w: usize, gt_h: usize },
    /// Not an ERP size.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// No pixel passes the validity test.
    #[error("no valid ground-truth pixel: every value is outside (0, {max_depth_m}] m or not finite")]
    NoValidPixels { max_depth_m: f32 },
    /// The prediction has no usable value to align.
    #[error("the prediction has no finite positive value at the valid pixels")]
    NoValidPrediction,
}

/// How to evaluate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalOptions {
    /// Lower clamp of the ground truth (metres).
    pub min_depth_m: f32,
    /// Ground truth above this is invalid (metres).
    pub max_depth_m: f32,
    /// Fraction of rows dropped at the top and at the bottom (0 for Matterport3D, 0.15 Stanford2D3D).
    pub crop_fraction: f32,
    /// Scale the prediction by median(gt)/median(pred) first.
    pub median_align: bool,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self { min_depth_m: 0.1, max_depth_m: 10.0, crop_fraction: 0.0, median_align: true }
    }
}

/// All metrics of one image; field names are the `rpg360 eval` JSON contract.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DepthMetrics {
    /// mean |g − p| / g
    pub abs_rel: f64,
    /// mean (g − p)² / g
    pub sq_rel: f64,
    /// √mean (g − p)² (metres)
    pub rmse: f64,
    /// √mean (log10 g − log10 p)²
    pub rmse_log: f64,
    /// fraction with max(g/p, p/g) < 1.25
    pub delta1: f64,
    /// … < 1.25²
    pub delta2: f64,
    /// … < 1.25³
    pub delta3: f64,
    /// mean d̂ + mean d (metres)
    pub chamfer: f64,
    /// F-score ×100 at τ = 0.1 m
    pub f_score: f64,
    /// IoU ×100 at τ = 0.1 m
    pub iou: f64,
    /// F-score ×100 at τ = 0.2 m
    pub f_score_20: f64,
    /// IoU ×100 at τ = 0.2 m
    pub iou_20: f64,
    /// Precision ×100 at τ = 0.1 m
    pub precision: f64,
    /// Recall ×100 at τ = 0.1 m
    pub recall: f64,
    /// Number of valid pixels used.
    pub valid_pixels: usize,
    /// Median-alignment scale applied to the prediction (1 when alignment is off).
    pub align_scale: f64,
}

fn median(values: &mut [f32]) -> f32 {
    let mid = values.len() / 2;
    let (_, m, _) = values.select_nth_unstable_by(mid, f32::total_cmp);
    *m
}

/// Precision, recall, F and IoU (all ×100) from nearest-neighbour distances at threshold τ.
fn f_and_iou(d_pred_to_gt: &[f32], d_gt_to_pred: &[f32], tau: f32) -> (f64, f64, f64, f64) {
    let frac = |d: &[f32]| d.iter().filter(|&&x| x < tau).count() as f64 / d.len() as f64;
    let (p, r) = (frac(d_pred_to_gt), frac(d_gt_to_pred));
    let f = if p + r > 0.0 { 2.0 * p * r / (p + r) } else { 0.0 };
    let denom = p + r - p * r;
    let iou = if denom > 0.0 { p * r / denom } else { 0.0 };
    (100.0 * p, 100.0 * r, 100.0 * f, 100.0 * iou)
}

/// How far two depth maps of one scene disagree up to a global scale: the median over pixels
/// where both are finite and positive of |s·a − b| / b, s the median of b / a. The yaw
/// consistency measure of issue 15 (a panorama and its turned copy, turned back). `None` when
/// no pixel qualifies or the lengths differ.
pub fn median_scaled_rel_difference(a: &[f32], b: &[f32]) -> Option<f64> {
    if a.len() != b.len() {
        return None;
    }
    let ok: Vec<(f64, f64)> = a
        .iter()
        .zip(b)
        .filter(|(x, y)| **x > 0.0 && **y > 0.0 && x.is_finite() && y.is_finite())
        .map(|(&x, &y)| (x as f64, y as f64))
        .collect();
    if ok.is_empty() {
        return None;
    }
    let median = |mut v: Vec<f64>| -> f64 {
        let mid = v.len() / 2;
        *v.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    let s = median(ok.iter().map(|(x, y)| y / x).collect());
    Some(median(ok.iter().map(|(x, y)| (s * x - y).abs() / y).collect()))
}

/// Distance from each query point to its nearest neighbour in `points`.
pub fn nearest_distances(points: &[[f32; 3]], queries: &[[f32; 3]]) -> Vec<f32> {
    let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(points);
    queries.iter().map(|q| tree.nearest_one::<SquaredEuclidean>(q).distance.sqrt()).collect()
}

/// Evaluates a predicted ERP depth map (radial metres) against ground truth.
pub fn evaluate_depth(pred: &Image<f32>, gt: &Image<f32>, opts: &EvalOptions) -> Result<DepthMetrics, MetricsError> {
    if pred.width != gt.width || pred.height != gt.height {
        return Err(MetricsError::SizeMismatch {
            pred_w: pred.width,
            pred_h: pred.height,
            gt_w: gt.width,
            gt_h: gt.height,
        });
    }
    let grid = ErpGrid::new(gt.width, gt.height)?;
    let crop = ((grid.height() as f32) * opts.crop_fraction.clamp(0.0, 0.49)).round() as usize;

    let mut idx = Vec::new();
    for v in crop..grid.height() - crop {
        for u in 0..grid.width() {
            let g = *gt.at(u, v);
            if g.is_finite() && g > 0.0 && g <= opts.max_depth_m {
                idx.push(v * grid.width() + u);
            }
        }
    }
    if idx.is_empty() {
        return Err(MetricsError::NoValidPixels { max_depth_m: opts.max_depth_m });
    }
    let g: Vec<f32> = idx.iter().map(|&k| gt.pixels[k].clamp(opts.min_depth_m, opts.max_depth_m)).collect();
    let raw: Vec<f32> = idx.iter().map(|&k| pred.pixels[k]).collect();
    let mut usable: Vec<f32> = raw.iter().copied().filter(|p| p.is_finite() && *p > 0.0).collect();
    if usable.is_empty() {
        return Err(MetricsError::NoValidPrediction);
    }
    let scale = if opts.median_align {
        let mut gs = g.clone();
        (median(&mut gs) / median(&mut usable)) as f64
    } else {
        1.0
    };
    let p: Vec<f32> = raw
        .iter()
        .map(|&x| if x.is_finite() && x > 0.0 { (x as f64 * scale) as f32 } else { opts.min_depth_m })
        .collect();

    let n = g.len() as f64;
    let (mut abs_rel, mut sq_rel, mut se, mut se_log) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut deltas = [0usize; 3];
    for (&gi, &pi) in g.iter().zip(&p) {
        let (gi, pi) = (gi as f64, pi as f64);
        let diff = gi - pi;
        abs_rel += diff.abs() / gi;
        sq_rel += diff * diff / gi;
        se += diff * diff;
        let dl = gi.log10() - pi.log10();
        se_log += dl * dl;
        let ratio = (gi / pi).max(pi / gi);
        for (k, d) in deltas.iter_mut().enumerate() {
            if ratio < 1.25f64.powi(k as i32 + 1) {
                *d += 1;
            }
        }
    }

    let point = |k: usize, depth: f32| -> [f32; 3] {
        let dir: Vec3 = grid.dir_from_pixel(k % grid.width(), k / grid.width());
        (dir * depth).to_array()
    };
    let pts_pred: Vec<[f32; 3]> = idx.iter().zip(&p).map(|(&k, &d)| point(k, d)).collect();
    let pts_gt: Vec<[f32; 3]> = idx.iter().zip(&g).map(|(&k, &d)| point(k, d)).collect();
    let d_pred = nearest_distances(&pts_gt, &pts_pred);
    let d_gt = nearest_distances(&pts_pred, &pts_gt);
    let mean = |d: &[f32]| d.iter().map(|&x| x as f64).sum::<f64>() / d.len() as f64;
    let (precision, recall, f_score, iou) = f_and_iou(&d_pred, &d_gt, 0.1);
    let (_, _, f_score_20, iou_20) = f_and_iou(&d_pred, &d_gt, 0.2);

    Ok(DepthMetrics {
        abs_rel: abs_rel / n,
        sq_rel: sq_rel / n,
        rmse: (se / n).sqrt(),
        rmse_log: (se_log / n).sqrt(),
        delta1: deltas[0] as f64 / n,
        delta2: deltas[1] as f64 / n,
        delta3: deltas[2] as f64 / n,
        chamfer: mean(&d_pred) + mean(&d_gt),
        f_score,
        iou,
        f_score_20,
        iou_20,
        precision,
        recall,
        valid_pixels: idx.len(),
        align_scale: scale,
    })
}

/// Mean of each metric over several images (the literature averages per image).
pub fn mean_metrics(all: &[DepthMetrics]) -> Option<DepthMetrics> {
    let n = all.len() as f64;
    let first = all.first()?;
    let avg = |f: fn(&DepthMetrics) -> f64| all.iter().map(f).sum::<f64>() / n;
    Some(DepthMetrics {
        abs_rel: avg(|m| m.abs_rel),
        sq_rel: avg(|m| m.sq_rel),
        rmse: avg(|m| m.rmse),
        rmse_log: avg(|m| m.rmse_log),
        delta1: avg(|m| m.delta1),
        delta2: avg(|m| m.delta2),
        delta3: avg(|m| m.delta3),
        chamfer: avg(|m| m.chamfer),
        f_score: avg(|m| m.f_score),
        iou: avg(|m| m.iou),
        f_score_20: avg(|m| m.f_score_20),
        iou_20: avg(|m| m.iou_20),
        precision: avg(|m| m.precision),
        recall: avg(|m| m.recall),
        valid_pixels: all.iter().map(|m| m.valid_pixels).sum::<usize>() / all.len(),
        align_scale: first.align_scale,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere(w: usize, r: f32) -> Image<f32> {
        Image::filled(w, w / 2, r)
    }

    #[test]
    fn scaled_difference_ignores_scale_and_bad_pixels_and_sees_a_turn() {
        let a: Vec<f32> = (0..64).map(|i| 1.0 + (i % 7) as f32 * 0.3).collect();
        let b: Vec<f32> = a.iter().map(|x| 2.5 * x).collect();
        assert!(median_scaled_rel_difference(&a, &b).unwrap() < 1e-6, "a global scale is no difference");
        let mut c = b.clone();
        c[3] = f32::NAN;
        c[4] = -1.0;
        assert!(median_scaled_rel_difference(&a, &c).unwrap() < 1e-6, "invalid pixels are left out");
        assert_eq!(median_scaled_rel_difference(&a, &b[..10]), None);
        assert_eq!(median_scaled_rel_difference(&[0.0; 4], &[1.0; 4]), None);
        // A panorama turned by k columns and turned back is itself; turned only one way it differs.
        let img = Image::from_fn(16, 8, |u, v| 1.0 + u as f32 * 0.25 + v as f32 * 0.01);
        let there_and_back = img.roll_columns(5).roll_columns(11);
        assert_eq!(there_and_back.pixels, img.pixels);
        assert!(median_scaled_rel_difference(&img.roll_columns(5).pixels, &img.pixels).unwrap() > 0.1);
    }

    #[test]
    fn a_map_against_itself_is_perfect() {
        let scene = crate::synth::RoomScene::random(5);
        let gt = scene.render_erp(ErpGrid::new(128, 64).unwrap()).radial_depth_m;
        let m = evaluate_depth(&gt, &gt, &EvalOptions::default()).unwrap();
        assert_eq!((m.abs_rel, m.sq_rel, m.rmse, m.rmse_log, m.chamfer), (0.0, 0.0, 0.0, 0.0, 0.0));
        assert_eq!((m.delta1, m.delta2, m.delta3), (1.0, 1.0, 1.0));
        assert_eq!((m.f_score, m.iou, m.f_score_20, m.iou_20), (100.0, 100.0, 100.0, 100.0));
        assert_eq!(m.valid_pixels, 128 * 64);
    }

    #[test]
    fn sphere_against_a_sphere_ten_percent_larger() {
        // gt radius r, pred radius 1.1 r, no alignment. By hand: AbsRel 0.1, SqRel 0.01 r,
        // RMSE 0.1 r, RMSElog log10(1.1), δ1 = 1 (1.1 < 1.25); every nearest neighbour is exactly
        // 0.1 r away radially (|1.1 r S_i − r S_j| ≥ 0.1 r), so Chamfer = 0.2 r.
        let opts = EvalOptions { median_align: false, ..Default::default() };
        for (r, f10, f20) in [(0.8f32, 100.0, 100.0), (1.5, 0.0, 100.0), (2.5, 0.0, 0.0)] {
            let m = evaluate_depth(&sphere(64, 1.1 * r), &sphere(64, r), &opts).unwrap();
            let r = r as f64;
            let close = |a: f64, b: f64, what: &str| {
                assert!((a - b).abs() < 1e-5 * (1.0 + b.abs()), "{what}: {a} vs {b} (r {r})")
            };
            close(m.abs_rel, 0.1, "abs_rel");
            close(m.sq_rel, 0.01 * r, "sq_rel");
            close(m.rmse, 0.1 * r, "rmse");
            close(m.rmse_log, 1.1f64.log10(), "rmse_log");
            close(m.delta1, 1.0, "delta1");
            close(m.chamfer, 0.2 * r, "chamfer");
            close(m.f_score, f10, "f@0.1");
            close(m.iou, f10, "iou@0.1");
            close(m.f_score_20, f20, "f@0.2");
        }
        // With median alignment the larger sphere becomes the same sphere.
        let m = evaluate_depth(&sphere(64, 2.2), &sphere(64, 2.0), &EvalOptions::default()).unwrap();
        assert!(m.abs_rel < 1e-6 && m.chamfer < 1e-5 && (m.align_scale - 1.0 / 1.1).abs() < 1e-6);
    }

    #[test]
    fn delta_thresholds_and_invalid_pixels() {
        // Half the pixels 1.3× too far (fails δ1, passes δ2), half exact; gt out of range ignored.
        let mut gt = sphere(32, 2.0);
        let mut pred = sphere(32, 2.0);
        for k in 0..pred.pixels.len() / 2 {
            pred.pixels[k] = 2.6;
        }
        gt.pixels[pred.pixels.len() - 1] = 50.0;
        gt.pixels[pred.pixels.len() - 2] = f32::NAN;
        let opts = EvalOptions { median_align: false, ..Default::default() };
        let m = evaluate_depth(&pred, &gt, &opts).unwrap();
        assert_eq!(m.valid_pixels, 32 * 16 - 2);
        let half = (32.0 * 8.0) / (32.0 * 16.0 - 2.0);
        assert!((m.delta1 - (1.0 - half)).abs() < 1e-9 && m.delta2 == 1.0, "{m:?}");
        // Crop: Stanford2D3D drops 15% of rows at each end.
        let crop = EvalOptions { crop_fraction: 0.15, ..opts };
        let m = evaluate_depth(&pred, &gt, &crop).unwrap();
        assert_eq!(m.valid_pixels, 32 * (16 - 2 * 2));
    }

    #[test]
    fn errors_are_typed() {
        let e = evaluate_depth(&sphere(32, 1.0), &sphere(64, 1.0), &EvalOptions::default()).unwrap_err();
        assert!(matches!(e, MetricsError::SizeMismatch { .. }));
        let e = evaluate_depth(&sphere(32, 1.0), &sphere(32, 20.0), &EvalOptions::default()).unwrap_err();
        assert!(e.to_string().contains("no valid ground-truth pixel"), "{e}");
        let e = evaluate_depth(&sphere(32, f32::NAN), &sphere(32, 2.0), &EvalOptions::default()).unwrap_err();
        assert_eq!(e, MetricsError::NoValidPrediction);
        let bad = Image::filled(30, 10, 1.0f32);
        assert!(matches!(evaluate_depth(&bad, &bad, &EvalOptions::default()), Err(MetricsError::Geometry(_))));
    }
}
