//! What people look at: the plotting library ([`plot`], SVG and PNG), network drawings
//! ([`render`]), the paper's figures and REPORT.md ([`figures`]), and the rule ablation
//! ([`ablation`]), all drawn from ensemble summaries and selected records.

pub mod plot;
pub mod render;
pub mod study;
pub mod figures;
pub mod ablation;
