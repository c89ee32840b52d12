// solver_geometry: per pixel n̂ = n/‖n‖ (or −S when n vanishes) and P = D·S, the inputs of the
// edge terms. Host: src/gpu/solver.rs.

@group(0) @binding(0) var<uniform> lp: LevelParams;
@group(0) @binding(1) var<storage, read> pix: array<PixelStatic>;
@group(0) @binding(2) var<storage, read> vars: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> geo: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= lp.n) {
        return;
    }
    let x = vars[i];
    let dir = pix[i].dir;
    geo[2u * i] = vec4<f32>(normalize_or(x.xyz, -dir), length(x.xyz));
    geo[2u * i + 1u] = vec4<f32>(dir * x.w, x.w);
}
