//! Twin of `shaders/cg_update.wgsl`.

use super::*;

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
