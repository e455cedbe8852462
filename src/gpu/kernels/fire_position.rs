//! Twin of `shaders/fire_position.wgsl`.

use super::*;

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
