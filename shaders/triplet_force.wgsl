// Per-triplet bending forces (energy::triplet_term) on the outer nodes j and k of hinge j-i-k,
// written to work[o_ft + 4m] = (f_j.x, f_j.y, f_k.x, f_k.y); the middle node gets -(f_j + f_k).

fn triplet_force_at(m: u32) {
    let j = idx[P.o_tj + m];
    let i = idx[P.o_ti + m];
    let k = idx[P.o_tk + m];
    let e0a = stat2(P.o_e0a + 2u * m);
    let e0b = stat2(P.o_e0b + 2u * m);
    let c = stat[P.o_c + m];
    let ui = ld2(i);
    let da = ld2(j) - ui;
    let db = ld2(k) - ui;
    let a = e0a + da;
    let b = e0b + db;
    let cr = cross2(e0a, e0b) + cross2(e0a, db) + cross2(da, e0b) + cross2(da, db);
    let aa = dot2(a, a);
    let bb = dot2(b, b);
    var fj = vec2<real>(0.0, 0.0);
    var fk = vec2<real>(0.0, 0.0);
    if aa > 0.0 && bb > 0.0 {
        let inv = 1.0 / sqrt(aa * bb);
        let s = cr * inv;
        let mj = -c * s / aa;
        let mk = c * s / bb;
        fj = vec2<real>(-mj * a.y, mj * a.x);
        fk = vec2<real>(-mk * b.y, mk * b.x);
    }
    let o = P.o_ft + 4u * m;
    work[o] = fj.x;
    work[o + 1u] = fj.y;
    work[o + 2u] = fk.x;
    work[o + 3u] = fk.y;
}

@compute @workgroup_size(WG)
fn triplet_force(@builtin(global_invocation_id) g: vec3<u32>) {
    let m = g.x;
    if m >= P.nt {
        return;
    }
    if ctl[idx[P.o_town + m]].eval == 0u {
        return;
    }
    triplet_force_at(m);
}
