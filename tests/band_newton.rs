//! Newton with the band linear algebra of the device (`solve::band::CpuBand`, the device
//! kernels' CPU twin behind `newton::Linear`) against the default Newton (faer's sparse Cholesky)
//! on small varied realizations: R2 = 6..10, p from 0.5 (floppy parts, nodes without bonds) to 1,
//! kappa 0 to 1e-3, models 1-3. Both run the default protocol (tangent predictor, step control,
//! force 1e-12) and must end in the same minimum: every bond tension within 1e-9 of the force
//! scale, D_far within 1e-9 relative.

use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::observe::observe;
use fibernet::model::scene::{Model, Scene};
use fibernet::solve::band::{BandOrdering, CpuBand};
use fibernet::solve::basin::{max_tension_difference, tensions};
use fibernet::solve::{relax_prepared, relax_terms, Method, Prepared, SolveOptions, Start};
use std::sync::Arc;

pub fn cases() -> Vec<Scene> {
    let mut out = Vec::new();
    let grid = [
        (6.0, 1.0, 1e-3, Model::M1, 1),
        (7.0, 0.6, 0.0, Model::M1, 2),
        (8.0, 0.55, 1e-6, Model::M2, 2),
        (8.0, 0.5, 1e-4, Model::M3, 3),
        (9.0, 0.65, 1e-5, Model::M1, 3),
        (10.0, 0.58, 1e-6, Model::M1, 4),
    ];
    for (i, &(r2, p, kappa, model, nd)) in grid.iter().enumerate() {
        out.push(Scene {
            r2,
            r1: (0.4 * r2).floor(),
            p,
            kappa,
            model,
            nd,
            seed: i as u64,
            ..Scene::default()
        });
    }
    out
}

#[test]
fn newton_on_the_band_twin_lands_where_sparse_newton_does() {
    let opts = SolveOptions::default_for::<f64>(Method::Newton);
    for (i, s) in cases().iter().enumerate() {
        let net = Network::build(s).expect("scene builds");
        let t = Terms::<f64>::new(&net);
        let reference = relax_terms::<f64>(&net, &t, &opts);
        let lin = Arc::new(CpuBand::new(&net, BandOrdering::Rows));
        let prep = Prepared::with_linear(&t, &opts, lin);
        let band = relax_prepared(&net, &t, &prep, &opts, Start::Reference, &mut |_, _| {});
        let dt = max_tension_difference(
            &tensions(&t, &reference.u),
            &tensions(&t, &band.u),
            net.force_scale(),
        );
        let (a, b) = (observe(&net, &t, &reference.u), observe(&net, &t, &band.u));
        let dd = (a.d_far - b.d_far).abs() / a.d_far.abs().max(1e-300);
        let its = |r: &fibernet::solve::Relaxed<f64>| -> usize {
            r.steps.iter().map(|s| s.iterations).sum()
        };
        eprintln!(
            "case {i}: tensions {dt:.1e}, D_far {dd:.1e}; iterations sparse {} band {}; residual {:.1e}",
            its(&reference),
            its(&band),
            b.residual
        );
        assert!(dt < 1e-9, "case {i} ({s:?}): tensions differ by {dt:e}");
        assert!(dd < 1e-9, "case {i}: D_far differs by {dd:e}");
        assert!(band.converged(), "case {i}: band Newton did not converge");
    }
}
