//! The mathematics of the analysis, on plain numbers: means and bootstrap intervals, fits and
//! tests ([`stats`]); the effective-medium theory and the inversion to p_eff ([`emt`]); spreads
//! across groups, paired estimates and the n_c^d line ([`spread`]). The
//! ensemble summaries (`ensemble::summary`) apply them to records.

pub mod stats;
pub mod emt;
pub mod spread;
