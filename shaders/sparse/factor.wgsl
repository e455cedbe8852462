// The CPU Newton's 2x2-block sparse Cholesky (solve::newton::block, its twin: same operations on
// every entry, in the same order) for a batch of realizations, each with its own pattern: one
// workgroup per realization, the WG threads of a team sharing each step's updates. A standalone
// module (gpu::sparse); the host prepends WG (workgroup size) and BUDGET (loop iterations one
// invocation may run: llvmpipe ends an invocation after about 65,535, hardware has no such cap).
//
// Per realization r, `info[r]` holds its number of node blocks and the offsets of its arrays:
// in `sym` (read only, u32) A's strictly upper blocks by column (a_ptr, a_row, four value slots
// each), the diagonal blocks' slots, L's column pointers, and each row's pattern of L in the
// order the CPU's elimination-tree reach visits it (r_ptr, r_idx); in `num` (f64) the Hessian's
// stored values (the CPU pattern's), L's strictly lower blocks (row-major 2x2), the diagonal
// blocks' factors (l00, l10, l11), the dense row accumulator x (a 2x2 block per node) and the
// right-hand side; in `aux` (u32) L's block rows and each column's fill pointer.
//
// sparse_factor: L L^T = H + shift I for the realizations whose op asks for it, rows prog.. on
// until the budget is spent (the host dispatches again until every row is done); ctl.stat 1
// while positive definite, 0 at the first pivot that is not. sparse_solve: rhs = (L L^T)^-1 rhs,
// forward and backward by levels of independent rows (columns), a thread each, with the CPU's
// operations on every entry in the CPU's order; when the op asks for both, after the
// factorisation of the same submission, and only if it succeeded.

const NONE: u32 = 0xffffffffu;
const OP_FACTOR: u32 = 1u;
const OP_SOLVE: u32 = 2u;
const OP_RELATIVE: u32 = 8u;

struct Info {
    nb: u32, o_aptr: u32, o_arow: u32, o_aslot: u32,
    o_dslot: u32, o_lptr: u32, o_rptr: u32, o_ridx: u32,
    o_vals: u32, o_lx: u32, o_d: u32, o_x: u32,
    o_rhs: u32, o_li: u32, o_fill: u32, op: u32,
    // The assembly's (assemble.wgsl): sizes, then offsets in sym, then in num.
    nnz: u32, nbond: u32, ntrip: u32, ndg: u32,
    o_bt: u32, o_tt: u32, o_gptr: u32, o_gidx: u32,
    o_dg: u32, o_bg: u32, o_tg: u32, o_u: u32,
    o_scr: u32, o_sc: u32,
    // The solves by levels (BlockImage's f_* and b_*): level counts, then offsets in sym.
    nlf: u32, nlb: u32,
    o_flvl: u32, o_frow: u32, o_fptr: u32, o_fcol: u32,
    o_fpos: u32, o_blvl: u32, o_bcol: u32, pad0: u32,
}

struct Ctl {
    stat: u32, prog: u32, pad0: u32, pad1: u32,
}

@group(0) @binding(0) var<storage, read> info: array<Info>;
@group(0) @binding(1) var<storage, read> sym: array<u32>;
@group(0) @binding(2) var<storage, read_write> num: array<f64>;
@group(0) @binding(3) var<storage, read_write> aux: array<u32>;
@group(0) @binding(4) var<storage, read_write> ctl: array<Ctl>;
@group(0) @binding(5) var<storage, read> shift: array<f64>;

var<workgroup> w_lo: u32;
var<workgroup> w_hi: u32;
var<workgroup> w_ok: u32;

fn sync() {
    storageBarrier();
    workgroupBarrier();
}

// The value in slot s of the stored Hessian (0 where structurally zero).
fn at(o: u32, s: u32) -> f64 {
    if s == NONE {
        return f64(0.0);
    }
    return num[o + s];
}

fn finite(x: f64) -> bool {
    return x == x && abs(x) < f64(1.0e300);
}

@compute @workgroup_size(WG)
fn sparse_factor(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let r = wid.x;
    let f = info[r];
    if lid == 0u {
        let c = ctl[r];
        w_lo = c.prog;
        w_hi = c.prog;
        if (f.op & OP_FACTOR) != 0u && c.stat == 1u {
            w_hi = f.nb;
        }
    }
    let lo = workgroupUniformLoad(&w_lo);
    let hi = workgroupUniformLoad(&w_hi);
    if lo == 0u && hi > 0u {
        // A new factorisation: every column's fill from its start (the CPU's f.fill), x clear.
        for (var i = lid; i < f.nb; i += WG) {
            aux[f.o_fill + i] = sym[f.o_lptr + i];
            for (var q = 0u; q < 4u; q++) {
                num[f.o_x + 4u * i + q] = f64(0.0);
            }
        }
        sync();
    }
    // OP_RELATIVE: the shift is a multiple of the last assembly's diagonal scale.
    var mu = shift[r];
    if (f.op & OP_RELATIVE) != 0u {
        mu = mu * num[f.o_sc + 1u];
    }
    var spent = 0u;
    var k = lo;
    loop {
        if k >= hi || spent >= BUDGET {
            break;
        }
        // x_i = A_ik for the blocks of A's column k (rows i < k).
        let a0 = sym[f.o_aptr + k];
        let a1 = sym[f.o_aptr + k + 1u];
        for (var p = a0 + lid; p < a1; p += WG) {
            let i = sym[f.o_arow + p];
            let sl = f.o_aslot + 4u * p;
            for (var q = 0u; q < 4u; q++) {
                num[f.o_x + 4u * i + q] = at(f.o_vals, sym[sl + q]);
            }
        }
        let ds = f.o_dslot + 3u * k;
        let a01 = at(f.o_vals, sym[ds + 1u]);
        var dk0 = at(f.o_vals, sym[ds]) + mu;
        var dk1 = a01;
        var dk3 = at(f.o_vals, sym[ds + 2u]) + mu;
        spent += 2u + (a1 - a0) / WG;
        sync();
        let t1 = sym[f.o_rptr + k + 1u];
        for (var t = sym[f.o_rptr + k]; t < t1; t++) {
            let i = sym[f.o_ridx + t];
            // Y = L_ii^-1 X_i, then L_ki = Y^T (every thread computes the same Y).
            let l00 = num[f.o_d + 3u * i];
            let l10 = num[f.o_d + 3u * i + 1u];
            let l11 = num[f.o_d + 3u * i + 2u];
            let xo = f.o_x + 4u * i;
            let y0 = num[xo] / l00;
            let y1 = num[xo + 1u] / l00;
            let y2 = (num[xo + 2u] - l10 * y0) / l11;
            let y3 = (num[xo + 3u] - l10 * y1) / l11;
            let fi = aux[f.o_fill + i];
            // X_j -= L_ji Y for the rows j < k already in column i (distinct j: no conflicts).
            for (var p = sym[f.o_lptr + i] + lid; p < fi; p += WG) {
                let j = aux[f.o_li + p];
                let lo4 = f.o_lx + 4u * p;
                let m0 = num[lo4];
                let m1 = num[lo4 + 1u];
                let m2 = num[lo4 + 2u];
                let m3 = num[lo4 + 3u];
                let xj = f.o_x + 4u * j;
                num[xj] = num[xj] - (m0 * y0 + m1 * y2);
                num[xj + 1u] = num[xj + 1u] - (m0 * y1 + m1 * y3);
                num[xj + 2u] = num[xj + 2u] - (m2 * y0 + m3 * y2);
                num[xj + 3u] = num[xj + 3u] - (m2 * y1 + m3 * y3);
            }
            // D_k -= Y^T Y.
            dk0 = dk0 - (y0 * y0 + y2 * y2);
            dk1 = dk1 - (y0 * y1 + y2 * y3);
            dk3 = dk3 - (y1 * y1 + y3 * y3);
            let span = sym[f.o_lptr + i + 1u] - sym[f.o_lptr + i];
            spent += 1u + span / WG;
            sync();
            if lid == 0u {
                for (var q = 0u; q < 4u; q++) {
                    num[xo + q] = f64(0.0);
                }
                let lo4 = f.o_lx + 4u * fi;
                num[lo4] = y0;
                num[lo4 + 1u] = y2;
                num[lo4 + 2u] = y1;
                num[lo4 + 3u] = y3;
                aux[f.o_li + fi] = k;
                aux[f.o_fill + i] = fi + 1u;
            }
        }
        // Cholesky of the 2x2 diagonal block (thread 0's verdict for the whole team).
        if lid == 0u {
            var ok = dk0 > f64(0.0);
            let m00 = sqrt(dk0);
            let m10 = dk1 / m00;
            let s = dk3 - m10 * m10;
            ok = ok && s > f64(0.0) && finite(s);
            if ok {
                num[f.o_d + 3u * k] = m00;
                num[f.o_d + 3u * k + 1u] = m10;
                num[f.o_d + 3u * k + 2u] = sqrt(s);
                w_ok = 1u;
            } else {
                ctl[r].stat = 0u;
                w_ok = 0u;
            }
        }
        storageBarrier();
        if workgroupUniformLoad(&w_ok) == 0u {
            break;
        }
        k++;
    }
    if lid == 0u && hi > lo {
        ctl[r].prog = k;
    }
}

@compute @workgroup_size(WG)
fn sparse_solve(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let r = wid.x;
    let f = info[r];
    if lid == 0u {
        w_lo = 0u;
        w_hi = 0u;
        // With OP_FACTOR as well (a factorisation in the same submission), only a factor that
        // is positive definite and whole is used.
        let c = ctl[r];
        let factored = (f.op & OP_FACTOR) == 0u || (c.stat == 1u && c.prog == f.nb);
        if (f.op & OP_SOLVE) != 0u && factored {
            w_lo = f.nlf;
            w_hi = f.nlb;
        }
    }
    let nlf = workgroupUniformLoad(&w_lo);
    let nlb = workgroupUniformLoad(&w_hi);
    let b = f.o_rhs;
    // Forward: L z = rhs, level by level; each row gathers its blocks by ascending column, the
    // order in which the CPU's column-by-column solve subtracts them.
    for (var lv = 0u; lv < nlf; lv++) {
        let t1 = sym[f.o_flvl + lv + 1u];
        for (var t = sym[f.o_flvl + lv] + lid; t < t1; t += WG) {
            let k = sym[f.o_frow + t];
            var a0 = num[b + 2u * k];
            var a1 = num[b + 2u * k + 1u];
            for (var e = sym[f.o_fptr + k]; e < sym[f.o_fptr + k + 1u]; e++) {
                let i = sym[f.o_fcol + e];
                let lo4 = f.o_lx + 4u * sym[f.o_fpos + e];
                let z0 = num[b + 2u * i];
                let z1 = num[b + 2u * i + 1u];
                a0 = a0 - (num[lo4] * z0 + num[lo4 + 1u] * z1);
                a1 = a1 - (num[lo4 + 2u] * z0 + num[lo4 + 3u] * z1);
            }
            let l00 = num[f.o_d + 3u * k];
            let l10 = num[f.o_d + 3u * k + 1u];
            let l11 = num[f.o_d + 3u * k + 2u];
            let z0 = a0 / l00;
            num[b + 2u * k] = z0;
            num[b + 2u * k + 1u] = (a1 - l10 * z0) / l11;
        }
        sync();
    }
    // Backward: L^T x = z, level by level, a thread per column of L (row of L^T).
    for (var lv = 0u; lv < nlb; lv++) {
        let t1 = sym[f.o_blvl + lv + 1u];
        for (var t = sym[f.o_blvl + lv] + lid; t < t1; t += WG) {
            let c = sym[f.o_bcol + t];
            var b0 = num[b + 2u * c];
            var b1 = num[b + 2u * c + 1u];
            let p1 = sym[f.o_lptr + c + 1u];
            for (var p = sym[f.o_lptr + c]; p < p1; p++) {
                let k = aux[f.o_li + p];
                let lo4 = f.o_lx + 4u * p;
                b0 = b0 - (num[lo4] * num[b + 2u * k] + num[lo4 + 2u] * num[b + 2u * k + 1u]);
                b1 = b1 - (num[lo4 + 1u] * num[b + 2u * k] + num[lo4 + 3u] * num[b + 2u * k + 1u]);
            }
            let l00 = num[f.o_d + 3u * c];
            let l10 = num[f.o_d + 3u * c + 1u];
            let l11 = num[f.o_d + 3u * c + 2u];
            let x1 = b1 / l11;
            num[b + 2u * c] = (b0 - l10 * x1) / l00;
            num[b + 2u * c + 1u] = x1;
        }
        sync();
    }
}
