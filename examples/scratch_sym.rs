use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::scene::Scene;
use fibernet::solve::newton::{Factorization, Pattern};
use std::time::Instant;
fn main() {
    let reps: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(50);
    let scene = Scene {
        nd: 20,
        ..Scene::default()
    };
    let net = Network::build(&scene).unwrap();
    let terms = Terms::<f64>::new(&net);
    let t0 = Instant::now();
    let mut s = 0;
    for _ in 0..reps {
        let p = Pattern::with_factorization(&terms, Factorization::NodeBlockSimplicial);
        s += p.n();
    }
    println!(
        "pattern(node-block) {:.2} ms ({s})",
        t0.elapsed().as_secs_f64() * 1e3 / reps as f64
    );
}
