//! One realization from network to record, on the CPU, in a chosen precision.

pub mod options;
pub mod record;
pub mod state;

use crate::model::energy::Terms;
use crate::model::network::Network;
use crate::model::observe::observe;
use crate::real::Real;
use crate::run::record::{Provenance, Record};
use crate::solve::newton::d_far_correction;
use crate::solve::{relax, relax_from, Method, Relaxed, SolveOptions, Start, Stop};
use serde::Serialize;
use std::time::Instant;

/// Floating-point precision of a solve (the one enum for flags, scene files and records).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// Single precision: the GPU's fast path; forces floor near 1e-6 of the force scale.
    F32,
    /// Double precision: every method, Newton included.
    F64,
}

impl Precision {
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::F64 => "f64",
        }
    }
}

/// Final displacements in f64 of a relaxation in any precision.
pub fn displacements_f64<T: Real>(r: &Relaxed<T>) -> Vec<f64> {
    r.u.iter().map(|x| x.to_f64()).collect()
}

fn run_in<T: Real>(
    net: &Network,
    prov: &Provenance,
    opts: &SolveOptions,
    start: Option<&crate::run::state::Saved>,
    keep: &mut dyn FnMut(u32, &[f64]),
) -> Record {
    let t0 = Instant::now();
    let terms_t = Terms::<T>::new(net);
    let start = match start {
        None => Start::Reference,
        Some(s) => Start::At {
            step: s.step,
            u: s.u.iter().map(|&x| T::from_f64(x)).collect(),
            prev: s
                .prev
                .as_ref()
                .map(|p| p.iter().map(|&x| T::from_f64(x)).collect()),
        },
    };
    let relaxed = relax_from(net, &terms_t, opts, start, &mut |step, u: &[T]| {
        let u64: Vec<f64> = u.iter().map(|x| x.to_f64()).collect();
        keep(step, &u64)
    });
    let terms = Terms::<f64>::new(net);
    let u = displacements_f64(&relaxed);
    let obs = observe(net, &terms, &u);
    let wall = t0.elapsed().as_secs_f64();
    let mut rec = Record::new(prov, net, opts, T::NAME, &relaxed, &obs, wall);
    finish_record(&mut rec, net, &terms, &u);
    rec
}

/// The untimed parts of a record: the D_far error estimate (one Hessian factorisation), the
/// verdict at the default accuracy target (callers with another target judge again,
/// [`Record::judge`]) and the bond tensions of the final state (for basin comparisons).
pub(crate) fn finish_record(rec: &mut Record, net: &Network, terms: &Terms<f64>, u: &[f64]) {
    rec.d_far_err_est = if rec.d_far.is_finite() {
        d_far_error_estimate(net, terms, u)
    } else {
        None
    };
    rec.judge(crate::run::record::DEFAULT_ACCURACY);
    rec.tensions = Some(crate::solve::basin::tensions(terms, u));
}

/// The estimated error of D_far at the state `u` (D_far(u) minus the converged D_far to first
/// order, [`d_far_correction`] with its sign turned): what a record's `d_far_err_est` holds.
pub fn d_far_error_estimate(net: &Network, terms: &Terms<f64>, u: &[f64]) -> Option<f64> {
    d_far_correction(net, terms, u).map(|c| -c)
}

/// Tolerance of the Newton reference (relative force); its round-off floor on the workload is
/// about 1e-15.
pub(crate) const REFERENCE_TOL: f64 = 1e-12;

/// D_far of the f64 Newton reference solution of `net` (force tolerance [`REFERENCE_TOL`]),
/// or None if some protocol step did not converge.
pub fn newton_reference(net: &Network) -> Option<f64> {
    let mut opts = SolveOptions::default_for::<f64>(Method::Newton);
    opts.stop = Stop::Force(REFERENCE_TOL);
    let r = relax::<f64>(net, &opts);
    if !r.converged() {
        return None;
    }
    let terms = Terms::<f64>::new(net);
    Some(observe(net, &terms, &r.u).d_far)
}

/// The quasi-static reference of `net`: Newton with the tangent predictor on a protocol four
/// times finer (the same final rest lengths), force tolerance [`REFERENCE_TOL`]. Its minimum is
/// the branch that finer protocols converge to (`results/accuracy/basins.md`), which plain
/// Newton on the ten-step protocol leaves on some W realizations. Returns D_far and the bond
/// tensions, or None if a step did not converge.
pub(crate) fn quasi_static_reference(net: &Network) -> Option<(f64, Vec<f64>)> {
    let fine = Network {
        steps: 4 * net.steps,
        ..net.clone()
    };
    let mut opts = SolveOptions::default_for::<f64>(Method::Newton);
    opts.stop = Stop::Force(REFERENCE_TOL);
    opts.predictor = true;
    let r = relax::<f64>(&fine, &opts);
    if !r.converged() {
        return None;
    }
    let terms = Terms::<f64>::new(net);
    Some((
        observe(net, &terms, &r.u).d_far,
        crate::solve::basin::tensions(&terms, &r.u),
    ))
}

/// Fills `rec.d_far_check` with the record's D_far minus the Newton reference's.
pub fn check_against_newton(net: &Network, rec: &mut Record) {
    rec.d_far_check = newton_reference(net).map(|d| rec.d_far - d);
}

/// Relaxes `net` through its protocol on the CPU and returns its record.
pub fn run_cpu(
    net: &Network,
    prov: &Provenance,
    opts: &SolveOptions,
    precision: Precision,
) -> Record {
    run_cpu_from(net, prov, opts, precision, None, &mut |_, _| {})
}

/// One record as `fibernet run` makes it on the CPU: relaxed ([`run_cpu`]), checked against the
/// Newton reference when `check` ([`check_against_newton`]), judged at `accuracy`.
pub fn record_cpu(
    net: &Network,
    prov: &Provenance,
    opts: &SolveOptions,
    precision: Precision,
    check: bool,
    accuracy: f64,
) -> Record {
    let mut r = run_cpu(net, prov, opts, precision);
    if check {
        check_against_newton(net, &mut r);
    }
    r.judge(accuracy);
    r
}

/// [`run_cpu`] from a saved state (its protocol step and displacements; `None`: the reference
/// state), handing the displacements after every protocol step to `keep` (in f64).
pub fn run_cpu_from(
    net: &Network,
    prov: &Provenance,
    opts: &SolveOptions,
    precision: Precision,
    start: Option<&crate::run::state::Saved>,
    keep: &mut dyn FnMut(u32, &[f64]),
) -> Record {
    match precision {
        Precision::F32 => run_in::<f32>(net, prov, opts, start, keep),
        Precision::F64 => run_in::<f64>(net, prov, opts, start, keep),
    }
}
