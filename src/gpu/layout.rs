//! `#[repr(C)]` Pod mirrors of the structs in `shaders/solver_common.wgsl`. Keep the two in sync:
//! the size tests below fail when a field is added on one side only (WGSL: vec3<f32> has
//! alignment 16 and size 12, so a scalar after it packs into the fourth lane).

use bytemuck::{Pod, Zeroable};

/// Per-level constants (uniform).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct LevelParams {
    pub n: u32,
    pub k: u32,
    pub width: u32,
    pub height: u32,
    pub alpha: f32,
    pub planar_scale: f32,
    pub data_scale: f32,
    pub w_depth: f32,
    pub w_normal: f32,
    pub w_planar: f32,
    pub min_depth: f32,
    pub max_depth: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub adam_eps: f32,
    pub inv_n: f32,
    pub coarse_width: u32,
    pub coarse_height: u32,
    pub groups: u32,
    pub _pad: u32,
}

/// One iteration's step: rates and Adam bias corrections (storage array, one per iteration).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Step {
    pub lr_depth: f32,
    pub lr_normal: f32,
    pub lr_scale: f32,
    pub c1: f32,
    pub c2: f32,
    pub update: u32,
    pub _pad0: u32,
    pub _pad1: u32,
}

/// What never changes for a pixel during a level.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct PixelStatic {
    pub dir: [f32; 3],
    pub depth_bar: f32,
    pub normal_bar: [f32; 3],
    pub confidence: f32,
    pub face: u32,
    pub rev_start: u32,
    pub rev_end: u32,
    pub _pad: u32,
}

/// Slots of the `state` buffer (λ, gauge, Adam moments of λ, iteration counter).
pub mod state {
    pub const SCALE: usize = 0;
    pub const GAUGE: usize = 6;
    pub const M: usize = 8;
    pub const V: usize = 14;
    pub const ITER: usize = 20;
    /// Length in f32 (padded).
    pub const LEN: usize = 32;
}

/// Partial sums per workgroup (planar, |r|·m, |Δn|₁·m, six ∂/∂λ).
pub const PARTIALS: usize = 9;
/// Invocations per workgroup of every kernel.
pub const WORKGROUP: u32 = 256;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_match_the_wgsl_structs() {
        // WGSL sizes (solver_common.wgsl): LevelParams 20 × 4 bytes, Step 8 × 4, PixelStatic:
        // vec3 + f32, vec3 + f32, 4 × u32 = 48 bytes, alignment 16.
        assert_eq!(std::mem::size_of::<LevelParams>(), 80);
        assert_eq!(std::mem::size_of::<Step>(), 32);
        assert_eq!(std::mem::size_of::<PixelStatic>(), 48);
        assert_eq!(std::mem::offset_of!(PixelStatic, normal_bar), 16);
        assert_eq!(std::mem::offset_of!(PixelStatic, face), 32);
        let common = include_str!("../../shaders/solver_common.wgsl");
        for (name, value) in [
            ("S_SCALE", state::SCALE),
            ("S_GAUGE", state::GAUGE),
            ("S_M", state::M),
            ("S_V", state::V),
            ("S_ITER", state::ITER),
        ] {
            assert!(common.contains(&format!("const {name}: u32 = {value}u;")), "{name} differs from the WGSL");
        }
        assert!(common.contains(&format!("const PARTIALS: u32 = {PARTIALS}u;")));
        assert!(common.contains(&format!("const WG: u32 = {WORKGROUP}u;")));
    }
}
