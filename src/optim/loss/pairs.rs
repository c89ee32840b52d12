//! The edge pass on AVX, two pixels at a time: pixel i's four edges of a block in the low half
//! of a 256-bit register, pixel i+1's in the high half. Each half runs exactly the operations of
//! [`super::pixel_edges`] on its pixel (IEEE single precision, no FMA, the lane sums in the same
//! order), and the accumulators are written in the same order as one pixel at a time: all of
//! i's scatters, then i's own terms, then i+1's. So the results are the same bits; only the
//! instruction count halves (one 256-bit operation serves two pixels' blocks, and a neighbour's
//! two accumulators, ∂/∂P and ∂/∂n̂, are one 32-byte read-modify-write).

use std::arch::x86_64::*;

use glam::{Vec3A, Vec4};

use super::{Acc, Node, EPS_NORMAL, EPS_PLANE};
use crate::optim::graph::Graph;

/// One block of four edges of both pixels: what the three loops hand each other.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
pub(super) struct PairBlock {
    /// The low pixel's neighbours as byte offsets from the band's first writable row.
    lo: [u32; 4],
    /// The high pixel's.
    hi: [u32; 4],
    /// The weights (low | high), then w·e once the point-to-plane loop has run.
    w: __m256,
    /// The normal term's share for each edge's neighbour, ∂h/∂n̂_j·α·w (low | high), lane l of
    /// the block as the l-th vector.
    to_nhat: [__m256; 4],
}

impl PairBlock {
    /// Scratch blocks for a graph of `k` neighbours.
    pub(super) fn scratch(k: usize) -> Vec<PairBlock> {
        // SAFETY: the all-zero bit pattern is a valid __m256.
        let zero = unsafe { _mm256_setzero_ps() };
        vec![PairBlock { lo: [0; 4], hi: [0; 4], w: zero, to_nhat: [zero; 4] }; k.div_ceil(4)]
    }
}

const SIZE: usize = std::mem::size_of::<Node>();
/// Byte offsets of n̂ and P in [`Node`], and of ∂/∂P and ∂/∂n̂ in [`Acc`] (both `repr(C)`).
const NHAT: usize = std::mem::offset_of!(Node, nhat);
const POINT: usize = std::mem::offset_of!(Node, point);
const _: () = assert!(std::mem::offset_of!(Acc, point) == 0 && std::mem::offset_of!(Acc, nhat) == 16);

/// The in-lane (per 128-bit half) version of [`crate::optim::lanes::transpose`].
#[inline(always)]
unsafe fn transpose(a: __m256, b: __m256, c: __m256, d: __m256) -> [__m256; 3] {
    let ab_lo = _mm256_unpacklo_ps(a, b); // ax bx ay by
    let cd_lo = _mm256_unpacklo_ps(c, d); // cx dx cy dy
    let ab_hi = _mm256_unpackhi_ps(a, b); // az bz ..
    let cd_hi = _mm256_unpackhi_ps(c, d); // cz dz ..
    let pd = _mm256_castps_pd;
    [
        _mm256_castpd_ps(_mm256_unpacklo_pd(pd(ab_lo), pd(cd_lo))),
        _mm256_castpd_ps(_mm256_unpackhi_pd(pd(ab_lo), pd(cd_lo))),
        _mm256_castpd_ps(_mm256_unpacklo_pd(pd(ab_hi), pd(cd_hi))),
    ]
}

/// The in-lane version of [`crate::optim::lanes::untranspose`] (w = 0).
#[inline(always)]
unsafe fn untranspose(x: __m256, y: __m256, z: __m256) -> [__m256; 4] {
    let zero = _mm256_setzero_ps();
    let xy_lo = _mm256_unpacklo_ps(x, y); // x0 y0 x1 y1
    let xy_hi = _mm256_unpackhi_ps(x, y); // x2 y2 x3 y3
    let z_lo = _mm256_unpacklo_ps(z, zero); // z0 0 z1 0
    let z_hi = _mm256_unpackhi_ps(z, zero); // z2 0 z3 0
    let (pd, ps) = (_mm256_castps_pd, _mm256_castpd_ps);
    [
        ps(_mm256_unpacklo_pd(pd(xy_lo), pd(z_lo))),
        ps(_mm256_unpackhi_pd(pd(xy_lo), pd(z_lo))),
        ps(_mm256_unpacklo_pd(pd(xy_hi), pd(z_hi))),
        ps(_mm256_unpackhi_pd(pd(xy_hi), pd(z_hi))),
    ]
}

/// Low and high half as lane vectors.
#[inline(always)]
unsafe fn halves(v: __m256) -> (Vec4, Vec4) {
    (_mm256_castps256_ps128(v).into(), _mm256_extractf128_ps::<1>(v).into())
}

/// One pixel's neighbours and weights into its half of the blocks, as [`super::pixel_edges`]
/// lays them out (a last partial block padded with the pixel itself at weight 0).
#[inline(always)]
fn offsets<'a>(
    nbr: &'a [u32],
    weight: &'a [f32],
    local: usize,
    base: u32,
) -> impl Iterator<Item = ([u32; 4], [f32; 4])> + 'a {
    let off = move |j: u32| (j - base) * SIZE as u32;
    let own = (local * SIZE) as u32;
    nbr.chunks(4).zip(weight.chunks(4)).map(move |(js, ws)| {
        let (mut j, mut w) = ([own; 4], [0.0f32; 4]);
        for (l, (&jl, &wl)) in js.iter().zip(ws).enumerate() {
            (j[l], w[l]) = (off(jl), wl);
        }
        (j, w)
    })
}

/// Pixels i and i+1 (both in the band): [`super::pixel_edges`] of each, the same bits, in the
/// same order of writes. Returns their g + α Σ_j w h.
///
/// # Safety
/// The contract of [`super::pixel_edges`], for both pixels; the CPU has AVX.
#[target_feature(enable = "avx")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn pair_edges(
    i: usize,
    graph: &Graph,
    node: &[Node],
    acc: &mut [Acc],
    acc_base: usize,
    alpha: f32,
    blocks: &mut [PairBlock],
) -> (f32, f32) {
    let k = graph.k();
    let (la, lb) = (i - acc_base, i + 1 - acc_base);
    let nbr = &graph.neighbours()[i * k..(i + 2) * k];
    let weight = &graph.weights()[i * k..(i + 2) * k];
    let base = acc_base as u32;
    let blocks = &mut blocks[..k.div_ceil(4)];
    let own_a = offsets(&nbr[..k], &weight[..k], la, base);
    let own_b = offsets(&nbr[k..], &weight[k..], lb, base);
    for (b, ((ja, wa), (jb, wb))) in blocks.iter_mut().zip(own_a.zip(own_b)) {
        b.lo = ja;
        b.hi = jb;
        b.w = _mm256_set_m128(_mm_loadu_ps(wb.as_ptr()), _mm_loadu_ps(wa.as_ptr()));
    }
    let node_bytes = node.as_ptr().cast::<u8>();
    let acc_bytes = acc.as_mut_ptr().cast::<u8>();
    // SAFETY (all three): every offset is that of a pixel in `acc` (the caller's contract),
    // hence also in `node`; SIZE-aligned offsets keep the alignment.
    let pair = |a: u32, b: u32, field: usize| {
        _mm256_set_m128(
            _mm_load_ps(node_bytes.add(b as usize + field).cast()),
            _mm_load_ps(node_bytes.add(a as usize + field).cast()),
        )
    };
    let acc_sub = |o: u32, v: __m256| {
        let at = acc_bytes.add(o as usize).cast::<f32>();
        _mm256_storeu_ps(at, _mm256_sub_ps(_mm256_loadu_ps(at), v));
    };
    let (own_lo, own_hi) = ((la * SIZE) as u32, (lb * SIZE) as u32);
    let ni = pair(own_lo, own_hi, NHAT);
    let (nx, ny, nz) = (_mm256_permute_ps::<0x00>(ni), _mm256_permute_ps::<0x55>(ni), _mm256_permute_ps::<0xAA>(ni));
    let splat = _mm256_set1_ps;
    // h_ij = √(‖n̂_i − n̂_j‖² + ε_n): Σ w h, ∂/∂n̂_i, and ∂h_ij/∂n̂_j·α·w kept for the scatter.
    let (eps_n, alpha_v) = (splat(EPS_NORMAL), splat(alpha));
    let mut smooth = _mm256_setzero_ps();
    let mut gs = [_mm256_setzero_ps(); 3];
    for b in blocks.iter_mut() {
        let (j, h) = (b.lo, b.hi);
        let [mx, my, mz] =
            transpose(pair(j[0], h[0], NHAT), pair(j[1], h[1], NHAT), pair(j[2], h[2], NHAT), pair(j[3], h[3], NHAT));
        let (ex, ey, ez) = (_mm256_sub_ps(nx, mx), _mm256_sub_ps(ny, my), _mm256_sub_ps(nz, mz));
        let sq = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(ex, ex), _mm256_mul_ps(ey, ey)), _mm256_mul_ps(ez, ez));
        let h = _mm256_sqrt_ps(_mm256_add_ps(sq, eps_n));
        let f = _mm256_div_ps(b.w, h);
        smooth = _mm256_add_ps(smooth, _mm256_mul_ps(b.w, h));
        gs[0] = _mm256_add_ps(gs[0], _mm256_mul_ps(ex, f));
        gs[1] = _mm256_add_ps(gs[1], _mm256_mul_ps(ey, f));
        gs[2] = _mm256_add_ps(gs[2], _mm256_mul_ps(ez, f));
        let af = _mm256_mul_ps(f, alpha_v);
        b.to_nhat = untranspose(_mm256_mul_ps(ex, af), _mm256_mul_ps(ey, af), _mm256_mul_ps(ez, af));
    }
    // e_ij = w_ij n̂_i·(P_i − P_j): Σ e², Σ e w, and Σ e w (P_i − P_j); e w kept for the scatter.
    let pi = pair(own_lo, own_hi, POINT);
    let (px, py, pz) = (_mm256_permute_ps::<0x00>(pi), _mm256_permute_ps::<0x55>(pi), _mm256_permute_ps::<0xAA>(pi));
    let mut sum_e2 = _mm256_setzero_ps();
    let mut sum_we = _mm256_setzero_ps();
    let mut gp = [_mm256_setzero_ps(); 3];
    for b in blocks.iter_mut() {
        let (j, h) = (b.lo, b.hi);
        let [qx, qy, qz] = transpose(
            pair(j[0], h[0], POINT),
            pair(j[1], h[1], POINT),
            pair(j[2], h[2], POINT),
            pair(j[3], h[3], POINT),
        );
        let (dx, dy, dz) = (_mm256_sub_ps(px, qx), _mm256_sub_ps(py, qy), _mm256_sub_ps(pz, qz));
        let dot = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(nx, dx), _mm256_mul_ps(ny, dy)), _mm256_mul_ps(nz, dz));
        let e = _mm256_mul_ps(b.w, dot);
        let ew = _mm256_mul_ps(e, b.w);
        sum_e2 = _mm256_add_ps(sum_e2, _mm256_mul_ps(e, e));
        sum_we = _mm256_add_ps(sum_we, ew);
        gp[0] = _mm256_add_ps(gp[0], _mm256_mul_ps(dx, ew));
        gp[1] = _mm256_add_ps(gp[1], _mm256_mul_ps(dy, ew));
        gp[2] = _mm256_add_ps(gp[2], _mm256_mul_ps(dz, ew));
        b.w = ew;
    }
    // Per pixel, as pixel_edges: g, 1/g, then (low pixel first) the scatters and the own terms.
    let (e2_lo, e2_hi) = halves(sum_e2);
    let g_lo = (e2_lo.element_sum() + EPS_PLANE).sqrt();
    let g_hi = (e2_hi.element_sum() + EPS_PLANE).sqrt();
    let (inv_lo, inv_hi) = (1.0 / g_lo, 1.0 / g_hi);
    let inv_g = _mm256_set_m128(_mm_set1_ps(inv_hi), _mm_set1_ps(inv_lo));
    // ∂g_i/∂P_j = −(e_ij/g_i) w_ij n̂_i, with the normal term's share: [∂/∂P | ∂/∂n̂] per edge.
    // The low pixel's go to its neighbours now; the high pixel's wait (in `to_nhat`) until the
    // low pixel's own terms are in.
    for b in blocks.iter_mut() {
        let c = _mm256_mul_ps(b.w, inv_g);
        let to_point = untranspose(_mm256_mul_ps(nx, c), _mm256_mul_ps(ny, c), _mm256_mul_ps(nz, c));
        for l in 0..4 {
            acc_sub(b.lo[l], _mm256_permute2f128_ps::<0x20>(to_point[l], b.to_nhat[l]));
            b.to_nhat[l] = _mm256_permute2f128_ps::<0x31>(to_point[l], b.to_nhat[l]);
        }
    }
    let own = |o: u32| &mut *acc_bytes.add(o as usize).cast::<Acc>();
    let (we_lo, we_hi) = halves(sum_we);
    let (gp0, gp1, gp2) = (halves(gp[0]), halves(gp[1]), halves(gp[2]));
    let (gs0, gs1, gs2) = (halves(gs[0]), halves(gs[1]), halves(gs[2]));
    let (ni_lo, ni_hi) = halves(ni);
    let (ni_lo, ni_hi) = (Vec3A::from_vec4(ni_lo), Vec3A::from_vec4(ni_hi));
    let (sm_lo, sm_hi) = halves(smooth);
    {
        let grad_n_plane = Vec3A::new(gp0.0.element_sum(), gp1.0.element_sum(), gp2.0.element_sum());
        let grad_n_smooth = Vec3A::new(gs0.0.element_sum(), gs1.0.element_sum(), gs2.0.element_sum());
        let a = own(own_lo);
        a.point += ni_lo * (we_lo.element_sum() * inv_lo);
        a.nhat += grad_n_plane * inv_lo + grad_n_smooth * alpha;
    }
    for b in blocks.iter() {
        for l in 0..4 {
            acc_sub(b.hi[l], b.to_nhat[l]);
        }
    }
    {
        let grad_n_plane = Vec3A::new(gp0.1.element_sum(), gp1.1.element_sum(), gp2.1.element_sum());
        let grad_n_smooth = Vec3A::new(gs0.1.element_sum(), gs1.1.element_sum(), gs2.1.element_sum());
        let a = own(own_hi);
        a.point += ni_hi * (we_hi.element_sum() * inv_hi);
        a.nhat += grad_n_plane * inv_hi + grad_n_smooth * alpha;
    }
    (g_lo + alpha * sm_lo.element_sum(), g_hi + alpha * sm_hi.element_sum())
}
