//! The mathematics of the analysis, on plain numbers: means and bootstrap intervals, fits and
//! tests ([`stats`]); the effective-medium theory and the inversion to p_eff ([`emt`]). The
//! ensemble summaries (`ensemble::summary`) apply them to records.

pub mod stats;
pub mod emt;
