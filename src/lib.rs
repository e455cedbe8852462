//! fibernet: relaxation of disordered elastic fiber networks with embedded contractile force
//! dipoles, after Kumar, Quint & Dasbiswas.

pub mod emt;
pub mod stats;
pub mod plot;
