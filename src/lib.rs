//! fibernet: relaxation of disordered elastic fiber networks with embedded contractile force
//! dipoles, after Kumar, Quint & Dasbiswas, "Cooperative effect of local active stresses on the
//! macroscopic contractility of elastic fiber networks".
//!
//! Data flows one way: [`scene::Scene`] (what to simulate) -> [`network::Network`] (one
//! realization) -> [`solve`] (relaxation through the contraction protocol) -> [`observe`]
//! (D_far, D_loc, energies) -> [`record::Record`] (one JSON line per realization).

#![allow(
    clippy::neg_cmp_op_on_partial_ord,
    reason = "`!(x < y)` is deliberate: it is true for NaN, which must take the safe branch"
)]
#![allow(
    clippy::needless_range_loop,
    reason = "kernels walk several parallel arrays (struct-of-arrays) with one index"
)]

pub mod ablation;
pub mod basin;
pub mod bench;
pub mod emt;
pub mod energy;
pub mod ensemble;
pub mod error;
pub mod figures;
pub mod gpu;
pub mod hard;
pub mod io;
pub mod lattice;
pub mod netjson;
pub mod network;
pub mod observe;
pub mod plot;
pub mod real;
pub mod record;
pub mod render;
pub mod rng;
pub mod rules;
pub mod run;
pub mod scene;
pub mod solve;
pub mod state;
pub mod stats;
pub mod summary;
pub mod sweep;
