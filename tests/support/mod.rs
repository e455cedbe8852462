//! Helpers shared by the integration tests that compare device kernels with their CPU twins
//! (`gpu_band.rs`, `gpu_sparse.rs`): small scenes, reproducible random vectors, and the
//! norm-wise difference the kernel tolerances are stated in.

use fibernet::model::network::Network;
use fibernet::model::scene::{Model, Scene};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The network of a scene of outer radius `r2` (r1 = 0.4 r2 rounded down) and the given
/// dilution, bending stiffness, dipole model, dipole count and seed.
pub fn net(r2: f64, p: f64, kappa: f64, model: Model, nd: usize, seed: u64) -> Network {
    Network::build(&Scene {
        r2,
        r1: (0.4 * r2).floor(),
        p,
        kappa,
        model,
        nd,
        seed,
        ..Scene::default()
    })
    .expect("test scene builds")
}

/// `n` values uniform in [-amp / 2, amp / 2), reproducible from `seed`.
pub fn random(n: usize, amp: f64, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| amp * (rng.random::<f64>() - 0.5)).collect()
}

/// max |a - b| / max |b|.
pub fn normwise(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().map(|x| x.abs()).fold(0.0, f64::max);
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
        / scale.max(f64::MIN_POSITIVE)
}
