// solver_finish: one workgroup reduces the per-workgroup partial sums to the loss terms, logs
// (total, L_p, L_d, L_n) of this iteration, takes the Adam step on the six λ_c (clamped ≥ 1e-3,
// then shifted so that their log-mean stays at the gauge), and advances the iteration.
// Host: src/gpu/solver.rs; CPU reference: optim::cpu.

@group(0) @binding(0) var<uniform> lp: LevelParams;
@group(0) @binding(1) var<storage, read> partials: array<f32>;
@group(0) @binding(2) var<storage, read_write> state: array<f32>;
@group(0) @binding(3) var<storage, read> steps: array<Step>;
@group(0) @binding(4) var<storage, read_write> loss_log: array<vec4<f32>>;

var<workgroup> red: array<array<f32, WG>, PARTIALS>;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32) {
    var acc: array<f32, PARTIALS>;
    for (var t = 0u; t < PARTIALS; t++) {
        acc[t] = 0.0;
    }
    for (var g = lid; g < lp.groups; g += WG) {
        for (var t = 0u; t < PARTIALS; t++) {
            acc[t] += partials[g * PARTIALS + t];
        }
    }
    for (var t = 0u; t < PARTIALS; t++) {
        red[t][lid] = acc[t];
    }
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride >>= 1u) {
        if (lid < stride) {
            for (var t = 0u; t < PARTIALS; t++) {
                red[t][lid] += red[t][lid + stride];
            }
        }
        workgroupBarrier();
    }
    if (lid != 0u) {
        return;
    }
    let it = u32(state[S_ITER]);
    let planar = red[P_PLANAR][0] * lp.inv_n;
    let l_d = red[P_DEPTH][0] * lp.data_scale;
    let l_n = red[P_NORMAL][0] * lp.data_scale;
    loss_log[it] = vec4<f32>(lp.w_planar * planar + lp.w_depth * l_d + lp.w_normal * l_n, planar, l_d, l_n);
    let st = steps[it];
    if (st.update == 1u) {
        var log_sum = 0.0;
        for (var c = 0u; c < 6u; c++) {
            let g = red[P_SCALE + c][0] * lp.data_scale;
            let m = lp.beta1 * state[S_M + c] + (1.0 - lp.beta1) * g;
            let v = lp.beta2 * state[S_V + c] + (1.0 - lp.beta2) * g * g;
            state[S_M + c] = m;
            state[S_V + c] = v;
            let s = state[S_SCALE + c] - st.lr_scale * (m / st.c1) / (sqrt(v / st.c2) + lp.adam_eps);
            state[S_SCALE + c] = max(s, MIN_SCALE);
            log_sum += log(state[S_SCALE + c]);
        }
        let shift = exp(state[S_GAUGE] - log_sum / 6.0);
        for (var c = 0u; c < 6u; c++) {
            state[S_SCALE + c] *= shift;
        }
    }
    state[S_ITER] = f32(it + 1u);
}
