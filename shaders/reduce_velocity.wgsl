// FIRE 2.0 velocity norm, one workgroup per realization: vv = v.v in the order of
// reduce_forces, then (thread 0) mix = alpha |v| / |f|, keep = 1 - alpha, and the iteration and
// evaluation counters of the step.

fn reduce_velocity_wg(r: u32, lid: u32) {
    let rg = ranges[r];
    var s: real = 0.0;
    for (var q = lid; q < rg.n_nodes; q += WG) {
        let n = rg.node_off + q;
        let vx = v[2u * n];
        let vy = v[2u * n + 1u];
        s += vx * vx;
        s += vy * vy;
    }
    red_a[lid] = s;
    workgroupBarrier();
    for (var w = WG / 2u; w > 0u; w >>= 1u) {
        if lid < w {
            red_a[lid] += red_a[lid + w];
        }
        workgroupBarrier();
    }
    if lid == 0u {
        let vv = red_a[0];
        let vnorm = sqrt(vv);
        let fnorm = sqrt(scal[r].f_dot_f);
        let a = scal[r].alpha;
        var mix: real = 0.0;
        if fnorm > 0.0 {
            mix = a * vnorm / fnorm;
        }
        scal[r].vv = vv;
        scal[r].mix = mix;
        scal[r].keep = 1.0 - a;
        ctl[r].iter += 1u;
        ctl[r].evals += 1u;
    }
    workgroupBarrier();
}

@compute @workgroup_size(WG)
fn reduce_velocity(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = wid.x;
    if lid.x == 0u {
        wg_flag = select(0u, 1u, ctl[r].mode == MODE_STEP && ctl[r].eval != 0u);
    }
    if workgroupUniformLoad(&wg_flag) == 0u {
        return;
    }
    reduce_velocity_wg(r, lid.x);
}
