//! Twin of `shaders/fire_velocity.wgsl`.

use super::*;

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
