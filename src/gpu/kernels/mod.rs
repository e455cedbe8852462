//! CPU twins of the shaders: one function per kernel, with the kernel's name, doing the same
//! arithmetic on the same packed buffers in the same order (per-node gather order, reduction
//! tree). `*_matches_cpu_reference` tests run a kernel and its twin on the same state.
//! [`iterate`] runs one iteration of a layout's kernel sequence, so a whole batch can also be
//! relaxed by the twins alone.
//!
//! One file per twin, named as its shader (`shaders/NAME.wgsl` ↔ `kernels/NAME.rs`); this module
//! holds the state, the shared helpers and the twins of `common.wgsl`'s functions.

use super::batch::Batch;
use super::device::{iteration_sequence, KernelId};
use super::types::*;
use crate::real::Real;
use crate::solve::cg::CgParams;
use crate::solve::fire::FireParams;

mod bond_force;
mod triplet_force;
mod node_gather;
mod reduce_forces;
mod fire_control;
mod fire_velocity;
mod reduce_velocity;
mod fire_position;
mod cg_control;
mod cg_update;
mod persistent;
mod band_arm;
mod band_assemble;
mod band_diag;
mod band_shift;
mod band_factor;
mod band_solve;

pub use band_arm::*;
pub use band_assemble::*;
pub use band_diag::*;
pub use band_factor::*;
pub use band_shift::*;
pub use band_solve::*;
pub use bond_force::*;
pub use cg_control::*;
pub use cg_update::*;
pub use fire_control::*;
pub use fire_position::*;
pub use fire_velocity::*;
pub use node_gather::*;
pub use persistent::*;
pub use reduce_forces::*;
pub use reduce_velocity::*;
pub use triplet_force::*;

/// The device buffers of a batch, mirrored on the host.
#[derive(Clone, Debug, PartialEq)]
pub struct State<T> {
    pub u: Vec<T>,
    pub v: Vec<T>,
    pub f: Vec<T>,
    pub work: Vec<T>,
    pub ctl: Vec<Ctl>,
    pub scal: Vec<Scal<T>>,
    pub log: Vec<u32>,
}

/// A parameter or literal in the kernel's precision (`T::from_f64`).
fn real<T: Real>(x: f64) -> T {
    T::from_f64(x)
}

/// Initial device state: zero displacements, every realization at protocol step 1 in
/// `MODE_INIT`, force tolerance `tol` (relative to each realization's force scale).
pub fn init_state<T: GpuReal>(b: &Batch<T>, tol: f64) -> State<T> {
    let nn2 = (2 * b.params.nn as usize).max(4);
    State {
        u: vec![T::zero(); nn2],
        v: vec![T::zero(); nn2],
        f: vec![T::zero(); nn2],
        work: vec![T::zero(); b.work_len],
        ctl: b
            .ranges
            .iter()
            .map(|rg| {
                if rg.n_nodes == 0 {
                    // An empty realization (a slotted batch's padding owner) is done at once.
                    Ctl {
                        mode: MODE_DONE,
                        ..Ctl::default()
                    }
                } else {
                    start_ctl()
                }
            })
            .collect(),
        scal: b.scale.iter().map(|&s| start_scal(s, tol)).collect(),
        log: vec![0; b.log_len],
    }
}

/// The integer state a realization starts its protocol in.
pub(crate) fn start_ctl() -> Ctl {
    Ctl {
        mode: MODE_INIT,
        step: 1,
        evals: 1,
        fresh: 1,
        ..Ctl::default()
    }
}

/// The real state a realization of force scale `scale` starts its protocol in, with stop
/// tolerance `tol`.
pub(crate) fn start_scal<T: GpuReal>(scale: T, tol: f64) -> Scal<T> {
    let fp = FireParams::default();
    let cp = CgParams::default();
    Scal {
        dt: real(fp.dt_start),
        alpha: real(fp.alpha_start),
        scale,
        tol: real(tol),
        a_prev: real(cp.a_start),
        ..Scal::default()
    }
}

#[inline]
fn dot2<T: Real>(a: [T; 2], b: [T; 2]) -> T {
    a[0] * b[0] + a[1] * b[1]
}

#[inline]
fn cross2<T: Real>(a: [T; 2], b: [T; 2]) -> T {
    a[0] * b[1] - a[1] * b[0]
}

#[inline]
fn ld2<T: Real>(u: &[T], i: u32) -> [T; 2] {
    [u[2 * i as usize], u[2 * i as usize + 1]]
}

#[inline]
fn sub<T: Real>(a: [T; 2], b: [T; 2]) -> [T; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

#[inline]
fn add<T: Real>(a: [T; 2], b: [T; 2]) -> [T; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

fn rest_of<T: Real>(b: &Batch<T>, s: &State<T>, bond: usize, r: usize) -> T {
    let p = &b.params;
    let step = s.ctl[r].step;
    let steps = b.ranges[r].steps;
    let rf = b.stat[p.o_rest as usize + bond];
    if step >= steps {
        return rf;
    }
    let l = b.stat[p.o_len0 as usize + bond];
    let fr = T::from_f64(step as f64) / T::from_f64(steps as f64);
    l + (rf - l) * fr
}

/// The workgroup tree over the wg partials (stride wg/2 down to 1).
fn tree<T: Real>(mut x: Vec<T>, op: impl Fn(T, T) -> T) -> T {
    let mut w = x.len() / 2;
    while w > 0 {
        for l in 0..w {
            x[l] = op(x[l], x[l + w]);
        }
        w /= 2;
    }
    x[0]
}

/// WGSL `max` for non-NaN inputs.
fn wmax<T: Real>(a: T, b: T) -> T {
    if b > a {
        b
    } else {
        a
    }
}

fn wmin<T: Real>(a: T, b: T) -> T {
    if b < a {
        b
    } else {
        a
    }
}

fn finish_step<T: GpuReal>(
    b: &Batch<T>,
    log: &mut [u32],
    r: usize,
    c: &mut Ctl,
    s: &mut Scal<T>,
    status: u32,
    res: T,
) {
    let at = (b.ranges[r].log_off + 4 * (c.step - 1)) as usize;
    log[at] = c.iter;
    log[at + 1] = c.evals;
    log[at + 2] = status;
    log[at + 3] = res.to_f32().to_bits();
    if status == ST_DIVERGED || c.step >= b.ranges[r].steps {
        c.mode = MODE_DONE;
        c.eval = 0;
        return;
    }
    let fp = FireParams::default();
    c.step += 1;
    c.mode = MODE_RESTART;
    c.eval = 1;
    c.iter = 0;
    c.evals = 1;
    c.n_pos = 0;
    c.n_neg = 0;
    c.backstep = 0;
    c.fresh = 1;
    c.phase = PH_CHECK;
    s.dt = self::real(fp.dt_start);
    s.alpha = self::real(fp.alpha_start);
    s.a_prev = self::real(CgParams::default().a_start);
    s.slope_prev = T::zero();
    if b.params.pause != 0 {
        c.mode = MODE_DONE;
        c.eval = 0;
        c.held = 1;
    }
}

fn drive_check<T: GpuReal>(p: &Params, c: &Ctl, s: &mut Scal<T>) -> u32 {
    let res = s.f_max2.sqrt() / s.scale;
    s.res_base = res;
    if !(res.is_finite() && s.f_dot_f.is_finite()) {
        return ST_DIVERGED;
    }
    if res <= s.tol {
        return ST_CONVERGED;
    }
    if c.iter >= p.max_iter {
        return ST_MAXITER;
    }
    ST_NONE
}

/// Twin of `control_start` in `common.wgsl`: false when the control does nothing more this pass.
fn control_start(cc: &mut Ctl, stored: &mut Ctl) -> bool {
    if cc.mode == MODE_DONE {
        *stored = *cc;
        return false;
    }
    cc.passes += 1;
    if cc.mode == MODE_INIT {
        cc.mode = MODE_RESTART;
        cc.eval = 1;
        *stored = *cc;
        return false;
    }
    if cc.mode == MODE_RESTART {
        cc.mode = MODE_STEP;
        cc.phase = PH_CHECK;
    }
    true
}

fn owner<T>(b: &Batch<T>, n: usize) -> usize {
    b.idx[b.params.o_nown as usize + n] as usize
}

/// A twin over the iteration buffers.
pub type Twin<T> = fn(&Batch<T>, &mut State<T>);

/// The twin of kernel `id` over the iteration buffers; None for the band kernels (their twins
/// take the band state too) and the persistent kernel (it runs [`iterate`] itself).
pub fn twin<T: GpuReal>(id: KernelId) -> Option<Twin<T>> {
    Some(match id {
        KernelId::BondForce => bond_force::<T>,
        KernelId::TripletForce => triplet_force::<T>,
        KernelId::NodeGather => node_gather::<T>,
        KernelId::ReduceForces => reduce_forces::<T>,
        KernelId::FireControl => fire_control::<T>,
        KernelId::FireVelocity => fire_velocity::<T>,
        KernelId::ReduceVelocity => reduce_velocity::<T>,
        KernelId::FirePosition => fire_position::<T>,
        KernelId::CgControl => cg_control::<T>,
        KernelId::CgUpdate => cg_update::<T>,
        KernelId::Persistent
        | KernelId::BandAssemble
        | KernelId::BandDiag
        | KernelId::BandArm
        | KernelId::BandShift
        | KernelId::BandFactor
        | KernelId::BandSolve => return None,
    })
}

/// One iteration through the twins: the same kernel sequence the device dispatches in the
/// multi-dispatch layout ([`iteration_sequence`], written once); the persistent
/// kernel does the same per realization.
pub fn iterate<T: GpuReal>(b: &Batch<T>, s: &mut State<T>) {
    for &id in iteration_sequence(b.params.method) {
        let run =
            twin::<T>(id).unwrap_or_else(|| panic!("{} is not an iteration kernel", id.name()));
        run(b, s);
    }
}
