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
//! scatter), the same scheme the GPU kernels use. Per-pixel arithmetic is f64; ε_p, ε_n only keep
//! the square roots differentiable at 0.

use glam::{DVec3, Vec3};

use super::graph::Graph;
use super::par;
use super::prepare::Level;
use super::RefineParams;

const EPS_PLANE: f64 = 1e-12;
const EPS_NORMAL: f64 = 1e-10;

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

/// Gradient of the total loss.
#[derive(Clone, Debug)]
pub struct Gradient {
    /// ∂L/∂D per pixel.
    pub depth: Vec<f32>,
    /// ∂L/∂n per pixel (n unnormalised).
    pub normal: Vec<Vec3>,
    /// ∂L/∂λ_c.
    pub scale: [f64; 6],
}

impl Gradient {
    /// A zero gradient for `n` pixels.
    pub fn zeros(n: usize) -> Self {
        Self { depth: vec![0.0; n], normal: vec![Vec3::ZERO; n], scale: [0.0; 6] }
    }
}

#[derive(Clone, Copy, Default)]
struct Own {
    g: f64,
    grad_d: f64,
    grad_nhat: DVec3,
    planar: f64,
}

fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

const CHUNK: usize = 4096;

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
    let alpha = p.alpha as f64;
    let nhat: Vec<DVec3> = par::map_range(n, |i| normal[i].as_dvec3().normalize_or(level.dirs[i].as_dvec3() * -1.0));
    let point: Vec<DVec3> = par::map_range(n, |i| level.dirs[i].as_dvec3() * depth[i] as f64);

    // Pass 1: each pixel's own terms.
    let mut own = vec![Own::default(); n];
    par::for_each_chunk_mut(&mut own, CHUNK, |chunk, out| {
        for (local, o) in out.iter_mut().enumerate() {
            let i = chunk * CHUNK + local;
            let (ni, pi, si) = (nhat[i], point[i], level.dirs[i].as_dvec3());
            let mut sum_e2 = 0.0;
            let mut grad_n_plane = DVec3::ZERO;
            let mut sum_we = 0.0;
            let mut smooth = 0.0;
            let mut grad_n_smooth = DVec3::ZERO;
            for s in 0..k {
                let e_id = i * k + s;
                let w = graph.weight[e_id] as f64;
                if w == 0.0 {
                    continue;
                }
                let j = graph.nbr[e_id] as usize;
                let diff = pi - point[j];
                let e = w * ni.dot(diff);
                sum_e2 += e * e;
                sum_we += e * w;
                grad_n_plane += diff * (e * w);
                let dn = ni - nhat[j];
                let h = (dn.length_squared() + EPS_NORMAL).sqrt();
                smooth += w * h;
                grad_n_smooth += dn * (w / h);
            }
            let g = (sum_e2 + EPS_PLANE).sqrt();
            *o = Own {
                g,
                grad_d: sum_we / g * ni.dot(si),
                grad_nhat: grad_n_plane / g + grad_n_smooth * alpha,
                planar: g + alpha * smooth,
            };
        }
    });

    // Pass 2: gather the terms that pixel q receives as somebody's neighbour, then data terms.
    let planar_scale = p.w_planar as f64 / n as f64;
    let data_scale = 1.0 / level.confidence_sum as f64;
    let (wd, wn) = (p.w_depth as f64, p.w_normal as f64);
    let mut out_d = std::mem::take(&mut grad.depth);
    let mut out_n = std::mem::take(&mut grad.normal);
    out_d.resize(n, 0.0);
    out_n.resize(n, Vec3::ZERO);
    let mut packed: Vec<(f32, Vec3)> = vec![(0.0, Vec3::ZERO); n];
    par::for_each_chunk_mut(&mut packed, CHUNK, |chunk, out| {
        for (local, slot) in out.iter_mut().enumerate() {
            let q = chunk * CHUNK + local;
            let (nq, pq, sq) = (nhat[q], point[q], level.dirs[q].as_dvec3());
            let mut gd = own[q].grad_d;
            let mut gn = own[q].grad_nhat;
            for &e_id in &graph.rev_edge[graph.rev_offset[q] as usize..graph.rev_offset[q + 1] as usize] {
                let e_id = e_id as usize;
                let i = e_id / k;
                let w = graph.weight[e_id] as f64;
                let ni = nhat[i];
                let e = w * ni.dot(point[i] - pq);
                gd -= e / own[i].g * w * ni.dot(sq);
                let dn = ni - nq;
                let h = (dn.length_squared() + EPS_NORMAL).sqrt();
                gn -= dn * (alpha * w / h);
            }
            gd *= planar_scale;
            gn *= planar_scale;
            let m = level.confidence[q] as f64;
            if m > 0.0 {
                let c = level.face[q] as usize;
                let r = depth[q] as f64 - scale[c] as f64 * level.depth_bar[q] as f64;
                gd += wd * sign(r) * m * data_scale;
                let dn = nq - level.normal_bar[q].as_dvec3();
                gn += DVec3::new(sign(dn.x), sign(dn.y), sign(dn.z)) * (wn * m * data_scale);
            }
            // Through the normalisation n̂ = n/‖n‖.
            let len = normal[q].as_dvec3().length().max(1e-12);
            let g_n = (gn - nq * nq.dot(gn)) / len;
            *slot = (gd as f32, g_n.as_vec3());
        }
    });
    for (q, (gd, gn)) in packed.into_iter().enumerate() {
        out_d[q] = gd;
        out_n[q] = gn;
    }
    grad.depth = out_d;
    grad.normal = out_n;

    // Reductions: the loss terms and ∂L/∂λ.
    let planar: f64 = own.iter().map(|o| o.planar).sum::<f64>() / n as f64;
    let mut l_d = 0.0;
    let mut l_n = 0.0;
    let mut g_scale = [0.0f64; 6];
    for q in 0..n {
        let m = level.confidence[q] as f64;
        if m == 0.0 {
            continue;
        }
        let c = level.face[q] as usize;
        let dbar = level.depth_bar[q] as f64;
        let r = depth[q] as f64 - scale[c] as f64 * dbar;
        l_d += r.abs() * m;
        g_scale[c] -= wd * sign(r) * dbar * m * data_scale;
        let dn = nhat[q] - level.normal_bar[q].as_dvec3();
        l_n += (dn.x.abs() + dn.y.abs() + dn.z.abs()) * m;
    }
    l_d *= data_scale;
    l_n *= data_scale;
    grad.scale = g_scale;
    LossParts { total: p.w_planar as f64 * planar + wd * l_d + wn * l_n, planar, depth: l_d, normal: l_n }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CubeFace, ErpGrid};
    use crate::optim::prepare::prepare;
    use crate::optim::FacePredictions;
    use crate::synth::{RoomScene, SplitMix64};

    fn small_problem() -> (Level, RefineParams) {
        let grid = ErpGrid::new(64, 32).unwrap();
        let scene = RoomScene::random(4);
        let rgb = scene.render_erp(grid).rgb;
        let faces = scene.render_faces(CubeFace::new(16).unwrap());
        let preds = FacePredictions { z_depth_m: faces.z_depth_m, normals_cam: Some(faces.normals_cam) };
        let params = RefineParams::default();
        let prepared = prepare(&rgb, &preds, &params, true, true).unwrap();
        (prepared.levels.into_iter().next_back().unwrap(), params)
    }

    #[test]
    fn gradient_matches_central_finite_differences() {
        let (level, params) = small_problem();
        let graph = level.graph.clone().unwrap();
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
