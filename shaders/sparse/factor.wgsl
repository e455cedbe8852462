// The CPU Newton's 2x2-block sparse Cholesky (solve::newton::block, its twin: same operations on
// every entry, in the same order) for a batch of realizations, each with its own pattern: one
// workgroup per realization. A standalone module (gpu::sparse); the host prepends WG (workgroup
// size) and BUDGET (loop iterations one invocation may run: llvmpipe ends an invocation after
// about 65,535, hardware has no such cap).
//
// Per realization r, `info[r]` holds its number of node blocks and the offsets of its arrays:
// in `sym` (read only, u32) A's strictly upper blocks by column (a_ptr, a_row, four value slots
// each), the diagonal blocks' slots, L's column pointers, each row's pattern of L in the order
// the CPU's elimination-tree reach visits it (r_ptr, r_idx) with each block's place in L
// (r_pos), the levels of rows (f_lvl, f_row: each level's longest pattern first), the
// factorisation's plan (BlockImage::level_plan: per level its team size and steps, f_plan) and
// the solves' (BlockImage::solve_plan: per level a team size, s_plan); in `num` (f64) the Hessian's stored
// values (the CPU pattern's), L's strictly lower blocks (row-major 2x2), the diagonal blocks'
// factors with their diagonal inverted (1 / l00, l10, 1 / l11: block.rs's), the dense row accumulator x (a 2x2 block per node) and the
// right-hand side; in `aux` (u32) L's block rows.
//
// sparse_factor: L L^T = H + shift I for the realizations whose op asks for it, by levels of
// rows: a row needs only the rows of its pattern, all of earlier levels, and the rows of one
// level have disjoint subtrees of the elimination tree (their accumulators and blocks of L never
// meet), so a level's rows run together, each on a team of threads (one thread: its row alone,
// no barriers; more: the team's lanes share each block's updates, the teams in lock step, a
// barrier per block). Each row sees the CPU's operations in the CPU's order. Levels prog.. on
// until the budget is spent (the host dispatches again until every level is done); ctl.stat 1
// while positive definite, 0 after a level with a pivot that is not. sparse_solve: rhs =
// (L L^T)^-1 rhs, forward and backward by levels of independent rows (columns), each on a team:
// one thread subtracts the row's blocks in the CPU's order (the CPU's operations on every
// entry); a larger team's lanes take every team-th block and their partial sums are added by a
// tree before the one subtraction (rounding differently from the CPU, within 1e-12 of it in
// tests/gpu_sparse.rs). When the op asks for both, the solve runs after the factorisation of
// the same submission, and only if it succeeded.

const NONE: u32 = 0xffffffffu;
const OP_FACTOR: u32 = 1u;
const OP_SOLVE: u32 = 2u;
const OP_RELATIVE: u32 = 8u;

struct Info {
    nb: u32, o_aptr: u32, o_arow: u32, o_aslot: u32,
    o_dslot: u32, o_lptr: u32, o_rptr: u32, o_ridx: u32,
    o_vals: u32, o_lx: u32, o_d: u32, o_x: u32,
    o_rhs: u32, o_li: u32, o_rpos: u32, nnz: u32,
    // The assembly's (assemble.wgsl): sizes, then offsets in sym, then in num.
    nbond: u32, ntrip: u32, ndg: u32, nnode: u32,
    o_bt: u32, o_tt: u32, o_gptr: u32, o_gidx: u32,
    o_dg: u32, o_bg: u32, o_tg: u32, o_u: u32,
    o_scr: u32, o_sc: u32,
    // The solves by levels (BlockImage's f_* and b_*): level counts, then offsets in sym.
    nlf: u32, nlb: u32,
    o_flvl: u32, o_frow: u32, o_fptr: u32, o_fcol: u32,
    o_fpos: u32, o_blvl: u32, o_bcol: u32, o_fplan: u32,
    // The solves' teams by level (BlockImage::solve_plan): forward, then backward.
    o_splan: u32,
    // The evaluation's (eval.wgsl): offsets in sym, then in num.
    o_dof: u32, o_iptr: u32, o_ient: u32,
    o_tr: u32, o_fo: u32, o_es: u32, pad0: u32,
}

// Per slot and round, written by the host before each round: what the round does for the slot
// (OP_*), and the factorisation's flag and progress.
struct Ctl {
    stat: u32, prog: u32, op: u32, pad0: u32,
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
var<workgroup> w_fail: atomic<u32>;
var<workgroup> w_red: array<f64, 2u * WG>;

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

// Block t of a row's pattern (L_ki, i = r_idx[t]): Y = L_ii^-1 X_i, returned as
// (y0, y1, y2, y3) = row-major Y, and X_j -= L_ji Y for the rows j < k of column i, the blocks
// above L_ki, rows of earlier levels (distinct j: no conflicts), shared by the lanes of a team
// (every lane computes the same Y).
fn block_step(f: Info, t: u32, lane: u32, team: u32) -> array<f64, 4> {
    let i = sym[f.o_ridx + t];
    let r00 = num[f.o_d + 3u * i];
    let l10 = num[f.o_d + 3u * i + 1u];
    let r11 = num[f.o_d + 3u * i + 2u];
    let xo = f.o_x + 4u * i;
    let y0 = num[xo] * r00;
    let y1 = num[xo + 1u] * r00;
    let y2 = (num[xo + 2u] - l10 * y0) * r11;
    let y3 = (num[xo + 3u] - l10 * y1) * r11;
    let pk = sym[f.o_rpos + t];
    for (var p = sym[f.o_lptr + i] + lane; p < pk; p += team) {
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
    return array<f64, 4>(y0, y1, y2, y3);
}

// After block t's step: X_i cleared for the next factorisation, L_ki = Y^T stored with its row.
fn block_store(f: Info, k: u32, t: u32, y: array<f64, 4>) {
    let i = sym[f.o_ridx + t];
    for (var c = 0u; c < 4u; c++) {
        num[f.o_x + 4u * i + c] = f64(0.0);
    }
    let pk = sym[f.o_rpos + t];
    let lo4 = f.o_lx + 4u * pk;
    num[lo4] = y[0];
    num[lo4 + 1u] = y[2];
    num[lo4 + 2u] = y[1];
    num[lo4 + 3u] = y[3];
    aux[f.o_li + pk] = k;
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
        if (c.op & OP_FACTOR) != 0u && c.stat == 1u {
            w_hi = f.nlf;
        }
        atomicStore(&w_fail, 0u);
    }
    let lo = workgroupUniformLoad(&w_lo);
    let hi = workgroupUniformLoad(&w_hi);
    if lo == 0u && hi > 0u {
        // A new factorisation: the accumulator clear.
        for (var i = lid; i < f.nb; i += WG) {
            for (var q = 0u; q < 4u; q++) {
                num[f.o_x + 4u * i + q] = f64(0.0);
            }
        }
        sync();
    }
    // OP_RELATIVE: the shift is a multiple of the last assembly's diagonal scale.
    var mu = shift[r];
    if (ctl[r].op & OP_RELATIVE) != 0u {
        mu = mu * num[f.o_sc + 1u];
    }
    var spent = 0u;
    var lv = lo;
    loop {
        if lv >= hi || spent >= BUDGET {
            break;
        }
        // The level's rows, `WG / team` at a time, each on a team of `team` threads.
        let team = sym[f.o_fplan + 2u * lv];
        let teams = WG / team;
        let me = lid / team;
        let lane = lid % team;
        let q1 = sym[f.o_flvl + lv + 1u];
        for (var base = sym[f.o_flvl + lv]; base < q1; base += teams) {
            let q = base + me;
            let on = q < q1;
            var k = 0u;
            var n_t = 0u;
            var dk0 = f64(0.0);
            var dk1 = f64(0.0);
            var dk3 = f64(0.0);
            if on {
                k = sym[f.o_frow + q];
                n_t = sym[f.o_rptr + k + 1u] - sym[f.o_rptr + k];
                // x_i = A_ik for the blocks of A's column k (rows i < k).
                let a1 = sym[f.o_aptr + k + 1u];
                for (var p = sym[f.o_aptr + k] + lane; p < a1; p += team) {
                    let i = sym[f.o_arow + p];
                    let sl = f.o_aslot + 4u * p;
                    for (var c = 0u; c < 4u; c++) {
                        num[f.o_x + 4u * i + c] = at(f.o_vals, sym[sl + c]);
                    }
                }
                let ds = f.o_dslot + 3u * k;
                dk0 = at(f.o_vals, sym[ds]) + mu;
                dk1 = at(f.o_vals, sym[ds + 1u]);
                dk3 = at(f.o_vals, sym[ds + 2u]) + mu;
            }
            if team == 1u {
                // A row per thread, no barriers.
                if on {
                    for (var s = 0u; s < n_t; s++) {
                        let t = sym[f.o_rptr + k] + s;
                        let y = block_step(f, t, 0u, 1u);
                        dk0 = dk0 - (y[0] * y[0] + y[2] * y[2]);
                        dk1 = dk1 - (y[0] * y[1] + y[2] * y[3]);
                        dk3 = dk3 - (y[1] * y[1] + y[3] * y[3]);
                        block_store(f, k, t, y);
                    }
                }
            } else {
                // The teams in lock step, as many steps as the pass's first row has blocks
                // (the longest), a barrier each.
                let k0 = sym[f.o_frow + base];
                let steps = sym[f.o_rptr + k0 + 1u] - sym[f.o_rptr + k0];
                sync();
                for (var s = 0u; s < steps; s++) {
                    let live = on && s < n_t;
                    let t = sym[f.o_rptr + k] + s;
                    var y = array<f64, 4>(f64(0.0), f64(0.0), f64(0.0), f64(0.0));
                    if live {
                        y = block_step(f, t, lane, team);
                        dk0 = dk0 - (y[0] * y[0] + y[2] * y[2]);
                        dk1 = dk1 - (y[0] * y[1] + y[2] * y[3]);
                        dk3 = dk3 - (y[1] * y[1] + y[3] * y[3]);
                    }
                    sync();
                    if live && lane == 0u {
                        block_store(f, k, t, y);
                    }
                }
            }
            // Cholesky of the 2x2 diagonal block (the team's lane 0).
            if on && lane == 0u {
                var ok = dk0 > f64(0.0);
                let m00 = sqrt(dk0);
                let m10 = dk1 / m00;
                let sc = dk3 - m10 * m10;
                ok = ok && sc > f64(0.0) && finite(sc);
                if ok {
                    num[f.o_d + 3u * k] = f64(1.0) / m00;
                    num[f.o_d + 3u * k + 1u] = m10;
                    num[f.o_d + 3u * k + 2u] = f64(1.0) / sqrt(sc);
                } else {
                    atomicStore(&w_fail, 1u);
                }
            }
        }
        // The level's blocks and diagonals, visible to the next level's rows.
        sync();
        if lid == 0u {
            w_ok = atomicLoad(&w_fail);
            if w_ok != 0u {
                ctl[r].stat = 0u;
            }
        }
        if workgroupUniformLoad(&w_ok) != 0u {
            break;
        }
        spent += sym[f.o_fplan + 2u * lv + 1u];
        lv++;
    }
    if lid == 0u && hi > lo {
        ctl[r].prog = lv;
    }
}

// The sums of (s0, s1) over each team of `team` lanes (a power of two; lane = lid % team),
// added by a tree in workgroup memory; every lane gets its team's. All of the workgroup's
// threads call it together (its barriers).
fn team_sum(lid: u32, team: u32, s0: f64, s1: f64) -> array<f64, 2> {
    w_red[2u * lid] = s0;
    w_red[2u * lid + 1u] = s1;
    workgroupBarrier();
    let lane = lid % team;
    for (var h = team / 2u; h > 0u; h = h / 2u) {
        if lane < h {
            w_red[2u * lid] = w_red[2u * lid] + w_red[2u * (lid + h)];
            w_red[2u * lid + 1u] = w_red[2u * lid + 1u] + w_red[2u * (lid + h) + 1u];
        }
        workgroupBarrier();
    }
    let head = lid - lane;
    let out = array<f64, 2>(w_red[2u * head], w_red[2u * head + 1u]);
    // Every lane has read its sum before the next call writes.
    workgroupBarrier();
    return out;
}

// Where row (or column) k's gather starts: from its right-hand side for a team of one, which
// subtracts its blocks from it in the CPU's order; from zero for a larger team's lanes, whose
// partial sums `gathered` adds to it.
fn gather_from(b: u32, k: u32, team: u32) -> array<f64, 2> {
    if team == 1u {
        return array<f64, 2>(num[b + 2u * k], num[b + 2u * k + 1u]);
    }
    return array<f64, 2>(f64(0.0), f64(0.0));
}

// Row (or column) k's gathered value: a team of one's own; a larger team's partial sums added by
// a tree, then to the right-hand side. All of the workgroup's threads call it together.
fn gathered(lid: u32, team: u32, b: u32, k: u32, s0: f64, s1: f64) -> array<f64, 2> {
    if team == 1u {
        return array<f64, 2>(s0, s1);
    }
    let sum = team_sum(lid, team, s0, s1);
    return array<f64, 2>(num[b + 2u * k] + sum[0], num[b + 2u * k + 1u] + sum[1]);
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
        let factored = (c.op & OP_FACTOR) == 0u || (c.stat == 1u && c.prog == f.nlf);
        if (c.op & OP_SOLVE) != 0u && factored {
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
        let team = sym[f.o_splan + lv];
        let teams = WG / team;
        let lane = lid % team;
        let t1 = sym[f.o_flvl + lv + 1u];
        for (var base = sym[f.o_flvl + lv]; base < t1; base += teams) {
            let q = base + lid / team;
            let on = q < t1;
            var k = 0u;
            var a0 = f64(0.0);
            var a1 = f64(0.0);
            if on {
                k = sym[f.o_frow + q];
                let start = gather_from(b, k, team);
                a0 = start[0];
                a1 = start[1];
                for (var e = sym[f.o_fptr + k] + lane; e < sym[f.o_fptr + k + 1u]; e += team) {
                    let i = sym[f.o_fcol + e];
                    let lo4 = f.o_lx + 4u * sym[f.o_fpos + e];
                    let z0 = num[b + 2u * i];
                    let z1 = num[b + 2u * i + 1u];
                    a0 = a0 - (num[lo4] * z0 + num[lo4 + 1u] * z1);
                    a1 = a1 - (num[lo4 + 2u] * z0 + num[lo4 + 3u] * z1);
                }
            }
            let a = gathered(lid, team, b, k, a0, a1);
            a0 = a[0];
            a1 = a[1];
            if on && lane == 0u {
                let r00 = num[f.o_d + 3u * k];
                let l10 = num[f.o_d + 3u * k + 1u];
                let r11 = num[f.o_d + 3u * k + 2u];
                let z0 = a0 * r00;
                num[b + 2u * k] = z0;
                num[b + 2u * k + 1u] = (a1 - l10 * z0) * r11;
            }
        }
        sync();
    }
    // Backward: L^T x = z, level by level, a team per column of L (row of L^T).
    for (var lv = 0u; lv < nlb; lv++) {
        let team = sym[f.o_splan + nlf + lv];
        let teams = WG / team;
        let lane = lid % team;
        let t1 = sym[f.o_blvl + lv + 1u];
        for (var base = sym[f.o_blvl + lv]; base < t1; base += teams) {
            let q = base + lid / team;
            let on = q < t1;
            var c = 0u;
            var b0 = f64(0.0);
            var b1 = f64(0.0);
            if on {
                c = sym[f.o_bcol + q];
                let start = gather_from(b, c, team);
                b0 = start[0];
                b1 = start[1];
                let p1 = sym[f.o_lptr + c + 1u];
                for (var p = sym[f.o_lptr + c] + lane; p < p1; p += team) {
                    let k = aux[f.o_li + p];
                    let lo4 = f.o_lx + 4u * p;
                    b0 = b0 - (num[lo4] * num[b + 2u * k] + num[lo4 + 2u] * num[b + 2u * k + 1u]);
                    b1 = b1 - (num[lo4 + 1u] * num[b + 2u * k] + num[lo4 + 3u] * num[b + 2u * k + 1u]);
                }
            }
            let g = gathered(lid, team, b, c, b0, b1);
            b0 = g[0];
            b1 = g[1];
            if on && lane == 0u {
                let r00 = num[f.o_d + 3u * c];
                let l10 = num[f.o_d + 3u * c + 1u];
                let r11 = num[f.o_d + 3u * c + 2u];
                let x1 = b1 * r11;
                num[b + 2u * c] = (b0 - l10 * x1) * r00;
                num[b + 2u * c + 1u] = x1;
            }
        }
        sync();
    }
}
