//! fibernet: relaxation of disordered elastic fiber networks with embedded contractile force
//! dipoles, after Kumar, Quint & Dasbiswas, "Cooperative effect of local active stresses on the
//! macroscopic contractility of elastic fiber networks".
//!
//! Data flows one way (`docs/architecture.md` draws it and says how to extend each stage):
//! [`model::scene::Scene`] (what to simulate) -> [`model::network::Network`] (one realization,
//! built by the named [`model::rules`]) -> [`solve`] or [`gpu`] (relaxation through the
//! contraction protocol) -> [`model::observe`] (D_far, D_loc, energies) -> [`run::record::Record`]
//! (one JSON line) -> [`ensemble::sweep`] (ensembles of records, resumable) ->
//! [`ensemble::summary`] (means, intervals, p_eff, with [`analysis`]) -> [`report::figures`] (the
//! paper's figures and report). The folders are declared below in that order, and each uses only
//! the ones above it.
//!
//! One realization from Rust:
//!
//! ```
//! use fibernet::model::{energy::Terms, network::Network, observe::observe, scene::Scene};
//! use fibernet::solve::{relax, Method, SolveOptions};
//!
//! let scene = Scene { r2: 8.0, r1: 4.0, nd: 2, ..Scene::default() };
//! let net = Network::build(&scene).expect("the scene fits");
//! let relaxed = relax::<f64>(&net, &SolveOptions::default_for::<f64>(Method::Newton));
//! assert!(relaxed.converged());
//! let obs = observe(&net, &Terms::<f64>::new(&net), &relaxed.u);
//! assert!(obs.d_far > 0.0, "contractile dipoles pull the boundary in");
//! ```

#![allow(
    clippy::neg_cmp_op_on_partial_ord,
    reason = "`!(x < y)` is deliberate: it is true for NaN, which must take the safe branch"
)]
#![allow(
    clippy::needless_range_loop,
    reason = "kernels walk several parallel arrays (struct-of-arrays) with one index"
)]

// Shared: numbers, errors, files.
pub mod error;
pub mod io;
pub mod real;
#[cfg(target_arch = "x86_64")]
pub(crate) mod simd;
// What one realization is: scene -> network -> energy, observables.
pub mod model;
// Relaxing it through the protocol, on the CPU (and which minimum a solve reached).
pub mod solve;
// One realization end to end: record, saved state.
pub mod run;
// Many realizations at once on a GPU (and the GPU-CPU hybrid).
pub mod gpu;
// Statistics and the effective-medium theory, on plain numbers.
pub mod analysis;
// Ensembles: ids, the record log, sweeps, summaries.
pub mod ensemble;
// Figures, reports, drawings, the rule ablation.
pub mod report;
// Solver comparisons: speed against error, hard cases, the quasi-static branch.
pub mod tools;
