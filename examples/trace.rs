use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::scene::Scene;
use fibernet::solve::{cg::CgState, fire::FireState, Minimizer, Problem};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let method = args.get(1).map(String::as_str).unwrap_or("cg");
    let nd: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let iters: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(20000);
    let scene = Scene {
        nd,
        ..Scene::default()
    };
    let net = Network::build(&scene).unwrap();
    eprintln!(
        "nodes {} bonds {} triplets {} info {:?}",
        net.nodes.len(),
        net.bonds.len(),
        net.triplets.len(),
        net.info
    );
    let t = Terms::<f64>::new(&net);
    let rest = t.rest_at(1, 10);
    let p = Problem {
        terms: &t,
        rest: &rest,
        scale: net.force_scale(),
    };
    let u = vec![0.0; 2 * net.nodes.len()];
    let t0 = std::time::Instant::now();
    let mut m: Box<dyn Minimizer<f64>> = if method == "cg" {
        Box::new(CgState::init(&p, u, Default::default()))
    } else {
        Box::new(FireState::init(&p, u, Default::default()))
    };
    for i in 0..iters {
        if i % (iters / 20).max(1) == 0 {
            eprintln!(
                "{i} E={:.15e} res={:.3e} evals={} t={:.2}",
                m.energy(),
                p.residual(m.forces()),
                m.force_evals(),
                t0.elapsed().as_secs_f64()
            );
        }
        if !m.step(&p) {
            eprintln!("stalled at {i}");
            break;
        }
    }
    eprintln!(
        "end E={:.15e} res={:.3e} evals={}",
        m.energy(),
        p.residual(m.forces()),
        m.force_evals()
    );
}
