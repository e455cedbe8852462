//! Twin of `shaders/persistent.wgsl`.

use super::*;

/// Twin of `persistent.wgsl`: `P.iters` iterations.
pub fn persistent<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    for _ in 0..b.params.iters {
        if s.ctl.iter().all(|c| c.mode == MODE_DONE) {
            break;
        }
        iterate(b, s);
    }
}
