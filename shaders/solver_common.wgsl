// Shared declarations of the GPU solver kernels (src/gpu/solver.rs prepends this file to each
// kernel). The #[repr(C)] Pod structs in src/gpu/layout.rs mirror these structs, and every
// constant below has its Rust twin in layout::WGSL_CONSTANTS: a native test checks sizes, field
// offsets and values against naga's reading of this file.
//
// Conventions: one invocation per ERP pixel i = v·W + u of the level (row-major, row 0 at the
// top), workgroups of 256 along x. Directions S are unit rays in the world frame of
// src/geometry (x right, y up, z forward); depth is radial metres; P = D·S.
// vars[i]  = (n.x, n.y, n.z, D): the optimisation variables (n unnormalised).
// geo[2i]  = (n̂, ‖n‖), geo[2i+1] = (P, D): derived once per iteration by solver_geometry.
// grads[i] = (∂L/∂n, ∂L/∂D) (solver_plane_terms writes the pixel's own terms there first).
// state    = [λ_0..λ_5, gauge ln-mean, _, m_0..m_5, v_0..v_5, iteration]: λ lives on the GPU.

struct LevelParams {
    n: u32,
    k: u32,
    width: u32,
    height: u32,
    alpha: f32,
    planar_scale: f32,   // w_p / N
    data_scale: f32,     // 1 / Σm
    w_depth: f32,
    w_normal: f32,
    w_planar: f32,
    min_depth: f32,
    max_depth: f32,
    beta1: f32,
    beta2: f32,
    adam_eps: f32,
    inv_n: f32,
    coarse_width: u32,   // the previous level (solver_upsample only)
    coarse_height: u32,
    groups: u32,         // workgroups of a per-pixel dispatch (= partial sums to reduce)
    upsample_correction: u32, // 1: solver_upsample carries the coarse correction (depth-only faces)
}

struct Step {
    lr_depth: f32,
    lr_normal: f32,
    lr_scale: f32,
    c1: f32,             // 1 − β1^t
    c2: f32,             // 1 − β2^t
    update: u32,         // 0 for the last evaluation of a level (loss only)
    _pad0: u32,
    _pad1: u32,
}

struct PixelStatic {
    dir: vec3<f32>,
    depth_bar: f32,
    normal_bar: vec3<f32>,
    confidence: f32,
    face: u32,
    rev_start: u32,      // edges pointing at this pixel: rev_edge[rev_start..rev_end]
    rev_end: u32,
    _pad: u32,
}

const WG: u32 = 256u;
const S_SCALE: u32 = 0u;
const S_GAUGE: u32 = 6u;
const S_M: u32 = 8u;
const S_V: u32 = 14u;
const S_ITER: u32 = 20u;
const PARTIALS: u32 = 9u;  // per workgroup, slots P_*: planar, |r|·m, |Δn|₁·m, ∂/∂λ_0..5 (unscaled)
const P_PLANAR: u32 = 0u;
const P_DEPTH: u32 = 1u;
const P_NORMAL: u32 = 2u;
const P_SCALE: u32 = 3u;
const EPS_PLANE: f32 = 1e-12;
const EPS_NORMAL: f32 = 1e-10;
const EPS_LENGTH: f32 = 1e-12;
const MIN_SCALE: f32 = 1e-3;
const UPSAMPLE_SIGMA_LOG: f32 = 0.05;

fn normalize_or(v: vec3<f32>, fallback: vec3<f32>) -> vec3<f32> {
    let len = length(v);
    if (len > 0.0 && len < 3.0e38) {
        return v / len;
    }
    return fallback;
}
