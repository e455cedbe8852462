//! One realization from network to record, on the CPU, in a chosen precision.

use crate::energy::Terms;
use crate::network::Network;
use crate::observe::observe;
use crate::real::Real;
use crate::record::{Provenance, Record};
use crate::solve::{relax, Relaxed, SolveOptions};
use serde::Serialize;
use std::time::Instant;

/// Floating-point precision of a solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    F32,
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

fn run_in<T: Real>(net: &Network, prov: &Provenance, opts: &SolveOptions) -> Record {
    let t0 = Instant::now();
    let relaxed = relax::<T>(net, opts);
    let terms = Terms::<f64>::new(net);
    let obs = observe(net, &terms, &displacements_f64(&relaxed));
    Record::new(
        prov,
        net,
        opts,
        T::NAME,
        &relaxed,
        &obs,
        t0.elapsed().as_secs_f64(),
    )
}

/// Relaxes `net` through its protocol on the CPU and returns its record.
pub fn run_cpu(
    net: &Network,
    prov: &Provenance,
    opts: &SolveOptions,
    precision: Precision,
) -> Record {
    match precision {
        Precision::F32 => run_in::<f32>(net, prov, opts),
        Precision::F64 => run_in::<f64>(net, prov, opts),
    }
}
