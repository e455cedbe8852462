// The energy and the free DOFs' forces at a trial point, for the realizations whose op has
// OP_EVAL and whose solve of the same submission ran (solve::Problem::eval, its twin: each
// term's energy and forces as model::energy::bond_term and triplet_term compute them, each
// node's force summed from its terms in the order energy::forces adds them, a clamped node's
// left out). The trial point is the solution of the round's solve scattered to the free DOFs
// and added to a base: the state's displacements u (OP_EVAL_STATE) or the host's base, written
// into the trial point's own array before the round. Newton's line search takes its full
// step's (u + d) and its curve's (u + d + d2) first trial points from here, in the request that
// solves for d or d2 (gpu::newton_sparse). Appended to factor.wgsl (bindings, Info, sync,
// w_red) and assemble.wgsl (u2, w_hi); one workgroup per realization.
//
// Per realization r, `info[r]` adds: in `sym` each node's first free DOF (NONE when clamped)
// and each node's incident terms in energy::forces's order (o_iptr, nnode + 1; o_ient: id << 3
// | role, role 0 the bond's end j, 1 its end i, 2 the hinge's outer node j, 3 its outer node k,
// 4 its middle node i); in `num` the trial point (two per node), the forces out (free DOFs, in
// the solve's numbering) and the energy out (num[o_sc + 2]). The terms' energies and forces
// go into a scratch of their own (o_es: 3 per bond: e, f_j; 5 per hinge: e, f_j, f_k), after
// L's end in the room L shares with the assembly's scratch: L stays whole for a later solve.

const OP_EVAL: u32 = 16u;
const OP_EVAL_STATE: u32 = 32u;

fn tr2(f: Info, n: u32) -> vec2<f64> {
    return vec2<f64>(num[f.o_tr + 2u * n], num[f.o_tr + 2u * n + 1u]);
}

fn dot2(a: vec2<f64>, b: vec2<f64>) -> f64 {
    return a.x * b.x + a.y * b.y;
}

fn cross2(a: vec2<f64>, b: vec2<f64>) -> f64 {
    return a.x * b.y - a.y * b.x;
}

@compute @workgroup_size(WG)
fn sparse_eval(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let r = wid.x;
    let f = info[r];
    let c = ctl[r];
    if lid == 0u {
        // As sparse_solve decides whether it ran: a factorisation asked in the same round must
        // have succeeded.
        let factored = (c.op & OP_FACTOR) == 0u || (c.stat == 1u && c.prog == f.nlf);
        let asked = (c.op & OP_EVAL) != 0u && (c.op & OP_SOLVE) != 0u;
        w_hi = select(0u, 1u, asked && factored);
    }
    if workgroupUniformLoad(&w_hi) == 0u {
        return;
    }
    let base = select(f.o_tr, f.o_u, (c.op & OP_EVAL_STATE) != 0u);
    // The trial point: base + the solution (0 on a clamped node, as the host's scatter).
    for (var n = lid; n < f.nnode; n += WG) {
        let d = sym[f.o_dof + n];
        var s = vec2<f64>(f64(0.0), f64(0.0));
        if d != NONE {
            s = vec2<f64>(num[f.o_rhs + d], num[f.o_rhs + d + 1u]);
        }
        num[f.o_tr + 2u * n] = num[base + 2u * n] + s.x;
        num[f.o_tr + 2u * n + 1u] = num[base + 2u * n + 1u] + s.y;
    }
    sync();
    let frac = num[f.o_sc];
    var stretch = f64(0.0);
    for (var b = lid; b < f.nbond; b += WG) {
        let i = sym[f.o_bt + 2u * b];
        let j = sym[f.o_bt + 2u * b + 1u];
        let g = f.o_bg + 5u * b;
        let e0 = vec2<f64>(num[g], num[g + 1u]);
        let len0 = num[g + 2u];
        let rf = num[g + 3u];
        let k = num[g + 4u];
        // Model::Terms::rest_at_fraction, then energy::bond_stretch and bond_term.
        let rest = select(len0 + (rf - len0) * frac, rf, frac >= f64(1.0));
        let du = tr2(f, j) - tr2(f, i);
        let d = e0 + du;
        let len = sqrt(dot2(d, d));
        let ext = (f64(2.0) * dot2(e0, du) + dot2(du, du)) / (len + len0);
        let s = ext + (len0 - rest);
        let e = f64(0.5) * k * s * s;
        var fj = vec2<f64>(f64(0.0), f64(0.0));
        if len > f64(0.0) {
            let m = -k * s / len;
            fj = vec2<f64>(m * d.x, m * d.y);
        }
        let o = f.o_es + 3u * b;
        num[o] = e;
        num[o + 1u] = fj.x;
        num[o + 2u] = fj.y;
        stretch = stretch + e;
    }
    var bend = f64(0.0);
    for (var m = lid; m < f.ntrip; m += WG) {
        let j = sym[f.o_tt + 3u * m];
        let i = sym[f.o_tt + 3u * m + 1u];
        let k = sym[f.o_tt + 3u * m + 2u];
        let g = f.o_tg + 5u * m;
        let e0a = vec2<f64>(num[g], num[g + 1u]);
        let e0b = vec2<f64>(num[g + 2u], num[g + 3u]);
        let cc = num[g + 4u];
        // energy::triplet_term.
        let ui = tr2(f, i);
        let da = tr2(f, j) - ui;
        let db = tr2(f, k) - ui;
        let a = e0a + da;
        let bv = e0b + db;
        let cr = cross2(e0a, e0b) + cross2(e0a, db) + cross2(da, e0b) + cross2(da, db);
        let aa = dot2(a, a);
        let bb = dot2(bv, bv);
        var e = f64(0.0);
        var fj = vec2<f64>(f64(0.0), f64(0.0));
        var fk = vec2<f64>(f64(0.0), f64(0.0));
        if aa > f64(0.0) && bb > f64(0.0) {
            let inv = f64(1.0) / sqrt(aa * bb);
            let s = cr * inv;
            let gg = dot2(a, bv) * inv;
            if gg <= f64(0.0) {
                e = cc * (s * s / (f64(1.0) - gg));
            } else {
                e = cc * (f64(1.0) + gg);
            }
            let mj = -cc * s / aa;
            let mk = cc * s / bb;
            fj = vec2<f64>(-mj * a.y, mj * a.x);
            fk = vec2<f64>(-mk * bv.y, mk * bv.x);
        }
        let o = f.o_es + 3u * f.nbond + 5u * m;
        num[o] = e;
        num[o + 1u] = fj.x;
        num[o + 2u] = fj.y;
        num[o + 3u] = fk.x;
        num[o + 4u] = fk.y;
        bend = bend + e;
    }
    w_red[lid] = stretch;
    w_red[WG + lid] = bend;
    sync();
    // Each free node's force from its terms, in energy::forces's order.
    for (var n = lid; n < f.nnode; n += WG) {
        let d = sym[f.o_dof + n];
        if d == NONE {
            continue;
        }
        var fx = f64(0.0);
        var fy = f64(0.0);
        for (var q = sym[f.o_iptr + n]; q < sym[f.o_iptr + n + 1u]; q++) {
            let ent = sym[f.o_ient + q];
            let id = ent >> 3u;
            let role = ent & 7u;
            let ob = f.o_es + 3u * id;
            let ot = f.o_es + 3u * f.nbond + 5u * id;
            switch role {
                case 0u: {
                    fx = fx + num[ob + 1u];
                    fy = fy + num[ob + 2u];
                }
                case 1u: {
                    fx = fx - num[ob + 1u];
                    fy = fy - num[ob + 2u];
                }
                case 2u: {
                    fx = fx + num[ot + 1u];
                    fy = fy + num[ot + 2u];
                }
                case 3u: {
                    fx = fx + num[ot + 3u];
                    fy = fy + num[ot + 4u];
                }
                default: {
                    fx = fx - (num[ot + 1u] + num[ot + 3u]);
                    fy = fy - (num[ot + 2u] + num[ot + 4u]);
                }
            }
        }
        num[f.o_fo + d] = fx;
        num[f.o_fo + d + 1u] = fy;
    }
    // The energy: each thread's partial sums, then the threads' in order (the CPU sums the
    // terms one after another: the same value within round-off).
    if lid == 0u {
        var es = f64(0.0);
        var eb = f64(0.0);
        for (var t = 0u; t < WG; t++) {
            es = es + w_red[t];
            eb = eb + w_red[WG + t];
        }
        num[f.o_sc + 2u] = es + eb;
    }
}
