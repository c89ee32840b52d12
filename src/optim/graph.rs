//! The texture-weighted neighbour graph (METHOD.md §2 step 5).
//!
//! For pixel i, candidates j in a window×window box (9×9 **[ref]**), columns wrapping, rows
//! outside the image excluded; w_ij = exp(−‖Q_i − Q_j‖²_F / (2σ_Q²)) · exp(−‖i − j‖² / (2σ_s²))
//! with Q the 3×3 grey patch in [0, 1] (rows clamped at the poles, columns wrapped). The
//! `neighbours` strongest are kept and normalised to sum to 1. Selection and normalisation work
//! in log space, so a pixel whose candidates all differ strongly in texture still gets a
//! well-defined (relative) weighting instead of 0/0.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

use glam::{Vec3, Vec3A, Vec4};

use crate::geometry::Image;

use super::par;

/// Neighbour lists with weights; [`Graph::reverse`] gives the reverse adjacency (which edges
/// point at a pixel) for solvers that gather.
///
/// Only [`Graph::build`] makes one, and the fields are read through accessors, so that
/// [`Graph::reach`] is always the builder's measured one: the CPU edge pass sizes its bands by it
/// and checks each band's neighbours against it once. Every stored neighbour other than the
/// pixel itself has a non-zero weight, so the reach covers all of them.
#[derive(Clone, Debug)]
pub struct Graph {
    /// Neighbours per pixel (K).
    k: usize,
    /// `nbr[i*K + s]`: the s-th neighbour of pixel i (i itself with weight 0 as padding, also in
    /// place of a candidate whose weight underflowed to 0).
    nbr: Vec<u32>,
    /// `weight[i*K + s]`, summing to 1 over s for each i.
    weight: Vec<f32>,
    /// The largest row distance between a pixel and a stored neighbour (at most window/2).
    reach: usize,
    /// [`Graph::measured_reach`] once measured: (the width it was measured for, the reach).
    measured: OnceLock<(usize, usize)>,
}

/// The reverse adjacency of a [`Graph`].
#[derive(Clone, Debug)]
pub struct Reverse {
    /// CSR offsets into `edge` per pixel (N + 1 entries).
    pub offset: Vec<u32>,
    /// Edge ids e = i*K + s with `nbr[e]` = the pixel, grouped by pixel, ascending.
    pub edge: Vec<u32>,
}

/// Grey level of linear RGB in [0, 1].
pub fn grey(rgb: &Image<[f32; 3]>) -> Image<f32> {
    Image::from_fn_par(rgb.width, rgb.height, |x, y| {
        let c = rgb.at(x, y);
        0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2]
    })
}

/// Geometry that the edge weights may also respect: the aligned input depth and normals.
#[derive(Clone, Copy, Debug)]
pub struct GeometryGuide<'a> {
    /// λ·D̄ per pixel (radial metres).
    pub depth_m: &'a [f32],
    /// n̄ per pixel.
    pub normals: &'a [Vec3],
    /// S per pixel.
    pub dirs: &'a [Vec3],
    /// σ_g of the relative point-to-plane distance n̄_i·(P_i − P_j)/D_i.
    pub sigma_rel: f32,
}

impl Graph {
    /// Builds the graph on an ERP grey image. With a [`GeometryGuide`], each weight is also
    /// multiplied by exp(−(n̄_i·(P_i − P_j)/D_i)² / (2σ_g²)): neighbours off pixel i's plane
    /// (across a depth edge) are not chosen, whatever their texture.
    pub fn build(
        grey: &Image<f32>,
        window: usize,
        neighbours: usize,
        sigma_texture: f32,
        sigma_spatial: f32,
        geometry: Option<GeometryGuide<'_>>,
    ) -> Self {
        let (w, h) = (grey.width, grey.height);
        let n = w * h;
        let r = (window / 2) as i64;
        let k = neighbours;
        // Offsets stay within one width, so a compare beats rem_euclid (a division) in the hot loop.
        let col = |u: i64| {
            let w = w as i64;
            (if u < 0 {
                u + w
            } else if u >= w {
                u - w
            } else {
                u
            }) as usize
        };
        let row = |v: i64| v.clamp(0, h as i64 - 1) as usize;
        // The 3×3 patches as nine planes (value t of every pixel's patch), so that four
        // neighbouring candidates' values load as one lane vector.
        let planes: [Vec<f32>; 9] = std::array::from_fn(|t| {
            let (a, b) = (t as i64 % 3 - 1, t as i64 / 3 - 1);
            par::map_range(n, |i| *grey.at(col((i % w) as i64 + a), row((i / w) as i64 + b)))
        });
        let patch_at = |i: usize| Patch::new(std::array::from_fn(|t| planes[t][i]));
        let inv_2q = 1.0 / (2.0 * sigma_texture * sigma_texture);
        let inv_2s = 1.0 / (2.0 * sigma_spatial * sigma_spatial);
        // The window's offsets centre out (nearest first): the strongest candidates tend to come
        // first, so the running selection below replaces few of them (the set it keeps does not
        // depend on the order).
        let mut offsets: Vec<(i64, i64)> =
            (-r..=r).flat_map(|dy| (-r..=r).map(move |dx| (dy, dx))).filter(|&(dy, dx)| dx != 0 || dy != 0).collect();
        offsets.sort_by_key(|&(dy, dx)| (dx * dx + dy * dy, dy, dx));
        // Each offset's place in the window read row by row, and the index distance of each
        // place: where columns do not wrap, that order is the candidates' index order.
        let place_of: Vec<u32> = offsets.iter().map(|&(dy, dx)| ((dy + r) * window as i64 + dx + r) as u32).collect();
        let delta_of_place: Vec<i64> =
            (0..(window * window) as i64).map(|p| (p / window as i64 - r) * w as i64 + p % window as i64 - r).collect();
        let guide = geometry.map(|g| {
            let points: [Vec<f32>; 3] = std::array::from_fn(|c| par::map_range(n, |i| (g.dirs[i] * g.depth_m[i])[c]));
            (g, points, 2.0 * g.sigma_rel * g.sigma_rel)
        });
        // The spatial term per place.
        let spatial_of_place: Vec<f32> = (0..(window * window) as i64)
            .map(|p| {
                let (dy, dx) = (p / window as i64 - r, p % window as i64 - r);
                (dx * dx + dy * dy) as f32 * inv_2s
            })
            .collect();
        let mut nbr = vec![0u32; n * k];
        let mut weight = vec![0f32; n * k];
        let reach = AtomicUsize::new(0);
        // Each pixel's K slots are filled independently: chunk both arrays by pixel rows.
        let rows_per_chunk = 8usize;
        par::for_each_chunk_pair_mut(&mut nbr, &mut weight, rows_per_chunk * w * k, 1, |chunk_id, nbrs, weights| {
            // A candidate as one integer: its log-weight's order (descending) above its index, so
            // that selection compares integers, and equal weights go to the lower index.
            let mut cand: Vec<u64> = Vec::with_capacity(window * window);
            let mut top: Vec<u64> = Vec::with_capacity(k);
            let mut in_order: Vec<u64> = Vec::with_capacity(k);
            let mut key_at: Vec<u32> = vec![0; window * window];
            let mut chosen: Vec<u64> = vec![0; (window * window).div_ceil(64)];
            let mut exps: Vec<f32> = Vec::with_capacity(k);
            let mut chunk_reach = 0usize;
            for (local, (nbr_slots, weight_slots)) in nbrs.chunks_mut(k).zip(weights.chunks_mut(k)).enumerate() {
                let i = chunk_id * rows_per_chunk * w + local;
                let (u, v) = ((i % w) as i64, (i / w) as i64);
                let patch_i = patch_at(i);
                // The guide's n̄_i·(P_i − P_j)/D_i as (n̄_i·P_i − n̄_i·P_j)·(1/D_i).
                let point_at = |points: &[Vec<f32>; 3], j: usize| Vec3A::new(points[0][j], points[1][j], points[2][j]);
                let plane_i = guide.as_ref().map(|(g, points, two_sigma2)| {
                    let n = Vec3A::from(g.normals[i]);
                    (n, n.dot(point_at(points, i)), 1.0 / g.depth_m[i], 1.0 / two_sigma2, points)
                });
                cand.clear();
                // Away from the top and bottom rows and the wrapping columns each window row lies
                // contiguous in memory (four candidates load as lanes); elsewhere rows are
                // checked and columns wrap, one candidate at a time.
                let interior = v >= r && v < h as i64 - r && u >= r && u < w as i64 - r;
                // Columns that do not wrap: a candidate's place in the window orders it as its
                // index does, so the place stands in for the index in the key (the same ties,
                // broken the same way), and the chosen places read in window order are the
                // neighbours in index order, without a sort.
                let by_place = u >= r && u < w as i64 - r;
                // One candidate's key (the same arithmetic as the lanes below).
                let key_of = |j: usize, spatial: f32| {
                    let d2 = patch_i.distance2(&patch_at(j));
                    let mut log_w = -d2 * inv_2q - spatial;
                    if let Some((n, np_i, inv_d, inv_two_sigma2, points)) = &plane_i {
                        let rel = (np_i - n.dot(point_at(points, j))) * inv_d;
                        log_w -= rel * rel * inv_two_sigma2;
                    }
                    descending_key(log_w)
                };
                if interior {
                    // Every window row from its first pixel, four columns at a time as lanes
                    // (each lane the scalar arithmetic of `key_of`, in its order: the squared
                    // distance as Patch::distance2 sums it), the last columns one by one; the
                    // keys by place, then listed centre out for the selection.
                    let q: [Vec4; 9] = std::array::from_fn(|t| Vec4::splat(planes[t][i]));
                    let guide_lanes = plane_i.as_ref().map(|(nv, np_i, inv_d, inv_two_sigma2, points)| {
                        let splat = Vec4::splat;
                        (
                            [splat(nv.x), splat(nv.y), splat(nv.z)],
                            splat(*np_i),
                            splat(*inv_d),
                            splat(*inv_two_sigma2),
                            points,
                        )
                    });
                    let (inv_2q4, side) = (Vec4::splat(inv_2q), window);
                    for dy in 0..side {
                        let row_start = i + dy * w - r as usize * (w + 1);
                        let mut dx = 0;
                        while dx + 4 <= side {
                            let (j, place) = (row_start + dx, dy * side + dx);
                            let at = |plane: &[f32]| Vec4::from_slice(&plane[j..j + 4]);
                            let s: [Vec4; 4] = std::array::from_fn(|t| {
                                let (a, b) = (q[t] - at(&planes[t]), q[4 + t] - at(&planes[4 + t]));
                                a * a + b * b
                            });
                            let c = q[8] - at(&planes[8]);
                            let d2 = ((s[0] + s[1]) + (s[2] + s[3])) + c * c;
                            let mut log_w = -d2 * inv_2q4 - Vec4::from_slice(&spatial_of_place[place..place + 4]);
                            if let Some(([nx, ny, nz], np_i, inv_d, inv_two_sigma2, points)) = &guide_lanes {
                                let dot = *nx * at(&points[0]) + *ny * at(&points[1]) + *nz * at(&points[2]);
                                let rel = (*np_i - dot) * *inv_d;
                                log_w -= rel * rel * *inv_two_sigma2;
                            }
                            for (key, lw) in key_at[place..place + 4].iter_mut().zip(log_w.to_array()) {
                                *key = descending_key(lw);
                            }
                            dx += 4;
                        }
                        for dx in dx..side {
                            let place = dy * side + dx;
                            key_at[place] = key_of(row_start + dx, spatial_of_place[place]);
                        }
                    }
                    cand.extend(place_of.iter().map(|&place| ((key_at[place as usize] as u64) << 32) | place as u64));
                } else {
                    for (&(dy, dx), &place) in offsets.iter().zip(&place_of) {
                        let vv = v + dy;
                        if vv < 0 || vv >= h as i64 {
                            continue;
                        }
                        let j = vv as usize * w + col(u + dx);
                        let key = key_of(j, spatial_of_place[place as usize]);
                        if by_place {
                            key_at[place as usize] = key;
                            cand.push(((key as u64) << 32) | place as u64);
                        } else {
                            cand.push(((key as u64) << 32) | j as u64);
                        }
                    }
                }
                smallest_keys(&cand, k, &mut top);
                // Deterministic order (by index) whatever the selection did.
                let best: &[u64] = if by_place {
                    for &c in &top {
                        let p = c as u32 as usize;
                        chosen[p / 64] |= 1 << (p % 64);
                    }
                    in_order.clear();
                    for (word, bits) in chosen.iter_mut().enumerate() {
                        while *bits != 0 {
                            let p = word * 64 + bits.trailing_zeros() as usize;
                            *bits &= *bits - 1;
                            let j = (i as i64 + delta_of_place[p]) as u64;
                            in_order.push(((key_at[p] as u64) << 32) | j);
                        }
                    }
                    &in_order
                } else {
                    top.sort_unstable_by_key(|c| *c as u32);
                    &top
                };
                let log_w = |c: u64| log_weight_of_key((c >> 32) as u32);
                let max = best.iter().map(|&c| log_w(c)).fold(f32::NEG_INFINITY, f32::max);
                exps.clear();
                exps.extend(best.iter().map(|&c| (log_w(c) - max).exp()));
                let sum: f32 = exps.iter().sum();
                // The stored neighbours' smallest and largest index: rows grow with the index,
                // so the farthest row is one of theirs (two divisions a pixel instead of K).
                let (mut j_lo, mut j_hi) = (u32::MAX, 0u32);
                for (s, (nb, wt)) in nbr_slots.iter_mut().zip(weight_slots.iter_mut()).enumerate() {
                    (*nb, *wt) = match (best.get(s), exps.get(s).map(|&ev| ev / sum)) {
                        // A selected candidate whose weight underflows to 0 is no edge: it is
                        // stored as padding (i itself), so that every stored neighbour lies
                        // within the reach that the edge pass sizes its bands by.
                        (Some(&c), Some(weight)) if weight > 0.0 => {
                            let j = c as u32;
                            (j_lo, j_hi) = (j_lo.min(j), j_hi.max(j));
                            (j, weight)
                        }
                        _ => (i as u32, 0.0),
                    };
                }
                if j_lo <= j_hi {
                    let row_of = |j: u32| j as usize / w;
                    chunk_reach =
                        chunk_reach.max(row_of(j_lo).abs_diff(v as usize)).max(row_of(j_hi).abs_diff(v as usize));
                }
            }
            reach.fetch_max(chunk_reach, Ordering::Relaxed);
        });
        Self { k, nbr, weight, reach: reach.into_inner(), measured: OnceLock::new() }
    }

    /// Neighbours per pixel (K).
    pub fn k(&self) -> usize {
        self.k
    }

    /// All neighbour lists: `neighbours()[i*K + s]` is the s-th neighbour of pixel i (i itself,
    /// at weight 0, pads a pixel with fewer candidates than K).
    pub fn neighbours(&self) -> &[u32] {
        &self.nbr
    }

    /// All weights, `weights()[i*K + s]` that of `neighbours()[i*K + s]`; they sum to 1 over s.
    pub fn weights(&self) -> &[f32] {
        &self.weight
    }

    /// The largest row distance between a pixel and any stored neighbour (at most window/2; the
    /// padding is the pixel itself): how far the CPU's edge pass may write from the rows it
    /// works on.
    pub fn reach(&self) -> usize {
        self.reach
    }

    /// The largest row distance between a pixel and any of its stored neighbours on an image
    /// `width` pixels wide, read from the neighbour lists themselves (not the builder's
    /// [`Graph::reach`]); `usize::MAX` when a neighbour is no pixel of the image or `width`
    /// does not divide the pixel count. One pass over the lists the first time, then kept, so
    /// that the CPU edge pass can check its bands against it on every evaluation without
    /// reading the lists again.
    pub fn measured_reach(&self, width: usize) -> usize {
        let &(measured_for, reach) = self.measured.get_or_init(|| (width, self.measure_reach(width)));
        if measured_for == width {
            reach
        } else {
            self.measure_reach(width)
        }
    }

    fn measure_reach(&self, width: usize) -> usize {
        let n = self.len();
        if width == 0 || n % width != 0 {
            return usize::MAX;
        }
        let row_len = width * self.k;
        // Indices grow with the row, so a row's farthest neighbour row is that of its smallest
        // or its largest neighbour index.
        let per_row = par::map_range(n / width, |v| {
            let row = &self.nbr[v * row_len..(v + 1) * row_len];
            let lo = row.iter().copied().fold(u32::MAX, u32::min) as usize;
            let hi = row.iter().copied().fold(0, u32::max) as usize;
            if row.is_empty() {
                0
            } else if hi >= n {
                usize::MAX
            } else {
                (v - (lo / width).min(v)).max(hi / width - (hi / width).min(v))
            }
        });
        per_row.into_iter().max().unwrap_or(0)
    }

    /// Test support: points edge `e` at pixel `j` unchecked, breaking the reach invariant on
    /// purpose (the edge pass must refuse such a graph rather than read outside its band).
    #[cfg(test)]
    pub(crate) fn point_edge_unchecked(&mut self, e: usize, j: u32) {
        self.nbr[e] = j;
        self.measured = OnceLock::new();
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.nbr.len() / self.k.max(1)
    }

    /// The reverse adjacency: incoming edges per pixel, in CSR form (zero-weight padding edges
    /// left out). The CPU solver scatters and does not need it; the GPU kernels gather with it.
    pub fn reverse(&self) -> Reverse {
        let (offset, edge) = reverse(&self.nbr, &self.weight, self.len());
        Reverse { offset, edge }
    }

    /// True for a graph of no pixels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A pixel's 3×3 grey patch as two lane vectors and the ninth value, so that the squared
/// Frobenius distance of two patches takes a few vector operations.
#[derive(Clone, Copy, Debug)]
struct Patch {
    first: Vec4,
    second: Vec4,
    last: f32,
}

impl Patch {
    fn new(q: [f32; 9]) -> Self {
        Self { first: Vec4::new(q[0], q[1], q[2], q[3]), second: Vec4::new(q[4], q[5], q[6], q[7]), last: q[8] }
    }

    /// ‖Q_i − Q_j‖²_F.
    #[inline(always)]
    fn distance2(&self, other: &Patch) -> f32 {
        let (a, b, c) = (self.first - other.first, self.second - other.second, self.last - other.last);
        (a * a + b * b).element_sum() + c * c
    }
}

/// The `keep` smallest of `cand` into `top`, in ascending order: the first `keep` sorted, then
/// one pass that inserts a candidate only when it beats the list's last. The same set as
/// `select_nth_unstable(keep − 1)` on `cand`; for 80 candidates and K = 20, about 1,400
/// instructions a pixel instead of 2,400 (callgrind, `solver_passes` 512×256).
fn smallest_keys(cand: &[u64], keep: usize, top: &mut Vec<u64>) {
    let keep = keep.min(cand.len());
    top.clear();
    top.extend_from_slice(&cand[..keep]);
    top.sort_unstable();
    let Some(mut last) = top.last().copied() else { return };
    let kept = &mut top[..];
    for &c in &cand[keep..] {
        if c < last {
            let mut p = keep - 1;
            while p > 0 && kept[p - 1] > c {
                kept[p] = kept[p - 1];
                p -= 1;
            }
            kept[p] = c;
            last = kept[keep - 1];
        }
    }
}

/// A u32 whose ascending order is `x`'s descending order (total order of f32, as
/// `f32::total_cmp`), so that the strongest candidates sort first.
fn descending_key(x: f32) -> u32 {
    let b = x.to_bits();
    let ascending = if b >> 31 == 1 { !b } else { b | 0x8000_0000 };
    !ascending
}

/// The inverse of [`descending_key`].
fn log_weight_of_key(key: u32) -> f32 {
    let ascending = !key;
    f32::from_bits(if ascending >> 31 == 1 { ascending & 0x7fff_ffff } else { !ascending })
}

/// Incoming edges per pixel (zero-weight padding edges are left out).
fn reverse(nbr: &[u32], weight: &[f32], n: usize) -> (Vec<u32>, Vec<u32>) {
    let mut count = vec![0u32; n + 1];
    for (e, &j) in nbr.iter().enumerate() {
        if weight[e] > 0.0 {
            count[j as usize + 1] += 1;
        }
    }
    for i in 0..n {
        count[i + 1] += count[i];
    }
    let mut fill = count.clone();
    let mut rev = vec![0u32; count[n] as usize];
    for (e, &j) in nbr.iter().enumerate() {
        if weight[e] > 0.0 {
            let slot = &mut fill[j as usize];
            rev[*slot as usize] = e as u32;
            *slot += 1;
        }
    }
    (count, rev)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one_and_respect_texture_edges() {
        // Left half dark, right half bright: neighbours of a pixel next to the edge stay on its side.
        let img = Image::from_fn(64, 32, |u, _| if (16..48).contains(&u) { 0.9 } else { 0.1 });
        let g = Graph::build(&img, 9, 20, 0.07, 3.0, None);
        for i in 0..g.len() {
            let s: f32 = g.weight[i * 20..(i + 1) * 20].iter().sum();
            assert!((s - 1.0).abs() < 1e-5, "pixel {i}: {s}");
        }
        let i = 10 * 64 + 18; // two pixels inside the bright band
        let across: f32 =
            (0..20).filter(|&s| (g.nbr[i * 20 + s] as usize % 64) < 16).map(|s| g.weight[i * 20 + s]).sum();
        assert!(across < 1e-6, "weight across the texture edge {across}");
    }

    #[test]
    fn columns_wrap_and_rows_do_not() {
        let img = Image::filled(32, 16, 0.5);
        let g = Graph::build(&img, 9, 20, 0.07, 3.0, None);
        let i = 5 * 32; // u = 0
        let wrapped = (0..20).any(|s| g.nbr[i * 20 + s] as usize % 32 >= 28);
        assert!(wrapped, "u = 0 has neighbours at u = W − 1 …");
        let top = 3; // v = 0
        assert!((0..20).all(|s| g.nbr[top * 20 + s] as usize / 32 <= 4));
        // Reverse adjacency lists every weighted edge exactly once.
        let total: usize = g.weight.iter().filter(|&&w| w > 0.0).count();
        let rev = g.reverse();
        assert_eq!(rev.edge.len(), total);
        assert!((1..=4).contains(&g.reach), "reach {}", g.reach);
        for p in 0..g.len() {
            for &e in &rev.edge[rev.offset[p] as usize..rev.offset[p + 1] as usize] {
                assert_eq!(g.nbr[e as usize] as usize, p);
            }
        }
    }

    /// Every stored neighbour other than the pixel itself has a weight and lies within the
    /// reach, also where candidates' weights underflow (here every row differs sharply from the
    /// next, so only the pixel's own row keeps any weight).
    #[test]
    fn stored_neighbours_are_weighted_and_within_reach() {
        for (sigma_texture, want_reach) in [(0.002f32, Some(0usize)), (0.07, None)] {
            let img = Image::from_fn(48, 24, |u, v| v as f32 / 24.0 + 0.01 * (u % 3) as f32);
            let g = Graph::build(&img, 9, 20, sigma_texture, 3.0, None);
            if let Some(r) = want_reach {
                assert_eq!(g.reach(), r);
            }
            for (e, (&j, &wt)) in g.neighbours().iter().zip(g.weights()).enumerate() {
                let i = e / g.k();
                if j as usize != i {
                    assert!(wt > 0.0, "edge {e}: stored at weight 0");
                    assert!((j as usize / 48).abs_diff(i / 48) <= g.reach(), "edge {e} beyond the reach");
                }
            }
        }
    }

    /// The reach that the edge pass checks its bands against is read from the lists: the
    /// builder's on a built graph, larger after an edge is pointed far away, and refused (MAX)
    /// for a width that does not fit the image or a neighbour that is no pixel of it.
    #[test]
    fn measured_reach_reads_the_lists() {
        for (sigma_texture, width) in [(0.002f32, 48usize), (0.07, 48), (0.07, 20)] {
            let img = Image::from_fn(width, width / 2, |u, v| v as f32 / 24.0 + 0.01 * (u % 3) as f32);
            let mut g = Graph::build(&img, 9, 20, sigma_texture, 3.0, None);
            assert_eq!(g.measured_reach(width), g.reach(), "width {width}, σ {sigma_texture}");
            // Kept: the same answer again, and another width measured without replacing it.
            assert_eq!(g.measured_reach(width), g.reach());
            assert_eq!(g.measured_reach(width + 1), usize::MAX, "a width that does not divide the pixels");
            assert_eq!(g.measured_reach(width), g.reach());
            let n = g.len();
            // Pixel 1 (top row) at the last pixel (bottom row): the whole height away.
            g.point_edge_unchecked(g.k(), (n - 1) as u32);
            assert_eq!(g.measured_reach(width), width / 2 - 1);
            g.point_edge_unchecked(g.k(), n as u32);
            assert_eq!(g.measured_reach(width), usize::MAX, "a neighbour past the last pixel");
        }
    }

    /// The builder against a plain one: every candidate of the window, sorted by weight (ties to
    /// the lower index), the K first, then sorted by index. The same neighbours and the same
    /// weights bit for bit, on images narrower than the window (columns wrapping onto each
    /// other), at the poles, and for every window size up to the largest allowed.
    #[test]
    fn graph_matches_a_plain_full_sort_selection() {
        let cases = [(64, 32, 9, 20), (40, 20, 3, 5), (12, 6, 9, 20), (70, 35, 31, 20), (6, 3, 5, 7)];
        for ((w, h, window, k), guided) in cases.into_iter().flat_map(|c| [(c, false), (c, true)]) {
            let img =
                Image::from_fn(w, h, |u, v| ((u * 7 + v * 13) % 5) as f32 * 0.05 + if u > w / 2 { 0.3 } else { 0.0 });
            let (sigma_q, sigma_s, sigma_rel) = (0.07f32, 3.0f32, 0.02f32);
            // A guide whose depth steps and whose normals vary, so that its term matters.
            let depth: Vec<f32> =
                (0..w * h).map(|i| 2.0 + if i % w > w / 3 { 0.5 } else { 0.0 } + 0.01 * (i % 7) as f32).collect();
            let dirs: Vec<Vec3> = (0..w * h).map(|i| Vec3::new(1.0, 0.1 * (i % 5) as f32, 0.2).normalize()).collect();
            let normals: Vec<Vec3> =
                (0..w * h).map(|i| Vec3::new(-1.0, 0.05 * (i % 3) as f32, 0.1).normalize()).collect();
            let guide = guided.then_some(GeometryGuide { depth_m: &depth, normals: &normals, dirs: &dirs, sigma_rel });
            let g = Graph::build(&img, window, k, sigma_q, sigma_s, guide);
            let r = (window / 2) as i64;
            let patch = |u: i64, v: i64| {
                let mut q = [0.0; 9];
                for (t, item) in q.iter_mut().enumerate() {
                    let (a, b) = (t as i64 % 3 - 1, t as i64 / 3 - 1);
                    *item = *img.at((u + a).rem_euclid(w as i64) as usize, (v + b).clamp(0, h as i64 - 1) as usize);
                }
                Patch::new(q)
            };
            let (inv_2q, inv_2s) = (1.0 / (2.0 * sigma_q * sigma_q), 1.0 / (2.0 * sigma_s * sigma_s));
            for i in 0..w * h {
                let (u, v) = ((i % w) as i64, (i / w) as i64);
                let mut cand = Vec::new();
                for dy in -r..=r {
                    for dx in -r..=r {
                        let vv = v + dy;
                        if (dx == 0 && dy == 0) || vv < 0 || vv >= h as i64 {
                            continue;
                        }
                        let uu = u + dx;
                        let j = vv as usize * w
                            + (if uu < 0 {
                                uu + w as i64
                            } else if uu >= w as i64 {
                                uu - w as i64
                            } else {
                                uu
                            }) as usize;
                        let mut log_w =
                            -patch(u, v).distance2(&patch(uu, vv)) * inv_2q - (dx * dx + dy * dy) as f32 * inv_2s;
                        if guided {
                            let (n, point) = (Vec3A::from(normals[i]), |p: usize| Vec3A::from(dirs[p] * depth[p]));
                            let rel = (n.dot(point(i)) - n.dot(point(j))) * (1.0 / depth[i]);
                            log_w -= rel * rel * (1.0 / (2.0 * sigma_rel * sigma_rel));
                        }
                        cand.push((descending_key(log_w), j));
                    }
                }
                cand.sort_unstable();
                cand.truncate(k);
                cand.sort_unstable_by_key(|c| c.1);
                let max = cand.iter().map(|c| log_weight_of_key(c.0)).fold(f32::NEG_INFINITY, f32::max);
                let exps: Vec<f32> = cand.iter().map(|c| (log_weight_of_key(c.0) - max).exp()).collect();
                let sum: f32 = exps.iter().sum();
                for s in 0..k {
                    let (want_j, want_w) = match (cand.get(s), exps.get(s).map(|e| e / sum)) {
                        (Some(c), Some(wt)) if wt > 0.0 => (c.1 as u32, wt),
                        _ => (i as u32, 0.0),
                    };
                    let e = i * k + s;
                    assert_eq!(
                        (g.nbr[e], g.weight[e].to_bits()),
                        (want_j, want_w.to_bits()),
                        "{w}×{h} window {window} guided {guided}: pixel {i} slot {s}"
                    );
                }
            }
        }
    }

    /// The running selection keeps exactly the set that a full selection keeps.
    #[test]
    fn smallest_keys_match_a_full_selection() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut top = Vec::new();
        for len in [0usize, 1, 5, 19, 20, 21, 48, 80] {
            for keep in [0usize, 1, 3, 20, 80] {
                // Few distinct high halves, as candidates of equal weight have.
                let cand: Vec<u64> = (0..len).map(|j| ((next() % 7) << 32) | j as u64).collect();
                smallest_keys(&cand, keep, &mut top);
                let mut want = cand.clone();
                want.sort_unstable();
                want.truncate(keep);
                assert_eq!(top, want, "len {len}, keep {keep}");
            }
        }
    }

    #[test]
    fn candidate_keys_order_weights_descending_and_round_trip() {
        let xs = [f32::NEG_INFINITY, -1e30, -3.5, -1.0, -1e-30, -0.0, 0.0, 1e-30, 0.25, 7.0, 1e30, f32::INFINITY];
        for w in xs.windows(2) {
            assert!(descending_key(w[0]) > descending_key(w[1]) || w[0] == w[1], "{} vs {}", w[0], w[1]);
        }
        for &x in &xs {
            assert_eq!(log_weight_of_key(descending_key(x)).to_bits(), x.to_bits());
        }
        // Equal weights: the lower index is chosen first (the packed key's low half).
        let a = ((descending_key(-2.0) as u64) << 32) | 7;
        let b = ((descending_key(-2.0) as u64) << 32) | 3;
        assert!(b < a);
    }
}
