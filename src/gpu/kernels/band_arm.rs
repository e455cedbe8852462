//! Twin of `shaders/band_arm.wgsl`.

use crate::gpu::band::BandCtl;
use crate::gpu::types::GpuReal;

/// Twin of `band_arm.wgsl`: every realization's progress back to 0 (the precision parameter
/// only names the module the kernel is compiled in).
pub fn band_arm<T: GpuReal>(ctl: &mut [BandCtl]) {
    for c in ctl {
        c.prog = 0;
    }
}
