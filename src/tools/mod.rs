//! Tools that compare solvers rather than produce physics: speed against error ([`bench`]), the
//! hard-case suite ([`hard`]) and the quasi-static branch suite ([`branch`]).

pub mod bench;
pub mod branch;
pub mod hard;
