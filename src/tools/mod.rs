//! Tools that compare solvers rather than produce physics: speed against error ([`bench`]) and
//! the hard-case suite ([`hard`]).

pub mod bench;
pub mod hard;
