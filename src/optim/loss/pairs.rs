//! The edge pass on AVX, two pixels at a time: pixel i's four edges of a block in the low half
//! of a 256-bit register, pixel i+1's in the high half. Each half runs exactly the operations of
//! [`super::pixel_edges`] on its pixel (IEEE single precision, no FMA, the lane sums in the same
//! order), and the accumulators are written in the same order as one pixel at a time: all of
//! i's scatters, then i's own terms, then i+1's. So the results are the same bits; only the
//! instruction count halves (one 256-bit operation serves two pixels' blocks, and a neighbour's
//! two accumulators, ∂/∂P and ∂/∂n̂, are one 32-byte read-modify-write).

use std::arch::x86_64::*;

use glam::Vec4;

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
    /// The weights (low | high, written by the first loop), then w·e once the point-to-plane
    /// loop has run.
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

/// The in-lane (per 128-bit half) version of [`crate::optim::lanes::transpose`]: the first
/// three rows of [`transpose4`].
#[inline(always)]
unsafe fn transpose(a: __m256, b: __m256, c: __m256, d: __m256) -> [__m256; 3] {
    let [x, y, z, _] = transpose4(a, b, c, d);
    [x, y, z]
}

/// A 4×4 transpose in each half: lane l of the result's c-th vector is lane c of the l-th input.
#[inline(always)]
unsafe fn transpose4(a: __m256, b: __m256, c: __m256, d: __m256) -> [__m256; 4] {
    let ab_lo = _mm256_unpacklo_ps(a, b); // a0 b0 a1 b1
    let cd_lo = _mm256_unpacklo_ps(c, d); // c0 d0 c1 d1
    let ab_hi = _mm256_unpackhi_ps(a, b); // a2 b2 a3 b3
    let cd_hi = _mm256_unpackhi_ps(c, d); // c2 d2 c3 d3
    let (pd, ps) = (_mm256_castps_pd, _mm256_castpd_ps);
    [
        ps(_mm256_unpacklo_pd(pd(ab_lo), pd(cd_lo))),
        ps(_mm256_unpackhi_pd(pd(ab_lo), pd(cd_lo))),
        ps(_mm256_unpacklo_pd(pd(ab_hi), pd(cd_hi))),
        ps(_mm256_unpackhi_pd(pd(ab_hi), pd(cd_hi))),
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

/// A last partial block of one pixel, as [`super::pixel_edges`] pads it: the pixel itself at
/// weight 0 in the lanes past its neighbours.
#[inline(always)]
fn padded(js: &[u32], ws: &[f32], own: u32, off: impl Fn(u32) -> u32) -> ([u32; 4], __m128) {
    let (mut j, mut w) = ([own; 4], [0.0f32; 4]);
    for (l, (&jl, &wl)) in js.iter().zip(ws).enumerate() {
        (j[l], w[l]) = (off(jl), wl);
    }
    // SAFETY: an unaligned load of four f32 from an array of four.
    (j, unsafe { _mm_loadu_ps(w.as_ptr()) })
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
    let off = |j: u32| (j - base) * SIZE as u32;
    let (own_lo, own_hi) = ((la * SIZE) as u32, (lb * SIZE) as u32);
    // Whole blocks four lanes at a time (the compiler vectorises the offsets); a last partial
    // block padded as pixel_edges pads it.
    let (nbr_a, nbr_b) = nbr.split_at(k);
    let (weight_a, weight_b) = weight.split_at(k);
    let whole = k / 4;
    for (b, (ja, jb)) in blocks.iter_mut().zip(nbr_a.chunks_exact(4).zip(nbr_b.chunks_exact(4))) {
        let (ja, jb): (&[u32; 4], &[u32; 4]) = (ja.try_into().expect("fours"), jb.try_into().expect("fours"));
        b.lo = ja.map(off);
        b.hi = jb.map(off);
    }
    let mut last_w = _mm256_setzero_ps();
    if k % 4 != 0 {
        let (ja, wa) = padded(&nbr_a[4 * whole..], &weight_a[4 * whole..], own_lo, off);
        let (jb, wb) = padded(&nbr_b[4 * whole..], &weight_b[4 * whole..], own_hi, off);
        let b = &mut blocks[whole];
        (b.lo, b.hi) = (ja, jb);
        last_w = _mm256_set_m128(wb, wa);
    }
    // Block b's weights (low | high), read from the graph by the first loop and kept in a
    // register there (the padded block's from `last_w`). Written into the block here as two
    // 128-bit halves and read back there as one 256-bit load, the load could not take its
    // value from the two stores still in flight (on AMD Zen a forwarded load must lie within
    // one store) and waited for them to reach the cache: one evaluation at 256×128 took 1.41 ms
    // instead of 1.61–2.27 (benches/solver_passes, alternating runs).
    let block_w = |b: usize| match (weight_a.get(4 * b..4 * b + 4), weight_b.get(4 * b..4 * b + 4)) {
        (Some(wa), Some(wb)) => _mm256_set_m128(_mm_loadu_ps(wb.as_ptr()), _mm_loadu_ps(wa.as_ptr())),
        _ => last_w,
    };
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
    let ni = pair(own_lo, own_hi, NHAT);
    let (nx, ny, nz) = (_mm256_permute_ps::<0x00>(ni), _mm256_permute_ps::<0x55>(ni), _mm256_permute_ps::<0xAA>(ni));
    let splat = _mm256_set1_ps;
    // h_ij = √(‖n̂_i − n̂_j‖² + ε_n): Σ w h, ∂/∂n̂_i, and ∂h_ij/∂n̂_j·α·w kept for the scatter.
    let (eps_n, alpha_v) = (splat(EPS_NORMAL), splat(alpha));
    let mut smooth = _mm256_setzero_ps();
    let mut gs = [_mm256_setzero_ps(); 3];
    for (blk, b) in blocks.iter_mut().enumerate() {
        let (j, h) = (b.lo, b.hi);
        let w = block_w(blk);
        let [mx, my, mz] =
            transpose(pair(j[0], h[0], NHAT), pair(j[1], h[1], NHAT), pair(j[2], h[2], NHAT), pair(j[3], h[3], NHAT));
        let (ex, ey, ez) = (_mm256_sub_ps(nx, mx), _mm256_sub_ps(ny, my), _mm256_sub_ps(nz, mz));
        let sq = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(ex, ex), _mm256_mul_ps(ey, ey)), _mm256_mul_ps(ez, ez));
        let h = _mm256_sqrt_ps(_mm256_add_ps(sq, eps_n));
        let f = _mm256_div_ps(w, h);
        smooth = _mm256_add_ps(smooth, _mm256_mul_ps(w, h));
        gs[0] = _mm256_add_ps(gs[0], _mm256_mul_ps(ex, f));
        gs[1] = _mm256_add_ps(gs[1], _mm256_mul_ps(ey, f));
        gs[2] = _mm256_add_ps(gs[2], _mm256_mul_ps(ez, f));
        let af = _mm256_mul_ps(f, alpha_v);
        b.to_nhat = untranspose(_mm256_mul_ps(ex, af), _mm256_mul_ps(ey, af), _mm256_mul_ps(ez, af));
        b.w = w;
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
    // The per-pixel sums of both pixels at once: four accumulators transposed (in each half)
    // and their rows added as (0 + 1) + (2 + 3), which is `Vec4::element_sum`'s order, so each
    // sum is the one-pixel loop's bits. `plane` holds Σ e w (P_i − P_j) in lanes 0–2 and Σ e w
    // in lane 3, `normal` ∂/∂n̂ of the normal term and Σ w h, `e2` Σ e² in lane 0.
    let rows = |[c0, c1, c2, c3]: [__m256; 4]| _mm256_add_ps(_mm256_add_ps(c0, c1), _mm256_add_ps(c2, c3));
    let plane = rows(transpose4(gp[0], gp[1], gp[2], sum_we));
    let normal = rows(transpose4(gs[0], gs[1], gs[2], smooth));
    let e2 = _mm256_add_ps(sum_e2, _mm256_permute_ps::<0b00_11_00_01>(sum_e2));
    let e2 = _mm256_add_ps(e2, _mm256_permute_ps::<0b00_00_00_10>(e2));
    // g = √(Σ e² + ε_p) and 1/g in lane 0 of each half (the scalar operations, lane-wise).
    let g = _mm256_sqrt_ps(_mm256_add_ps(e2, splat(EPS_PLANE)));
    let inv_g = _mm256_permute_ps::<0>(_mm256_div_ps(splat(1.0), g));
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
    // Own terms (low | high), as pixel_edges forms them: ∂/∂P += n̂_i (Σ e w · 1/g), and
    // ∂/∂n̂ += Σ e w (P_i − P_j) · 1/g + (the normal term's sum) · α (lane 3 zeroed).
    let own_point = _mm256_mul_ps(ni, _mm256_mul_ps(_mm256_permute_ps::<0xFF>(plane), inv_g));
    let own_nhat = _mm256_add_ps(_mm256_mul_ps(plane, inv_g), _mm256_mul_ps(normal, alpha_v));
    let own_nhat = _mm256_blend_ps::<0b1000_1000>(own_nhat, _mm256_setzero_ps());
    let acc_add = |o: u32, v: __m256| {
        let at = acc_bytes.add(o as usize).cast::<f32>();
        _mm256_storeu_ps(at, _mm256_add_ps(_mm256_loadu_ps(at), v));
    };
    acc_add(own_lo, _mm256_permute2f128_ps::<0x20>(own_point, own_nhat));
    for b in blocks.iter() {
        for l in 0..4 {
            acc_sub(b.hi[l], b.to_nhat[l]);
        }
    }
    acc_add(own_hi, _mm256_permute2f128_ps::<0x31>(own_point, own_nhat));
    // g + α Σ w h: Σ w h from lane 3 to lane 0.
    let planar = _mm256_add_ps(g, _mm256_mul_ps(alpha_v, _mm256_permute_ps::<0b11>(normal)));
    let (lo, hi) = halves(planar);
    (lo.x, hi.x)
}
