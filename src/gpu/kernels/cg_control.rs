//! Twin of `shaders/cg_control.wgsl`.

use super::*;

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
