//! Relative-depth and disparity faces → metric z-depth faces (issue 12, part 2).
//!
//! An affine-invariant model gives, per face c, y = s_c·x + t_c of the true quantity x (z-depth
//! for a relative-depth model, 1/z for a disparity model), with an unknown scale *and* shift per
//! face. Three steps, each in the model's own space first:
//! 1. **Per-face affine from the seams.** Where two faces meet, both see the same point at the same
//!    ‖K⁻¹p̃‖, so x agrees across the seam: a_a·y_i + b_a = a_b·y_j + b_b for every seam pair (each
//!    side extrapolated to the seam midpoint). Twelve unknowns, robust least squares (Cauchy IRLS
//!    from the residuals' MAD), with the gauge Σ a_c = 6, Σ b_c = 0 as exact constraints. This
//!    leaves one global affine map of x undetermined, which no seam can fix.
//! 2. **The global shift from the geometry.** A wrong shift of x bends space: with relative depth
//!    planes stop being planes, with disparity each face's planes tilt toward its own axis, so a
//!    smooth surface creases where it crosses a seam (and the extreme, x all equal, is the cube).
//!    The shift is the one that makes ln ρ smooth across the seams: per seam, the median kink of
//!    ln ρ fitted across it (a quadratic plus a kink, 8 pixels a side), minimised by a grid and a
//!    golden section search.
//! 3. **Metric scale from the camera height.** The floor under the camera (the centre of the down
//!    face) is put `camera_height_m` below it; without a given height [`DEFAULT_CAMERA_HEIGHT_M`]
//!    is assumed, and the result says so.
//!
//! The metric faces then go through the same merge, seam alignment and graph optimisation as a
//! metric model's (depth-only faces: plane-fit normals, λ fixed).

use crate::geometry::{face_size_of, CubeFace, ErpGrid, Face, FaceSet, Image};

use super::linalg::{median, solve_dense};
use super::SolveError;

/// What a model's per-face output means.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FaceKind {
    /// z-depth in metres (up to a per-face scale).
    Metric,
    /// z-depth up to a per-face scale and shift.
    Relative,
    /// 1/z up to a per-face scale and shift.
    Disparity,
}

impl FaceKind {
    /// The name the CLI and JS use.
    pub fn as_str(self) -> &'static str {
        match self {
            FaceKind::Metric => "metric",
            FaceKind::Relative => "relative",
            FaceKind::Disparity => "disparity",
        }
    }
}

impl std::fmt::Display for FaceKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for FaceKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "metric" => Ok(FaceKind::Metric),
            "relative" => Ok(FaceKind::Relative),
            "disparity" => Ok(FaceKind::Disparity),
            other => Err(format!("unknown face kind '{other}': use metric, relative or disparity")),
        }
    }
}

/// Camera height above the floor assumed for the metric scale of relative and disparity faces
/// when none is given (a tripod or a hand-held 360 camera at eye level: 1.6 m).
pub const DEFAULT_CAMERA_HEIGHT_M: f32 = 1.6;

/// How the faces were brought to metric z-depth.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AffineFit {
    /// The faces' kind.
    pub kind: FaceKind,
    /// Per face: x = a_c·(y − centre)/spread + b_c (model units normalised by `centre`, `spread`).
    pub a: [f32; 6],
    /// Per face: the shift b_c.
    pub b: [f32; 6],
    /// Median of the model's output (the normalisation's centre).
    pub centre: f32,
    /// Median absolute deviation of the model's output (the normalisation's spread).
    pub spread: f32,
    /// The global shift of x found from the geometry.
    pub global_shift: f32,
    /// Metres per unit of the aligned z.
    pub metric_scale: f32,
    /// Camera height used for the metric scale (metres).
    pub camera_height_m: f32,
    /// Whether that height was assumed ([`DEFAULT_CAMERA_HEIGHT_M`]) rather than given.
    pub camera_height_assumed: bool,
    /// Seam pairs the affine fit used.
    pub seam_pairs: usize,
    /// Face pixels left without a positive depth (masked downstream, like invalid metric depth).
    pub masked_pixels: usize,
}

/// A seam pair in model units: faces (a, b), both sides extrapolated to the seam, and the ERP
/// pixels [i−2, i−1, i, j, j+1, j+2] for the slope test.
#[derive(Clone, Copy, Debug)]
struct Pair {
    a: usize,
    b: usize,
    ya: f64,
    yb: f64,
    px: [usize; STENCIL],
}

/// Pixels per side of the crease stencil.
const SIDE: usize = 8;
/// Pixels of the crease stencil (i − 7 … i on face a, j … j + 7 on face b).
const STENCIL: usize = 2 * SIDE;

/// Least-squares weights w_t such that Σ w_t f(t) is κ in f(t) ≈ c₀ + c₁t + c₂t² + κ·max(t, 0)
/// over the stencil (t = −7.5 … 7.5, the seam at 0): the kink of ln ρ at the seam, with the
/// smooth curvature of ln ρ on the ERP grid fitted away.
fn kink_weights() -> [f64; STENCIL] {
    let t: [f64; STENCIL] = std::array::from_fn(|k| k as f64 - SIDE as f64 + 0.5);
    let basis = |x: f64| [1.0, x, x * x, x.max(0.0)];
    let mut ata = vec![vec![0.0; 4]; 4];
    for &x in &t {
        let b = basis(x);
        for r in 0..4 {
            for c in 0..4 {
                ata[r][c] += b[r] * b[c];
            }
        }
    }
    // Row 3 of (AᵀA)⁻¹ Aᵀ: solve (AᵀA) y = e₃, then w_t = basis(t)·y.
    let y = solve_dense(ata, vec![0.0, 0.0, 0.0, 1.0]);
    t.map(|x| basis(x).iter().zip(&y).map(|(b, v)| b * v).sum())
}

/// Width of the ERP grid the fit works on (the seams need no more).
const WORK_WIDTH_MAX: usize = 1024;

/// Brings relative or disparity faces (the model's raw output) to metric z-depth. Metric faces
/// are returned as they are. Non-finite values are masked and counted; a face without any usable
/// value, or one that is constant, is an error that names it.
pub fn faces_to_metric(
    input: FaceSet<f32>,
    kind: FaceKind,
    camera_height_m: Option<f32>,
) -> Result<(FaceSet<f32>, Option<AffineFit>), SolveError> {
    if kind == FaceKind::Metric {
        return Ok((input, None));
    }
    let raw = &input;
    check_faces(raw, kind)?;
    let Fitted { a, b, centre, spread, global_shift, pairs } = fit_faces(raw, kind)?;
    let norm = |y: f32| ((y - centre) / spread) as f64;
    // The faces in aligned z (unit scale), then metres from the floor under the camera.
    let to_z = |c: usize, value: f32| -> f32 {
        if !value.is_finite() {
            return f32::NAN;
        }
        let x = a[c] * norm(value) + b[c] + global_shift;
        let z = match kind {
            FaceKind::Relative => x,
            _ => 1.0 / x,
        };
        if z.is_finite() && z > 0.0 {
            z as f32
        } else {
            f32::NAN
        }
    };
    let mut faces: FaceSet<f32> = std::array::from_fn(|c| raw[c].map(|&v| to_z(c, v)));
    let (height, assumed) = match camera_height_m {
        Some(hm) => (hm, false),
        None => (DEFAULT_CAMERA_HEIGHT_M, true),
    };
    let floor = floor_distance(&faces[3]).ok_or(SolveError::BadFaces {
        face: Some(3),
        why: "the down face has no usable depth under the camera, so the metric scale cannot be set".into(),
    })?;
    let metric_scale = height / floor;
    let mut masked = 0;
    for f in faces.iter_mut() {
        for z in f.pixels.iter_mut() {
            if z.is_finite() {
                *z *= metric_scale;
            } else {
                masked += 1;
            }
        }
    }
    let fit = AffineFit {
        kind,
        a: a.map(|v| v as f32),
        b: b.map(|v| v as f32),
        centre,
        spread,
        global_shift: global_shift as f32,
        metric_scale,
        camera_height_m: height,
        camera_height_assumed: assumed,
        seam_pairs: pairs,
        masked_pixels: masked,
    };
    Ok((faces, Some(fit)))
}

/// The per-face affine maps of relative or disparity faces in normalised model units, and the
/// global shift from the geometry.
struct Fitted {
    a: [f64; 6],
    b: [f64; 6],
    centre: f32,
    spread: f32,
    global_shift: f64,
    pairs: usize,
}

fn fit_faces(raw: &FaceSet<f32>, kind: FaceKind) -> Result<Fitted, SolveError> {
    let face_size = face_size_of(raw)?;
    let mut values: Vec<f32> = raw.iter().flat_map(|f| f.pixels.iter().copied()).filter(|v| v.is_finite()).collect();
    if values.is_empty() {
        return Err(SolveError::BadFaces { face: None, why: "no face has a finite value".into() });
    }
    let centre = median_f32(&mut values);
    let mut dev: Vec<f32> = values.iter().map(|v| (v - centre).abs()).collect();
    let spread = median_f32(&mut dev).max(f32::MIN_POSITIVE);
    let norm = |y: f32| ((y - centre) / spread) as f64;

    let width = (4 * face_size).clamp(8, WORK_WIDTH_MAX);
    let grid = ErpGrid::from_width(width)?;
    let (w, h) = (grid.width(), grid.height());
    let Samples { y, face, rho } = sample_faces(raw, grid, &norm)?;
    let pairs = seam_pairs(&y, &face, w, h);
    if pairs.len() < 12 {
        return Err(SolveError::BadFaces {
            face: None,
            why: format!("only {} usable seam pixel pairs; the faces are too small or mostly invalid", pairs.len()),
        });
    }
    let sigma = face_spreads(raw, &norm);
    let gauge = Gauge { sigma, sigma_target: 6.0, zero_mean_offset: true, offset_ridge: 1e-9 };
    let (a, b) = fit_affine(&pairs, &vec![1.0; pairs.len()], &gauge);
    let x_hat: Vec<f64> = (0..y.len()).map(|k| a[face[k]] * y[k] + b[face[k]]).collect();
    let global_shift = find_global_shift(&x_hat, &rho, &pairs, kind);
    Ok(Fitted { a, b, centre, spread, global_shift, pairs: pairs.len() })
}

/// Metric z-depth faces without model normals, corrected per face by an affine map z ↦ α_c·z + β_c
/// from the seams (a model's per-face scale *and* offset, which the paper's scale-only seam
/// alignment cannot undo). Seams leave one global affine map free, and a face whose depth is
/// (nearly) constant, a floor or ceiling seen head-on, leaves its own α/β trade-off free: a
/// weak ridge on the offsets settles both toward pure scales (no offset unless the seams ask for
/// one), and the geometric mean over the faces of (median corrected z / median input z) is one,
/// as Σ ln λ_c = 0 in the seam alignment. Returns the corrected faces and the per-face (α_c, β_c)
/// (β in metres).
pub fn metric_faces_affine(input: FaceSet<f32>) -> Result<(FaceSet<f32>, [[f32; 2]; 6]), SolveError> {
    let face_size = face_size_of(&input)?;
    let mut values: Vec<f32> =
        input.iter().flat_map(|f| f.pixels.iter().copied()).filter(|v| v.is_finite() && *v > 0.0).collect();
    if values.len() < 12 {
        return Err(SolveError::BadFaces { face: None, why: "no face has a positive depth".into() });
    }
    let centre = median_f32(&mut values) as f64;
    let norm = |z: f32| if z > 0.0 { z as f64 / centre } else { f64::NAN };
    let width = (4 * face_size).clamp(8, WORK_WIDTH_MAX);
    let grid = ErpGrid::from_width(width)?;
    let (w, h) = (grid.width(), grid.height());
    let Samples { y, face, .. } = sample_faces(&input, grid, &norm)?;
    let pairs = line_extrapolated(seam_pairs(&y, &face, w, h), &y);
    if pairs.len() < 12 {
        return Err(SolveError::BadFaces {
            face: None,
            why: format!("only {} usable seam pixel pairs; the faces are too small or mostly invalid", pairs.len()),
        });
    }
    // (The kink search that sets the global shift of relative faces gave F 1–13 points less
    // here, on every error model of `cargo bench --bench refine`: metric faces have no shift to
    // find, only per-face offsets that average out.)
    // The gauge weights each face by the spread of its depth: a constant face (a ceiling seen
    // head-on) must not take the scale, or every other face collapses to one constant depth,
    // which fits every seam exactly (the cube).
    let sigma = face_spreads(&input, &norm);
    let gauge = Gauge {
        sigma,
        sigma_target: sigma.iter().sum::<f64>().max(1e-12),
        zero_mean_offset: false,
        offset_ridge: OFFSET_RIDGE,
    };
    // Relative residuals: each pair divided by its mean y.
    let pair_scale: Vec<f64> = pairs.iter().map(|p| 1.0 / (0.5 * (p.ya + p.yb)).max(1e-3)).collect();
    let (a, b) = fit_affine(&pairs, &pair_scale, &gauge);
    let mut alpha = a;
    let mut beta: [f64; 6] = std::array::from_fn(|c| b[c] * centre);
    let mut log_ratio = 0.0;
    let mut faces_used = 0;
    for c in 0..6 {
        let mut z: Vec<f32> = input[c].pixels.iter().copied().filter(|v| v.is_finite() && *v > 0.0).collect();
        if z.is_empty() {
            continue;
        }
        let m = median_f32(&mut z) as f64;
        let corrected = alpha[c] * m + beta[c];
        if corrected > 0.0 {
            log_ratio += (corrected / m).ln();
            faces_used += 1;
        }
    }
    if faces_used == 0 {
        return Err(SolveError::BadFaces {
            face: None,
            why: "the per-face affine fit left no face with a positive depth".into(),
        });
    }
    let k = (-log_ratio / faces_used as f64).exp();
    alpha.iter_mut().for_each(|v| *v *= k);
    beta.iter_mut().for_each(|v| *v *= k);
    let faces: FaceSet<f32> = std::array::from_fn(|c| {
        input[c].map(|&z| {
            let out = alpha[c] * z as f64 + beta[c];
            if z.is_finite() && out > 0.0 && out.is_finite() {
                out as f32
            } else {
                f32::NAN
            }
        })
    });
    Ok((faces, std::array::from_fn(|c| [alpha[c] as f32, beta[c] as f32])))
}

/// Each side of each seam pair extrapolated to the seam by a least-squares line through its 8
/// pixels instead of its last two: with noisy depth the two-pixel estimate (1.5·σ of noise)
/// biases the fitted α_c toward zero (errors in the variables), which pulls every face toward
/// one constant depth; eight pixels cut that noise to 0.7·σ.
fn line_extrapolated(mut pairs: Vec<Pair>, y: &[f64]) -> Vec<Pair> {
    // Positions t = −7.5 … −0.5 on face a (the seam at 0); face b mirrors them.
    let t: [f64; SIDE] = std::array::from_fn(|k| k as f64 - SIDE as f64 + 0.5);
    let mean_t = t.iter().sum::<f64>() / SIDE as f64;
    let stt: f64 = t.iter().map(|x| (x - mean_t) * (x - mean_t)).sum();
    // ŷ(0) = ȳ − t̄·slope = Σ w_k y_k.
    let w: [f64; SIDE] = std::array::from_fn(|k| 1.0 / SIDE as f64 - mean_t * (t[k] - mean_t) / stt);
    for p in &mut pairs {
        p.ya = (0..SIDE).map(|k| w[k] * y[p.px[k]]).sum();
        p.yb = (0..SIDE).map(|k| w[k] * y[p.px[STENCIL - 1 - k]]).sum();
    }
    pairs
}

/// Relative weight of the ridge on the metric offsets b_c (per face, against the total seam
/// weight): small enough that a determined offset moves by a fraction of a percent, large enough
/// to settle the directions no seam determines. 2 % (issue 12, `cargo bench --bench refine`, with
/// the depth-only solver of `RefineParams::effective`): at 1 % the fit followed correlated seam
/// errors (its start below the paper's seam alignment on the `correlated` and `smooth` models,
/// Chamfer 0.0963 vs 0.0947 at 512); at 3 % the `offset` model lost 0.6 F, at 10 % 2.5 F.
const OFFSET_RIDGE: f64 = 2e-2;

/// The normalised model output per ERP pixel, bilinear within its face (NaN where a neighbour
/// is not finite), with the face and ρ = ‖K⁻¹p̃‖ = 1/(S·axis) of the exact direction: slopes of
/// ln ρ need smooth samples, which the nearest-pixel merge does not give.
fn sample_faces(raw: &FaceSet<f32>, grid: ErpGrid, norm: &(dyn Fn(f32) -> f64 + Sync)) -> Result<Samples, SolveError> {
    let f = face_size_of(raw)?;
    let cam = CubeFace::new(f)?;
    let max = (f - 1) as f64;
    let (w, rays) = (grid.width(), grid.rays());
    let samples = crate::par::map_range(grid.len(), |k| {
        let dir = rays.dir(k % w, k / w);
        let c = Face::from_dir(dir);
        let (x, yy) = cam.face_xy_from_dir(c, dir).unwrap_or((0.0, 0.0));
        let (px, py) = ((x - 0.5).clamp(0.0, max), (yy - 0.5).clamp(0.0, max));
        let (x0, y0) = (px.floor() as usize, py.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(f - 1), (y0 + 1).min(f - 1));
        let (fx, fy) = (px - x0 as f64, py - y0 as f64);
        let at = |i: usize, j: usize| raw[c.index()].pixels[j * f + i];
        let corners = [at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1)];
        let value = if corners.iter().all(|v| v.is_finite()) {
            let [a, b, cc, d] = corners.map(norm);
            (a * (1.0 - fx) + b * fx) * (1.0 - fy) + (cc * (1.0 - fx) + d * fx) * fy
        } else {
            f64::NAN
        };
        let axis = c.world_from_cam() * glam::Vec3::Z;
        (value, c.index(), 1.0 / (dir.dot(axis) as f64).max(1e-6))
    });
    Ok(Samples {
        y: samples.iter().map(|s| s.0).collect(),
        face: samples.iter().map(|s| s.1).collect(),
        rho: samples.iter().map(|s| s.2).collect(),
    })
}

/// Per ERP pixel: the normalised output, its face, and ρ.
struct Samples {
    y: Vec<f64>,
    face: Vec<usize>,
    rho: Vec<f64>,
}

/// Refuses faces that cannot be relative depth or disparity: a face with (almost) no finite
/// value, an output that is constant everywhere, or a "disparity" that is nowhere positive. One
/// constant face is fine: a fronto-parallel wall or ceiling gives one (its seams place it).
fn check_faces(raw: &FaceSet<f32>, kind: FaceKind) -> Result<(), SolveError> {
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for (c, f) in raw.iter().enumerate() {
        let finite = f.pixels.iter().filter(|v| v.is_finite()).count();
        if finite * 10 < f.pixels.len() {
            return Err(SolveError::BadFaces {
                face: Some(c),
                why: format!("only {finite} of {} values are finite", f.pixels.len()),
            });
        }
        for &v in f.pixels.iter().filter(|v| v.is_finite()) {
            (lo, hi) = (lo.min(v), hi.max(v));
        }
    }
    if hi - lo <= 1e-6 * hi.abs().max(lo.abs()).max(1e-30) {
        return Err(SolveError::BadFaces {
            face: None,
            why: format!("every value of every face is {lo}: a {kind} model's output must vary"),
        });
    }
    if kind == FaceKind::Disparity && hi <= 0.0 {
        return Err(SolveError::BadFaces {
            face: None,
            why: format!("no disparity is positive (the largest is {hi}): is the output really disparity?"),
        });
    }
    Ok(())
}

fn median_f32(v: &mut [f32]) -> f32 {
    median(v, f32::total_cmp)
}

fn median_f64(v: &mut [f64]) -> f64 {
    median(v, f64::total_cmp)
}

/// Seam pairs of 4-neighbours i | j on two faces, each with two more pixels on its own face
/// (i−1, i−2 and j+1, j+2 along the same line), all finite.
fn seam_pairs(y: &[f64], face: &[usize], w: usize, h: usize) -> Vec<Pair> {
    // Row by row in parallel, joined in row order: the list one loop over the image makes.
    crate::par::map_range(h, |v| seam_pairs_of_row(y, face, w, h, v)).concat()
}

/// The pairs of [`seam_pairs`] whose centre pixels lie in row `v`, in its order.
fn seam_pairs_of_row(y: &[f64], face: &[usize], w: usize, h: usize, v: usize) -> Vec<Pair> {
    let mut out = Vec::new();
    let mut push = |line: [usize; STENCIL]| {
        let (i, j) = (line[SIDE - 1], line[SIDE]);
        let (fa, fb) = (face[i], face[j]);
        if fa == fb || line[..SIDE].iter().any(|&k| face[k] != fa) || line[SIDE..].iter().any(|&k| face[k] != fb) {
            return;
        }
        if line.iter().any(|&k| !y[k].is_finite()) {
            return;
        }
        let (m1, p1) = (line[SIDE - 2], line[SIDE + 1]);
        out.push(Pair { a: fa, b: fb, ya: 1.5 * y[i] - 0.5 * y[m1], yb: 1.5 * y[j] - 0.5 * y[p1], px: line });
    };
    let offset = |k: usize| k as isize - SIDE as isize + 1;
    for u in 0..w {
        push(std::array::from_fn(|k| (u as isize + offset(k)).rem_euclid(w as isize) as usize + v * w));
        if v + 1 >= SIDE && v + SIDE < h {
            push(std::array::from_fn(|k| (v as isize + offset(k)) as usize * w + u));
        }
    }
    out
}

/// How the per-face affine fit is pinned down: Σ a_c·σ_c = `sigma_target` (σ_c the spread of
/// face c's values: a constant face, a ceiling seen head-on, must not take the whole gauge while
/// the others collapse to one constant with no residual at all), Σ b_c = 0 when
/// `zero_mean_offset` (relative and disparity faces, whose global shift is found later), and a
/// ridge of `offset_ridge` × the seam weight on each b_c (metric faces: toward no offset).
struct Gauge {
    sigma: [f64; 6],
    sigma_target: f64,
    zero_mean_offset: bool,
    offset_ridge: f64,
}

/// Weighted least squares of k_i·(a_a·ya + b_a − a_b·yb − b_b) = 0 (k_i = `pair_scale`) under
/// the gauge (Lagrange multipliers).
fn weighted_affine(pairs: &[Pair], weights: &[f64], pair_scale: &[f64], gauge: &Gauge) -> ([f64; 6], [f64; 6]) {
    let n = if gauge.zero_mean_offset { 14 } else { 13 };
    let mut m = vec![vec![0.0; n]; n];
    let mut rhs = vec![0.0; n];
    for ((p, &wgt), &k) in pairs.iter().zip(weights).zip(pair_scale) {
        let mut g = [0.0f64; 12];
        g[p.a] += p.ya;
        g[6 + p.a] += 1.0;
        g[p.b] -= p.yb;
        g[6 + p.b] -= 1.0;
        let w = wgt * k * k;
        for r in 0..12 {
            if g[r] == 0.0 {
                continue;
            }
            for c in 0..12 {
                m[r][c] += w * g[r] * g[c];
            }
        }
    }
    // A face without seams keeps a = 1, b = 0 (a tiny pull toward them).
    let total: f64 = weights.iter().zip(pair_scale).map(|(w, k)| w * k * k).sum::<f64>().max(1.0);
    for c in 0..6 {
        m[c][c] += total * 1e-9;
        rhs[c] += total * 1e-9;
        m[6 + c][6 + c] += total * gauge.offset_ridge;
        m[c][12] = gauge.sigma[c];
        m[12][c] = gauge.sigma[c];
        if gauge.zero_mean_offset {
            m[6 + c][13] = 1.0;
            m[13][6 + c] = 1.0;
        }
    }
    rhs[12] = gauge.sigma_target;
    let x = solve_dense(m, rhs);
    (std::array::from_fn(|c| x[c]), std::array::from_fn(|c| x[6 + c]))
}

/// The per-face affine maps from the seam pairs, robustly: Cauchy IRLS with the scale from the
/// (scaled) residuals' MAD.
fn fit_affine(pairs: &[Pair], pair_scale: &[f64], gauge: &Gauge) -> ([f64; 6], [f64; 6]) {
    let mut weights = vec![1.0; pairs.len()];
    let (mut a, mut b) = weighted_affine(pairs, &weights, pair_scale, gauge);
    for _ in 0..30 {
        let residual = |p: &Pair, k: f64| k * (a[p.a] * p.ya + b[p.a] - a[p.b] * p.yb - b[p.b]);
        let mut abs_res: Vec<f64> = pairs.iter().zip(pair_scale).map(|(p, &k)| residual(p, k).abs()).collect();
        let mad = median_f64(&mut abs_res);
        let c = (2.385 * 1.4826 * mad).max(1e-4);
        for ((wgt, p), &k) in weights.iter_mut().zip(pairs).zip(pair_scale) {
            let e = residual(p, k) / c;
            *wgt = 1.0 / (1.0 + e * e);
        }
        let (na, nb) = weighted_affine(pairs, &weights, pair_scale, gauge);
        let change = na.iter().zip(&a).chain(nb.iter().zip(&b)).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        (a, b) = (na, nb);
        if change < 1e-9 {
            break;
        }
    }
    (a, b)
}

/// Spread (standard deviation) of each face's normalised values (`norm`; non-finite skipped).
fn face_spreads(faces: &FaceSet<f32>, norm: &dyn Fn(f32) -> f64) -> [f64; 6] {
    std::array::from_fn(|c| {
        let ys: Vec<f64> = faces[c].pixels.iter().map(|&v| norm(v)).filter(|v| v.is_finite()).collect();
        let mean = ys.iter().sum::<f64>() / ys.len().max(1) as f64;
        (ys.iter().map(|y| (y - mean) * (y - mean)).sum::<f64>() / ys.len().max(1) as f64).sqrt()
    })
}

/// How much ln ρ creases at the seams for shift β: per seam pair, the kink κ of a least-squares
/// fit c₀ + c₁t + c₂t² + κ·max(t, 0) to ln ρ along 8 pixels on each side ([`kink_weights`]: the
/// quadratic takes up the smooth curvature of ln ρ on the ERP grid, 16 samples average the
/// noise); per seam (face pair) the median of the signed κ (it keeps its sign whichever way the
/// line is scanned, so a wrong shift shows while noise averages out); then the pair-weighted mean
/// of |median|.
fn seam_crease(x_hat: &[f64], rho: &[f64], pairs: &[Pair], kind: FaceKind, beta: f64, weights: &[f64; STENCIL]) -> f64 {
    let ln_rho = |k: usize| {
        let x = x_hat[k] + beta;
        let z = if kind == FaceKind::Relative { x } else { 1.0 / x };
        (z > 0.0 && z.is_finite()).then(|| (z * rho[k]).ln())
    };
    let mut per_seam: std::collections::BTreeMap<(usize, usize), Vec<f64>> = Default::default();
    let mut broken = 0usize;
    for p in pairs {
        let mut kink = 0.0;
        let mut ok = true;
        for (&k, w) in p.px.iter().zip(weights) {
            match ln_rho(k) {
                Some(v) => kink += w * v,
                None => ok = false,
            }
        }
        if ok {
            per_seam.entry((p.a.min(p.b), p.a.max(p.b))).or_default().push(kink);
        } else {
            broken += 1;
        }
    }
    let (mut sum, mut count) = (0.0, 0usize);
    for kinks in per_seam.values_mut() {
        sum += median_f64(kinks).abs().min(1.0) * kinks.len() as f64;
        count += kinks.len();
    }
    // A pair whose depth is not positive counts as a full crease.
    (sum + broken as f64) / (count + broken).max(1) as f64
}

/// The global shift of x that makes ln ρ smoothest across the seams.
fn find_global_shift(x_hat: &[f64], rho: &[f64], pairs: &[Pair], kind: FaceKind) -> f64 {
    let mut finite: Vec<f64> = x_hat.iter().copied().filter(|v| v.is_finite()).collect();
    finite.sort_by(f64::total_cmp);
    let low = finite[finite.len() / 200];
    let high = finite[finite.len() - 1 - finite.len() / 200];
    let span = (high - low).max(1e-9);
    // x + β must stay positive almost everywhere; beyond 50 spans x is nearly constant (the cube).
    let lo = -low + 1e-3 * span;
    let hi = -low + 50.0 * span;
    let beta_at = |t: f64| lo + (hi - lo) * t * t * t;
    let weights = kink_weights();
    let score = |t: f64| seam_crease(x_hat, rho, pairs, kind, beta_at(t), &weights);
    const GRID: usize = 64;
    let scores: Vec<f64> = (0..=GRID).map(|k| score(k as f64 / GRID as f64)).collect();
    let best = (0..=GRID).min_by(|&x, &y| scores[x].total_cmp(&scores[y])).unwrap_or(0);
    let (mut l, mut r) = (best.saturating_sub(1) as f64 / GRID as f64, (best + 1).min(GRID) as f64 / GRID as f64);
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    let (mut m1, mut m2) = (r - phi * (r - l), l + phi * (r - l));
    let (mut s1, mut s2) = (score(m1), score(m2));
    for _ in 0..30 {
        if s1 <= s2 {
            (r, m2, s2) = (m2, m1, s1);
            m1 = r - phi * (r - l);
            s1 = score(m1);
        } else {
            (l, m1, s1) = (m1, m2, s2);
            m2 = l + phi * (r - l);
            s2 = score(m2);
        }
    }
    beta_at(0.5 * (l + r))
}

/// Median z over the central part of the down face (the floor under the camera).
fn floor_distance(down: &Image<f32>) -> Option<f32> {
    let f = down.width;
    let (c0, c1) = (f * 3 / 8, (f * 5 / 8).max(f * 3 / 8 + 1));
    let mut z: Vec<f32> = (c0..c1)
        .flat_map(|j| (c0..c1).map(move |i| (i, j)))
        .map(|(i, j)| *down.at(i, j))
        .filter(|z| z.is_finite() && *z > 0.0)
        .collect();
    (!z.is_empty()).then(|| median_f32(&mut z))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::CubeFace;
    use crate::synth::{faces_of_kind, RoomScene};

    /// Exact faces, a known affine per face: the fit recovers z up to the global gauge.
    #[test]
    fn a_known_affine_per_face_is_recovered_up_to_the_gauge() {
        for (kind, seed) in [(FaceKind::Disparity, 3u64), (FaceKind::Relative, 5)] {
            let scene = RoomScene::random(seed);
            let truth = scene.render_faces(CubeFace::new(64).unwrap()).z_depth_m;
            let (raw, _) = faces_of_kind(&truth, kind, seed);
            let (z, fit) = faces_to_metric(raw.clone(), kind, None).unwrap();
            let fit = fit.unwrap();
            assert!(fit.camera_height_assumed && fit.camera_height_m == DEFAULT_CAMERA_HEIGHT_M);
            // One global factor k = z / truth for every face pixel.
            let mut ratios: Vec<f32> = (0..6)
                .flat_map(|c| z[c].pixels.iter().zip(&truth[c].pixels).map(|(a, b)| a / b).collect::<Vec<_>>())
                .filter(|r| r.is_finite())
                .collect();
            let k = median_f32(&mut ratios);
            let mut rel: Vec<f32> = ratios.iter().map(|r| (r / k - 1.0).abs()).collect();
            rel.sort_by(f32::total_cmp);
            let (med, p95) = (rel[rel.len() / 2], rel[rel.len() * 95 / 100]);
            assert!(med < 0.01 && p95 < 0.05, "{kind}: z/truth varies: median {med:.4}, p95 {p95:.4} ({fit:?})");
        }
    }

    /// Metric faces with a known scale and offset per face, z' = s_c·(z + o_c): the correction
    /// takes out much of what the best scale-only model (dividing each face by its s_c) leaves.
    /// (The offsets are shrunk toward zero by [`OFFSET_RIDGE`], and the scales follow.)
    #[test]
    fn metric_faces_lose_their_per_face_offsets() {
        let scene = RoomScene::random(4);
        let truth = scene.render_faces(CubeFace::new(96).unwrap()).z_depth_m;
        let s = [1.3f32, 0.8, 1.1, 0.9, 1.5, 0.7];
        let o = [0.3f32, -0.2, 0.0, 0.25, -0.3, 0.1];
        let faces: FaceSet<f32> = std::array::from_fn(|c| truth[c].map(|z| s[c] * (z + o[c])));
        let (z, ab) = metric_faces_affine(faces.clone()).unwrap();
        let spread = |z: &FaceSet<f32>| {
            let mut r: Vec<f32> = (0..6)
                .flat_map(|c| z[c].pixels.iter().zip(&truth[c].pixels).map(|(a, b)| a / b).collect::<Vec<_>>())
                .collect();
            let k = median_f32(&mut r);
            let mut rel: Vec<f32> = r.iter().map(|x| (x / k - 1.0).abs()).collect();
            rel.sort_by(f32::total_cmp);
            (rel[rel.len() / 2], rel[rel.len() * 95 / 100])
        };
        let oracle_scale_only: FaceSet<f32> = std::array::from_fn(|c| faces[c].map(|z| z / s[c]));
        let ((med, p95), (med0, p95_0)) = (spread(&z), spread(&oracle_scale_only));
        assert!(
            med < 0.6 * med0 && p95 < 0.75 * p95_0,
            "z/truth: median {med:.4}, p95 {p95:.4} vs scale-only {med0:.4}, {p95_0:.4} ({ab:?})"
        );
        // Exact metric faces stay as they are (within 2 %).
        let (same, ab) = metric_faces_affine(truth.clone()).unwrap();
        assert!(ab.iter().all(|[a, b]| (a - 1.0).abs() < 0.02 && b.abs() < 0.02), "{ab:?}");
        assert!(spread(&same).1 < 0.02, "exact faces: {:?}", spread(&same));
        // Too little to fit: a typed error, not a panic.
        let empty: FaceSet<f32> = std::array::from_fn(|_| Image::filled(8, 8, f32::NAN));
        assert!(metric_faces_affine(empty).is_err());
    }

    #[test]
    fn bad_faces_are_named() {
        let scene = RoomScene::random(2);
        let truth = scene.render_faces(CubeFace::new(32).unwrap()).z_depth_m;
        let (raw, _) = faces_of_kind(&truth, FaceKind::Disparity, 2);
        let mut constant = raw.clone();
        constant.iter_mut().for_each(|f| f.pixels.iter_mut().for_each(|v| *v = 0.0));
        let e = faces_to_metric(constant, FaceKind::Disparity, None).unwrap_err();
        assert!(e.to_string().contains("must vary"), "{e}");
        let mut negative = raw.clone();
        negative.iter_mut().for_each(|f| f.pixels.iter_mut().for_each(|v| *v = -v.abs() - 0.1));
        let e = faces_to_metric(negative, FaceKind::Disparity, None).unwrap_err();
        assert!(e.to_string().contains("no disparity is positive"), "{e}");
        let mut nan_face = raw.clone();
        nan_face[4].pixels.iter_mut().for_each(|v| *v = f32::NAN);
        let e = faces_to_metric(nan_face, FaceKind::Relative, None).unwrap_err();
        assert!(e.to_string().contains("face 4") && e.to_string().contains("finite"), "{e}");
        assert_eq!(e.code(), crate::ErrorCode::ModelOutput);
        // One constant face (a wall or ceiling seen head-on gives one) is placed by its seams.
        let mut flat = raw.clone();
        flat[2].pixels.iter_mut().for_each(|v| *v = 0.7);
        let (z, _) = faces_to_metric(flat, FaceKind::Disparity, None).unwrap();
        assert!(z[2].pixels.iter().all(|v| v.is_finite() && *v > 0.0), "the constant face gets one positive depth");
        // NaN in a few pixels is masked and counted, not an error.
        let (mut raw, _) = faces_of_kind(&truth, FaceKind::Disparity, 2);
        raw[1].pixels[10] = f32::NAN;
        raw[2].pixels[20] = f32::INFINITY;
        let (z, fit) = faces_to_metric(raw, FaceKind::Disparity, Some(1.5)).unwrap();
        assert!(z[1].pixels[10].is_nan() && fit.unwrap().masked_pixels >= 2);
        assert_eq!("disparity".parse::<FaceKind>(), Ok(FaceKind::Disparity));
        assert!("inverse".parse::<FaceKind>().is_err());
    }
}
