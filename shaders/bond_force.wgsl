// Per-bond force (energy::bond_term): the force on end j, written to work[o_fb + 2b].
// Rest lengths are ramped in-shader from len0 to rest_final at the realization's protocol step.

fn rest_of(b: u32, r: u32) -> real {
    let step = ctl[r].step;
    let steps = ranges[r].steps;
    let rf = stat[P.o_rest + b];
    if step >= steps {
        return rf;
    }
    let l = stat[P.o_len0 + b];
    let fr = real(step) / real(steps);
    return l + (rf - l) * fr;
}

fn bond_force_at(b: u32, r: u32) {
    let i = idx[P.o_bi + b];
    let j = idx[P.o_bj + b];
    let e0 = stat2(P.o_e0 + 2u * b);
    let len0 = stat[P.o_len0 + b];
    let k = stat[P.o_k + b];
    let rest = rest_of(b, r);
    let du = ld2(j) - ld2(i);
    let d = e0 + du;
    let len = sqrt(dot2(d, d));
    let ext = (2.0 * dot2(e0, du) + dot2(du, du)) / (len + len0);
    let s = ext + (len0 - rest);
    var fb = vec2<real>(0.0, 0.0);
    if len > 0.0 {
        let m = -k * s / len;
        fb = vec2<real>(m * d.x, m * d.y);
    }
    work[P.o_fb + 2u * b] = fb.x;
    work[P.o_fb + 2u * b + 1u] = fb.y;
}

@compute @workgroup_size(WG)
fn bond_force(@builtin(global_invocation_id) g: vec3<u32>) {
    let b = g.x;
    if b >= P.nb {
        return;
    }
    let r = idx[P.o_bown + b];
    if ctl[r].eval == 0u {
        return;
    }
    bond_force_at(b, r);
}
