// solver_plane_terms (pass 1 of the gradient): each pixel's own planarity terms and the per-edge
// factors that pass 2 (solver_gather) needs, as in optim::loss:
//   e_ij = w_ij n̂_i·(P_i − P_j), g_i = √(Σ_j e_ij² + ε_p), h_ij = √(‖n̂_i − n̂_j‖² + ε_n)
//   factors[i·K + s] = (e_is·w_is / g_i, α·w_is / h_is); grads[i] = (∂/∂n̂_i own, ∂/∂D_i own)
// and the workgroup's sum of g_i + α Σ_j w_ij h_ij into partials[wg·9 + P_PLANAR]. Edges are
// (neighbour index, weight bits); weight 0 marks padding. Host: src/gpu/solver.rs.

@group(0) @binding(0) var<uniform> lp: LevelParams;
@group(0) @binding(1) var<storage, read> pix: array<PixelStatic>;
@group(0) @binding(2) var<storage, read> geo: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> edges: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read_write> factors: array<vec2<f32>>;
@group(0) @binding(5) var<storage, read_write> grads: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> partials: array<f32>;

var<workgroup> red: array<f32, WG>;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
        @builtin(workgroup_id) wid: vec3<u32>) {
    let i = gid.x;
    var planar = 0.0;
    if (i < lp.n) {
        let ni = geo[2u * i].xyz;
        let pi = geo[2u * i + 1u].xyz;
        var sum_e2 = 0.0;
        var sum_we = 0.0;
        var grad_n_plane = vec3<f32>(0.0);
        var smooth_sum = 0.0;
        var grad_n_smooth = vec3<f32>(0.0);
        let base = i * lp.k;
        for (var s = 0u; s < lp.k; s++) {
            let edge = edges[base + s];
            let w = bitcast<f32>(edge.y);
            if (w == 0.0) {
                factors[base + s] = vec2<f32>(0.0);
                continue;
            }
            let j = edge.x;
            let diff = pi - geo[2u * j + 1u].xyz;
            let e = w * dot(ni, diff);
            sum_e2 += e * e;
            sum_we += e * w;
            grad_n_plane += diff * (e * w);
            let dn = ni - geo[2u * j].xyz;
            let h = sqrt(dot(dn, dn) + EPS_NORMAL);
            smooth_sum += w * h;
            grad_n_smooth += dn * (w / h);
            factors[base + s] = vec2<f32>(e * w, lp.alpha * w / h);
        }
        let g = sqrt(sum_e2 + EPS_PLANE);
        let inv_g = 1.0 / g;
        for (var s = 0u; s < lp.k; s++) {
            factors[base + s].x *= inv_g;
        }
        grads[i] = vec4<f32>(grad_n_plane * inv_g + grad_n_smooth * lp.alpha,
                             sum_we * inv_g * dot(ni, pix[i].dir));
        planar = g + lp.alpha * smooth_sum;
    }
    red[lid] = planar;
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride >>= 1u) {
        if (lid < stride) {
            red[lid] += red[lid + stride];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        partials[wid.x * PARTIALS + P_PLANAR] = red[0];
    }
}
