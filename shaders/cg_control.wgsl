// Batched nonlinear CG control, one thread per realization: solve::cg::CgState::step unrolled
// into a state machine with one force evaluation per pass. Phases:
//   CHECK  (forces at the base point u): drive test; descent test (restart along f if needed);
//          initial trial step; op START.
//   EVAL   (forces at u = ub + a d): one iteration of the derivative-only line search (bracket,
//          Illinois-safeguarded secant); op TRIAL for the next point, or accept.
//   REEVAL (forces at the best point, when it was not the last one evaluated): accept.
// Accepting computes beta = max(0, PR) from pr_num = f.(f - fo) and fo_dot_fo = fo.fo; op DIR.

fn cg_accept(c: ptr<function, Ctl>, s: ptr<function, Scal>) {
    (*s).a_prev = (*s).a;
    (*s).slope_prev = (*s).s0;
    var beta: real = 0.0;
    if (*s).fo_dot_fo > 0.0 {
        beta = max((*s).pr_num / (*s).fo_dot_fo, 0.0);
    }
    (*s).beta = beta;
    (*c).op = OP_DIR;
    (*c).iter += 1u;
    (*c).phase = PH_CHECK;
}

fn cg_control_at(r: u32) {
    var c = ctl[r];
    var s = scal[r];
    c.eval = 0u;
    c.op = OP_NONE;
    if !control_start(&c, r) {
        return;
    }
    var end = ST_NONE;
    if c.phase == PH_CHECK {
        end = drive_check(&c, &s);
        if end == ST_NONE {
            var s0 = -s.f_dot_v;
            c.restart_d = 0u;
            if c.fresh != 0u {
                // d = f at the start of a minimisation.
                s0 = -s.f_dot_f;
                c.restart_d = 1u;
                c.fresh = 0u;
            } else if !(s0 < 0.0) {
                c.restart_d = 1u;
                s0 = -s.f_dot_f;
            }
            if !(s0 < 0.0) {
                end = ST_STALLED;
                c.iter += 1u;
            } else {
                var a = s.a_prev;
                if !(c.iter == 0u || !(s.slope_prev < 0.0)) {
                    a = min(s.a_prev * s.slope_prev / s0, s.a_prev * 10.0);
                }
                s.s0 = s0;
                s.a = a;
                s.lo = 0.0;
                s.s_lo = s0;
                c.has_hi = 0u;
                c.hi_inf = 0u;
                c.has_best = 0u;
                c.side = 0u;
                s.a_last = 0.0;
                c.n_ls = 0u;
                c.op = OP_START;
                c.eval = 1u;
                c.evals += 1u;
                c.phase = PH_EVAL;
            }
        }
    } else if c.phase == PH_EVAL {
        let sl = -s.f_dot_v;
        let a = s.a;
        c.n_ls += 1u;
        s.a_last = a;
        var stop = false;
        if !(finite(sl) && finite(s.f_dot_f)) {
            c.has_hi = 1u;
            c.hi_inf = 1u;
            s.hi = a;
            s.a = s.lo + (a - s.lo) * 0.1;
        } else {
            if c.has_best == 0u || abs(sl) < s.best_s {
                c.has_best = 1u;
                s.best_a = a;
                s.best_s = abs(sl);
            }
            if abs(sl) <= CG_SIGMA * abs(s.s0) {
                stop = true;
            } else {
                if sl > 0.0 {
                    if c.side == 1u {
                        s.s_lo = s.s_lo * 0.5;
                    }
                    c.side = 1u;
                    c.has_hi = 1u;
                    c.hi_inf = 0u;
                    s.hi = a;
                    s.s_hi = sl;
                } else {
                    if c.side == 2u && c.has_hi != 0u {
                        s.s_hi = s.s_hi * 0.5;
                    }
                    c.side = 2u;
                    s.lo = a;
                    s.s_lo = sl;
                }
                if c.has_hi != 0u && c.hi_inf == 0u {
                    let x = s.lo - s.s_lo * (s.hi - s.lo) / (s.s_hi - s.s_lo);
                    let w = s.hi - s.lo;
                    s.a = min(max(x, s.lo + w * 0.01), s.hi - w * 0.01);
                } else if c.has_hi != 0u {
                    s.a = s.lo + (s.hi - s.lo) * 0.5;
                } else {
                    var x = s.lo * 8.0;
                    if s.s_lo > s.s0 {
                        x = s.lo - s.s_lo * s.lo / (s.s_lo - s.s0);
                    }
                    s.a = min(max(x, s.lo * 2.0), s.lo * 8.0);
                }
            }
        }
        if !stop && c.n_ls >= CG_MAX_EVALS {
            stop = true;
        }
        if !stop {
            c.op = OP_TRIAL;
            c.eval = 1u;
            c.evals += 1u;
        } else if c.has_best == 0u || !(s.best_a > 0.0) {
            // No usable point: back to the base point, the step stalls.
            c.op = OP_RESTORE;
            end = ST_STALLED;
            c.iter += 1u;
        } else if s.best_a != s.a_last {
            s.a = s.best_a;
            c.op = OP_TRIAL;
            c.eval = 1u;
            c.evals += 1u;
            c.phase = PH_REEVAL;
        } else {
            s.a = s.best_a;
            cg_accept(&c, &s);
        }
    } else {
        cg_accept(&c, &s);
    }
    if end != ST_NONE {
        let op = c.op;
        finish_step(&c, &s, r, end, s.res_base);
        c.op = op;
    }
    ctl[r] = c;
    scal[r] = s;
}

@compute @workgroup_size(WG)
fn cg_control(@builtin(global_invocation_id) g: vec3<u32>) {
    if g.x >= P.n_real {
        return;
    }
    cg_control_at(g.x);
}
