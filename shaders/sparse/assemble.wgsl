// The Hessian's stored values of the realizations whose op has OP_ASSEMBLE, at their
// displacements u and ramp fraction (solve::newton::Pattern::assemble, its twin: the same
// entries summed in the same order), and their diagonal scale (Pattern::diag_scale). Appended
// to factor.wgsl (its bindings and Info) and lib/hessian.wgsl (the terms' blocks); one
// workgroup per realization.
//
// Per realization r, `info[r]` adds: in `sym` the bonds' ends (i, j), the hinges' nodes
// (j, i, k), the gather lists (ptr, nnz + 1; idx: the terms' local entries value by value, in
// assemble's order, Pattern::assembly_image) and the diagonal values; in `num` the bonds' e0,
// len0, rest_final and k, the hinges' e0a, e0b and c (five each), u (two per node), the terms'
// local entries (16 per bond, 36 per hinge: the scratch the values gather from, in L's room,
// which the factorisation after every assembly overwrites) and two
// scalars, the ramp fraction (in) and the diagonal scale (out). The factorisation with
// OP_RELATIVE takes its shift as a multiple of that scale.

const OP_ASSEMBLE: u32 = 4u;
const MIN_POSITIVE: f64 = 2.2250738585072014e-308lf;

var<workgroup> w_max: array<f64, WG>;

fn u2(f: Info, n: u32) -> vec2<f64> {
    return vec2<f64>(num[f.o_u + 2u * n], num[f.o_u + 2u * n + 1u]);
}

// d2E/dd2 of one bond (solve::newton::bond_hessian; the stretch as solve::energy::bond_stretch).
fn bond_hessian(e0: vec2<f64>, len0: f64, rest: f64, k: f64, du: vec2<f64>) -> vec4<f64> {
    let d = e0 + du;
    let len = sqrt(d.x * d.x + d.y * d.y);
    let ext = (f64(2.0) * (e0.x * du.x + e0.y * du.y) + (du.x * du.x + du.y * du.y)) / (len + len0);
    return bond_block_of(d, len, ext + (len0 - rest), k);
}

@compute @workgroup_size(WG)
fn sparse_assemble(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let r = wid.x;
    let f = info[r];
    if lid == 0u {
        w_hi = select(0u, 1u, (ctl[r].op & OP_ASSEMBLE) != 0u);
    }
    if workgroupUniformLoad(&w_hi) == 0u {
        return;
    }
    let frac = num[f.o_sc];
    // Each term's local entries into the scratch.
    for (var b = lid; b < f.nbond; b += WG) {
        let i = sym[f.o_bt + 2u * b];
        let j = sym[f.o_bt + 2u * b + 1u];
        let g = f.o_bg + 5u * b;
        let len0 = num[g + 2u];
        let rf = num[g + 3u];
        // Model::Terms::rest_at_fraction.
        let rest = select(len0 + (rf - len0) * frac, rf, frac >= f64(1.0));
        let h = bond_hessian(vec2<f64>(num[g], num[g + 1u]), len0, rest, num[g + 4u], u2(f, j) - u2(f, i));
        // Row-major over (i.x, i.y, j.x, j.y): [[h, -h], [-h, h]].
        let o = f.o_scr + 16u * b;
        for (var p = 0u; p < 4u; p++) {
            for (var q = 0u; q < 4u; q++) {
                let v = h[2u * (p % 2u) + q % 2u];
                num[o + 4u * p + q] = select(-v, v, p / 2u == q / 2u);
            }
        }
    }
    for (var m = lid; m < f.ntrip; m += WG) {
        let j = sym[f.o_tt + 3u * m];
        let i = sym[f.o_tt + 3u * m + 1u];
        let k = sym[f.o_tt + 3u * m + 2u];
        let g = f.o_tg + 5u * m;
        let ui = u2(f, i);
        let a = vec2<f64>(num[g], num[g + 1u]) + (u2(f, j) - ui);
        let b = vec2<f64>(num[g + 2u], num[g + 3u]) + (u2(f, k) - ui);
        // solve::newton::triplet_block: node blocks over (j, i, k).
        var blk = hinge_node_blocks(hinge_arms(a, b, num[g + 4u]));
        let o = f.o_scr + 16u * f.nbond + 36u * m;
        for (var p = 0u; p < 6u; p++) {
            for (var q = 0u; q < 6u; q++) {
                num[o + 6u * p + q] = blk[3u * (p / 2u) + q / 2u][2u * (p % 2u) + q % 2u];
            }
        }
    }
    sync();
    // Each value from its entries, in assemble's order.
    for (var v = lid; v < f.nnz; v += WG) {
        var acc = f64(0.0);
        for (var t = sym[f.o_gptr + v]; t < sym[f.o_gptr + v + 1u]; t++) {
            acc = acc + num[f.o_scr + sym[f.o_gidx + t]];
        }
        num[f.o_vals + v] = acc;
    }
    sync();
    // The largest |diagonal value| (an exact reduction: the order does not matter).
    var mx = f64(0.0);
    for (var d = lid; d < f.ndg; d += WG) {
        mx = max(mx, abs(num[f.o_vals + sym[f.o_dg + d]]));
    }
    w_max[lid] = mx;
    workgroupBarrier();
    if lid == 0u {
        var all = f64(0.0);
        for (var t = 0u; t < WG; t++) {
            all = max(all, w_max[t]);
        }
        num[f.o_sc + 1u] = max(all, MIN_POSITIVE);
    }
}
