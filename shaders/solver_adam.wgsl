// solver_adam: one Adam step on every pixel's (n, D) with the level's per-group rates, then D is
// clamped into [min_depth, max_depth]. Moments: moments[2i] = m, moments[2i + 1] = v, in the
// layout of vars. The step (rates, bias corrections) of the current iteration is
// steps[state[S_ITER]]; solver_finish advances the iteration afterwards. Host: src/gpu/solver.rs.

@group(0) @binding(0) var<uniform> lp: LevelParams;
@group(0) @binding(1) var<storage, read> grads: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> vars: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> moments: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> steps: array<Step>;
@group(0) @binding(5) var<storage, read> state: array<f32>;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= lp.n) {
        return;
    }
    let st = steps[u32(state[S_ITER])];
    let g = grads[i];
    let m = lp.beta1 * moments[2u * i] + (1.0 - lp.beta1) * g;
    let v = lp.beta2 * moments[2u * i + 1u] + (1.0 - lp.beta2) * g * g;
    moments[2u * i] = m;
    moments[2u * i + 1u] = v;
    let lr = vec4<f32>(st.lr_normal, st.lr_normal, st.lr_normal, st.lr_depth);
    var x = vars[i] - lr * (m / st.c1) / (sqrt(v / st.c2) + lp.adam_eps);
    x.w = clamp(x.w, lp.min_depth, lp.max_depth);
    vars[i] = x;
}
