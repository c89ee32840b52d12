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
//! ∂/∂D is taken as ∂/∂P·S. Per-pixel arithmetic is f32 (reductions f64); ε_p, ε_n only keep
//! the square roots differentiable at 0.
//!
//! Implementation: one pass over the edges per evaluation. Each edge (i, j) is computed once,
//! and the terms that land on the neighbour j are scattered to it (the GPU kernels gather them
//! through the graph's reverse adjacency instead; the sums are the same up to their order).
//! Rows are processed in bands, even bands in parallel and then odd ones, so that no two
//! threads write to the same pixel; the layout of the sums depends only on the image size.

use glam::{Vec3, Vec3A, Vec4};

use super::graph::Graph;
use super::lanes;
use super::par;
use super::prepare::Level;
use super::RefineParams;

#[cfg(target_arch = "x86_64")]
mod pairs;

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
    /// n̂ and P per pixel, the only per-pixel values the edge pass reads of a neighbour.
    node: Vec<Node>,
    /// ∂L_p/∂P and ∂L_p/∂n̂ per pixel (unscaled by w_p/N), accumulated by the edge pass.
    acc: Vec<Acc>,
    /// g_i + α Σ_j w_ij h_ij per pixel.
    planar: Vec<f32>,
    /// Per-chunk partial sums of the reductions ([`partial`] slots).
    partials: Vec<[f64; partial::LEN]>,
}

impl Gradient {
    /// A zero gradient for `n` pixels.
    pub fn zeros(n: usize) -> Self {
        Self {
            depth: vec![0.0; n],
            normal: vec![Vec3::ZERO; n],
            scale: [0.0; 6],
            node: vec![Node::default(); n],
            acc: vec![Acc::default(); n],
            planar: vec![0.0; n],
            partials: Vec::new(),
        }
    }
}

/// A pixel as its neighbours see it (32 bytes: one load pair per edge).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C)]
pub(crate) struct Node {
    nhat: Vec3A,
    point: Vec3A,
}

impl Node {
    /// n̂ = n/‖n‖ (−S for a zero n) and P = D·S.
    #[inline(always)]
    pub(crate) fn new(dir: Vec3, depth: f32, normal: Vec3) -> Self {
        let s = Vec3A::from(dir);
        Self { nhat: Vec3A::from(normal).normalize_or(-s), point: s * depth }
    }
}

/// What the edge pass accumulates per pixel (`repr(C)`: the AVX pass writes both as one
/// 32-byte vector).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C)]
struct Acc {
    /// ∂/∂P: ∂/∂D is its dot product with S.
    point: Vec3A,
    /// ∂/∂n̂.
    nhat: Vec3A,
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

/// Pixels per group of the fused per-pixel step ([`loss_and_step`]); divides [`CHUNK`].
const STEP_GROUP: usize = 8;

/// Pixels per chunk of the per-pixel passes (and of the reductions' partial sums).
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
    grad.load(level, depth, normal);
    loss_and_gradient_loaded(level, graph, depth, normal, scale, p, grad)
}

/// [`loss_and_gradient`] when `grad` already holds n̂ and P of (`depth`, `normal`) (from
/// [`Gradient::load`] or the previous step, [`loss_and_step`]).
pub(crate) fn loss_and_gradient_loaded(
    level: &Level,
    graph: &Graph,
    depth: &[f32],
    normal: &[Vec3],
    scale: &[f32; 6],
    p: &RefineParams,
    grad: &mut Gradient,
) -> LossParts {
    edge_pass(graph, level.grid.width(), &grad.node, &mut grad.acc, &mut grad.planar, p.alpha);
    finish(level, depth, normal, scale, p, grad)
}

impl Gradient {
    /// Computes n̂ and P per pixel from (`depth`, `normal`), and clears the accumulators.
    pub(crate) fn load(&mut self, level: &Level, depth: &[f32], normal: &[Vec3]) {
        let n = level.len();
        if self.node.len() != n {
            *self = Gradient::zeros(n);
        }
        let dirs = &level.dirs;
        par::for_each_chunk_pair_mut(&mut self.node, &mut self.acc, CHUNK, 1, |chunk, nodes, accs| {
            let base = chunk * CHUNK;
            for (local, (o, a)) in nodes.iter_mut().zip(accs.iter_mut()).enumerate() {
                let i = base + local;
                *o = Node::new(dirs[i], depth[i], normal[i]);
                *a = Acc::default();
            }
        });
    }
}

/// Rows per band of the edge pass: at least twice the graph's row reach, so that the rows two
/// bands apart write to never overlap; about 32 bands per level otherwise.
fn band_rows(height: usize, reach: usize) -> usize {
    (2 * reach).max(height.div_ceil(32)).max(1)
}

/// The planar term's edge pass: for every pixel i, its own terms and, through each edge (i, j),
/// the terms that land on j (scattered, not gathered). Rows are cut into bands; all even bands
/// run in parallel, then all odd ones, so that no two running bands write to the same pixel.
/// The order of the sums is fixed by the band layout, not by the thread count.
fn edge_pass(graph: &Graph, width: usize, node: &[Node], acc: &mut [Acc], planar: &mut [f32], alpha: f32) {
    edge_pass_on(EdgeKernel::detect(), graph, width, node, acc, planar, alpha);
}

/// Which band loop the edge pass runs: the same bits either way.
#[derive(Clone, Copy, Debug, PartialEq)]
enum EdgeKernel {
    /// One pixel at a time, four edges per SSE (or SIMD128) register.
    Lanes,
    /// Two pixels at a time in AVX registers ([`pairs`]). Only [`EdgeKernel::detect`] may
    /// choose it (or a test, after the same check): it needs a CPU with AVX.
    #[cfg(target_arch = "x86_64")]
    AvxPairs,
}

impl EdgeKernel {
    /// The fastest loop this CPU runs.
    fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx") {
            return EdgeKernel::AvxPairs;
        }
        EdgeKernel::Lanes
    }
}

/// [`edge_pass`] with a given band loop.
#[allow(clippy::too_many_arguments)]
fn edge_pass_on(
    kernel: EdgeKernel,
    graph: &Graph,
    width: usize,
    node: &[Node],
    acc: &mut [Acc],
    planar: &mut [f32],
    alpha: f32,
) {
    let n = node.len();
    let height = n / width.max(1);
    let reach = graph.reach();
    let band = band_rows(height, reach);
    let bands = height.div_ceil(band);
    for phase in 0..2 {
        // (first pixel of the band, its pixels in `planar`, the rows it may write in `acc`).
        let mut work = Vec::with_capacity(bands / 2 + 1);
        let mut acc_rest = &mut acc[..];
        let mut acc_at = 0usize;
        let mut planar_bands = planar.chunks_mut(band * width).enumerate();
        for b in (phase..bands).step_by(2) {
            let lo = (b * band).saturating_sub(reach) * width;
            let hi = ((b + 1) * band + reach).min(height) * width;
            let (_, tail) = std::mem::take(&mut acc_rest).split_at_mut(lo - acc_at);
            let (piece, tail) = tail.split_at_mut(hi - lo);
            acc_rest = tail;
            acc_at = hi;
            let own = planar_bands.by_ref().find(|(c, _)| *c == b).map(|(_, c)| c);
            if let Some(own) = own {
                work.push((b * band * width, lo, own, piece));
            }
        }
        par::for_each_item(work, |(first, acc_base, own_planar, acc_piece)| {
            let band = Band { first, graph, node, acc: acc_piece, acc_base, alpha, width };
            match kernel {
                EdgeKernel::Lanes => band.run(own_planar),
                // SAFETY: the kernel is chosen only where the CPU has AVX.
                #[cfg(target_arch = "x86_64")]
                EdgeKernel::AvxPairs => unsafe { band.run_avx(own_planar) },
            }
        });
    }
}

/// One band of the edge pass: its pixels from `first` on, and the accumulators it may write
/// (`acc`, holding pixels from `acc_base` on).
struct Band<'a> {
    first: usize,
    graph: &'a Graph,
    node: &'a [Node],
    acc: &'a mut [Acc],
    acc_base: usize,
    alpha: f32,
    /// Pixels per image row.
    width: usize,
}

impl Band<'_> {
    /// Checks once, for the whole band of `pixels` pixels, what [`pixel_edges`] relies on: the
    /// band's pixels and every neighbour of theirs lie in the rows it may write (`acc`), and
    /// `node` covers them. The neighbours' rows come from the graph's measured reach (its lists
    /// read once per graph, [`Graph::measured_reach`]), not from the lists on every evaluation:
    /// every neighbour lies within that many rows of its pixel.
    #[inline(always)]
    fn check(&self, pixels: usize) {
        let Band { first, graph, node, acc, acc_base, width, .. } = self;
        let (first, acc_base, width) = (*first, *acc_base, *width);
        let node = &node[acc_base..];
        assert!(acc.len() <= node.len(), "the band's accumulators outrun its nodes");
        assert!(acc.len() <= u32::MAX as usize / std::mem::size_of::<Acc>(), "the band's bytes exceed u32 offsets");
        assert!(
            first >= acc_base && first - acc_base + pixels <= acc.len(),
            "band pixels {first}..{} outside its rows",
            first + pixels
        );
        if pixels == 0 {
            return;
        }
        assert!(width > 0, "a band of an image 0 pixels wide");
        let reach = graph.measured_reach(width);
        assert!(reach != usize::MAX, "a neighbour that is no pixel of the image: outside the band's rows");
        let (row_lo, row_hi) = (first / width, (first + pixels - 1) / width);
        let lo = row_lo.saturating_sub(reach) * width;
        let hi = row_hi.saturating_add(reach).saturating_add(1).saturating_mul(width).min(graph.len());
        assert!(
            lo >= acc_base && hi <= acc_base + acc.len(),
            "a neighbour of band pixels {first}..{} (up to {reach} rows away) outside the band's rows",
            first + pixels
        );
    }

    /// Runs the band, writing each pixel's g_i + α Σ_j w_ij h_ij to `planar`.
    #[inline(always)]
    fn run(self, planar: &mut [f32]) {
        self.check(planar.len());
        let Band { first, graph, node, acc, acc_base, alpha, .. } = self;
        let node = &node[acc_base..];
        let mut blocks = vec![([0u32; 4], Vec4::ZERO); graph.k().div_ceil(4)];
        for (local, planar_out) in planar.iter_mut().enumerate() {
            // SAFETY: pixel `first + local` and all its neighbours are within `acc` (checked
            // above for the whole band), and `acc` is no longer than `node`.
            *planar_out = unsafe { pixel_edges(first + local, graph, node, acc, acc_base, alpha, &mut blocks) };
        }
    }

    /// [`Band::run`] on AVX: two pixels at a time ([`pairs::pair_edges`], the same bits), a
    /// last odd pixel alone (the SSE operations in the three-operand encoding).
    ///
    /// # Safety
    /// The CPU has AVX.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    unsafe fn run_avx(self, planar: &mut [f32]) {
        self.check(planar.len());
        let Band { first, graph, node, acc, acc_base, alpha, .. } = self;
        let node = &node[acc_base..];
        let mut pair_blocks = pairs::PairBlock::scratch(graph.k());
        let last_pixel = first + planar.len().saturating_sub(1);
        let mut pairs_out = planar.chunks_exact_mut(2);
        for (pair, out) in pairs_out.by_ref().enumerate() {
            // SAFETY: both pixels and their neighbours are within `acc` (checked above); AVX
            // is there (the caller's contract).
            (out[0], out[1]) =
                unsafe { pairs::pair_edges(first + 2 * pair, graph, node, acc, acc_base, alpha, &mut pair_blocks) };
        }
        if let [last] = pairs_out.into_remainder() {
            let mut blocks = vec![([0u32; 4], Vec4::ZERO); graph.k().div_ceil(4)];
            // SAFETY: as above.
            *last = unsafe { pixel_edges(last_pixel, graph, node, acc, acc_base, alpha, &mut blocks) };
        }
    }
}

/// Pixel i's edges, four at a time (lanes = edges; a last partial block is padded with i
/// itself at weight 0, which adds nothing): its own terms into `acc[i]`, and the terms that
/// land on each neighbour j into `acc[j]`. `node` and `acc` both start at pixel `acc_base`
/// (the band's first writable row), so that one offset serves both. Returns
/// g_i + α Σ_j w_ij h_ij.
///
/// Three short loops over the pixel's blocks instead of one: the normal term (reads n̂_j), the
/// point-to-plane term (reads P_j) and the scatter of ∂g_i/∂P_j (needs g_i, known only after
/// all of i's edges). Each loop's live values fit the 16 SSE/AVX registers, where one loop over
/// both terms spilled to the stack on every block; every sum is still taken in block order.
/// The blocks hold each neighbour as a u32 byte offset into `node` and `acc` (the same for both:
/// [`Node`] and [`Acc`] have one size), computed once per pixel, so that the three loops only
/// load it.
///
/// # Safety
/// Pixel i and every neighbour of it in `graph` lie in `acc_base .. acc_base + acc.len()`,
/// `acc.len() <= node.len()`, and `acc`'s bytes can be addressed by u32 offsets ([`Band::run`]
/// checks all three once per band).
#[inline(always)]
unsafe fn pixel_edges(
    i: usize,
    graph: &Graph,
    node: &[Node],
    acc: &mut [Acc],
    acc_base: usize,
    alpha: f32,
    blocks: &mut [([u32; 4], Vec4)],
) -> f32 {
    const _: () = assert!(std::mem::size_of::<Node>() == std::mem::size_of::<Acc>());
    const SIZE: usize = std::mem::size_of::<Node>();
    let k = graph.k();
    let local = i - acc_base;
    let Node { nhat: ni, point: pi } = node[local];
    let (nx, ny, nz) = (Vec4::splat(ni.x), Vec4::splat(ni.y), Vec4::splat(ni.z));
    // Two slices cut with the one K: a helper returning both (re-reading K) cost 3 % more
    // instructions in this pass (callgrind), for its range arithmetic per pixel.
    let nbr = &graph.neighbours()[i * k..(i + 1) * k];
    let weight = &graph.weights()[i * k..(i + 1) * k];
    // The blocks' neighbours (byte offsets from `acc_base`) and weights. No call inside the
    // loops after this one: a possible one, such as a growing Vec's, makes the compiler keep
    // every lane vector on the stack.
    // In u32 (the band's bytes fit: checked per band), four at a time in vector registers.
    let base = acc_base as u32;
    let off = |j: u32| (j - base) * SIZE as u32;
    let blocks = &mut blocks[..k.div_ceil(4)];
    let (js4, js_rest) = nbr.split_at(k - k % 4);
    let ws4 = &weight[..js4.len()];
    for ((b, js), ws) in blocks.iter_mut().zip(js4.chunks_exact(4)).zip(ws4.chunks_exact(4)) {
        let js: &[u32; 4] = js.try_into().expect("chunks of four");
        *b = (js.map(off), Vec4::from_slice(ws));
    }
    if !js_rest.is_empty() {
        let (mut j, mut w) = ([(local * SIZE) as u32; 4], [0.0f32; 4]);
        for (l, (&jl, &wl)) in js_rest.iter().zip(&weight[js4.len()..]).enumerate() {
            (j[l], w[l]) = (off(jl), wl);
        }
        blocks[blocks.len() - 1] = (j, Vec4::from_array(w));
    }
    let node_bytes = node.as_ptr().cast::<u8>();
    let acc_bytes = acc.as_mut_ptr().cast::<u8>();
    // SAFETY (both): every offset in `blocks` is that of a pixel in `acc` (the caller's
    // contract), hence also in `node`; SIZE-aligned offsets keep the alignment.
    let node_at = |o: u32| unsafe { *node_bytes.add(o as usize).cast::<Node>() };
    let acc_at = |o: u32| unsafe { &mut *acc_bytes.add(o as usize).cast::<Acc>() };
    // h_ij = √(‖n̂_i − n̂_j‖² + ε_n): Σ w h, ∂/∂n̂_i, and ∂h_ij/∂n̂_j = −(n̂_i − n̂_j)/h_ij to j.
    let eps_n = Vec4::splat(EPS_NORMAL);
    let mut smooth = Vec4::ZERO;
    let mut gs = [Vec4::ZERO; 3];
    for &(j, w) in blocks.iter() {
        let [mx, my, mz] =
            lanes::transpose(node_at(j[0]).nhat, node_at(j[1]).nhat, node_at(j[2]).nhat, node_at(j[3]).nhat);
        let (ex, ey, ez) = (nx - mx, ny - my, nz - mz);
        let h = lanes::sqrt(ex * ex + ey * ey + ez * ez + eps_n);
        let f = w / h;
        smooth += w * h;
        gs[0] += ex * f;
        gs[1] += ey * f;
        gs[2] += ez * f;
        let af = f * alpha;
        let to_j = lanes::untranspose(ex * af, ey * af, ez * af);
        for l in 0..4 {
            acc_at(j[l]).nhat -= to_j[l];
        }
    }
    // e_ij = w_ij n̂_i·(P_i − P_j): Σ e², Σ e w, and Σ e w (P_i − P_j); e w kept for the scatter.
    let (px, py, pz) = (Vec4::splat(pi.x), Vec4::splat(pi.y), Vec4::splat(pi.z));
    let mut sum_e2 = Vec4::ZERO;
    let mut sum_we = Vec4::ZERO;
    let mut gp = [Vec4::ZERO; 3];
    for (j, w) in blocks.iter_mut() {
        let [qx, qy, qz] =
            lanes::transpose(node_at(j[0]).point, node_at(j[1]).point, node_at(j[2]).point, node_at(j[3]).point);
        let (dx, dy, dz) = (px - qx, py - qy, pz - qz);
        let e = *w * (nx * dx + ny * dy + nz * dz);
        let ew = e * *w;
        sum_e2 += e * e;
        sum_we += ew;
        gp[0] += dx * ew;
        gp[1] += dy * ew;
        gp[2] += dz * ew;
        *w = ew;
    }
    let g = (sum_e2.element_sum() + EPS_PLANE).sqrt();
    let inv_g = 1.0 / g;
    // ∂g_i/∂P_j = −(e_ij/g_i) w_ij n̂_i.
    for &(j, ew) in blocks.iter() {
        let c = ew * inv_g;
        let to_j = lanes::untranspose(nx * c, ny * c, nz * c);
        for l in 0..4 {
            acc_at(j[l]).point -= to_j[l];
        }
    }
    let grad_n_plane = Vec3A::new(gp[0].element_sum(), gp[1].element_sum(), gp[2].element_sum());
    let grad_n_smooth = Vec3A::new(gs[0].element_sum(), gs[1].element_sum(), gs[2].element_sum());
    let own = acc_at((local * SIZE) as u32);
    own.point += ni * (sum_we.element_sum() * inv_g);
    own.nhat += grad_n_plane * inv_g + grad_n_smooth * alpha;
    g + alpha * smooth.element_sum()
}

/// The constants of the per-pixel end of an evaluation.
#[derive(Clone, Copy)]
struct EndScales {
    /// w_p / N.
    planar: f32,
    /// 1 / Σm.
    data: f32,
    /// w_d, w_n.
    wd: f32,
    wn: f32,
}

impl EndScales {
    fn new(level: &Level, p: &RefineParams) -> Self {
        Self {
            planar: p.w_planar / level.len() as f32,
            data: 1.0 / level.confidence_sum,
            wd: p.w_depth,
            wn: p.w_normal,
        }
    }
}

/// Pixel q's end of the gradient: the planar term's sums `acc` scaled, the L1 data terms, and
/// the normalisation n̂ = n/‖n‖. Adds q's share of the reductions to `sums`; returns ∂L/∂D and
/// ∂L/∂n.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn pixel_end(
    level: &Level,
    q: usize,
    depth: f32,
    normal: Vec3,
    nq: Vec3A,
    acc: Acc,
    planar: f32,
    scale: &[f32; 6],
    k: EndScales,
    sums: &mut [f64; partial::LEN],
) -> (f32, Vec3) {
    let Acc { point: acc_point, nhat: acc_nhat } = acc;
    let mut gd = acc_point.dot(Vec3A::from(level.dirs[q])) * k.planar;
    let mut gn = acc_nhat * k.planar;
    sums[partial::PLANAR] += planar as f64;
    let m = level.confidence[q];
    if m > 0.0 {
        let c = level.face[q] as usize;
        let r = depth - scale[c] * level.depth_bar[q];
        gd += k.wd * sign(r) * m * k.data;
        let dn = nq - Vec3A::from(level.normal_bar[q]);
        gn += Vec3A::new(sign(dn.x), sign(dn.y), sign(dn.z)) * (k.wn * m * k.data);
        let (m, dbar) = (m as f64, level.depth_bar[q] as f64);
        let r = depth as f64 - scale[c] as f64 * dbar;
        sums[partial::DEPTH] += r.abs() * m;
        sums[partial::SCALE + c] -= k.wd as f64 * (sign(r as f32) as f64) * dbar * m;
        sums[partial::NORMAL] += (dn.x.abs() + dn.y.abs() + dn.z.abs()) as f64 * m;
    }
    // Through the normalisation n̂ = n/‖n‖.
    let len = Vec3A::from(normal).length().max(EPS_LENGTH);
    (gd, ((gn - nq * nq.dot(gn)) / len).into())
}

/// sign() per lane: 1, −1, or 0 (also for NaN).
#[inline(always)]
fn sign4(x: Vec4) -> Vec4 {
    let zero = Vec4::ZERO;
    Vec4::select(x.cmpgt(zero), Vec4::ONE, Vec4::select(x.cmplt(zero), -Vec4::ONE, zero))
}

/// x, y and z of four [`Vec3`] as three lane vectors.
#[inline(always)]
fn lanes_of(v: &[Vec3]) -> [Vec4; 3] {
    lanes::transpose(Vec3A::from(v[0]), Vec3A::from(v[1]), Vec3A::from(v[2]), Vec3A::from(v[3]))
}

/// [`pixel_end`] of the four pixels q … q+3, lanes = pixels: each lane runs pixel_end's IEEE
/// operations in its order (the dot products as glam sums them, (x + y) + z; f32::max and
/// sign() as selects: a lane max would propagate NaN in wasm, where f32::max does not), so each
/// pixel gets pixel_end's bits. The reductions stay scalar, in
/// pixel order per slot. The accumulators are read and cleared. Returns each pixel's
/// (∂L/∂D, ∂L/∂n) as one vector, in registers (transposed from the lanes).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn pixel_ends4(
    level: &Level,
    q: usize,
    depth: &[f32],
    normal: &[Vec3],
    node: &[Node],
    acc: &mut [Acc],
    planar: &[f32],
    scale: &[f32; 6],
    k: EndScales,
    sums: &mut [f64; partial::LEN],
) -> [Vec4; 4] {
    let acc: [Acc; 4] = std::array::from_fn(|t| std::mem::take(&mut acc[t]));
    let [apx, apy, apz] = lanes::transpose(acc[0].point, acc[1].point, acc[2].point, acc[3].point);
    let [anx, any, anz] = lanes::transpose(acc[0].nhat, acc[1].nhat, acc[2].nhat, acc[3].nhat);
    let [sx, sy, sz] = lanes_of(&level.dirs[q..q + 4]);
    let kp = Vec4::splat(k.planar);
    let mut gd = ((apx * sx + apy * sy) + apz * sz) * kp;
    let mut gn = [anx * kp, any * kp, anz * kp];
    for &p in planar {
        sums[partial::PLANAR] += p as f64;
    }
    let conf = &level.confidence[q..q + 4];
    let m = Vec4::from_slice(conf);
    let live = m.cmpgt(Vec4::ZERO);
    // λ_c of each pixel's face, read only where the pixel counts (as pixel_end reads it).
    let lambda: [f32; 4] = std::array::from_fn(|t| if conf[t] > 0.0 { scale[level.face[q + t] as usize] } else { 0.0 });
    let dbar = Vec4::from_slice(&level.depth_bar[q..q + 4]);
    let d = Vec4::from_slice(depth);
    let r = d - Vec4::from_array(lambda) * dbar;
    let kd = Vec4::splat(k.data);
    gd = Vec4::select(live, gd + ((Vec4::splat(k.wd) * sign4(r)) * m) * kd, gd);
    let [nqx, nqy, nqz] = lanes::transpose(node[0].nhat, node[1].nhat, node[2].nhat, node[3].nhat);
    let [nbx, nby, nbz] = lanes_of(&level.normal_bar[q..q + 4]);
    let dn = [nqx - nbx, nqy - nby, nqz - nbz];
    let wn = (Vec4::splat(k.wn) * m) * kd;
    for (g, e) in gn.iter_mut().zip(&dn) {
        *g = Vec4::select(live, *g + sign4(*e) * wn, *g);
    }
    let dn_l1 = (dn[0].abs() + dn[1].abs()) + dn[2].abs();
    let dn_l1 = dn_l1.to_array();
    for t in 0..4 {
        let m = conf[t];
        if m > 0.0 {
            let c = level.face[q + t] as usize;
            let (m, dbar) = (m as f64, level.depth_bar[q + t] as f64);
            let r = depth[t] as f64 - lambda[t] as f64 * dbar;
            sums[partial::DEPTH] += r.abs() * m;
            sums[partial::SCALE + c] -= k.wd as f64 * (sign(r as f32) as f64) * dbar * m;
            sums[partial::NORMAL] += dn_l1[t] as f64 * m;
        }
    }
    // Through the normalisation n̂ = n/‖n‖: ‖n‖ as f32::max(length, ε) does it.
    let [nx, ny, nz] = lanes_of(normal);
    let length = lanes::sqrt((nx * nx + ny * ny) + nz * nz);
    let eps = Vec4::splat(EPS_LENGTH);
    let len = Vec4::select(length.cmpgt(eps), length, eps);
    let dot = (nqx * gn[0] + nqy * gn[1]) + nqz * gn[2];
    let [ox, oy, oz] = [(gn[0] - nqx * dot) / len, (gn[1] - nqy * dot) / len, (gn[2] - nqz * dot) / len];
    lanes::transpose4(gd, ox, oy, oz)
}

/// [`Node::new`] of four pixels, lanes = pixels, with its bits: n̂ = n · (1/‖n‖) where that
/// reciprocal is finite and positive (glam's normalize_or), else −S; P = S·D. `x` holds each
/// pixel's (D, n) as one vector, as the step returns it: transposed here in registers, not
/// read back from the depth and normal just written (four 4-byte stores read as one 16-byte
/// load cannot be forwarded, and the load would wait for the stores to reach the cache).
#[inline(always)]
fn nodes4(dirs: &[Vec3], x: &[Vec4], out: &mut [Node]) {
    let [sx, sy, sz] = lanes_of(dirs);
    let [d, nx, ny, nz] = lanes::transpose4(x[0], x[1], x[2], x[3]);
    let rcp = Vec4::ONE / lanes::sqrt((nx * nx + ny * ny) + nz * nz);
    let ok = rcp.cmpgt(Vec4::ZERO) & rcp.cmplt(Vec4::INFINITY);
    let pick = |n: Vec4, s: Vec4| Vec4::select(ok, n * rcp, -s);
    let nhat = lanes::untranspose(pick(nx, sx), pick(ny, sy), pick(nz, sz));
    let point = lanes::untranspose(sx * d, sy * d, sz * d);
    for (t, o) in out.iter_mut().enumerate() {
        *o = Node { nhat: nhat[t], point: point[t] };
    }
}

/// Empties the per-chunk partial sums for an evaluation of `n` pixels.
fn clear_partials(partials: &mut Vec<[f64; partial::LEN]>, n: usize) {
    partials.clear();
    partials.resize(n.div_ceil(CHUNK), [0.0; partial::LEN]);
}

/// The loss terms and ∂L/∂λ from the per-chunk partial sums, summed in chunk order (so the
/// result does not depend on the thread count).
fn reduce(level: &Level, p: &RefineParams, k: EndScales, grad: &mut Gradient) -> LossParts {
    let n = level.len();
    let mut total = [0.0f64; partial::LEN];
    for acc in grad.partials.iter() {
        for (t, a) in total.iter_mut().zip(acc) {
            *t += a;
        }
    }
    let planar = total[partial::PLANAR] / n as f64;
    let (l_d, l_n) = (total[partial::DEPTH], total[partial::NORMAL]);
    let g_scale: [f64; 6] = std::array::from_fn(|c| total[partial::SCALE + c]);
    let ds = k.data as f64;
    grad.scale = g_scale.map(|g| g * ds);
    let (wd, wn) = (p.w_depth as f64, p.w_normal as f64);
    LossParts {
        total: p.w_planar as f64 * planar + wd * l_d * ds + wn * l_n * ds,
        planar,
        depth: l_d * ds,
        normal: l_n * ds,
    }
}

/// The per-pixel end of the gradient ([`pixel_end`]) into ∂L/∂D and ∂L/∂n, and the reductions.
/// The accumulators are read and cleared for the next evaluation in the same pass.
fn finish(
    level: &Level,
    depth: &[f32],
    normal: &[Vec3],
    scale: &[f32; 6],
    p: &RefineParams,
    grad: &mut Gradient,
) -> LossParts {
    let n = level.len();
    let k = EndScales::new(level, p);
    let Gradient { depth: depth_out, normal: normal_out, node, acc, planar, partials, .. } = grad;
    let (node, planar) = (&*node, &*planar);
    depth_out.resize(n, 0.0);
    normal_out.resize(n, Vec3::ZERO);
    clear_partials(partials, n);
    let work: Vec<_> = depth_out
        .chunks_mut(CHUNK)
        .zip(normal_out.chunks_mut(CHUNK))
        .zip(acc.chunks_mut(CHUNK))
        .zip(partials.iter_mut())
        .enumerate()
        .collect();
    par::for_each_item(work, |(chunk, (((ds, ns), accs), part))| {
        let base = chunk * CHUNK;
        let mut sums = [0.0f64; partial::LEN];
        for (local, ((d_out, n_out), a)) in ds.iter_mut().zip(ns.iter_mut()).zip(accs.iter_mut()).enumerate() {
            let q = base + local;
            let acc = std::mem::take(a);
            (*d_out, *n_out) =
                pixel_end(level, q, depth[q], normal[q], node[q].nhat, acc, planar[q], scale, k, &mut sums);
        }
        *part = sums;
    });
    reduce(level, p, k, grad)
}

/// One evaluation and, in the same pass over the pixels, each pixel's optimiser step: `step`
/// gets pixel q's (D, n) as one vector, its optimiser state and (∂L/∂D, ∂L/∂n) as one vector,
/// updates the state and returns the new (D, n) (the per-pixel gradient is never stored). n̂
/// and P of the updated variables are written for the next evaluation. Returns the loss at the variables before the step; ∂L/∂λ is in
/// `grad.scale`. The same arithmetic as [`loss_and_gradient_loaded`] followed by the step.
#[allow(clippy::too_many_arguments)]
pub(crate) fn loss_and_step<M: Send>(
    level: &Level,
    graph: &Graph,
    depth: &mut [f32],
    normal: &mut [Vec3],
    state: &mut [M],
    scale: &[f32; 6],
    p: &RefineParams,
    grad: &mut Gradient,
    step: impl Fn(Vec4, &mut M, Vec4) -> Vec4 + Sync + Send,
) -> LossParts {
    // One choice of loop for both passes: the AVX step where the edge pass runs on AVX.
    let kernel = EdgeKernel::detect();
    edge_pass_on(kernel, graph, level.grid.width(), &grad.node, &mut grad.acc, &mut grad.planar, p.alpha);
    let n = level.len();
    let k = EndScales::new(level, p);
    let Gradient { node, acc, planar, partials, .. } = &mut *grad;
    let planar = &*planar;
    clear_partials(partials, n);
    let work: Vec<_> = depth
        .chunks_mut(CHUNK)
        .zip(normal.chunks_mut(CHUNK))
        .zip(state.chunks_mut(CHUNK))
        .zip(node.chunks_mut(CHUNK))
        .zip(acc.chunks_mut(CHUNK))
        .zip(partials.iter_mut())
        .enumerate()
        .collect();
    par::for_each_item(work, |(chunk, (((((ds, ns), ms), nodes), accs), part))| {
        let chunk = StepChunk { level, first: chunk * CHUNK, planar, scale, k };
        #[cfg(target_arch = "x86_64")]
        if kernel == EdgeKernel::AvxPairs {
            // SAFETY: the AVX kernel is chosen only where the CPU has AVX.
            *part = unsafe { chunk.run_avx(ds, ns, ms, nodes, accs, &step) };
            return;
        }
        *part = chunk.run(ds, ns, ms, nodes, accs, &step);
    });
    reduce(level, p, k, grad)
}

/// One chunk of the fused per-pixel step ([`loss_and_step`]): its first pixel and what every
/// pixel reads besides its own variables.
struct StepChunk<'a> {
    level: &'a Level,
    first: usize,
    planar: &'a [f32],
    scale: &'a [f32; 6],
    k: EndScales,
}

impl StepChunk<'_> {
    /// The chunk's pixels: gradient end, step, new n̂ and P; returns its partial sums.
    #[inline(always)]
    fn run<M>(
        &self,
        ds: &mut [f32],
        ns: &mut [Vec3],
        ms: &mut [M],
        nodes: &mut [Node],
        accs: &mut [Acc],
        step: &impl Fn(Vec4, &mut M, Vec4) -> Vec4,
    ) -> [f64; partial::LEN] {
        let StepChunk { level, first: base, planar, scale, k } = *self;
        let dirs = &level.dirs;
        let mut sums = [0.0f64; partial::LEN];
        // STEP_GROUP pixels at a time, each phase for all of them before the next: a pixel's
        // Adam step and its new n̂ are one long chain of divisions and square roots, and the
        // group's chains are independent, so the CPU overlaps them (one pixel at a time it
        // could not: the loop body is too long for its window). The same arithmetic per pixel,
        // and the reductions still in pixel order.
        let groups = ds
            .chunks_mut(STEP_GROUP)
            .zip(ns.chunks_mut(STEP_GROUP))
            .zip(ms.chunks_mut(STEP_GROUP))
            .zip(nodes.chunks_mut(STEP_GROUP))
            .zip(accs.chunks_mut(STEP_GROUP));
        for (group, ((((ds, ns), ms), nodes), accs)) in groups.enumerate() {
            let first = base + group * STEP_GROUP;
            // Each pixel's gradient and then its new (D, n) as one vector per pixel, handed on
            // in registers (or same-size spills) from one phase to the next.
            let mut grads = [Vec4::ZERO; STEP_GROUP];
            // Whole quads as lanes (pixel_ends4: pixel_end's bits), a last partial quad pixel
            // by pixel.
            let quads = ds.len() / 4;
            for t in 0..quads {
                let at = 4 * t;
                grads[at..at + 4].copy_from_slice(&pixel_ends4(
                    level,
                    first + at,
                    &ds[at..at + 4],
                    &ns[at..at + 4],
                    &nodes[at..at + 4],
                    &mut accs[at..at + 4],
                    &planar[first + at..first + at + 4],
                    scale,
                    k,
                    &mut sums,
                ));
            }
            for t in 4 * quads..ds.len() {
                let (q, acc) = (first + t, std::mem::take(&mut accs[t]));
                let (gd, gn) = pixel_end(level, q, ds[t], ns[t], nodes[t].nhat, acc, planar[q], scale, k, &mut sums);
                grads[t] = Vec4::new(gd, gn.x, gn.y, gn.z);
            }
            let mut stepped = [Vec4::ZERO; STEP_GROUP];
            for (t, (((d, nrm), m), &g)) in ds.iter_mut().zip(ns.iter_mut()).zip(ms.iter_mut()).zip(&grads).enumerate()
            {
                let x = step(Vec4::new(*d, nrm.x, nrm.y, nrm.z), m, g);
                (*d, *nrm) = (x.x, Vec3::new(x.y, x.z, x.w));
                stepped[t] = x;
            }
            for t in 0..quads {
                let at = 4 * t;
                nodes4(&dirs[first + at..first + at + 4], &stepped[at..at + 4], &mut nodes[at..at + 4]);
            }
            for t in 4 * quads..ds.len() {
                nodes[t] = Node::new(dirs[first + t], ds[t], ns[t]);
            }
        }
        sums
    }

    /// [`StepChunk::run`] compiled for AVX: the same SSE operations (no FMA: the same bits) in
    /// the three-operand encoding.
    ///
    /// # Safety
    /// The CPU has AVX.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    unsafe fn run_avx<M>(
        &self,
        ds: &mut [f32],
        ns: &mut [Vec3],
        ms: &mut [M],
        nodes: &mut [Node],
        accs: &mut [Acc],
        step: &impl Fn(Vec4, &mut M, Vec4) -> Vec4,
    ) -> [f64; partial::LEN] {
        self.run(ds, ns, ms, nodes, accs, step)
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
        small_problem_with(RefineParams::default())
    }

    fn small_problem_with(params: RefineParams) -> (Level, Graph, RefineParams) {
        problem_of_width(64, params)
    }

    /// A one-level problem `width` wide (faces width/4).
    fn problem_of_width(width: usize, params: RefineParams) -> (Level, Graph, RefineParams) {
        let grid = ErpGrid::new(width, width / 2).unwrap();
        let scene = RoomScene::random(4);
        let rgb = scene.render_erp(grid).rgb;
        let faces = scene.render_faces(CubeFace::new(width / 4).unwrap());
        let preds = FacePredictions {
            z_depth_m: faces.z_depth_m,
            normals_cam: Some(faces.normals_cam),
            per_face_affine: false,
        };
        let prepared = prepare(&rgb, &preds, &params, crate::optim::Method::Seam).unwrap();
        let problem = crate::optim::prepare::Problem::new(prepared, &[1.0; 6], &params).unwrap();
        let (level, graph) = problem.level(0);
        (level.clone(), graph.clone(), params)
    }

    /// The edge pass reads a neighbour's values without a bounds check, on the strength of one
    /// check per band: a graph with a neighbour beyond its stated row reach must be refused
    /// there (a panic, not a read outside the band).
    #[test]
    #[should_panic(expected = "outside the band's rows")]
    fn a_neighbour_beyond_the_graphs_reach_is_refused() {
        let (level, mut graph, params) = small_problem();
        let n = level.len();
        // Pixel 0 (top row) pointing at the last pixel (bottom row), far beyond the reach.
        graph.point_edge_unchecked(0, (n - 1) as u32);
        let depth = level.depth_bar.clone();
        let normal = level.normal_bar.clone();
        let mut grad = Gradient::zeros(n);
        loss_and_gradient(&level, &graph, &depth, &normal, &[1.0; 6], &params, &mut grad);
    }

    /// A candidate whose weight underflows to 0 is no edge: on an image whose weighted edges all
    /// stay in their own row (a steep vertical gradient, a sharp texture term), the graph's reach
    /// is 0, and the pass must run on it, not refuse the zero-weight rows above and below.
    #[test]
    fn zero_weight_candidates_do_not_stretch_the_bands() {
        let (level, _, params) = small_problem();
        let (w, h) = (level.grid.width(), level.grid.height());
        let grey = crate::geometry::Image::from_fn(w, h, |_, v| v as f32 / h as f32);
        let graph = Graph::build(&grey, 9, 20, 0.002, 3.0, None);
        assert_eq!(graph.reach(), 0, "every weighted edge lies in its own row");
        let n = level.len();
        let mut grad = Gradient::zeros(n);
        let parts =
            loss_and_gradient(&level, &graph, &level.depth_bar, &level.normal_bar, &[1.0; 6], &params, &mut grad);
        assert!(parts.planar.is_finite() && grad.depth.iter().all(|g| g.is_finite()));
    }

    /// The fused pass (evaluation + each pixel's step) hands every pixel exactly the gradient
    /// that the plain evaluation writes, returns the same loss and ∂L/∂λ, and leaves n̂ and P of
    /// the stepped variables for the next evaluation.
    #[test]
    fn the_fused_step_sees_the_plain_gradient_bit_for_bit() {
        // 2048 pixels (one chunk, whole groups of STEP_GROUP) and 4050 (two chunks, the second
        // ending in a partial group).
        for width in [64, 90] {
            fused_step_matches_the_plain_gradient(problem_of_width(width, RefineParams::default()));
        }
    }

    fn fused_step_matches_the_plain_gradient((mut level, graph, params): (Level, Graph, RefineParams)) {
        let n = level.len();
        let mut rng = SplitMix64::new(11);
        let scale = [1.02f32, 0.98, 1.0, 1.01, 0.99, 1.03];
        // Pixels outside the data terms' masks (every 7th), among the four-pixel lanes.
        for i in (3..n).step_by(7) {
            level.confidence[i] = 0.0;
        }
        let depth: Vec<f32> = (0..n).map(|i| level.depth_bar[i] * (1.0 + 0.05 * rng.gaussian())).collect();
        // A zero normal (‖n‖ clamped to ε) at every 13th pixel, and at every 11th one that the
        // step below turns into zero (n̂ falls back to −S).
        let normal: Vec<Vec3> = (0..n)
            .map(|i| match i {
                _ if i % 13 == 0 => Vec3::ZERO,
                _ if i % 11 == 0 => -0.1 * Vec3::X,
                _ => level.normal_bar[i] + 0.2 * Vec3::new(rng.gaussian(), rng.gaussian(), rng.gaussian()),
            })
            .collect();
        let mut plain = Gradient::zeros(n);
        let parts = loss_and_gradient(&level, &graph, &depth, &normal, &scale, &params, &mut plain);

        let mut fused = Gradient::zeros(n);
        fused.load(&level, &depth, &normal);
        let (mut d, mut nr) = (depth.clone(), normal.clone());
        let mut seen = vec![(0.0f32, Vec3::ZERO); n];
        let step = |x: Vec4, s: &mut (f32, Vec3), g: Vec4| {
            *s = (g.x, Vec3::new(g.y, g.z, g.w));
            Vec4::new(x.x * 1.01, x.y + 0.1, x.z, x.w)
        };
        let fused_parts = loss_and_step(&level, &graph, &mut d, &mut nr, &mut seen, &scale, &params, &mut fused, step);
        assert_eq!(fused_parts, parts);
        assert_eq!(fused.scale, plain.scale);
        for (i, (s, (gd, gn))) in seen.iter().zip(plain.depth.iter().zip(&plain.normal)).enumerate() {
            assert_eq!(s.0.to_bits(), gd.to_bits(), "∂L/∂D[{i}]");
            assert_eq!(s.1.to_array().map(f32::to_bits), gn.to_array().map(f32::to_bits), "∂L/∂n[{i}]");
        }
        // The next evaluation starts from the stepped variables' n̂ and P.
        let mut reloaded = Gradient::zeros(n);
        reloaded.load(&level, &d, &nr);
        for (i, (a, b)) in fused.node.iter().zip(&reloaded.node).enumerate() {
            let bits = |v: Vec3A| v.to_array().map(f32::to_bits);
            assert_eq!((bits(a.nhat), bits(a.point)), (bits(b.nhat), bits(b.point)), "n̂ and P of pixel {i}");
        }
        let next = loss_and_gradient_loaded(&level, &graph, &d, &nr, &scale, &params, &mut fused);
        let fresh = loss_and_gradient_loaded(&level, &graph, &d, &nr, &scale, &params, &mut reloaded);
        assert_eq!(next, fresh);
        assert_ne!(next, parts, "the step changed the variables");
    }

    /// The AVX band loop (two pixels at a time) writes the same bits as the one-pixel loop: every
    /// accumulator and every pixel's planar term, for K a multiple of four and not (a padded last
    /// block), over whole bands and over a band of an odd number of pixels (the last one alone).
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_avx_pair_loop_writes_the_same_bits_as_the_lane_loop() {
        if !std::arch::is_x86_feature_detected!("avx") {
            eprintln!("no AVX on this CPU: the pair loop is never chosen here");
            return;
        }
        let bits = |a: &[Acc]| -> Vec<[u32; 6]> {
            a.iter()
                .map(|a| {
                    let (p, n) = (a.point.to_array().map(f32::to_bits), a.nhat.to_array().map(f32::to_bits));
                    [p[0], p[1], p[2], n[0], n[1], n[2]]
                })
                .collect()
        };
        for (width, k) in [(64, 20), (90, 13), (64, 6)] {
            let (level, graph, params) = problem_of_width(width, RefineParams { neighbours: k, ..Default::default() });
            assert_eq!(graph.k(), k);
            let n = level.len();
            let mut rng = SplitMix64::new(5);
            let depth: Vec<f32> = (0..n).map(|i| level.depth_bar[i] * (1.0 + 0.05 * rng.gaussian())).collect();
            let normal: Vec<Vec3> = (0..n)
                .map(|i| level.normal_bar[i] + 0.2 * Vec3::new(rng.gaussian(), rng.gaussian(), rng.gaussian()))
                .collect();
            let mut grad = Gradient::zeros(n);
            grad.load(&level, &depth, &normal);
            let node = grad.node.clone();
            let run = |kernel| {
                let (mut acc, mut planar) = (vec![Acc::default(); n], vec![0.0f32; n]);
                edge_pass_on(kernel, &graph, width, &node, &mut acc, &mut planar, params.alpha);
                (bits(&acc), planar.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
            };
            let (lanes, pairs) = (run(EdgeKernel::Lanes), run(EdgeKernel::AvxPairs));
            assert!(lanes.0 == pairs.0, "accumulators differ (width {width}, K {k})");
            assert!(lanes.1 == pairs.1, "planar terms differ (width {width}, K {k})");
            assert!(lanes.0.iter().any(|a| a.iter().any(|&x| x != 0)), "the pass wrote something");

            // A band of 7 pixels: three pairs, then the last pixel on its own.
            let band = |avx: bool| {
                let (mut acc, mut planar) = (vec![Acc::default(); n], vec![0.0f32; 7]);
                let b = Band {
                    first: n / 2 + 3,
                    graph: &graph,
                    node: &node,
                    acc: &mut acc,
                    acc_base: 0,
                    alpha: 0.7,
                    width,
                };
                if avx {
                    // SAFETY: AVX checked above.
                    unsafe { b.run_avx(&mut planar) }
                } else {
                    b.run(&mut planar)
                }
                (bits(&acc), planar.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
            };
            assert!(band(false) == band(true), "an odd band differs (width {width}, K {k})");
        }
    }

    #[test]
    fn gradient_matches_central_finite_differences() {
        check_gradient_against_finite_differences(small_problem());
    }

    /// K = 13: the edge pass's last block of four is partial (padded with i at weight 0).
    #[test]
    fn gradient_matches_finite_differences_with_a_partial_last_block() {
        let problem = small_problem_with(RefineParams { neighbours: 13, ..Default::default() });
        assert_eq!(problem.1.k() % 4, 1);
        check_gradient_against_finite_differences(problem);
    }

    fn check_gradient_against_finite_differences((level, graph, params): (Level, Graph, RefineParams)) {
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
