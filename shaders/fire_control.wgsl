// FIRE 2.0 control, one thread per realization (solve::drive's test, then the scalar part of
// solve::fire::FireState::step: power test, dt/alpha update, whether to step half back).
// Sets ctl.eval when this pass moves the nodes and evaluates forces.

fn fire_control_at(r: u32) {
    var c = ctl[r];
    var s = scal[r];
    c.eval = 0u;
    if !control_start(&c, r) {
        return;
    }
    var end = drive_check(&c, &s);
    if end == ST_NONE {
        c.backstep = 0u;
        if s.f_dot_v > 0.0 {
            c.n_pos += 1u;
            c.n_neg = 0u;
            if c.n_pos > FIRE_N_DELAY {
                s.dt = min(s.dt * FIRE_F_INC, FIRE_DT_MAX);
                s.alpha *= FIRE_F_ALPHA;
            }
        } else {
            c.n_pos = 0u;
            c.n_neg += 1u;
            if c.n_neg > FIRE_N_NEG_MAX {
                end = ST_STALLED;
                c.iter += 1u;
            } else {
                if c.iter >= FIRE_N_DELAY {
                    let dt = s.dt * FIRE_F_DEC;
                    if dt >= FIRE_DT_MIN {
                        s.dt = dt;
                    }
                    s.alpha = FIRE_ALPHA_START;
                }
                c.backstep = 1u;
            }
        }
        if end == ST_NONE {
            c.eval = 1u;
        }
    }
    if end != ST_NONE {
        finish_step(&c, &s, r, end, s.res_base);
    }
    ctl[r] = c;
    scal[r] = s;
}

@compute @workgroup_size(WG)
fn fire_control(@builtin(global_invocation_id) g: vec3<u32>) {
    if g.x >= P.n_real {
        return;
    }
    fire_control_at(g.x);
}
