// FIRE 2.0 velocity kick, per node: half step back and v = 0 when the power was not positive,
// then v += dt f. At the start of a protocol step (MODE_RESTART) it only zeroes v.

fn fire_velocity_at(n: u32, r: u32) {
    let mode = ctl[r].mode;
    if mode == MODE_RESTART {
        v[2u * n] = 0.0;
        v[2u * n + 1u] = 0.0;
        return;
    }
    if mode != MODE_STEP || ctl[r].eval == 0u {
        return;
    }
    let dt = scal[r].dt;
    var vx = v[2u * n];
    var vy = v[2u * n + 1u];
    if ctl[r].backstep != 0u {
        let h = 0.5 * dt;
        u[2u * n] -= h * vx;
        u[2u * n + 1u] -= h * vy;
        vx = 0.0;
        vy = 0.0;
    }
    v[2u * n] = vx + dt * f[2u * n];
    v[2u * n + 1u] = vy + dt * f[2u * n + 1u];
}

@compute @workgroup_size(WG)
fn fire_velocity(@builtin(global_invocation_id) g: vec3<u32>) {
    let n = g.x;
    if n >= P.nn {
        return;
    }
    fire_velocity_at(n, idx[P.o_nown + n]);
}
