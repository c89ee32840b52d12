// solver_upsample: edge-aware ×2 upsampling of (n, D) from the previous level, guided by this
// level's λ·D̄ (joint bilateral; the CPU reference is optim::cpu::upsample). Columns wrap, rows
// clamp. With lp.upsample_correction (faces without model normals) it carries the coarse
// level's correction ln(D_c / λ·D̄_c) onto this level's λ·D̄ instead of the coarse depth.
// Host: src/gpu/solver.rs.

@group(0) @binding(0) var<uniform> lp: LevelParams;
@group(0) @binding(1) var<storage, read> pix: array<PixelStatic>;
@group(0) @binding(2) var<storage, read> coarse: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> coarse_pix: array<PixelStatic>;
@group(0) @binding(4) var<storage, read_write> vars: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> state: array<f32>;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= lp.n) {
        return;
    }
    let p = pix[i];
    let u = i % lp.width;
    let v = i / lp.width;
    let wc = lp.coarse_width;
    let hc = lp.coarse_height;
    let guide = state[S_SCALE + p.face] * p.depth_bar;
    let xc = (f32(u) + 0.5) * f32(wc) / f32(lp.width) - 0.5;
    let yc = clamp((f32(v) + 0.5) * f32(hc) / f32(lp.height) - 0.5, 0.0, f32(hc - 1u));
    let x0 = floor(xc);
    let y0 = floor(yc);
    let fx = xc - x0;
    let fy = yc - y0;
    let inv_2s2 = 1.0 / (2.0 * UPSAMPLE_SIGMA_LOG * UPSAMPLE_SIGMA_LOG);
    var wsum = 0.0;
    var dsum = 0.0;
    var nsum = vec3<f32>(0.0);
    var log_correction = 0.0;
    for (var t = 0u; t < 4u; t++) {
        let dx = i32(t & 1u);
        let dy = t >> 1u;
        let bx = select(1.0 - fx, fx, dx == 1);
        let by = select(1.0 - fy, fy, dy == 1u);
        let cu = u32(((i32(x0) + dx) % i32(wc) + i32(wc)) % i32(wc));
        let cv = min(u32(y0) + dy, hc - 1u);
        let k = cv * wc + cu;
        let c = coarse[k];
        let ld = log(c.w / guide);
        let w = bx * by * exp(-ld * ld * inv_2s2);
        wsum += w;
        dsum += w * c.w;
        nsum += w * c.xyz;
        if (lp.upsample_correction != 0u) {
            let cp = coarse_pix[k];
            log_correction += w * log(c.w / (state[S_SCALE + cp.face] * cp.depth_bar));
        }
    }
    var d = guide;
    var n = p.normal_bar;
    if (wsum > 1e-4) {
        d = select(dsum / wsum, guide * exp(log_correction / wsum), lp.upsample_correction != 0u);
        n = normalize_or(nsum, p.normal_bar);
    }
    vars[i] = vec4<f32>(n, clamp(d, lp.min_depth, lp.max_depth));
}
