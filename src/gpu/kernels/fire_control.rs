//! Twin of `shaders/fire_control.wgsl`.

use super::*;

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
