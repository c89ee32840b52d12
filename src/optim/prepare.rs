//! From face predictions to the per-level problems of the solver (METHOD.md §2 steps 2–5).
//!
//! Level sizes: H_l = round(H / 2^l) for l = 2, 1, 0 (coarsest first), W_l = 2·H_l. Each level
//! merges the faces onto its own grid (nearest, ×ρ), so D̄, n̄ and the face index are exact at
//! every level; colour is box-downsampled for the graph. Face depth that is not finite or ≤ 0 is
//! masked (confidence 0), counted, and filled from valid neighbours so that it never propagates.

use glam::Vec3;

use crate::geometry::{face_size_of, CubeFace, CubeView, ErpFaceMap, ErpGrid, FaceSet, Image};

use super::confidence::{
    confidence, normals_from_erp_depth, normals_from_face_depth, planarity_confidence, plane_fit_normals, range_mask,
};
use super::graph::{grey, GeometryGuide, Graph};
use super::views::{fuse, joint_scales, MergedView, ViewFaces};
use super::{FacePredictions, Method, RefineParams, SolveError};
use crate::par;

/// Number of pyramid levels.
pub const LEVELS: usize = 3;

/// One level of the problem.
#[derive(Clone, Debug)]
pub struct Level {
    /// ERP grid of this level.
    pub grid: ErpGrid,
    /// Unit ray S per pixel.
    pub dirs: Vec<Vec3>,
    /// D̄: merged radial depth (metres), invalid pixels filled.
    pub depth_bar: Vec<f32>,
    /// Whether D̄ came from a valid face pixel.
    pub valid: Vec<bool>,
    /// n̄: merged unit normals (world frame, toward the camera).
    pub normal_bar: Vec<Vec3>,
    /// Confidence m.
    pub confidence: Vec<f32>,
    /// Σ m (the data terms' normaliser).
    pub confidence_sum: f32,
    /// Face index per pixel.
    pub face: Vec<u8>,
    /// Grey level of the colour at this level (the graph's texture term).
    pub grey: Image<f32>,
    /// Without model normals: the depth's noise level, the median relative plane-fit residual
    /// of λ·D̄ ([`derive_normals_without_model`]); `None` with model normals.
    pub noise_rel: Option<f32>,
}

impl Level {
    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.dirs.len()
    }

    /// Whether the level's faces came without model normals (n̄ and m derived from the depth by
    /// [`derive_normals_without_model`]): the solver then upsamples corrections, not depth, and
    /// guards the depth edges (`super::cpu::upsample`, `super::guard`).
    pub fn depth_only(&self) -> bool {
        self.noise_rel.is_some()
    }

    /// True for an empty level (never, for a validated grid).
    pub fn is_empty(&self) -> bool {
        self.dirs.is_empty()
    }
}

/// All levels, coarsest first (the last one is the full resolution).
#[derive(Clone, Debug)]
pub struct Prepared {
    /// Coarsest first.
    pub levels: Vec<Level>,
    /// Face pixels that were not finite, ≤ 0 (masked, filled).
    pub invalid_face_pixels: usize,
    /// Face size F.
    pub face_size: usize,
    /// Whether the faces came with model normals; without them, [`derive_normals_without_model`]
    /// replaces n̄ and m once the scales are aligned.
    pub model_normals: bool,
    /// With several views: view 0's own merge at full resolution, every λ = 1, invalid pixels
    /// filled and clamped to the depth range: what [`super::RefineResult::merged_depth_m`] shows
    /// as "before alignment" (the fused D̄ is already aligned). `None` with one view.
    pub view0_merged_depth_m: Option<Vec<f32>>,
}

/// Box-downsamples colour to `width`×`height`.
pub fn downsample_rgb(img: &Image<[f32; 3]>, width: usize, height: usize) -> Image<[f32; 3]> {
    if img.width == width && img.height == height {
        return img.clone();
    }
    let (sx, sy) = (img.width as f64 / width as f64, img.height as f64 / height as f64);
    Image::from_fn_par(width, height, |u, v| {
        let (x0, x1) = ((u as f64 * sx).floor() as usize, (((u + 1) as f64 * sx).ceil() as usize).min(img.width));
        let (y0, y1) = ((v as f64 * sy).floor() as usize, (((v + 1) as f64 * sy).ceil() as usize).min(img.height));
        let mut acc = [0.0f32; 3];
        let mut n = 0.0;
        for y in y0..y1.max(y0 + 1) {
            for x in x0..x1.max(x0 + 1) {
                let p = img.at(x.min(img.width - 1), y.min(img.height - 1));
                for c in 0..3 {
                    acc[c] += p[c];
                }
                n += 1.0;
            }
        }
        acc.map(|a| a / n)
    })
}

/// Fills invalid depth from valid 4-neighbours (repeated), then with the median of valid depth.
fn fill_invalid(depth: &mut [f32], valid: &[bool], width: usize, height: usize) {
    let mut known: Vec<bool> = valid.to_vec();
    for _ in 0..64 {
        let mut changed = false;
        let snapshot = depth.to_vec();
        let known_before = known.clone();
        for v in 0..height {
            for u in 0..width {
                let i = v * width + u;
                if known_before[i] {
                    continue;
                }
                let mut acc = 0.0;
                let mut n = 0;
                let mut nb = vec![v * width + (u + 1) % width, v * width + (u + width - 1) % width];
                if v > 0 {
                    nb.push(i - width);
                }
                if v + 1 < height {
                    nb.push(i + width);
                }
                for j in nb {
                    if known_before[j] {
                        acc += snapshot[j];
                        n += 1;
                    }
                }
                if n > 0 {
                    depth[i] = acc / n as f32;
                    known[i] = true;
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }
    let mut good: Vec<f32> = depth.iter().zip(&known).filter(|(_, &k)| k).map(|(&d, _)| d).collect();
    let fallback = if good.is_empty() {
        1.0
    } else {
        let mid = good.len() / 2;
        *good.select_nth_unstable_by(mid, f32::total_cmp).1
    };
    for (d, k) in depth.iter_mut().zip(&known) {
        if !k {
            *d = fallback;
        }
    }
}

/// The grid of level `l` (0 = coarsest) for a full-resolution grid.
pub fn level_grid(full: ErpGrid, l: usize) -> Result<ErpGrid, SolveError> {
    let shift = (LEVELS - 1 - l) as i32;
    let h = (full.height() as f64 / 2f64.powi(shift)).round() as usize;
    ErpGrid::new(2 * h, h).map_err(|_| SolveError::TooSmallForLevels {
        width: full.width(),
        height: full.height(),
        levels: LEVELS,
        min_width: 2 * crate::geometry::MIN_ERP_HEIGHT * (1 << (LEVELS - 1)),
    })
}

/// Sanitised faces: depth that is not finite or ≤ 0 becomes NaN; with model normals, the
/// model's where usable, else from the face depth. Without model normals, none: the levels get
/// theirs from plane fits ([`derive_normals_without_model`]). Returns the invalid count too.
fn sanitise(preds: &FacePredictions, cam: CubeFace) -> (FaceSet<f32>, Option<FaceSet<Vec3>>, usize) {
    let face_size = cam.size();
    let mut invalid = 0;
    let depth: FaceSet<f32> = std::array::from_fn(|c| {
        preds.z_depth_m[c].map(|&z| {
            if z.is_finite() && z > 0.0 {
                z
            } else {
                invalid += 1;
                f32::NAN
            }
        })
    });
    let normals = preds.normals_cam.as_ref().map(|model| -> FaceSet<Vec3> {
        std::array::from_fn(|c| {
            let from_depth = normals_from_face_depth(&depth[c], cam);
            Image::from_fn(face_size, face_size, |i, j| {
                let n = *model[c].at(i, j);
                if n.is_finite() && n.length() > 1e-6 {
                    n.normalize()
                } else {
                    *from_depth.at(i, j)
                }
            })
        })
    });
    (depth, normals, invalid)
}

/// Builds the levels `method` needs from the panorama colour and the face predictions: the whole
/// pyramid for `rpg360`, the full resolution only for `naive` and `seam`.
pub fn prepare(
    rgb: &Image<[f32; 3]>,
    preds: &FacePredictions,
    params: &RefineParams,
    method: Method,
) -> Result<Prepared, SolveError> {
    prepare_views(rgb, &[ViewFaces::front(preds)], params, method).map(|(p, _)| p)
}

/// Sanitised faces of one view, ready to merge.
struct ViewInput {
    view: CubeView,
    depth: FaceSet<f32>,
    /// With model normals only.
    normals: Option<FaceSet<Vec3>>,
}

impl ViewInput {
    fn merge(&self, grid: ErpGrid, face_size: usize) -> Result<MergedView, SolveError> {
        let map = ErpFaceMap::new_in_view(grid, face_size, self.view)?;
        let merged = map.merge(&self.depth, self.normals.as_ref())?;
        let depth = merged.radial_depth_m.pixels;
        Ok(MergedView {
            valid: depth.iter().map(|d| d.is_finite() && *d > 0.0).collect(),
            normals: merged.normals_world.map(|n| n.pixels).unwrap_or_else(|| vec![Vec3::ZERO; depth.len()]),
            face: merged.face_index.pixels,
            rho: map.rho().to_vec(),
            depth,
        })
    }
}

/// [`prepare`] for one or several cubemaps (issue 15). With one view this is the paper's merge.
/// With several, the views are aligned jointly at full resolution and fused at every level
/// ([`super::views`]); the levels then carry view 0's face index, and the joint λ per view are
/// returned (empty for one view, whose λ the caller aligns on the seams as before). `naive`
/// fuses with every λ = 1.
pub fn prepare_views(
    rgb: &Image<[f32; 3]>,
    views: &[ViewFaces],
    params: &RefineParams,
    method: Method,
) -> Result<(Prepared, Vec<[f32; 6]>), SolveError> {
    params.validate()?;
    let full = ErpGrid::new(rgb.width, rgb.height)?;
    if rgb.pixels.len() != full.len() {
        return Err(crate::geometry::GeometryError::BufferSize {
            what: "the panorama",
            len: rgb.pixels.len(),
            width: rgb.width,
            height: rgb.height,
            expected: full.len(),
        }
        .into());
    }
    if views.is_empty() || views.len() > crate::geometry::MAX_VIEWS {
        return Err(crate::geometry::GeometryError::BadViewCount(views.len()).into());
    }
    let face_size = face_size_of(&views[0].faces.z_depth_m)?;
    let mut inputs = Vec::with_capacity(views.len());
    let mut invalid = 0;
    for (v, view) in views.iter().enumerate() {
        let preds = view.faces;
        let this_size = face_size_of(&preds.z_depth_m)?;
        let sizes = std::iter::once(this_size).chain(preds.normals_cam.as_ref().map(face_size_of).transpose()?);
        for nf in sizes {
            if nf != face_size {
                return Err(crate::geometry::GeometryError::FaceSizeMismatch {
                    face: 6 * v,
                    width: nf,
                    height: nf,
                    expected: face_size,
                }
                .into());
            }
        }
        let (depth_faces, normal_faces, bad) = sanitise(preds, CubeFace::new(face_size)?);
        let total = 6 * face_size * face_size;
        let in_range = depth_faces
            .iter()
            .flat_map(|f| f.pixels.iter())
            .filter(|&&z| z.is_finite() && z >= params.min_depth_m && z <= params.max_depth_m)
            .count();
        if in_range * 100 < total {
            return Err(SolveError::NoValidDepth {
                valid: in_range,
                total,
                min_m: params.min_depth_m,
                max_m: params.max_depth_m,
            });
        }
        invalid += bad;
        inputs.push(ViewInput { view: view.view, depth: depth_faces, normals: normal_faces });
    }
    let model_normals = inputs.iter().all(|v| v.normals.is_some());

    // Several views: one joint alignment at full resolution, used to fuse every level.
    let mut merged_full: Option<Vec<MergedView>> = None;
    let view_scales: Vec<[f32; 6]> = match (inputs.len(), method) {
        (1, _) => Vec::new(),
        (n, Method::Naive) => vec![[1.0; 6]; n],
        _ => {
            let merged: Vec<MergedView> = inputs.iter().map(|v| v.merge(full, face_size)).collect::<Result<_, _>>()?;
            let scales = joint_scales(&merged, full.width(), full.height());
            merged_full = Some(merged);
            scales
        }
    };
    // The full-resolution merges of the alignment serve the last level, and view 0's alone is
    // the "before alignment" image: each view is merged once per level.
    let view0_merged_depth_m = if inputs.len() > 1 {
        let own;
        let m = match &merged_full {
            Some(m) => &m[0],
            None => {
                own = inputs[0].merge(full, face_size)?;
                &own
            }
        };
        let mut depth = m.depth.clone();
        fill_invalid(&mut depth, &m.valid, full.width(), full.height());
        depth.iter_mut().for_each(|d| *d = d.clamp(params.min_depth_m, params.max_depth_m.max(params.min_depth_m)));
        Some(depth)
    } else {
        None
    };

    let first = if method == Method::Rpg360 { 0 } else { LEVELS - 1 };
    let mut levels = Vec::new();
    for l in first..LEVELS {
        let grid = level_grid(full, l)?;
        let (w, h) = (grid.width(), grid.height());
        let mut merged: Vec<MergedView> = match merged_full.take() {
            Some(m) if l == LEVELS - 1 => m,
            kept => {
                merged_full = kept;
                inputs.iter().map(|v| v.merge(grid, face_size)).collect::<Result<_, _>>()?
            }
        };
        let (mut depth_bar, valid, normals, face) = if merged.len() == 1 {
            let m = merged.remove(0);
            (m.depth, m.valid, m.normals, m.face)
        } else {
            let (d, valid, n) = fuse(&merged, &view_scales);
            (d, valid, n, merged.swap_remove(0).face)
        };
        fill_invalid(&mut depth_bar, &valid, w, h);
        let dirs = grid.dirs();
        let normal_bar: Vec<Vec3> =
            normals.into_iter().zip(&dirs).map(|(n, s)| if n == Vec3::ZERO { -*s } else { n }).collect();
        let range_m = [params.min_depth_m, params.max_depth_m];
        let conf = if model_normals {
            let from_depth = normals_from_erp_depth(&depth_bar, &dirs, w, h);
            confidence(&normal_bar, &from_depth, &depth_bar, &valid, w, h, range_m, params.confidence_clip)
        } else {
            // Without model normals, derive_normals_without_model gives n̄ and m once the
            // scales are aligned; until then n̄ is −S and m the mask alone. (Normals of the face
            // depth, merged and compared with the ERP depth's, were thrown away there: two
            // thirds of `prepare` at 1024×512, benches/prep_passes.)
            range_mask(&depth_bar, &valid, range_m, params.confidence_clip)
        };
        let confidence_sum = conf.iter().sum::<f32>().max(1e-6);
        levels.push(Level {
            grid,
            dirs,
            depth_bar,
            valid,
            normal_bar,
            confidence: conf,
            confidence_sum,
            face,
            grey: grey(&downsample_rgb(rgb, w, h)),
            noise_rel: None,
        });
    }
    Ok((Prepared { levels, invalid_face_pixels: invalid, face_size, model_normals, view0_merged_depth_m }, view_scales))
}

/// Plane-fit window radius per level for depth-only faces, coarsest first (5×5 everywhere: a
/// coarse level's pixel already spans several full-resolution ones).
const PLANE_FIT_RADIUS: usize = 2;
/// Neighbours further than this (relative depth) from the centre are left out of the fit.
const PLANE_FIT_EDGE_REL: f32 = 0.05;

/// For faces without model normals (issue 12): n̄ and m of every level from plane fits on the
/// seam-aligned depth λ·D̄ ([`plane_fit_normals`], [`planarity_confidence`]), so that L_n and the
/// data terms get normals that are not the noise of the depth itself, and a confidence that is
/// low where the surface is not planar instead of 1 everywhere. No-op with model normals.
pub fn derive_normals_without_model(prepared: &mut Prepared, scales: &[f32; 6], params: &RefineParams) {
    if prepared.model_normals {
        return;
    }
    for level in &mut prepared.levels {
        let (w, h) = (level.grid.width(), level.grid.height());
        let aligned: Vec<f32> = (0..level.len()).map(|i| scales[level.face[i] as usize] * level.depth_bar[i]).collect();
        let (normals, residual) =
            plane_fit_normals(&aligned, &level.valid, &level.dirs, w, h, PLANE_FIT_RADIUS, PLANE_FIT_EDGE_REL);
        let conf = planarity_confidence(
            &residual,
            &level.depth_bar,
            &level.valid,
            w,
            h,
            [params.min_depth_m, params.max_depth_m],
            params.confidence_clip,
        );
        level.confidence_sum = conf.iter().sum::<f32>().max(1e-6);
        level.confidence = conf;
        level.normal_bar = normals;
        // Too few pixels to measure the noise: taken as none (the edge guard's floor applies).
        level.noise_rel = Some(noise_level_rel(&aligned, &level.valid, &level.face, w, h).unwrap_or(0.0));
    }
}

/// Pixel noise of a depth map, relative: from the second differences along rows and columns,
/// r = (D_i − (D_l + D_r)/2) / D_i within one face (var r = 1.5 σ² for independent noise σ; a
/// plane's own curvature is negligible at pixel scale), σ̂ = 1.4826·median|r|/√1.5 (robust to
/// the depth edges). `None` when too few pixels qualify.
pub fn noise_level_rel(depth: &[f32], valid: &[bool], face: &[u8], width: usize, height: usize) -> Option<f32> {
    let ok = |i: usize| valid[i] && depth[i] > 0.0 && depth[i].is_finite();
    // Row by row in parallel, joined in row order: the same list as one loop over the image.
    let rows = par::map_range(height, |v| {
        let mut r = Vec::with_capacity(2 * width);
        for u in 0..width {
            let i = v * width + u;
            if !ok(i) {
                continue;
            }
            let (l, rr) = (v * width + (u + width - 1) % width, v * width + (u + 1) % width);
            if ok(l) && ok(rr) && face[l] == face[i] && face[rr] == face[i] {
                r.push(((depth[i] - 0.5 * (depth[l] + depth[rr])) / depth[i]).abs());
            }
            if v >= 1 && v + 1 < height {
                let (up, dn) = (i - width, i + width);
                if ok(up) && ok(dn) && face[up] == face[i] && face[dn] == face[i] {
                    r.push(((depth[i] - 0.5 * (depth[up] + depth[dn])) / depth[i]).abs());
                }
            }
        }
        r
    });
    let mut r: Vec<f32> = rows.concat();
    if r.len() < 16 {
        return None;
    }
    Some(1.4826 * super::linalg::median(&mut r, f32::total_cmp) / 1.5f32.sqrt())
}

/// What the solver runs on: the prepared levels, each with its neighbour graph (built once the
/// scales are aligned: the geometric edge term uses λ·D̄). A level without a graph cannot exist.
#[derive(Clone, Debug)]
pub struct Problem {
    prepared: Prepared,
    graphs: Vec<Graph>,
}

impl Problem {
    /// Builds every level's graph. Errors only on a `Prepared` without levels (never one that
    /// [`prepare`] made).
    pub fn new(prepared: Prepared, scales: &[f32; 6], params: &RefineParams) -> Result<Self, SolveError> {
        if prepared.levels.is_empty() {
            return Err(SolveError::Internal("a prepared problem without levels"));
        }
        let graphs = prepared
            .levels
            .iter()
            .map(|level| {
                let depth: Vec<f32> =
                    par::map_range(level.len(), |i| scales[level.face[i] as usize] * level.depth_bar[i]);
                let guide = (params.sigma_geometry > 0.0).then_some(GeometryGuide {
                    depth_m: &depth,
                    normals: &level.normal_bar,
                    dirs: &level.dirs,
                    sigma_rel: params.sigma_geometry,
                });
                Graph::build(
                    &level.grey,
                    params.window,
                    params.neighbours,
                    params.sigma_texture,
                    params.sigma_spatial,
                    guide,
                )
            })
            .collect();
        Ok(Self { prepared, graphs })
    }

    /// The levels with their graphs, coarsest first (never empty).
    pub fn levels(&self) -> impl ExactSizeIterator<Item = (&Level, &Graph)> {
        self.prepared.levels.iter().zip(&self.graphs)
    }

    /// Number of levels (at least 1).
    pub fn len(&self) -> usize {
        self.graphs.len()
    }

    /// Always false: a problem has at least one level.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Level `l` with its graph.
    pub fn level(&self, l: usize) -> (&Level, &Graph) {
        (&self.prepared.levels[l], &self.graphs[l])
    }

    /// The full-resolution level.
    pub fn finest(&self) -> &Level {
        &self.prepared.levels[self.graphs.len() - 1]
    }

    /// The prepared levels without the graphs.
    pub fn prepared(&self) -> &Prepared {
        &self.prepared
    }

    /// Gives the prepared levels back (the graphs are dropped).
    pub fn into_prepared(self) -> Prepared {
        self.prepared
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CubeFace, ErpGrid};
    use crate::optim::{FacePredictions, Method};
    use crate::synth::{simulate_model, ModelErrors, RoomScene};

    /// Faces without model normals: `prepare` leaves n̄ = −S and m = the range mask (it derives
    /// no normals of the face depth to merge and compare), and `derive_normals_without_model`
    /// gives every level plane-fit normals closer to the room's and a confidence that varies.
    #[test]
    fn depth_only_levels_get_their_normals_and_confidence_from_the_plane_fits() {
        let scene = RoomScene::random(6);
        let grid = ErpGrid::from_width(256).unwrap();
        let render = scene.render_erp(grid);
        let sim = simulate_model(&scene.render_faces(CubeFace::new(64).unwrap()), &ModelErrors::default(), 6);
        let preds = FacePredictions { z_depth_m: sim.z_depth_m, normals_cam: None, per_face_affine: false };
        let params = RefineParams::default();
        let mut prepared = prepare(&render.rgb, &preds, &params, Method::Rpg360).unwrap();
        assert!(!prepared.model_normals);
        for level in &prepared.levels {
            assert!(level.normal_bar.iter().zip(&level.dirs).all(|(n, s)| *n == -*s));
            for (i, &m) in level.confidence.iter().enumerate() {
                let d = level.depth_bar[i];
                let in_range = level.valid[i] && d >= params.min_depth_m && d <= params.max_depth_m;
                assert_eq!(m, if in_range { params.confidence_clip[1] } else { 0.0 });
            }
        }
        derive_normals_without_model(&mut prepared, &[1.0; 6], &params);
        let finest = prepared.levels.last().unwrap();
        // The room's normals at the finest level's pixels (the render is 256 wide, as it is).
        let truth = &render.normals_world.pixels;
        let median_cos = |normals: &[Vec3]| {
            let mut c: Vec<f32> = normals.iter().zip(truth).map(|(a, b)| a.dot(*b)).collect();
            crate::optim::linalg::median(&mut c, f32::total_cmp)
        };
        let fitted = median_cos(&finest.normal_bar);
        let rays: Vec<Vec3> = finest.dirs.iter().map(|s| -*s).collect();
        let placeholder = median_cos(&rays);
        assert!(fitted > 0.93 && fitted > placeholder + 0.05, "median cos: plane fits {fitted}, −S {placeholder}");
        for level in &prepared.levels {
            let (lo, hi) = level.confidence.iter().fold((f32::MAX, f32::MIN), |(a, b), &m| (a.min(m), b.max(m)));
            assert!(hi > lo, "the planarity confidence varies: {lo}..{hi}");
            assert!(level.depth_only());
        }
    }
}
