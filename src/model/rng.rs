//! Keyed random streams. Every random draw of a realization comes from a stream keyed by
//! (master seed, purpose, index), so a realization is reproducible on its own whatever the
//! backend, batch, thread count or shard, and varying one index leaves the other streams alone.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a stream is for. The discriminant is part of the key and must never change.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Purpose {
    /// Dilution of bonds with both ends inside R1.
    InnerNetwork = 1,
    /// Positions of the dipole centres.
    DipolePlacement = 2,
    /// Dilution of every other bond (the outer annulus).
    OuterAnnulus = 3,
    /// Model 2 transverse bonds, one sub-stream per dipole (keyed by placement and dipole rank).
    Transverse = 4,
    /// Bonds between two ring nodes as drawn before they are forced on (rule `prune-all` only;
    /// keyed by the annulus index).
    RingBonds = 5,
    /// Bonds touching a node beyond the ring (rule `outer-patch`; keyed by the annulus index).
    OuterPatch = 6,
}

/// SplitMix64 finaliser: a bijective 64-bit mixer.
pub(crate) fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The stream for `(master, purpose, index, sub)`.
pub fn stream(master: u64, purpose: Purpose, index: u64, sub: u64) -> ChaCha8Rng {
    let key = mix64(mix64(mix64(master) ^ purpose as u64) ^ index);
    ChaCha8Rng::seed_from_u64(mix64(key ^ sub.wrapping_mul(0xD6E8_FEB8_6659_FD93)))
}
