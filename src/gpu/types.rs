//! The `#[repr(C)]` structs shared with the shaders (`shaders/common.wgsl`), the precision trait
//! of the GPU path and the comparison [`Tolerance`]. A test checks every struct's field offsets
//! and size against the WGSL layout computed by naga.

use crate::real::Real;
use bytemuck::{Pod, Zeroable};

/// Default workgroup size of every kernel (`WG` in the prelude) on hardware adapters.
pub(crate) const WG: u32 = 64;
/// Workgroup size on software adapters (lavapipe): its barriers switch between SIMD-8
/// invocation groups, so a small workgroup is several times faster there.
pub(crate) const WG_SOFTWARE: u32 = 16;

/// Defines the state constants shared with the shaders once: as Rust `pub const`s, and as the
/// table [`STATE_CONSTANTS`] that the host writes into the WGSL prelude (`device::shader_source`),
/// so the two cannot drift.
macro_rules! state_constants {
    ($($(#[doc = $doc:literal])* $name:ident = $v:literal;)*) => {
        $( $(#[doc = $doc])* pub const $name: u32 = $v; )*
        /// Every state constant by name, as written into the WGSL prelude.
        pub const STATE_CONSTANTS: &[(&str, u32)] = &[$((stringify!($name), $v)),*];
    };
}

state_constants! {
    /// Ctl.mode: protocol finished (or diverged, or held for the host): costs nothing any more.
    MODE_DONE = 0;
    /// Ctl.mode: minimising.
    MODE_STEP = 1;
    /// Ctl.mode: a protocol step just began: forces are evaluated this pass.
    MODE_RESTART = 2;
    /// Ctl.mode: nothing evaluated yet.
    MODE_INIT = 3;
    /// Step status, as `solve::Status`.
    ST_CONVERGED = 0;
    ST_MAXITER = 1;
    ST_DIVERGED = 2;
    ST_STALLED = 3;
    /// No decision yet (the drive loop goes on).
    ST_NONE = 99;
    METHOD_FIRE = 0;
    METHOD_CG = 1;
    /// Roles of a CSR incidence entry (entry = id << 3 | role): +f_bond.
    ROLE_BOND_J = 0;
    /// -f_bond.
    ROLE_BOND_I = 1;
    /// +f_j of a hinge.
    ROLE_TRIP_J = 2;
    /// +f_k of a hinge.
    ROLE_TRIP_K = 3;
    /// -(f_j + f_k) of a hinge.
    ROLE_TRIP_I = 4;
    /// CG node operations: none.
    OP_NONE = 0;
    /// (d = f if restart_d); ub = u; fo = f; u = ub + a d.
    OP_START = 1;
    /// u = ub + a d.
    OP_TRIAL = 2;
    /// u = ub; f = fo.
    OP_RESTORE = 3;
    /// d = f + beta d.
    OP_DIR = 4;
    /// CG phases.
    PH_CHECK = 0;
    PH_EVAL = 1;
    PH_REEVAL = 2;
    /// BandCtl.op flags: the realization's Hessian is assembled (band_assemble, band_diag).
    BAND_OP_ASSEMBLE = 1;
    /// It is shifted and factorised (band_shift, band_factor).
    BAND_OP_FACTOR = 2;
    /// Its vector is solved with its factor (band_solve).
    BAND_OP_SOLVE = 4;
    /// Its shift is relative: band_shift adds shift x diag (band_diag's scale of the same pass).
    BAND_OP_RELATIVE = 8;
}

/// Batch-wide parameters (uniform): sizes, method, and the section offsets of the packed
/// `idx` (u32), `stat` (real) and `work` (real) buffers.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Params {
    pub n_real: u32,
    pub nn: u32,
    pub nb: u32,
    pub nt: u32,
    pub iters: u32,
    pub method: u32,
    pub max_iter: u32,
    /// Workgroup size the kernels were compiled with.
    pub wg: u32,
    pub o_bi: u32,
    pub o_bj: u32,
    pub o_ti: u32,
    pub o_tj: u32,
    pub o_tk: u32,
    pub o_free: u32,
    pub o_csr: u32,
    pub o_inc: u32,
    pub o_nown: u32,
    pub o_bown: u32,
    pub o_town: u32,
    pub o_e0: u32,
    pub o_len0: u32,
    pub o_k: u32,
    pub o_rest: u32,
    pub o_e0a: u32,
    pub o_e0b: u32,
    pub o_c: u32,
    pub o_fb: u32,
    pub o_ft: u32,
    pub o_ub: u32,
    pub o_fo: u32,
    /// 1: a finished protocol step (but the last) is handed to the host instead of starting the
    /// next one: the realization waits with `mode` = done and `held` = 1 (the hybrid path).
    pub pause: u32,
    pub pad2: u32,
}

/// One realization's ranges in the batch (nodes, bonds, triplets, step log).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Range {
    pub node_off: u32,
    pub n_nodes: u32,
    pub bond_off: u32,
    pub n_bonds: u32,
    pub trip_off: u32,
    pub n_trips: u32,
    pub log_off: u32,
    pub steps: u32,
}

/// Per-realization integer state of the device solver.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Ctl {
    pub mode: u32,
    pub step: u32,
    pub iter: u32,
    pub evals: u32,
    pub n_pos: u32,
    pub n_neg: u32,
    pub backstep: u32,
    pub eval: u32,
    pub phase: u32,
    pub op: u32,
    pub restart_d: u32,
    pub side: u32,
    pub n_ls: u32,
    pub has_hi: u32,
    pub hi_inf: u32,
    pub has_best: u32,
    pub fresh: u32,
    /// 1 while the realization waits for the host between protocol steps (`Params::pause`):
    /// `step` is already the next one, `mode` is done.
    pub held: u32,
    /// Device iterations (passes of the control kernel) this realization has been active in, over
    /// its whole protocol: what it cost the device.
    pub passes: u32,
}

/// Per-realization real state: FIRE scalars, the reductions, and the CG line search.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Scal<T> {
    pub dt: T,
    pub alpha: T,
    pub scale: T,
    pub tol: T,
    /// Reduction f.v (the FIRE power; CG: f.d, the line search's slope).
    pub f_dot_v: T,
    /// Reduction f.f.
    pub f_dot_f: T,
    /// Reduction max over nodes of |f_i|^2 (the residual, squared).
    pub f_max2: T,
    /// CG: f.(f - fo), the Polak–Ribière numerator.
    pub pr_num: T,
    /// CG: fo.fo, its denominator.
    pub fo_dot_fo: T,
    pub vv: T,
    pub mix: T,
    pub keep: T,
    pub a: T,
    pub lo: T,
    pub s_lo: T,
    pub hi: T,
    pub s_hi: T,
    pub best_a: T,
    pub best_s: T,
    pub a_last: T,
    pub s0: T,
    pub a_prev: T,
    pub slope_prev: T,
    pub beta: T,
    pub res_base: T,
    pub pad0: T,
}

// SAFETY: `Scal<T>` is `repr(C)` with every field of the same type `T`, which is `Pod`
// (f32 or f64), so it has no padding and every bit pattern is valid.
unsafe impl<T: GpuReal> Zeroable for Scal<T> {}
// SAFETY: as above.
unsafe impl<T: GpuReal> Pod for Scal<T> {}

/// A precision the kernels are compiled in: the WGSL prelude that defines `real`.
pub trait GpuReal: Real + Pod {
    /// Prepended to the shader sources.
    const PRELUDE: &'static str;
    /// Whether the device needs `Features::SHADER_F64`.
    const NEEDS_F64: bool;
    /// The smallest positive normal number of the precision (`REAL_MIN_POSITIVE`), as f64.
    const MIN_POSITIVE_F64: f64;
    fn to_f32(self) -> f32 {
        self.to_f64() as f32
    }
}

impl GpuReal for f32 {
    /// `finite` tests the exponent bits: WGSL lets an implementation assume that no float is
    /// NaN or infinite, so a float comparison could be folded away.
    const PRELUDE: &'static str = "alias real = f32;\nconst REAL_MAX: real = 3.40282347e38;\nconst REAL_MIN_POSITIVE: real = 1.17549435e-38;\n\
        fn finite(x: real) -> bool { return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u; }\n";
    const NEEDS_F64: bool = false;
    const MIN_POSITIVE_F64: f64 = f32::MIN_POSITIVE as f64;
}

impl GpuReal for f64 {
    /// `finite` tests the exponent bits of the value converted to f32 (naga reads an f64 bitcast
    /// as u64, which needs SHADER_INT64): NaN and infinities stay what they are, and a finite
    /// value beyond the f32 range (3.4e38, where every quantity of this solver is O(1)) counts
    /// as non-finite, a divergence either way.
    const PRELUDE: &'static str = "alias real = f64;\nconst REAL_MAX: real = 1.7976931348623157e308;\nconst REAL_MIN_POSITIVE: real = 2.2250738585072014e-308;\n\
        fn finite(x: real) -> bool { return (bitcast<u32>(f32(x)) & 0x7f800000u) != 0x7f800000u; }\n";
    const NEEDS_F64: bool = true;
    const MIN_POSITIVE_F64: f64 = f64::MIN_POSITIVE;
}

/// A comparison tolerance: `|a - b| <= abs + rel * max(|a|, |b|)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    pub rel: f64,
    pub abs: f64,
}

impl Tolerance {
    /// A kernel against its Rust twin in f32: same arithmetic, differing only where the driver
    /// contracts a*b + c into a fused multiply-add or rounds division/sqrt differently.
    pub const KERNEL_F32: Tolerance = Tolerance {
        rel: 1e-6,
        abs: 1e-12,
    };
    /// A kernel against its Rust twin in f64.
    pub const KERNEL_F64: Tolerance = Tolerance {
        rel: 1e-12,
        abs: 1e-24,
    };
    /// Several device iterations against as many twin iterations in f32: the dynamics amplify
    /// last-bit differences (fused multiply-adds in the driver) over the iterations.
    pub const ITERATED_F32: Tolerance = Tolerance {
        rel: 1e-4,
        abs: 0.0,
    };
    /// Several device iterations against as many twin iterations in f64.
    pub const ITERATED_F64: Tolerance = Tolerance {
        rel: 1e-10,
        abs: 0.0,
    };
    /// A whole relaxation on the device against the CPU solver in f64 (both converged to the
    /// force tolerance 1e-10 of the force scale).
    pub const SOLVE_F64: Tolerance = Tolerance {
        rel: 1e-7,
        abs: 1e-12,
    };
    /// A whole relaxation on the device against the CPU solver in f32 (both converged to the
    /// f32 force tolerance 2e-5): different reduction orders move the end point within the
    /// tolerance ball.
    pub const SOLVE_F32: Tolerance = Tolerance {
        rel: 2e-3,
        abs: 1e-6,
    };

    pub fn check(&self, a: f64, b: f64) -> bool {
        (a - b).abs() <= self.abs + self.rel * a.abs().max(b.abs())
    }

    /// Relative difference |a - b| / max(|a|, |b|, tiny).
    pub fn rel_diff(a: f64, b: f64) -> f64 {
        (a - b).abs() / a.abs().max(b.abs()).max(f64::MIN_POSITIVE)
    }
}
