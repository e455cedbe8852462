// Shared declarations of every fibernet kernel. The host prepends a prelude (`real`, REAL_MAX
// and `finite` per precision, gpu::types::GpuReal::PRELUDE; WG; the state constants; the
// FIRE/CG parameters) and concatenates this file with the kernel files into one module (one entry point per file).
// Only + - * / sqrt and comparisons are used on `real`: naga's f64 trigonometric builtins give
// wrong values, so none is used.
//
// Buffers are flat struct-of-arrays over the whole batch; every realization owns a contiguous
// range of nodes, bonds and triplets (`ranges`), and node indices in `idx` are batch-global.

// The state constants (Ctl.mode MODE_*, step status ST_*, METHOD_*, incidence roles ROLE_*,
// CG node operations OP_* and phases PH_*) are written into the prelude by the host from
// gpu::types::STATE_CONSTANTS, where each is defined and documented once.

// FIRE 2.0 and CG parameters (FIRE_DT_START, FIRE_DT_MAX, FIRE_DT_MIN, FIRE_N_DELAY,
// FIRE_N_NEG_MAX, FIRE_F_INC, FIRE_F_DEC, FIRE_ALPHA_START, FIRE_F_ALPHA, CG_SIGMA, CG_MAX_EVALS,
// CG_A_START) are written into the prelude by the host from solve::fire::FireParams::default()
// and solve::cg::CgParams::default(), so the device always runs the CPU's parameters.

struct Params {
    n_real: u32, nn: u32, nb: u32, nt: u32,
    iters: u32, method: u32, max_iter: u32, wg: u32,
    o_bi: u32, o_bj: u32, o_ti: u32, o_tj: u32,
    o_tk: u32, o_free: u32, o_csr: u32, o_inc: u32,
    o_nown: u32, o_bown: u32, o_town: u32, o_e0: u32,
    o_len0: u32, o_k: u32, o_rest: u32, o_e0a: u32,
    o_e0b: u32, o_c: u32, o_fb: u32, o_ft: u32,
    o_ub: u32, o_fo: u32, pause: u32, pad2: u32,
}

struct Range {
    node_off: u32, n_nodes: u32, bond_off: u32, n_bonds: u32,
    trip_off: u32, n_trips: u32, log_off: u32, steps: u32,
}

// Per-realization integer state.
struct Ctl {
    mode: u32, step: u32, iter: u32, evals: u32,
    n_pos: u32, n_neg: u32, backstep: u32, eval: u32,
    phase: u32, op: u32, restart_d: u32, side: u32,
    n_ls: u32, has_hi: u32, hi_inf: u32, has_best: u32,
    fresh: u32, held: u32, passes: u32,
}

// Per-realization real state: FIRE scalars, reductions, CG line search.
struct Scal {
    dt: real, alpha: real, scale: real, tol: real,
    f_dot_v: real, f_dot_f: real, f_max2: real, pr_num: real,
    fo_dot_fo: real, vv: real, mix: real, keep: real,
    a: real, lo: real, s_lo: real, hi: real,
    s_hi: real, best_a: real, best_s: real, a_last: real,
    s0: real, a_prev: real, slope_prev: real, beta: real,
    res_base: real, pad0: real,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> ranges: array<Range>;
@group(0) @binding(2) var<storage, read> idx: array<u32>;
@group(0) @binding(3) var<storage, read> stat: array<real>;
@group(0) @binding(4) var<storage, read_write> u: array<real>;
@group(0) @binding(5) var<storage, read_write> v: array<real>;
@group(0) @binding(6) var<storage, read_write> f: array<real>;
@group(0) @binding(7) var<storage, read_write> work: array<real>;
@group(0) @binding(8) var<storage, read_write> ctl: array<Ctl>;
@group(0) @binding(9) var<storage, read_write> scal: array<Scal>;
@group(0) @binding(10) var<storage, read_write> steplog: array<u32>;

var<workgroup> wg_flag: u32;
var<workgroup> red_a: array<real, WG>;
var<workgroup> red_b: array<real, WG>;
var<workgroup> red_c: array<real, WG>;
var<workgroup> red_d: array<real, WG>;
var<workgroup> red_e: array<real, WG>;

// finite(x) is defined in the prelude, per precision, on the bit pattern (WGSL may assume that
// no float is NaN or infinite, so `abs(x) <= REAL_MAX` could be folded to true).

fn dot2(a: vec2<real>, b: vec2<real>) -> real {
    return a.x * b.x + a.y * b.y;
}

fn cross2(a: vec2<real>, b: vec2<real>) -> real {
    return a.x * b.y - a.y * b.x;
}

fn ld2(i: u32) -> vec2<real> {
    return vec2<real>(u[2u * i], u[2u * i + 1u]);
}

fn stat2(i: u32) -> vec2<real> {
    return vec2<real>(stat[i], stat[i + 1u]);
}

// Bond b's vector d, length |d| and stretch s = |d| - rest at the batch's u
// (energy::bond_stretch: the extension without cancellation).
struct Stretch {
    d: vec2<real>,
    len: real,
    s: real,
}

fn bond_stretch_at(b: u32, rest: real) -> Stretch {
    let i = idx[P.o_bi + b];
    let j = idx[P.o_bj + b];
    let e0 = stat2(P.o_e0 + 2u * b);
    let len0 = stat[P.o_len0 + b];
    let du = ld2(j) - ld2(i);
    let d = e0 + du;
    let len = sqrt(dot2(d, d));
    let ext = (2.0 * dot2(e0, du) + dot2(du, du)) / (len + len0);
    return Stretch(d, len, ext + (len0 - rest));
}

// Both memory and execution barrier over the workgroup (storage writes become visible).
fn sync() {
    storageBarrier();
    workgroupBarrier();
}

// Ends the current protocol step of realization r with `status` and residual `res`: logs it,
// then either finishes the protocol or resets the minimiser for the next step; with P.pause the
// realization then waits for the host (mode done, held = 1), which may replace its positions
// and sets it going (mode init, held = 0: the forces at the new positions are evaluated first).
fn finish_step(c: ptr<function, Ctl>, s: ptr<function, Scal>, r: u32, status: u32, res: real) {
    let at = ranges[r].log_off + 4u * ((*c).step - 1u);
    steplog[at] = (*c).iter;
    steplog[at + 1u] = (*c).evals;
    steplog[at + 2u] = status;
    steplog[at + 3u] = bitcast<u32>(f32(res));
    if status == ST_DIVERGED || (*c).step >= ranges[r].steps {
        (*c).mode = MODE_DONE;
        (*c).eval = 0u;
        return;
    }
    (*c).step += 1u;
    (*c).mode = MODE_RESTART;
    (*c).eval = 1u;
    (*c).iter = 0u;
    (*c).evals = 1u;
    (*c).n_pos = 0u;
    (*c).n_neg = 0u;
    (*c).backstep = 0u;
    (*c).fresh = 1u;
    (*c).phase = PH_CHECK;
    (*s).dt = FIRE_DT_START;
    (*s).alpha = FIRE_ALPHA_START;
    (*s).a_prev = CG_A_START;
    (*s).slope_prev = 0.0;
    if P.pause != 0u {
        (*c).mode = MODE_DONE;
        (*c).eval = 0u;
        (*c).held = 1u;
    }
}

// The start of both control kernels, with c's eval already cleared: a finished realization does
// nothing (c is stored as it is); any other counts the pass (passes); one not yet evaluated has its forces evaluated this pass (init
// -> restart, eval = 1); a restarted step begins minimising (restart -> step, phase check).
// Returns whether the control goes on this pass.
fn control_start(c: ptr<function, Ctl>, r: u32) -> bool {
    if (*c).mode == MODE_DONE {
        ctl[r] = *c;
        return false;
    }
    (*c).passes += 1u;
    if (*c).mode == MODE_INIT {
        (*c).mode = MODE_RESTART;
        (*c).eval = 1u;
        ctl[r] = *c;
        return false;
    }
    if (*c).mode == MODE_RESTART {
        (*c).mode = MODE_STEP;
        (*c).phase = PH_CHECK;
    }
    return true;
}

// The drive loop's test (solve::drive) before a minimiser step: diverged, converged, capped?
fn drive_check(c: ptr<function, Ctl>, s: ptr<function, Scal>) -> u32 {
    let res = sqrt((*s).f_max2) / (*s).scale;
    (*s).res_base = res;
    if !(finite(res) && finite((*s).f_dot_f)) {
        return ST_DIVERGED;
    }
    if res <= (*s).tol {
        return ST_CONVERGED;
    }
    if (*c).iter >= P.max_iter {
        return ST_MAXITER;
    }
    return ST_NONE;
}

// ---- Band kernels of the device Newton (group 1)
// The band kernels (gpu::band; their twins in gpu::kernels apply solve::band per realization)
// run in this module with a second bind group:
//
// * binfo[r]: realization r's free DOFs n, half-bandwidth bw, its offsets into the band buffers
//   (band_off, in values) and into bvec (vec_off), the columns per dispatch of the kernels
//   that run over several dispatches (cols), and the columns per panel of the blocked
//   factorisation and per block of the solves (panel; 0: the factorisation goes column by
//   column in global memory).
// * dofs[node]: the batch node's first free DOF within its realization (NO_DOF when clamped).
// * hess: the assembled Hessians; fac: their shifted factors (the same shape: lower band by
//   columns, value (i, j), j <= i <= j + bw, at band_off + j (bw + 1) + i - j).
// * bvec: one free-DOF vector per realization (right-hand side in, solution out).
// * bscal[r]: the diagonal shift of its next factorisation (absolute), the fraction of the rest
//   length ramp its Hessian is assembled at, and its largest |diagonal entry| (band_diag).
// * bctl[r]: stat (1 when its last factorisation succeeded, 0 when a pivot was not positive),
//   prog (the next column or solve step of a kernel that runs over several dispatches; band_arm
//   clears it), and op (the BAND_OP_* flags of the work it takes part in; the others skip it).

struct BandInfo {
    n: u32, bw: u32, band_off: u32, vec_off: u32,
    cols: u32, panel: u32, pad1: u32, pad2: u32,
}

struct BandScal {
    shift: real, frac: real, diag: real, pad: real,
}

struct BandCtl {
    stat: u32, prog: u32, op: u32, pad: u32,
}

const NO_DOF: u32 = 0xffffffffu;

@group(1) @binding(0) var<storage, read> binfo: array<BandInfo>;
@group(1) @binding(1) var<storage, read> dofs: array<u32>;
@group(1) @binding(2) var<storage, read_write> hess: array<real>;
@group(1) @binding(3) var<storage, read_write> fac: array<real>;
@group(1) @binding(4) var<storage, read_write> bvec: array<real>;
@group(1) @binding(5) var<storage, read_write> bscal: array<BandScal>;
@group(1) @binding(6) var<storage, read_write> bctl: array<BandCtl>;

var<workgroup> band_n: u32;
var<workgroup> band_bw: u32;
var<workgroup> band_bad: u32;
var<workgroup> band_lo: u32;
var<workgroup> band_hi: u32;
var<workgroup> band_pw: u32;
// One panel of band_factor's blocked path: its columns in band storage (value (i, j) at
// (j - j0) (bw + 1) + i - j for panel columns j0 <= j < j0 + panel); PANEL_CAP is set in the
// prelude from the adapter's workgroup memory (gpu::band::panel_capacity).
var<workgroup> band_pan: array<real, PANEL_CAP>;

// Realization r's n and bw into band_n and band_bw, and this dispatch's span of its `steps` n
// column steps (from bctl[r].prog, at most binfo[r].cols; empty once done, when op lacks `flag`,
// or after a failed factorisation), as workgroup-uniform values: barriers sit in loops over them.
fn band_span(r: u32, lid: u32, steps: u32, flag: u32) -> vec2<u32> {
    if lid == 0u {
        let info = binfo[r];
        band_n = info.n;
        band_bw = info.bw;
        band_pw = info.panel;
        let at = bctl[r].prog;
        var end = min(steps * info.n, at + info.cols);
        if bctl[r].stat == 0u || (bctl[r].op & flag) == 0u {
            end = at;
        }
        band_lo = at;
        band_hi = end;
    }
    let lo = workgroupUniformLoad(&band_lo);
    let hi = workgroupUniformLoad(&band_hi);
    return vec2<u32>(lo, hi);
}

// The rest length of bond b of realization r at its ramp fraction (Terms::rest_at_fraction).
fn band_rest(b: u32, r: u32) -> real {
    let rf = stat[P.o_rest + b];
    let f = bscal[r].frac;
    if f >= 1.0 {
        return rf;
    }
    let l = stat[P.o_len0 + b];
    return l + (rf - l) * f;
}
