// solver_init: the coarsest level starts at D = clamp(λ_c·D̄), n = n̄ (host: src/gpu/solver.rs).

@group(0) @binding(0) var<uniform> lp: LevelParams;
@group(0) @binding(1) var<storage, read> pix: array<PixelStatic>;
@group(0) @binding(2) var<storage, read_write> vars: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> state: array<f32>;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= lp.n) {
        return;
    }
    let p = pix[i];
    let d = clamp(state[S_SCALE + p.face] * p.depth_bar, lp.min_depth, lp.max_depth);
    vars[i] = vec4<f32>(p.normal_bar, d);
}
