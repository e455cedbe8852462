//! fibernet: relaxation of disordered elastic fiber networks with embedded contractile force
//! dipoles, after Kumar, Quint & Dasbiswas, "Cooperative effect of local active stresses on the
//! macroscopic contractility of elastic fiber networks".
//!
//! Data flows one way (`docs/architecture.md` draws it and says how to extend each stage):
//! [`scene::Scene`] (what to simulate) -> [`network::Network`] (one realization, built by the
//! named [`rules`]) -> [`solve`] or [`gpu`] (relaxation through the contraction protocol) ->
//! [`observe`] (D_far, D_loc, energies) -> [`record::Record`] (one JSON line) -> [`sweep`]
//! (ensembles of records, resumable) -> [`summary`] (means, intervals, p_eff) -> [`figures`]
//! (the paper's figures and report). The modules are declared below in that order.
//!
//! One realization from Rust:
//!
//! ```
//! use fibernet::{energy::Terms, network::Network, observe::observe, scene::Scene};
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
// Model: scene -> network -> energy.
pub mod scene;
pub mod rng;
pub mod lattice;
pub mod rules;
pub mod network;
pub mod netjson;
pub mod energy;
// Solve: one realization through the protocol, on the CPU or the GPU.
pub mod solve;
pub mod gpu;
// One realization: observables, record, saved state.
pub mod observe;
pub mod record;
pub mod run;
pub mod state;
// Ensembles.
pub mod ensemble;
pub mod sweep;
// Analysis.
pub mod stats;
pub mod emt;
pub mod summary;
// Reports.
pub mod plot;
pub mod render;
pub mod figures;
pub mod ablation;
// Tools: solver comparisons.
pub mod basin;
pub mod bench;
pub mod hard;
