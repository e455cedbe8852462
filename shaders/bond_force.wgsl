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
    let k = stat[P.o_k + b];
    let st = bond_stretch_at(b, rest_of(b, r));
    let d = st.d;
    let len = st.len;
    let s = st.s;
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
