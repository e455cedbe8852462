//! Physics and structure of the model: gradients, invariants, dipole conservation, scaling with
//! kappa, network construction rules, determinism, and the network file round trip.

use fibernet::model::energy::{bond_term, energy, forces, triplet_term, Terms};
use fibernet::model::lattice::Domain;
use fibernet::model::netjson;
use fibernet::model::network::{dilute, Network};
use fibernet::model::scene::{Model, Scene};
use fibernet::run::record::Provenance;
use fibernet::run::{run_cpu, Precision};
use fibernet::solve::{Method, SolveOptions, Stop};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashSet;

fn small(p: f64, kappa: f64, model: Model, nd: usize) -> Scene {
    Scene {
        r2: 8.0,
        r1: 4.0,
        p,
        kappa,
        model,
        nd,
        ..Scene::default()
    }
}

fn perturbed(net: &Network, amp: f64, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..2 * net.nodes.len())
        .map(|_| amp * (rng.random::<f64>() - 0.5))
        .collect()
}

#[test]
fn node_counts_match_the_paper() {
    assert_eq!(Domain::disk(25.0, 0.5).len(), 2347);
    assert_eq!(Domain::disk(50.0, 0.5).len(), 9271);
    let ring = Domain::disk(25.0, 0.5).fixed.iter().filter(|&&f| f).count();
    assert_eq!(ring, 174);
}

#[test]
fn bond_and_triplet_terms_match_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..200 {
        let ang: f64 = rng.random::<f64>() * std::f64::consts::TAU;
        let e0 = [ang.cos(), ang.sin()];
        let du = [
            0.3 * (rng.random::<f64>() - 0.5),
            0.3 * (rng.random::<f64>() - 0.5),
        ];
        let (k, rest) = (0.5 + rng.random::<f64>(), 0.8 + 0.3 * rng.random::<f64>());
        let (_, f) = bond_term(e0, 1.0, rest, k, du);
        let h = 1e-6;
        for c in 0..2 {
            let mut p = du;
            let mut m = du;
            p[c] += h;
            m[c] -= h;
            let fd =
                -(bond_term(e0, 1.0, rest, k, p).0 - bond_term(e0, 1.0, rest, k, m).0) / (2.0 * h);
            assert!((fd - f[c]).abs() < 1e-8, "bond: fd {fd} vs {}", f[c]);
        }
        // Hinge with a straight reference and a random deflection.
        let cst = 0.1 + rng.random::<f64>();
        let e0b = [-e0[0], -e0[1]];
        let db = [
            0.3 * (rng.random::<f64>() - 0.5),
            0.3 * (rng.random::<f64>() - 0.5),
        ];
        let (_, fj, fk) = triplet_term(e0, e0b, cst, du, db);
        for c in 0..2 {
            let (mut ap, mut am, mut bp, mut bm) = (du, du, db, db);
            ap[c] += h;
            am[c] -= h;
            bp[c] += h;
            bm[c] -= h;
            let fda = -(triplet_term(e0, e0b, cst, ap, db).0
                - triplet_term(e0, e0b, cst, am, db).0)
                / (2.0 * h);
            let fdb = -(triplet_term(e0, e0b, cst, du, bp).0
                - triplet_term(e0, e0b, cst, du, bm).0)
                / (2.0 * h);
            assert!((fda - fj[c]).abs() < 1e-8, "hinge j: fd {fda} vs {}", fj[c]);
            assert!((fdb - fk[c]).abs() < 1e-8, "hinge k: fd {fdb} vs {}", fk[c]);
        }
    }
}

#[test]
fn total_forces_match_finite_differences_f64_and_f32() {
    let net = Network::build(&Scene {
        r2: 6.0,
        r1: 3.0,
        p: 0.8,
        kappa: 0.2,
        model: Model::M3,
        nd: 1,
        ..Scene::default()
    })
    .unwrap();
    let t = Terms::<f64>::new(&net);
    let t32 = Terms::<f32>::new(&net);
    let rest = t.rest_at(3, 10);
    let rest32 = t32.rest_at(3, 10);
    let u = perturbed(&net, 0.1, 1);
    let mut f = vec![0.0; u.len()];
    forces(&t, &rest, &u, &mut f);
    let u32v: Vec<f32> = u.iter().map(|&x| x as f32).collect();
    let mut f32v = vec![0.0f32; u.len()];
    forces(&t32, &rest32, &u32v, &mut f32v);
    let fmax = f.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let h = 1e-6;
    for c in 0..u.len() {
        let mut p = u.clone();
        let mut m = u.clone();
        p[c] += h;
        m[c] -= h;
        let fd = -(energy(&t, &rest, &p).total() - energy(&t, &rest, &m).total()) / (2.0 * h);
        assert!(
            (fd - f[c]).abs() < 1e-7 * fmax.max(1.0),
            "dof {c}: fd {fd} vs {}",
            f[c]
        );
        assert!(
            (f32v[c] as f64 - f[c]).abs() < 2e-5 * fmax,
            "dof {c}: f32 {} vs f64 {}",
            f32v[c],
            f[c]
        );
    }
}

#[test]
fn internal_forces_have_no_net_force_or_torque_and_energy_is_rigid_invariant() {
    let net = Network::build(&small(0.7, 0.05, Model::M2, 2)).unwrap();
    let t = Terms::<f64>::new(&net);
    let rest = t.rest_final.clone();
    let u = perturbed(&net, 0.2, 3);
    let mut f = vec![0.0; u.len()];
    let e = forces(&t, &rest, &u, &mut f);
    let (mut fx, mut fy, mut tq, mut scale) = (0.0, 0.0, 0.0, 0.0f64);
    for (i, x0) in net.nodes.iter().enumerate() {
        let x = [x0[0] + u[2 * i], x0[1] + u[2 * i + 1]];
        fx += f[2 * i];
        fy += f[2 * i + 1];
        tq += x[0] * f[2 * i + 1] - x[1] * f[2 * i];
        scale = scale.max(f[2 * i].abs() * 10.0);
    }
    assert!(
        fx.abs() < 1e-12 * scale && fy.abs() < 1e-12 * scale,
        "net force {fx} {fy}"
    );
    assert!(tq.abs() < 1e-11 * scale, "net torque {tq}");
    // Rotate by 0.7 rad and translate: x' = R x + t.
    let (c, s) = (0.7f64.cos(), 0.7f64.sin());
    let moved: Vec<f64> = (0..net.nodes.len())
        .flat_map(|i| {
            let x = [net.nodes[i][0] + u[2 * i], net.nodes[i][1] + u[2 * i + 1]];
            let y = [c * x[0] - s * x[1] + 1.3, s * x[0] + c * x[1] - 0.4];
            [y[0] - net.nodes[i][0], y[1] - net.nodes[i][1]]
        })
        .collect();
    let e2 = energy(&t, &rest, &moved);
    assert!(
        (e2.total() - e.total()).abs() < 1e-10 * e.total(),
        "{:?} vs {:?}",
        e2,
        e
    );
}

fn opts(method: Method, tol: f64) -> SolveOptions {
    SolveOptions {
        method,
        stop: Stop::Force(tol),
        max_iter: 1_000_000,
        predictor: false,
        step_control: false,
        step_rule: fibernet::solve::STEP_RULE,
        presolve: None,
        factorization: Default::default(),
        params: Default::default(),
    }
}

fn prov(scene: &Scene) -> Provenance {
    Provenance::cpu("lattice", Some(scene.clone()))
}

fn record(scene: &Scene, method: Method, tol: f64) -> fibernet::run::record::Record {
    let net = Network::build(scene).unwrap();
    run_cpu(&net, &prov(scene), &opts(method, tol), Precision::F64)
}

/// Dipole conservation (paper Appendix D): homogeneous linear lattice (p = 1, model 3) and a
/// small contraction. Geometric nonlinearity makes |D_far/D_loc - 1| linear in the contraction
/// (0.0047 at rest 0.99 for R2 = 25), so at rest 0.999 it must be below 1e-3.
#[test]
fn dipole_conservation_at_p1_model3_small_contraction() {
    let scene = Scene {
        r2: 10.0,
        r1: 4.0,
        p: 1.0,
        model: Model::M3,
        nd: 1,
        rest: 0.999,
        ..Scene::default()
    };
    let r = record(&scene, Method::Cg, 1e-10);
    assert!(r.converged);
    let ratio = r.d_far / r.d_loc;
    eprintln!("p = 1 conservation: D_far/D_loc = {ratio:.6}");
    assert!((ratio - 1.0).abs() < 1e-3, "D_far/D_loc = {ratio}");
}

#[test]
fn d_far_grows_linearly_with_kappa_in_bending_dominated_networks() {
    let a = record(&small(0.55, 1e-6, Model::M1, 1), Method::Fire, 1e-10);
    let b = record(&small(0.55, 1e-5, Model::M1, 1), Method::Fire, 1e-10);
    assert!(a.converged && b.converged);
    assert_eq!(a.regime, "bending");
    let ratio = b.d_far / a.d_far;
    eprintln!("D_far(1e-5)/D_far(1e-6) = {ratio:.4}");
    assert!((ratio - 10.0).abs() < 0.5, "ratio {ratio}");
}

#[test]
fn fire_and_cg_agree_on_d_far() {
    // At a force tolerance of 1e-10 the D_far error on this domain is about 1e5 times the
    // tolerance (relative), so the two minimisers must agree to 1e-4.
    for seed in 0..2 {
        let s = Scene {
            placement: seed,
            annulus: seed,
            ..small(0.55, 1e-5, Model::M1, 2)
        };
        let f = record(&s, Method::Fire, 1e-10);
        let c = record(&s, Method::Cg, 1e-10);
        assert!(f.converged && c.converged);
        let rel = (f.d_far - c.d_far).abs() / c.d_far.abs();
        assert!(
            rel < 1e-4,
            "seed {seed}: fire {} cg {} rel {rel:e}",
            f.d_far,
            c.d_far
        );
        assert!((f.d_loc - c.d_loc).abs() < 1e-8 * c.d_loc.abs());
    }
}

fn hexagon_nodes(net: &Network) -> Vec<u32> {
    net.dipoles
        .iter()
        .flat_map(|d| std::iter::once(d.center).chain(d.outer.iter().copied()))
        .collect()
}

fn has_bond(net: &Network, i: u32, j: u32) -> bool {
    net.bonds
        .iter()
        .any(|b| (b.i == i && b.j == j) || (b.i == j && b.j == i))
}

fn transverse_present(net: &Network) -> (usize, usize) {
    let mut n = 0;
    for d in &net.dipoles {
        for m in 0..6 {
            if has_bond(net, d.outer[m], d.outer[(m + 1) % 6]) {
                n += 1;
            }
        }
    }
    (n, 6 * net.dipoles.len())
}

#[test]
fn transverse_bonds_follow_the_model() {
    let base = Scene {
        r2: 20.0,
        r1: 12.0,
        nd: 20,
        ..Scene::default()
    };
    let m1 = Network::build(&Scene {
        model: Model::M1,
        ..base.clone()
    })
    .unwrap();
    let m3 = Network::build(&Scene {
        model: Model::M3,
        ..base.clone()
    })
    .unwrap();
    let m2 = Network::build(&Scene {
        model: Model::M2,
        ..base.clone()
    })
    .unwrap();
    assert_eq!(transverse_present(&m1).0, 0);
    assert_eq!(transverse_present(&m3), (120, 120));
    let (n2, all) = transverse_present(&m2);
    let frac = n2 as f64 / all as f64;
    assert!((frac - 0.55).abs() < 0.15, "model 2 fraction {frac}");
    for net in [&m1, &m2, &m3] {
        for d in &net.dipoles {
            assert_eq!(d.outer.len(), 6);
            for &b in &d.bonds {
                let b = net.bonds[b as usize];
                assert!((b.rest - 0.9).abs() < 1e-12);
            }
        }
    }
}

#[test]
fn hexagons_are_disjoint_and_placements_nested() {
    let base = Scene {
        r2: 20.0,
        r1: 12.0,
        ..Scene::default()
    };
    let big = Network::build(&Scene {
        nd: 30,
        ..base.clone()
    })
    .unwrap();
    let nodes = hexagon_nodes(&big);
    let set: HashSet<u32> = nodes.iter().copied().collect();
    assert_eq!(set.len(), nodes.len(), "hexagons share a node");
    let centres = |net: &Network| -> Vec<[f64; 2]> {
        net.dipoles
            .iter()
            .map(|d| net.nodes[d.center as usize])
            .collect()
    };
    let small = Network::build(&Scene { nd: 7, ..base }).unwrap();
    assert_eq!(centres(&small)[..], centres(&big)[..7]);
    for c in centres(&big) {
        assert!((c[0] * c[0] + c[1] * c[1]).sqrt() <= 12.0 + 1e-12);
    }
}

#[test]
fn dilution_streams_are_independent() {
    let base = Scene::default();
    let dom = Domain::disk(base.r2, base.dr);
    let bonds = dom.bonds();
    let inner = |i: usize, j: usize| dom.radius(i) <= base.r1 && dom.radius(j) <= base.r1;
    let a = dilute(&dom, &bonds, &base);
    let b = dilute(
        &dom,
        &bonds,
        &Scene {
            annulus: 5,
            ..base.clone()
        },
    );
    let c = dilute(
        &dom,
        &bonds,
        &Scene {
            inner: 5,
            ..base.clone()
        },
    );
    let d = dilute(
        &dom,
        &bonds,
        &Scene {
            placement: 9,
            nd: 20,
            ..base.clone()
        },
    );
    let (mut diff_outer, mut diff_inner) = (0, 0);
    for (m, &(i, j)) in bonds.iter().enumerate() {
        if inner(i, j) {
            assert_eq!(a[m], b[m], "annulus index changed an inner bond");
            diff_inner += (a[m] != c[m]) as usize;
        } else {
            assert_eq!(a[m], c[m], "inner index changed an outer bond");
            diff_outer += (a[m] != b[m]) as usize;
        }
    }
    assert_eq!(a, d, "dilution depends on the dipoles");
    assert!(
        diff_inner > 50 && diff_outer > 200,
        "{diff_inner} {diff_outer}"
    );
    let frac = a.iter().filter(|&&x| x).count() as f64 / a.len() as f64;
    assert!((frac - 0.57).abs() < 0.03, "occupied fraction {frac}");
}

#[test]
fn pruning_leaves_no_dangling_bonds_but_keeps_dipole_arms() {
    let net = Network::build(&Scene {
        nd: 10,
        p: 0.5,
        ..Scene::default()
    })
    .unwrap();
    let mut degree = vec![0; net.nodes.len()];
    for b in &net.bonds {
        degree[b.i as usize] += 1;
        degree[b.j as usize] += 1;
    }
    let fixed = net.fixed_mask();
    let arm_ends: HashSet<u32> = net.dipoles.iter().flat_map(|d| d.outer.clone()).collect();
    for (i, &d) in degree.iter().enumerate() {
        if !fixed[i] {
            assert!(
                d >= 2 || (d == 1 && arm_ends.contains(&(i as u32))),
                "node {i} degree {d}"
            );
        }
    }
    for d in &net.dipoles {
        assert_eq!(d.bonds.len(), 6);
    }
    assert!(net.info.dropped_bonds > 0 && net.info.dropped_nodes > 0);
}

#[test]
fn same_inputs_give_identical_records_and_export_import_round_trips() {
    let scene = small(0.6, 1e-4, Model::M2, 2);
    let strip = |r: &fibernet::run::record::Record| {
        let mut v: serde_json::Value = serde_json::from_str(&r.to_json()).unwrap();
        v.as_object_mut().unwrap().remove("wall_s");
        v.as_object_mut().unwrap().remove("source");
        serde_json::to_string(&v).unwrap()
    };
    let a = record(&scene, Method::Cg, 1e-8);
    let b = record(&scene, Method::Cg, 1e-8);
    assert_eq!(strip(&a), strip(&b));
    let net = Network::build(&scene).unwrap();
    let text = netjson::to_json(&net);
    let back = netjson::from_json(&text).unwrap();
    assert!(back == net, "export then import changed the network");
    let c = run_cpu(
        &back,
        &prov(&scene),
        &opts(Method::Cg, 1e-8),
        Precision::F64,
    );
    assert_eq!(strip(&a), strip(&c));
}

#[test]
fn too_many_dipoles_says_how_many_fit() {
    let e = Network::build(&Scene {
        r2: 10.0,
        r1: 4.0,
        nd: 40,
        ..Scene::default()
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("at most") && e.contains("fit"), "{e}");
}
