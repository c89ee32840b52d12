//! The edge guard for faces without model normals (issue 12).
//!
//! Without model normals the optimisation has no information that the depth does not already
//! carry: what it can do is remove noise and the steps where faces meet (its coarse-to-fine
//! levels and planarity smooth the depth). Measured on synthetic rooms (`cargo bench --bench
//! refine`, depth-only faces), on faces whose depth edges are already soft (the `smooth` model)
//! that smoothing turns the edges into flying pixels: so at a depth edge *inside* a face the
//! data is kept, D = λ·D̄. An edge is where the 3×3 median of λ·D̄ (within the face: the median
//! keeps the pixel noise from reading as edges) spans more than max([`EDGE_MIN_REL`],
//! [`EDGE_NOISE_MULTIPLE`]·σ̂) over the 5×5 window of the same face, σ̂ the robust pixel noise
//! ([`super::prepare::noise_level_rel`]). Windows never cross a face boundary, so the steps at
//! the seams, which the optimisation is there to remove, are never kept.
//!
//! (Cutting every change beyond 3σ̂ as well, tried first, changed no benchmark figure by more
//! than 0.05 F and, on a real panorama with FastDepth, whose output is smooth, put the seam steps
//! back: the median seam jump rose from 0.076 to 0.086.)
//!
//! With model normals the guard is off: normals are independent evidence, and the solver's
//! changes follow them. Both backends run it on the host on what they read back, so it cannot
//! split them.

use super::linalg::median;
use super::par;
use super::prepare::Level;

/// Smallest relative depth span (3×3 medians over 5×5) that counts as a depth edge.
pub const EDGE_MIN_REL: f32 = 0.05;
/// The same span, in units of the noise level, for noisy faces.
pub const EDGE_NOISE_MULTIPLE: f32 = 6.0;
/// Radius of the edge window (5×5).
const EDGE_RADIUS: i64 = 2;

/// Per pixel of a w×h ERP map (columns wrap): whether it sits on a depth edge of `depth`.
pub fn depth_edges(
    depth: &[f32],
    valid: &[bool],
    face: &[u8],
    width: usize,
    height: usize,
    noise_rel: f32,
) -> Vec<bool> {
    let at = |u: i64, v: i64| v as usize * width + u.rem_euclid(width as i64) as usize;
    // Both passes per pixel, in parallel.
    let filtered: Vec<f32> = par::map_range(depth.len(), |i| {
        let (u, v) = ((i % width) as i64, (i / width) as i64);
        let (mut window, mut len) = ([0f32; 9], 0);
        for vv in (v - 1).max(0)..=(v + 1).min(height as i64 - 1) {
            for uu in u - 1..=u + 1 {
                let j = at(uu, vv);
                if valid[j] && face[j] == face[i] {
                    window[len] = depth[j];
                    len += 1;
                }
            }
        }
        if len == 0 {
            depth[i]
        } else {
            median(&mut window[..len], f32::total_cmp)
        }
    });
    let limit = EDGE_MIN_REL.max(EDGE_NOISE_MULTIPLE * noise_rel);
    par::map_range(depth.len(), |i| {
        let (u, v) = ((i % width) as i64, (i / width) as i64);
        let (mut lo, mut hi) = (filtered[i], filtered[i]);
        for vv in (v - EDGE_RADIUS).max(0)..=(v + EDGE_RADIUS).min(height as i64 - 1) {
            for uu in u - EDGE_RADIUS..=u + EDGE_RADIUS {
                let j = at(uu, vv);
                if valid[j] && face[j] == face[i] {
                    lo = lo.min(filtered[j]);
                    hi = hi.max(filtered[j]);
                }
            }
        }
        lo > 0.0 && (hi - lo) / lo > limit
    })
}

/// Applies the guard to the finest level's depth in place; a no-op for a level with model
/// normals (`noise_rel` is `None`). Returns the number of pixels whose change was cut.
pub fn guard_depth(depth_m: &mut [f32], level: &Level, scales: &[f32; 6]) -> usize {
    let Some(noise) = level.noise_rel else {
        return 0;
    };
    let (w, h) = (level.grid.width(), level.grid.height());
    let aligned: Vec<f32> = (0..level.len()).map(|i| scales[level.face[i] as usize] * level.depth_bar[i]).collect();
    let edges = depth_edges(&aligned, &level.valid, &level.face, w, h, noise);
    let mut cut = 0;
    for (i, d) in depth_m.iter_mut().enumerate() {
        let init = aligned[i];
        if !(level.valid[i] && init > 0.0 && d.is_finite()) {
            continue;
        }
        if edges[i] && *d != init {
            cut += 1;
            *d = init;
        }
    }
    cut
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_is_an_edge_and_noise_is_not() {
        let (w, h) = (64, 32);
        let valid = vec![true; w * h];
        // Independent 3 % noise on a 2 m wall, a 1 m box in front of columns 20..30.
        let mut seed = 7u64;
        let mut noise = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 33) as f32 / (1u64 << 31) as f32 - 0.5) * 2.0 * 0.03 * 3f32.sqrt()
        };
        let depth: Vec<f32> =
            (0..w * h).map(|i| if (20..30).contains(&(i % w)) { 1.0 } else { 2.0 } * (1.0 + noise())).collect();
        let edges = depth_edges(&depth, &valid, &vec![0u8; w * h], w, h, 0.03);
        for v in 2..h - 2 {
            assert!(edges[v * w + 19] && edges[v * w + 20] && edges[v * w + 30], "row {v}: the box's sides");
            assert!(!edges[v * w + 10] && !edges[v * w + 25] && !edges[v * w + 45], "row {v}: flat wall and box");
        }
    }
}
