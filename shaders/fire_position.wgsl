// FIRE 2.0 mixing and drift, per node: v = (1 - alpha) v + mix f; u += dt v.

fn fire_position_at(n: u32, r: u32) {
    if ctl[r].mode != MODE_STEP || ctl[r].eval == 0u {
        return;
    }
    let dt = scal[r].dt;
    let keep = scal[r].keep;
    let mix = scal[r].mix;
    let vx = keep * v[2u * n] + mix * f[2u * n];
    let vy = keep * v[2u * n + 1u] + mix * f[2u * n + 1u];
    v[2u * n] = vx;
    v[2u * n + 1u] = vy;
    u[2u * n] += dt * vx;
    u[2u * n + 1u] += dt * vy;
}

@compute @workgroup_size(WG)
fn fire_position(@builtin(global_invocation_id) g: vec3<u32>) {
    let n = g.x;
    if n >= P.nn {
        return;
    }
    fire_position_at(n, idx[P.o_nown + n]);
}
