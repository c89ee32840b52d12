//! The RPG360 loss and its hand-derived gradient (METHOD.md §2 step 6).
//!
//! With n̂ = n/‖n‖ (normalised inside the loss, METHOD.md §3) and P = D·S:
//! - L_p = (1/N) Σ_i [ g_i + α Σ_j w_ij h_ij ], g_i = √(Σ_j e_ij² + ε_p), e_ij = w_ij n̂_i·(P_i − P_j),
//!   h_ij = √(‖n̂_i − n̂_j‖² + ε_n)  (the point-to-plane part is an L2 norm over i's neighbours **[ref]**)
//! - L_d = Σ_i |D_i − λ_c(i) D̄_i| m_i / Σ m,  L_n = Σ_i ‖n̂_i − n̄_i‖₁ m_i / Σ m
//! - L = w_p L_p + w_d L_d + w_n L_n (50, 0.5, 10).
//!
//! Gradients (∂/∂D and ∂/∂n̂, then ∂/∂n = (I − n̂n̂ᵀ)/‖n‖ · ∂/∂n̂):
//! ∂g_i/∂D_i = Σ_j (e_ij/g_i) w_ij n̂_i·S_i,  ∂g_i/∂D_j = −(e_ij/g_i) w_ij n̂_i·S_j,
//! ∂g_i/∂n̂_i = Σ_j (e_ij/g_i) w_ij (P_i − P_j),  ∂h_ij/∂n̂_i = −∂h_ij/∂n̂_j = (n̂_i − n̂_j)/h_ij.
//! Terms that land on a neighbour j are gathered through the graph's reverse adjacency (no
//! scatter), the same scheme the GPU kernels use. Per-pixel arithmetic is f32 (reductions f64); ε_p, ε_n only keep
//! the square roots differentiable at 0.

use glam::{Vec3, Vec3A};

use super::graph::Graph;
use super::par;
use super::prepare::Level;
use super::RefineParams;

/// ε_p inside g_i's square root (the WGSL kernels use the same constant: gpu::layout checks it).
pub const EPS_PLANE: f32 = 1e-12;
/// ε_n inside h_ij's square root.
pub const EPS_NORMAL: f32 = 1e-10;
/// Smallest ‖n‖ the normalisation divides by.
pub const EPS_LENGTH: f32 = 1e-12;

/// Slots of the per-chunk (CPU) and per-workgroup (GPU) partial sums, in the same order on both.
pub mod partial {
    /// Σ (g_i + α Σ_j w_ij h_ij).
    pub const PLANAR: usize = 0;
    /// Σ |r_i| m_i.
    pub const DEPTH: usize = 1;
    /// Σ ‖n̂_i − n̄_i‖₁ m_i.
    pub const NORMAL: usize = 2;
    /// ∂/∂λ_0 … ∂/∂λ_5 (unscaled by 1/Σm), six slots from here.
    pub const SCALE: usize = 3;
    /// Number of slots.
    pub const LEN: usize = 9;
}

/// The loss terms (unweighted) and the weighted total.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossParts {
    /// w_p L_p + w_d L_d + w_n L_n.
    pub total: f64,
    /// L_p.
    pub planar: f64,
    /// L_d.
    pub depth: f64,
    /// L_n.
    pub normal: f64,
}

/// Gradient of the total loss, with the scratch buffers of its computation (reused across
/// iterations so that the hot loop allocates nothing).
#[derive(Clone, Debug)]
pub struct Gradient {
    /// ∂L/∂D per pixel.
    pub depth: Vec<f32>,
    /// ∂L/∂n per pixel (n unnormalised).
    pub normal: Vec<Vec3>,
    /// ∂L/∂λ_c.
    pub scale: [f64; 6],
    nhat: Vec<Vec3A>,
    point: Vec<Vec3A>,
    own: Vec<Own>,
    packed: Vec<(f32, Vec3)>,
    /// Per edge (i, s): (e_is·w_is/g_i, α·w_is/h_is), written by pass 1, read by pass 2.
    edge: Vec<[f32; 2]>,
}

impl Gradient {
    /// A zero gradient for `n` pixels.
    pub fn zeros(n: usize) -> Self {
        Self {
            depth: vec![0.0; n],
            normal: vec![Vec3::ZERO; n],
            scale: [0.0; 6],
            nhat: vec![Vec3A::ZERO; n],
            point: vec![Vec3A::ZERO; n],
            own: vec![Own::default(); n],
            packed: vec![(0.0, Vec3::ZERO); n],
            edge: Vec::new(),
        }
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct Own {
    grad_d: f32,
    grad_nhat: Vec3A,
    planar: f32,
}

fn sign(x: f32) -> f32 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

const CHUNK: usize = 2048;

/// Loss and gradient at (D, n, λ) on one level.
pub fn loss_and_gradient(
    level: &Level,
    graph: &Graph,
    depth: &[f32],
    normal: &[Vec3],
    scale: &[f32; 6],
    p: &RefineParams,
    grad: &mut Gradient,
) -> LossParts {
    let n = level.len();
    let k = graph.k;
    let alpha = p.alpha;
    if grad.nhat.len() != n {
        *grad = Gradient::zeros(n);
    }
    let dirs = &level.dirs;
    par::for_each_chunk_mut(&mut grad.nhat, CHUNK, |chunk, out| {
        for (local, o) in out.iter_mut().enumerate() {
            let i = chunk * CHUNK + local;
            *o = Vec3A::from(normal[i]).normalize_or(-Vec3A::from(dirs[i]));
        }
    });
    par::for_each_chunk_mut(&mut grad.point, CHUNK, |chunk, out| {
        for (local, o) in out.iter_mut().enumerate() {
            let i = chunk * CHUNK + local;
            *o = Vec3A::from(dirs[i]) * depth[i];
        }
    });
    let (nhat, point) = (&grad.nhat, &grad.point);

    // Pass 1: each pixel's own terms, and the per-edge factors pass 2 needs.
    grad.edge.resize(n * k, [0.0; 2]);
    par::for_each_chunk_pair_mut(&mut grad.own, &mut grad.edge, CHUNK, k, |chunk, out, edge_out| {
        for (local, o) in out.iter_mut().enumerate() {
            let i = chunk * CHUNK + local;
            let edge_factors = &mut edge_out[local * k..(local + 1) * k];
            let (ni, pi) = (nhat[i], point[i]);
            let mut sum_e2 = 0.0f32;
            let mut sum_we = 0.0f32;
            let mut grad_n_plane = Vec3A::ZERO;
            let mut smooth = 0.0f32;
            let mut grad_n_smooth = Vec3A::ZERO;
            let edges = i * k..(i + 1) * k;
            for (s, (&j, &w)) in graph.nbr[edges.clone()].iter().zip(&graph.weight[edges]).enumerate() {
                if w == 0.0 {
                    edge_factors[s] = [0.0; 2];
                    continue;
                }
                let j = j as usize;
                let diff = pi - point[j];
                let e = w * ni.dot(diff);
                sum_e2 += e * e;
                sum_we += e * w;
                grad_n_plane += diff * (e * w);
                let dn = ni - nhat[j];
                let h = (dn.length_squared() + EPS_NORMAL).sqrt();
                smooth += w * h;
                grad_n_smooth += dn * (w / h);
                edge_factors[s] = [e * w, alpha * w / h];
            }
            let g = (sum_e2 + EPS_PLANE).sqrt();
            let inv_g = 1.0 / g;
            for f in edge_factors.iter_mut() {
                f[0] *= inv_g;
            }
            *o = Own {
                grad_d: sum_we * inv_g * ni.dot(Vec3A::from(dirs[i])),
                grad_nhat: grad_n_plane * inv_g + grad_n_smooth * alpha,
                planar: g + alpha * smooth,
            };
        }
    });
    let own = &grad.own;
    let edge = &grad.edge;

    // Pass 2: gather the terms that pixel q receives as somebody's neighbour, then data terms.
    let planar_scale = p.w_planar / n as f32;
    let data_scale = 1.0 / level.confidence_sum;
    let (wd, wn) = (p.w_depth, p.w_normal);
    let depth_out = &mut grad.depth;
    let normal_out = &mut grad.normal;
    depth_out.resize(n, 0.0);
    normal_out.resize(n, Vec3::ZERO);
    let gather = |q: usize| -> (f32, Vec3) {
        let (nq, sq) = (nhat[q], Vec3A::from(dirs[q]));
        let mut gd = own[q].grad_d;
        let mut gn = own[q].grad_nhat;
        for &e_id in &graph.rev_edge[graph.rev_offset[q] as usize..graph.rev_offset[q + 1] as usize] {
            let e_id = e_id as usize;
            let ni = nhat[e_id / k];
            let [plane, smooth] = edge[e_id];
            gd -= plane * ni.dot(sq);
            gn -= (ni - nq) * smooth;
        }
        gd *= planar_scale;
        gn *= planar_scale;
        let m = level.confidence[q];
        if m > 0.0 {
            let c = level.face[q] as usize;
            let r = depth[q] - scale[c] * level.depth_bar[q];
            gd += wd * sign(r) * m * data_scale;
            let dn = nq - Vec3A::from(level.normal_bar[q]);
            gn += Vec3A::new(sign(dn.x), sign(dn.y), sign(dn.z)) * (wn * m * data_scale);
        }
        // Through the normalisation n̂ = n/‖n‖.
        let len = Vec3A::from(normal[q]).length().max(EPS_LENGTH);
        let g_n = (gn - nq * nq.dot(gn)) / len;
        (gd, g_n.into())
    };
    let mut packed = std::mem::take(&mut grad.packed);
    packed.resize(n, (0.0, Vec3::ZERO));
    par::for_each_chunk_mut(&mut packed, CHUNK, |chunk, out| {
        for (local, o) in out.iter_mut().enumerate() {
            *o = gather(chunk * CHUNK + local);
        }
    });
    par::for_each_chunk_pair_mut(depth_out, normal_out, CHUNK, 1, |chunk, ds, ns| {
        let base = chunk * CHUNK;
        for (k, (d, nn)) in ds.iter_mut().zip(ns.iter_mut()).enumerate() {
            (*d, *nn) = packed[base + k];
        }
    });
    grad.packed = packed;

    // Reductions: the loss terms and ∂L/∂λ (in f64), per chunk then summed in chunk order so the
    // result does not depend on the thread count.
    let chunks = n.div_ceil(CHUNK);
    let partials: Vec<[f64; partial::LEN]> = par::map_range(chunks, |chunk| {
        let mut acc = [0.0f64; partial::LEN];
        for q in chunk * CHUNK..((chunk + 1) * CHUNK).min(n) {
            acc[partial::PLANAR] += own[q].planar as f64;
            let m = level.confidence[q] as f64;
            if m == 0.0 {
                continue;
            }
            let c = level.face[q] as usize;
            let dbar = level.depth_bar[q] as f64;
            let r = depth[q] as f64 - scale[c] as f64 * dbar;
            acc[partial::DEPTH] += r.abs() * m;
            acc[partial::SCALE + c] -= wd as f64 * (sign(r as f32) as f64) * dbar * m;
            let dn = nhat[q] - Vec3A::from(level.normal_bar[q]);
            acc[partial::NORMAL] += (dn.x.abs() + dn.y.abs() + dn.z.abs()) as f64 * m;
        }
        acc
    });
    let mut total = [0.0f64; partial::LEN];
    for acc in &partials {
        for (t, a) in total.iter_mut().zip(acc) {
            *t += a;
        }
    }
    let planar = total[partial::PLANAR] / n as f64;
    let (l_d, l_n) = (total[partial::DEPTH], total[partial::NORMAL]);
    let g_scale: [f64; 6] = std::array::from_fn(|c| total[partial::SCALE + c]);
    let ds = data_scale as f64;
    grad.scale = g_scale.map(|g| g * ds);
    LossParts {
        total: p.w_planar as f64 * planar + wd as f64 * l_d * ds + wn as f64 * l_n * ds,
        planar,
        depth: l_d * ds,
        normal: l_n * ds,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CubeFace, ErpGrid};
    use crate::optim::prepare::prepare;
    use crate::optim::FacePredictions;
    use crate::synth::{RoomScene, SplitMix64};

    fn small_problem() -> (Level, Graph, RefineParams) {
        let grid = ErpGrid::new(64, 32).unwrap();
        let scene = RoomScene::random(4);
        let rgb = scene.render_erp(grid).rgb;
        let faces = scene.render_faces(CubeFace::new(16).unwrap());
        let preds = FacePredictions {
            z_depth_m: faces.z_depth_m,
            normals_cam: Some(faces.normals_cam),
            per_face_affine: false,
        };
        let params = RefineParams::default();
        let prepared = prepare(&rgb, &preds, &params, crate::optim::Method::Seam).unwrap();
        let problem = crate::optim::prepare::Problem::new(prepared, &[1.0; 6], &params).unwrap();
        let (level, graph) = problem.level(0);
        (level.clone(), graph.clone(), params)
    }

    #[test]
    fn gradient_matches_central_finite_differences() {
        let (level, graph, params) = small_problem();
        let n = level.len();
        let mut rng = SplitMix64::new(99);
        // A generic point: depth and normals perturbed away from every kink.
        let scale = [1.05f32, 0.97, 1.02, 0.99, 1.01, 0.95];
        let depth: Vec<f32> = (0..n).map(|i| level.depth_bar[i] * (1.0 + 0.03 * rng.gaussian())).collect();
        let normal: Vec<Vec3> = (0..n)
            .map(|i| (level.normal_bar[i] + 0.1 * Vec3::new(rng.gaussian(), rng.gaussian(), rng.gaussian())) * 1.3)
            .collect();
        let mut grad = Gradient::zeros(n);
        loss_and_gradient(&level, &graph, &depth, &normal, &scale, &params, &mut grad);
        let mut scratch = Gradient::zeros(n);
        let mut eval = |d: &[f32], nr: &[Vec3], s: &[f32; 6]| {
            loss_and_gradient(&level, &graph, d, nr, s, &params, &mut scratch).total
        };

        let h = 1e-3f32;
        let mut checked = 0;
        // The L1 data terms have kinks; central differences are only meaningful away from them.
        let away_from_kinks = |i: usize| {
            let dn = normal[i].normalize() - level.normal_bar[i];
            let r = depth[i] - scale[level.face[i] as usize] * level.depth_bar[i];
            dn.abs().min_element() > 0.01 && r.abs() > 0.01
        };
        for trial in 0..40 {
            let mut i = (rng.next_u64() % n as u64) as usize;
            while !away_from_kinks(i) {
                i = (rng.next_u64() % n as u64) as usize;
            }
            // Depth.
            let (mut dp, mut dm) = (depth.clone(), depth.clone());
            dp[i] += h;
            dm[i] -= h;
            let fd = (eval(&dp, &normal, &scale) - eval(&dm, &normal, &scale)) / (2.0 * h as f64);
            let an = grad.depth[i] as f64;
            assert!((fd - an).abs() <= 2e-3 * fd.abs().max(an.abs()) + 2e-5, "∂/∂D[{i}]: fd {fd}, analytic {an}");
            // One normal component.
            let axis = trial % 3;
            let (mut np, mut nm) = (normal.clone(), normal.clone());
            np[i][axis] += h;
            nm[i][axis] -= h;
            let fd = (eval(&depth, &np, &scale) - eval(&depth, &nm, &scale)) / (2.0 * h as f64);
            let an = grad.normal[i][axis] as f64;
            assert!(
                (fd - an).abs() <= 2e-3 * fd.abs().max(an.abs()) + 2e-5,
                "∂/∂n[{i}].{axis}: fd {fd}, analytic {an}"
            );
            checked += 1;
        }
        for c in 0..6 {
            // A smaller step: λ moves every residual of its face, so a larger one crosses kinks.
            let hs = 1e-4f32;
            let (mut sp, mut sm) = (scale, scale);
            sp[c] += hs;
            sm[c] -= hs;
            let fd = (eval(&depth, &normal, &sp) - eval(&depth, &normal, &sm)) / ((sp[c] - sm[c]) as f64);
            let an = grad.scale[c];
            assert!((fd - an).abs() <= 1e-2 * fd.abs().max(an.abs()) + 1e-5, "∂/∂λ[{c}]: fd {fd}, analytic {an}");
        }
        assert_eq!(checked, 40);
    }
}
