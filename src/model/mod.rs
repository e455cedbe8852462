//! The model: what one realization is, before any solver. A [`scene::Scene`] (validated
//! parameters) is built into a [`network::Network`] (triangular lattice, dilution, pruning,
//! dipoles, by the named [`rules`], with independent [`rng`] streams; or read from a network file,
//! [`netjson`]); [`energy`] turns it into flat bond and hinge terms with their forces, and
//! [`observe`] measures a relaxed state (D_far, D_loc, energies).

pub mod scene;
pub mod rng;
pub mod lattice;
pub mod rules;
pub mod network;
pub mod netjson;
pub mod energy;
pub mod observe;
