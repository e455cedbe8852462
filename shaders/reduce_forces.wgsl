// Per-realization reductions after a force evaluation, one workgroup per realization:
//   f_dot_v = f.v (FIRE power, CG f.d), f_dot_f = f.f, f_max2 = max_i |f_i|^2 and, for CG,
//   pr_num = sum f (f - fo) (Polak-Ribiere numerator), fo_dot_fo = fo.fo.
// Thread t sums nodes t, t + WG, ... in order (x then y), then a tree over the WG partials
// (stride WG/2 down to 1). kernels::reduce_forces does the same arithmetic in the same order.

fn reduce_forces_wg(r: u32, lid: u32) {
    let rg = ranges[r];
    let cg = P.method == METHOD_CG;
    var s1: real = 0.0;
    var s2: real = 0.0;
    var m: real = 0.0;
    var s3: real = 0.0;
    var s4: real = 0.0;
    for (var q = lid; q < rg.n_nodes; q += WG) {
        let n = rg.node_off + q;
        let fx = f[2u * n];
        let fy = f[2u * n + 1u];
        let vx = v[2u * n];
        let vy = v[2u * n + 1u];
        s1 += fx * vx;
        s1 += fy * vy;
        s2 += fx * fx;
        s2 += fy * fy;
        m = max(m, fx * fx + fy * fy);
        if cg {
            let ox = work[P.o_fo + 2u * n];
            let oy = work[P.o_fo + 2u * n + 1u];
            s3 += fx * (fx - ox);
            s3 += fy * (fy - oy);
            s4 += ox * ox;
            s4 += oy * oy;
        }
    }
    red_a[lid] = s1;
    red_b[lid] = s2;
    red_c[lid] = m;
    red_d[lid] = s3;
    red_e[lid] = s4;
    workgroupBarrier();
    for (var w = WG / 2u; w > 0u; w >>= 1u) {
        if lid < w {
            red_a[lid] += red_a[lid + w];
            red_b[lid] += red_b[lid + w];
            red_c[lid] = max(red_c[lid], red_c[lid + w]);
            red_d[lid] += red_d[lid + w];
            red_e[lid] += red_e[lid + w];
        }
        workgroupBarrier();
    }
    if lid == 0u {
        scal[r].f_dot_v = red_a[0];
        scal[r].f_dot_f = red_b[0];
        scal[r].f_max2 = red_c[0];
        scal[r].pr_num = red_d[0];
        scal[r].fo_dot_fo = red_e[0];
    }
    workgroupBarrier();
}

@compute @workgroup_size(WG)
fn reduce_forces(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = wid.x;
    if lid.x == 0u {
        wg_flag = ctl[r].mode;
    }
    let mode = workgroupUniformLoad(&wg_flag);
    if mode == MODE_DONE || mode == MODE_INIT {
        return;
    }
    reduce_forces_wg(r, lid.x);
}
