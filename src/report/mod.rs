//! What people look at: the plotting library ([`plot`], SVG and PNG), network drawings
//! ([`render`]), the paper's figures and REPORT.md ([`figures`]), the rule ablation
//! ([`ablation`]) and the n_c^d map ([`ncdmap`]), all drawn from ensemble summaries and selected records.

pub mod plot;
pub mod render;
pub mod study;
pub mod figures;
pub mod ablation;
pub mod ncdmap;
