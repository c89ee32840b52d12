// solver_gather (pass 2 of the gradient): pixel q gathers the terms it receives as somebody's
// neighbour through the reverse adjacency (no scatter, no atomics), adds the L1 data terms under
// the confidence mask, and maps ∂/∂n̂ through the normalisation: ∂/∂n = (I − n̂n̂ᵀ)/‖n‖ · ∂/∂n̂.
// The workgroup's sums of |r|·m, ‖n̂ − n̄‖₁·m and ∂/∂λ_c go to partials[wg·9 + P_DEPTH..9].
// Host: src/gpu/solver.rs; CPU reference: optim::loss::loss_and_gradient.

@group(0) @binding(0) var<uniform> lp: LevelParams;
@group(0) @binding(1) var<storage, read> pix: array<PixelStatic>;
@group(0) @binding(2) var<storage, read> geo: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> factors: array<vec2<f32>>;
@group(0) @binding(4) var<storage, read> rev_edge: array<u32>;
@group(0) @binding(5) var<storage, read_write> grads: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> partials: array<f32>;
@group(0) @binding(7) var<storage, read> state: array<f32>;

// Slots P_DEPTH..PARTIALS: every partial sum but the planar one (solver_plane_terms writes that).
const GATHER_SLOTS: u32 = PARTIALS - P_DEPTH;
var<workgroup> red: array<array<f32, WG>, GATHER_SLOTS>;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
        @builtin(workgroup_id) wid: vec3<u32>) {
    let q = gid.x;
    var acc: array<f32, GATHER_SLOTS>;
    for (var t = 0u; t < GATHER_SLOTS; t++) {
        acc[t] = 0.0;
    }
    if (q < lp.n) {
        let p = pix[q];
        let g_q = geo[2u * q];
        let nq = g_q.xyz;
        let own = grads[q];
        var gd = own.w;
        var gn = own.xyz;
        for (var r = p.rev_start; r < p.rev_end; r++) {
            let e_id = rev_edge[r];
            let ni = geo[2u * (e_id / lp.k)].xyz;
            let f = factors[e_id];
            gd -= f.x * dot(ni, p.dir);
            gn -= (ni - nq) * f.y;
        }
        gd *= lp.planar_scale;
        gn *= lp.planar_scale;
        let m = p.confidence;
        if (m > 0.0) {
            let depth = geo[2u * q + 1u].w;
            let lambda = state[S_SCALE + p.face];
            let res = depth - lambda * p.depth_bar;
            gd += lp.w_depth * sign(res) * m * lp.data_scale;
            let dn = nq - p.normal_bar;
            gn += sign(dn) * (lp.w_normal * m * lp.data_scale);
            // acc[t] is slot P_DEPTH + t.
            acc[P_DEPTH - 1u] = abs(res) * m;
            acc[P_NORMAL - 1u] = (abs(dn.x) + abs(dn.y) + abs(dn.z)) * m;
            acc[P_SCALE - 1u + p.face] = -lp.w_depth * sign(res) * p.depth_bar * m;
        }
        let len = max(g_q.w, EPS_LENGTH);
        grads[q] = vec4<f32>((gn - nq * dot(nq, gn)) / len, gd);
    }
    for (var t = 0u; t < GATHER_SLOTS; t++) {
        red[t][lid] = acc[t];
    }
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride >>= 1u) {
        if (lid < stride) {
            for (var t = 0u; t < GATHER_SLOTS; t++) {
                red[t][lid] += red[t][lid + stride];
            }
        }
        workgroupBarrier();
    }
    if (lid < GATHER_SLOTS) {
        partials[wid.x * PARTIALS + P_DEPTH + lid] = red[lid][0];
    }
}
