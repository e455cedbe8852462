//! CPU twins of the shaders: one function per kernel, with the kernel's name, doing the same
//! arithmetic on the same packed buffers in the same order (per-node gather order, reduction
//! tree). `*_matches_cpu_reference` tests run a kernel and its twin on the same state.
//! [`iterate`] runs one iteration of a layout's kernel sequence, so a whole batch can also be
//! relaxed by the twins alone.

use super::batch::Batch;
use super::types::*;
use crate::real::Real;
use crate::solve::cg::CgParams;
use crate::solve::fire::FireParams;

/// The device buffers of a batch, mirrored on the host.
#[derive(Clone, Debug, PartialEq)]
pub struct State<T> {
    pub u: Vec<T>,
    pub v: Vec<T>,
    pub f: Vec<T>,
    pub work: Vec<T>,
    pub ctl: Vec<Ctl>,
    pub scal: Vec<Scal<T>>,
    pub log: Vec<u32>,
}

/// A parameter or literal in the kernel's precision (`T::from_f64`).
fn real<T: Real>(x: f64) -> T {
    T::from_f64(x)
}

/// Initial device state: zero displacements, every realization at protocol step 1 in
/// `MODE_INIT`, force tolerance `tol` (relative to each realization's force scale).
pub fn init_state<T: GpuReal>(b: &Batch<T>, tol: f64) -> State<T> {
    let nn2 = (2 * b.params.nn as usize).max(4);
    State {
        u: vec![T::zero(); nn2],
        v: vec![T::zero(); nn2],
        f: vec![T::zero(); nn2],
        work: vec![T::zero(); b.work_len],
        ctl: b
            .ranges
            .iter()
            .map(|rg| {
                if rg.n_nodes == 0 {
                    // An empty realization (a slotted batch's padding owner) is done at once.
                    Ctl {
                        mode: MODE_DONE,
                        ..Ctl::default()
                    }
                } else {
                    start_ctl()
                }
            })
            .collect(),
        scal: b.scale.iter().map(|&s| start_scal(s, tol)).collect(),
        log: vec![0; b.log_len],
    }
}

/// The integer state a realization starts its protocol in.
pub fn start_ctl() -> Ctl {
    Ctl {
        mode: MODE_INIT,
        step: 1,
        evals: 1,
        fresh: 1,
        ..Ctl::default()
    }
}

/// The real state a realization of force scale `scale` starts its protocol in, with stop
/// tolerance `tol`.
pub fn start_scal<T: GpuReal>(scale: T, tol: f64) -> Scal<T> {
    let fp = FireParams::default();
    let cp = CgParams::default();
    Scal {
        dt: real(fp.dt_start),
        alpha: real(fp.alpha_start),
        scale,
        tol: real(tol),
        a_prev: real(cp.a_start),
        ..Scal::default()
    }
}

#[inline]
fn dot2<T: Real>(a: [T; 2], b: [T; 2]) -> T {
    a[0] * b[0] + a[1] * b[1]
}

#[inline]
fn cross2<T: Real>(a: [T; 2], b: [T; 2]) -> T {
    a[0] * b[1] - a[1] * b[0]
}

#[inline]
fn ld2<T: Real>(u: &[T], i: u32) -> [T; 2] {
    [u[2 * i as usize], u[2 * i as usize + 1]]
}

#[inline]
fn sub<T: Real>(a: [T; 2], b: [T; 2]) -> [T; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

#[inline]
fn add<T: Real>(a: [T; 2], b: [T; 2]) -> [T; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

fn rest_of<T: Real>(b: &Batch<T>, s: &State<T>, bond: usize, r: usize) -> T {
    let p = &b.params;
    let step = s.ctl[r].step;
    let steps = b.ranges[r].steps;
    let rf = b.stat[p.o_rest as usize + bond];
    if step >= steps {
        return rf;
    }
    let l = b.stat[p.o_len0 as usize + bond];
    let fr = T::from_f64(step as f64) / T::from_f64(steps as f64);
    l + (rf - l) * fr
}

/// Twin of `bond_force.wgsl`.
pub fn bond_force<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    let p = &b.params;
    for bond in 0..p.nb as usize {
        let r = b.idx[p.o_bown as usize + bond] as usize;
        if s.ctl[r].eval == 0 {
            continue;
        }
        let i = b.idx[p.o_bi as usize + bond];
        let j = b.idx[p.o_bj as usize + bond];
        let o = p.o_e0 as usize + 2 * bond;
        let e0 = [b.stat[o], b.stat[o + 1]];
        let len0 = b.stat[p.o_len0 as usize + bond];
        let k = b.stat[p.o_k as usize + bond];
        let rest = rest_of(b, s, bond, r);
        let du = sub(ld2(&s.u, j), ld2(&s.u, i));
        let d = add(e0, du);
        let len = dot2(d, d).sqrt();
        let ext = (real::<T>(2.0) * dot2(e0, du) + dot2(du, du)) / (len + len0);
        let st = ext + (len0 - rest);
        let mut fb = [T::zero(); 2];
        if len > T::zero() {
            let m = -k * st / len;
            fb = [m * d[0], m * d[1]];
        }
        let w = p.o_fb as usize + 2 * bond;
        s.work[w] = fb[0];
        s.work[w + 1] = fb[1];
    }
}

/// Twin of `triplet_force.wgsl`.
pub fn triplet_force<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    let p = &b.params;
    for m in 0..p.nt as usize {
        let r = b.idx[p.o_town as usize + m] as usize;
        if s.ctl[r].eval == 0 {
            continue;
        }
        let j = b.idx[p.o_tj as usize + m];
        let i = b.idx[p.o_ti as usize + m];
        let k = b.idx[p.o_tk as usize + m];
        let oa = p.o_e0a as usize + 2 * m;
        let ob = p.o_e0b as usize + 2 * m;
        let e0a = [b.stat[oa], b.stat[oa + 1]];
        let e0b = [b.stat[ob], b.stat[ob + 1]];
        let cc = b.stat[p.o_c as usize + m];
        let ui = ld2(&s.u, i);
        let da = sub(ld2(&s.u, j), ui);
        let db = sub(ld2(&s.u, k), ui);
        let a = add(e0a, da);
        let bv = add(e0b, db);
        let cr = cross2(e0a, e0b) + cross2(e0a, db) + cross2(da, e0b) + cross2(da, db);
        let aa = dot2(a, a);
        let bb = dot2(bv, bv);
        let mut fj = [T::zero(); 2];
        let mut fk = [T::zero(); 2];
        if aa > T::zero() && bb > T::zero() {
            let inv = T::one() / (aa * bb).sqrt();
            let sn = cr * inv;
            let mj = -cc * sn / aa;
            let mk = cc * sn / bb;
            fj = [-mj * a[1], mj * a[0]];
            fk = [-mk * bv[1], mk * bv[0]];
        }
        let o = p.o_ft as usize + 4 * m;
        s.work[o] = fj[0];
        s.work[o + 1] = fj[1];
        s.work[o + 2] = fk[0];
        s.work[o + 3] = fk[1];
    }
}

/// Twin of `node_gather.wgsl`.
pub fn node_gather<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    let p = &b.params;
    let (fb, ft) = (p.o_fb as usize, p.o_ft as usize);
    for n in 0..p.nn as usize {
        if s.ctl[b.idx[p.o_nown as usize + n] as usize].eval == 0 {
            continue;
        }
        let (mut fx, mut fy) = (T::zero(), T::zero());
        let q0 = b.idx[p.o_csr as usize + n] as usize;
        let q1 = b.idx[p.o_csr as usize + n + 1] as usize;
        for q in q0..q1 {
            let ent = b.idx[p.o_inc as usize + q];
            let id = (ent >> 3) as usize;
            let w = &s.work;
            match ent & 7 {
                ROLE_BOND_J => {
                    fx += w[fb + 2 * id];
                    fy += w[fb + 2 * id + 1];
                }
                ROLE_BOND_I => {
                    fx -= w[fb + 2 * id];
                    fy -= w[fb + 2 * id + 1];
                }
                ROLE_TRIP_J => {
                    fx += w[ft + 4 * id];
                    fy += w[ft + 4 * id + 1];
                }
                ROLE_TRIP_K => {
                    fx += w[ft + 4 * id + 2];
                    fy += w[ft + 4 * id + 3];
                }
                _ => {
                    let o = ft + 4 * id;
                    fx -= w[o] + w[o + 2];
                    fy -= w[o + 1] + w[o + 3];
                }
            }
        }
        if b.idx[p.o_free as usize + n] == 0 {
            fx = T::zero();
            fy = T::zero();
        }
        s.f[2 * n] = fx;
        s.f[2 * n + 1] = fy;
    }
}

/// The workgroup tree over the wg partials (stride wg/2 down to 1).
fn tree<T: Real>(mut x: Vec<T>, op: impl Fn(T, T) -> T) -> T {
    let mut w = x.len() / 2;
    while w > 0 {
        for l in 0..w {
            x[l] = op(x[l], x[l + w]);
        }
        w /= 2;
    }
    x[0]
}

/// WGSL `max` for non-NaN inputs.
fn wmax<T: Real>(a: T, b: T) -> T {
    if b > a {
        b
    } else {
        a
    }
}

fn wmin<T: Real>(a: T, b: T) -> T {
    if b < a {
        b
    } else {
        a
    }
}

/// Twin of `reduce_forces.wgsl` for realization `r`.
pub fn reduce_forces_one<T: GpuReal>(b: &Batch<T>, s: &mut State<T>, r: usize) {
    let mode = s.ctl[r].mode;
    if mode == MODE_DONE || mode == MODE_INIT {
        return;
    }
    let p = &b.params;
    let rg = b.ranges[r];
    let cg = p.method == METHOD_CG;
    let wg = p.wg as usize;
    let z = vec![T::zero(); wg];
    let (mut a1, mut a2, mut am, mut a3, mut a4) = (z.clone(), z.clone(), z.clone(), z.clone(), z);
    for lid in 0..wg {
        let (mut s1, mut s2, mut m, mut s3, mut s4) =
            (T::zero(), T::zero(), T::zero(), T::zero(), T::zero());
        let mut q = lid;
        while q < rg.n_nodes as usize {
            let n = rg.node_off as usize + q;
            let (fx, fy) = (s.f[2 * n], s.f[2 * n + 1]);
            let (vx, vy) = (s.v[2 * n], s.v[2 * n + 1]);
            s1 += fx * vx;
            s1 += fy * vy;
            s2 += fx * fx;
            s2 += fy * fy;
            m = wmax(m, fx * fx + fy * fy);
            if cg {
                let ox = s.work[p.o_fo as usize + 2 * n];
                let oy = s.work[p.o_fo as usize + 2 * n + 1];
                s3 += fx * (fx - ox);
                s3 += fy * (fy - oy);
                s4 += ox * ox;
                s4 += oy * oy;
            }
            q += wg;
        }
        (a1[lid], a2[lid], am[lid], a3[lid], a4[lid]) = (s1, s2, m, s3, s4);
    }
    let sc = &mut s.scal[r];
    sc.f_dot_v = tree(a1, |x, y| x + y);
    sc.f_dot_f = tree(a2, |x, y| x + y);
    sc.f_max2 = tree(am, wmax);
    sc.pr_num = tree(a3, |x, y| x + y);
    sc.fo_dot_fo = tree(a4, |x, y| x + y);
}

/// Twin of `reduce_forces.wgsl` (all realizations).
pub fn reduce_forces<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    for r in 0..b.n_real() {
        reduce_forces_one(b, s, r);
    }
}

fn finish_step<T: GpuReal>(
    b: &Batch<T>,
    log: &mut [u32],
    r: usize,
    c: &mut Ctl,
    s: &mut Scal<T>,
    status: u32,
    res: T,
) {
    let at = (b.ranges[r].log_off + 4 * (c.step - 1)) as usize;
    log[at] = c.iter;
    log[at + 1] = c.evals;
    log[at + 2] = status;
    log[at + 3] = res.to_f32().to_bits();
    if status == ST_DIVERGED || c.step >= b.ranges[r].steps {
        c.mode = MODE_DONE;
        c.eval = 0;
        return;
    }
    let fp = FireParams::default();
    c.step += 1;
    c.mode = MODE_RESTART;
    c.eval = 1;
    c.iter = 0;
    c.evals = 1;
    c.n_pos = 0;
    c.n_neg = 0;
    c.backstep = 0;
    c.fresh = 1;
    c.phase = PH_CHECK;
    s.dt = self::real(fp.dt_start);
    s.alpha = self::real(fp.alpha_start);
    s.a_prev = self::real(CgParams::default().a_start);
    s.slope_prev = T::zero();
    if b.params.pause != 0 {
        c.mode = MODE_DONE;
        c.eval = 0;
        c.held = 1;
    }
}

fn drive_check<T: GpuReal>(p: &Params, c: &Ctl, s: &mut Scal<T>) -> u32 {
    let res = s.f_max2.sqrt() / s.scale;
    s.res_base = res;
    if !(res.is_finite() && s.f_dot_f.is_finite()) {
        return ST_DIVERGED;
    }
    if res <= s.tol {
        return ST_CONVERGED;
    }
    if c.iter >= p.max_iter {
        return ST_MAXITER;
    }
    ST_NONE
}

/// Twin of `control_start` in `common.wgsl`: false when the control does nothing more this pass.
fn control_start(cc: &mut Ctl, stored: &mut Ctl) -> bool {
    if cc.mode == MODE_DONE {
        *stored = *cc;
        return false;
    }
    cc.passes += 1;
    if cc.mode == MODE_INIT {
        cc.mode = MODE_RESTART;
        cc.eval = 1;
        *stored = *cc;
        return false;
    }
    if cc.mode == MODE_RESTART {
        cc.mode = MODE_STEP;
        cc.phase = PH_CHECK;
    }
    true
}

/// Twin of `fire_control.wgsl`.
pub fn fire_control<T: GpuReal>(b: &Batch<T>, st: &mut State<T>) {
    let fp = FireParams::default();
    for r in 0..b.n_real() {
        let mut cc = st.ctl[r];
        let mut s = st.scal[r];
        cc.eval = 0;
        if !control_start(&mut cc, &mut st.ctl[r]) {
            continue;
        }
        let mut end = drive_check(&b.params, &cc, &mut s);
        if end == ST_NONE {
            cc.backstep = 0;
            if s.f_dot_v > T::zero() {
                cc.n_pos += 1;
                cc.n_neg = 0;
                if cc.n_pos > fp.n_delay {
                    s.dt = wmin(s.dt * real(fp.f_inc), real(fp.dt_max));
                    s.alpha *= real(fp.f_alpha);
                }
            } else {
                cc.n_pos = 0;
                cc.n_neg += 1;
                if cc.n_neg > fp.n_neg_max {
                    end = ST_STALLED;
                    cc.iter += 1;
                } else {
                    if cc.iter >= fp.n_delay {
                        let dt = s.dt * real(fp.f_dec);
                        if dt >= real(fp.dt_min) {
                            s.dt = dt;
                        }
                        s.alpha = real(fp.alpha_start);
                    }
                    cc.backstep = 1;
                }
            }
            if end == ST_NONE {
                cc.eval = 1;
            }
        }
        if end != ST_NONE {
            let res = s.res_base;
            finish_step(b, &mut st.log, r, &mut cc, &mut s, end, res);
        }
        st.ctl[r] = cc;
        st.scal[r] = s;
    }
}

fn owner<T>(b: &Batch<T>, n: usize) -> usize {
    b.idx[b.params.o_nown as usize + n] as usize
}

/// Twin of `fire_velocity.wgsl`.
pub fn fire_velocity<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    for n in 0..b.params.nn as usize {
        let r = owner(b, n);
        let cc = s.ctl[r];
        if cc.mode == MODE_RESTART {
            s.v[2 * n] = T::zero();
            s.v[2 * n + 1] = T::zero();
            continue;
        }
        if cc.mode != MODE_STEP || cc.eval == 0 {
            continue;
        }
        let dt = s.scal[r].dt;
        let (mut vx, mut vy) = (s.v[2 * n], s.v[2 * n + 1]);
        if cc.backstep != 0 {
            let h = real::<T>(0.5) * dt;
            s.u[2 * n] -= h * vx;
            s.u[2 * n + 1] -= h * vy;
            vx = T::zero();
            vy = T::zero();
        }
        s.v[2 * n] = vx + dt * s.f[2 * n];
        s.v[2 * n + 1] = vy + dt * s.f[2 * n + 1];
    }
}

/// Twin of `reduce_velocity.wgsl`.
pub fn reduce_velocity<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    for r in 0..b.n_real() {
        if !(s.ctl[r].mode == MODE_STEP && s.ctl[r].eval != 0) {
            continue;
        }
        let rg = b.ranges[r];
        let wg = b.params.wg as usize;
        let mut part = vec![T::zero(); wg];
        for (lid, pv) in part.iter_mut().enumerate() {
            let mut q = lid;
            let mut acc = T::zero();
            while q < rg.n_nodes as usize {
                let n = rg.node_off as usize + q;
                let (vx, vy) = (s.v[2 * n], s.v[2 * n + 1]);
                acc += vx * vx;
                acc += vy * vy;
                q += wg;
            }
            *pv = acc;
        }
        let vv = tree(part, |x, y| x + y);
        let sc = &mut s.scal[r];
        let vnorm = vv.sqrt();
        let fnorm = sc.f_dot_f.sqrt();
        let a = sc.alpha;
        sc.vv = vv;
        sc.mix = if fnorm > T::zero() {
            a * vnorm / fnorm
        } else {
            T::zero()
        };
        sc.keep = T::one() - a;
        s.ctl[r].iter += 1;
        s.ctl[r].evals += 1;
    }
}

/// Twin of `fire_position.wgsl`.
pub fn fire_position<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    for n in 0..b.params.nn as usize {
        let r = owner(b, n);
        if s.ctl[r].mode != MODE_STEP || s.ctl[r].eval == 0 {
            continue;
        }
        let sc = s.scal[r];
        for x in [2 * n, 2 * n + 1] {
            let vx = sc.keep * s.v[x] + sc.mix * s.f[x];
            s.v[x] = vx;
            s.u[x] += sc.dt * vx;
        }
    }
}

fn cg_accept<T: Real>(cc: &mut Ctl, s: &mut Scal<T>) {
    s.a_prev = s.a;
    s.slope_prev = s.s0;
    s.beta = if s.fo_dot_fo > T::zero() {
        wmax(s.pr_num / s.fo_dot_fo, T::zero())
    } else {
        T::zero()
    };
    cc.op = OP_DIR;
    cc.iter += 1;
    cc.phase = PH_CHECK;
}

/// Twin of `cg_control.wgsl`.
pub fn cg_control<T: GpuReal>(b: &Batch<T>, st: &mut State<T>) {
    let cp = CgParams::default();
    for r in 0..b.n_real() {
        let mut cc = st.ctl[r];
        let mut s = st.scal[r];
        cc.eval = 0;
        cc.op = OP_NONE;
        if !control_start(&mut cc, &mut st.ctl[r]) {
            continue;
        }
        let mut end = ST_NONE;
        if cc.phase == PH_CHECK {
            end = drive_check(&b.params, &cc, &mut s);
            if end == ST_NONE {
                let mut s0 = -s.f_dot_v;
                cc.restart_d = 0;
                if cc.fresh != 0 {
                    s0 = -s.f_dot_f;
                    cc.restart_d = 1;
                    cc.fresh = 0;
                } else if !(s0 < T::zero()) {
                    cc.restart_d = 1;
                    s0 = -s.f_dot_f;
                }
                if !(s0 < T::zero()) {
                    end = ST_STALLED;
                    cc.iter += 1;
                } else {
                    let mut a = s.a_prev;
                    if cc.iter != 0 && s.slope_prev < T::zero() {
                        a = wmin(s.a_prev * s.slope_prev / s0, s.a_prev * real(10.0));
                    }
                    s.s0 = s0;
                    s.a = a;
                    s.lo = T::zero();
                    s.s_lo = s0;
                    cc.has_hi = 0;
                    cc.hi_inf = 0;
                    cc.has_best = 0;
                    cc.side = 0;
                    s.a_last = T::zero();
                    cc.n_ls = 0;
                    cc.op = OP_START;
                    cc.eval = 1;
                    cc.evals += 1;
                    cc.phase = PH_EVAL;
                }
            }
        } else if cc.phase == PH_EVAL {
            let sl = -s.f_dot_v;
            let a = s.a;
            cc.n_ls += 1;
            s.a_last = a;
            let mut stop = false;
            if !(sl.is_finite() && s.f_dot_f.is_finite()) {
                cc.has_hi = 1;
                cc.hi_inf = 1;
                s.hi = a;
                s.a = s.lo + (a - s.lo) * real(0.1);
            } else {
                if cc.has_best == 0 || sl.abs() < s.best_s {
                    cc.has_best = 1;
                    s.best_a = a;
                    s.best_s = sl.abs();
                }
                if sl.abs() <= real::<T>(cp.sigma) * s.s0.abs() {
                    stop = true;
                } else {
                    if sl > T::zero() {
                        if cc.side == 1 {
                            s.s_lo *= real(0.5);
                        }
                        cc.side = 1;
                        cc.has_hi = 1;
                        cc.hi_inf = 0;
                        s.hi = a;
                        s.s_hi = sl;
                    } else {
                        if cc.side == 2 && cc.has_hi != 0 {
                            s.s_hi *= real(0.5);
                        }
                        cc.side = 2;
                        s.lo = a;
                        s.s_lo = sl;
                    }
                    if cc.has_hi != 0 && cc.hi_inf == 0 {
                        let x = s.lo - s.s_lo * (s.hi - s.lo) / (s.s_hi - s.s_lo);
                        let w = s.hi - s.lo;
                        s.a = wmin(wmax(x, s.lo + w * real(0.01)), s.hi - w * real(0.01));
                    } else if cc.has_hi != 0 {
                        s.a = s.lo + (s.hi - s.lo) * real(0.5);
                    } else {
                        let x = if s.s_lo > s.s0 {
                            s.lo - s.s_lo * s.lo / (s.s_lo - s.s0)
                        } else {
                            s.lo * real(8.0)
                        };
                        s.a = wmin(wmax(x, s.lo * real(2.0)), s.lo * real(8.0));
                    }
                }
            }
            if !stop && cc.n_ls as usize >= cp.max_evals {
                stop = true;
            }
            if !stop {
                cc.op = OP_TRIAL;
                cc.eval = 1;
                cc.evals += 1;
            } else if cc.has_best == 0 || !(s.best_a > T::zero()) {
                cc.op = OP_RESTORE;
                end = ST_STALLED;
                cc.iter += 1;
            } else if s.best_a != s.a_last {
                s.a = s.best_a;
                cc.op = OP_TRIAL;
                cc.eval = 1;
                cc.evals += 1;
                cc.phase = PH_REEVAL;
            } else {
                s.a = s.best_a;
                cg_accept(&mut cc, &mut s);
            }
        } else {
            cg_accept(&mut cc, &mut s);
        }
        if end != ST_NONE {
            let op = cc.op;
            let res = s.res_base;
            finish_step(b, &mut st.log, r, &mut cc, &mut s, end, res);
            cc.op = op;
        }
        st.ctl[r] = cc;
        st.scal[r] = s;
    }
}

/// Twin of `cg_update.wgsl`.
pub fn cg_update<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    let p = &b.params;
    let (ub, fo) = (p.o_ub as usize, p.o_fo as usize);
    for n in 0..p.nn as usize {
        let r = owner(b, n);
        let op = s.ctl[r].op;
        let a = s.scal[r].a;
        for x in [2 * n, 2 * n + 1] {
            match op {
                OP_START => {
                    if s.ctl[r].restart_d != 0 {
                        s.v[x] = s.f[x];
                    }
                    s.work[ub + x] = s.u[x];
                    s.work[fo + x] = s.f[x];
                    s.u[x] = s.work[ub + x] + a * s.v[x];
                }
                OP_TRIAL => s.u[x] = s.work[ub + x] + a * s.v[x],
                OP_RESTORE => {
                    s.u[x] = s.work[ub + x];
                    s.f[x] = s.work[fo + x];
                }
                OP_DIR => s.v[x] = s.f[x] + s.scal[r].beta * s.v[x],
                _ => {}
            }
        }
    }
}

/// One force evaluation of every realization whose `eval` flag is set.
pub fn evaluate<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    bond_force(b, s);
    triplet_force(b, s);
    node_gather(b, s);
}

/// One iteration of the kernel sequence (multi-dispatch order; the persistent kernel does the
/// same per realization).
pub fn iterate<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    reduce_forces(b, s);
    if b.params.method == METHOD_FIRE {
        fire_control(b, s);
        fire_velocity(b, s);
        reduce_velocity(b, s);
        fire_position(b, s);
    } else {
        cg_control(b, s);
        cg_update(b, s);
    }
    evaluate(b, s);
}

/// Twin of `persistent.wgsl`: `P.iters` iterations.
pub fn persistent<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    for _ in 0..b.params.iters {
        if s.ctl.iter().all(|c| c.mode == MODE_DONE) {
            break;
        }
        iterate(b, s);
    }
}
