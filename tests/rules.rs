//! The rules of the authors' code (`src/model/rules.rs`, `docs/rules.md`), each shown to do what the
//! authors' code does on a small lattice (R2 = 6..10), and the paper's rules shown unchanged.

use fibernet::model::energy::{energy, forces, sign_error_delta, Terms};
use fibernet::model::lattice::{patch_side, Domain};
use fibernet::model::netjson;
use fibernet::model::network::Network;
use fibernet::model::observe::observe;
use fibernet::model::rules::Rules;
use fibernet::model::scene::{Model, Scene};
use fibernet::run::record::Provenance;
use fibernet::run::{run_cpu, Precision};
use fibernet::solve::{relax, Method, SolveOptions, Status, Stop};
use std::collections::HashMap;
use std::process::Command;

fn scene(r2: f64, p: f64, nd: usize, rules: &str) -> Scene {
    Scene {
        r2,
        r1: r2 / 2.0,
        p,
        nd,
        kappa: 1e-2,
        rules: Rules::parse(rules).unwrap(),
        ..Scene::default()
    }
}

fn build(s: &Scene) -> Network {
    Network::build(s).unwrap()
}

/// Bond lookup by unordered node pair.
fn bonds_by_pair(net: &Network) -> HashMap<(u32, u32), usize> {
    net.bonds
        .iter()
        .enumerate()
        .map(|(b, x)| ((x.i.min(x.j), x.i.max(x.j)), b))
        .collect()
}

fn node_at(net: &Network, x: [f64; 2]) -> Option<u32> {
    net.nodes
        .iter()
        .position(|n| (n[0] - x[0]).abs() < 1e-9 && (n[1] - x[1]).abs() < 1e-9)
        .map(|i| i as u32)
}

fn prov(s: &Scene) -> Provenance {
    Provenance::cpu("lattice", Some(s.clone()))
}

/// The record of `s` relaxed by Newton at its default tolerance.
fn newton_record(s: &Scene) -> fibernet::run::record::Record {
    run_cpu(
        &build(s),
        &prov(s),
        &SolveOptions::default_for::<f64>(Method::Newton),
        Precision::F64,
    )
}

#[test]
fn paper_rules_build_the_committed_network() {
    // The realization of the first record of results/full (R2 = 25, p = 0.55, N_d = 1, all
    // indices 0): node, bond and hinge counts are those it recorded, and rule `paper` is the
    // default.
    let s = Scene::default();
    assert!(s.rules.is_paper());
    let net = build(&s);
    assert_eq!(
        (net.nodes.len(), net.bonds.len(), net.triplets.len()),
        (2198, 3749, 2013)
    );
    assert_eq!(net.info.n_domain, 2347);
    assert_eq!(net.ring, net.fixed);
}

#[test]
fn second_shell_bonds_are_present_collinear_and_not_ramped() {
    let s = scene(10.0, 0.4, 3, "second-shell");
    let net = build(&s);
    let paper = build(&Scene {
        rules: Rules::PAPER,
        ..s.clone()
    });
    let by = bonds_by_pair(&net);
    let by_paper = bonds_by_pair(&paper);
    let mut missing_in_paper = 0;
    for d in &net.dipoles {
        assert_eq!(d.outer.len(), 6);
        let c = net.nodes[d.center as usize];
        for &n1 in &d.outer {
            let x1 = net.nodes[n1 as usize];
            let x2 = [2.0 * x1[0] - c[0], 2.0 * x1[1] - c[1]];
            let n2 = node_at(&net, x2).expect("the second-shell node is in the network");
            let b = by[&(n1.min(n2), n1.max(n2))];
            // Collinear with the radial bond c -> n1, at its reference length (not ramped).
            let e = net.bond_vector(&net.bonds[b]);
            let r = [x1[0] - c[0], x1[1] - c[1]];
            assert!((e[0] * r[1] - e[1] * r[0]).abs() < 1e-12);
            assert!((net.bonds[b].rest - net.bond_length(&net.bonds[b])).abs() < 1e-12);
            // A straight hinge c - n1 - n2 at n1.
            assert!(net
                .triplets
                .iter()
                .any(|t| t.i == n1
                    && ((t.j == d.center && t.k == n2) || (t.k == d.center && t.j == n2))));
            let (p1, p2) = (node_at(&paper, x1), node_at(&paper, x2));
            if !matches!((p1, p2), (Some(a), Some(b)) if by_paper.contains_key(&(a.min(b), a.max(b))))
            {
                missing_in_paper += 1;
            }
        }
    }
    assert!(
        missing_in_paper > 0,
        "at p = 0.4 some second-shell bonds are absent without the rule"
    );
}

fn degrees(net: &Network) -> Vec<usize> {
    let mut d = vec![0; net.nodes.len()];
    for b in &net.bonds {
        d[b.i as usize] += 1;
        d[b.j as usize] += 1;
    }
    d
}

#[test]
fn prune_all_removes_dangling_dipole_arms_and_only_under_that_rule() {
    // At p = 0.3 many arm nodes have no other bond. The paper keeps every arm (a dangling arm
    // node has one bond); prune-all leaves no free node with one bond, drops the dangling arms
    // with their outer nodes, and counts them in the record.
    let mut dangling_paper = 0;
    let mut dropped = 0;
    for placement in 0..4 {
        let s = Scene {
            placement,
            ..scene(10.0, 0.3, 3, "paper")
        };
        let paper = build(&s);
        assert_eq!(paper.info.dropped_dipole_bonds, 0);
        assert!(paper.dipoles.iter().all(|d| d.outer.len() == 6));
        let deg = degrees(&paper);
        dangling_paper += paper
            .dipoles
            .iter()
            .flat_map(|d| &d.outer)
            .filter(|&&o| deg[o as usize] == 1)
            .count();
        let pruned = build(&Scene {
            rules: Rules::parse("prune-all").unwrap(),
            ..s.clone()
        });
        let deg = degrees(&pruned);
        let fixed = pruned.fixed_mask();
        assert!((0..pruned.nodes.len()).all(|i| fixed[i] || deg[i] != 1));
        // Every surviving arm is a bond centre - outer node of the network.
        let by = bonds_by_pair(&pruned);
        for d in &pruned.dipoles {
            assert_eq!(d.outer.len(), d.bonds.len());
            for (&o, &b) in d.outer.iter().zip(&d.bonds) {
                assert_eq!(by[&(o.min(d.center), o.max(d.center))], b as usize);
            }
        }
        let arms_paper: usize = paper.dipoles.iter().map(|d| d.outer.len()).sum();
        let arms: usize = pruned.dipoles.iter().map(|d| d.outer.len()).sum();
        assert!(arms < arms_paper || pruned.info.dropped_dipole_bonds == 0);
        dropped += pruned.info.dropped_dipole_bonds;
    }
    assert!(
        dangling_paper > 0,
        "no dangling arm at p = 0.3 under the paper's rules"
    );
    assert!(dropped > 0, "prune-all dropped no dipole bond at p = 0.3");
}

#[test]
fn model_1_at_p_1_keeps_and_ramps_its_transverse_bonds_under_p1_transverse() {
    let ramped = |net: &Network| {
        net.bonds
            .iter()
            .filter(|b| (net.bond_length(b) - b.rest).abs() > 1e-12)
            .count()
    };
    let s = scene(8.0, 1.0, 2, "p1-transverse");
    let net = build(&s);
    assert_eq!(ramped(&net), 12 * 2);
    for b in &net.bonds {
        if (net.bond_length(b) - b.rest).abs() > 1e-12 {
            assert!((b.rest / net.bond_length(b) - 0.9).abs() < 1e-12);
        }
    }
    let paper = build(&Scene {
        rules: Rules::PAPER,
        ..s.clone()
    });
    assert_eq!(ramped(&paper), 6 * 2);
    assert_eq!(net.bonds.len(), paper.bonds.len() + 12);
    // Below p = 1 the rule does nothing: the same network as the paper's.
    let s = scene(8.0, 0.9, 2, "p1-transverse");
    let paper = build(&Scene {
        rules: Rules::PAPER,
        ..s.clone()
    });
    let net = build(&s);
    assert_eq!(
        (&net.nodes, &net.bonds, &net.triplets),
        (&paper.nodes, &paper.bonds, &paper.triplets)
    );
}

#[test]
fn authors_p1_normaliser_is_reproduced() {
    // D_far(p = 1, N_d = 1, R2 = 25, model 1) = 1.219 with the authors' public code;
    // ours is the exact-gradient, force-converged version of it.
    let s = Scene {
        p: 1.0,
        model: Model::M1,
        rules: Rules::AUTHORS_CODE,
        ..Scene::default()
    };
    let rec = newton_record(&s);
    assert!(rec.converged);
    assert!(
        (rec.d_far / 1.219 - 1.0).abs() < 0.01,
        "D_far = {}",
        rec.d_far
    );
    // Without p1-transverse the normaliser is the paper's 0.995.
    let rec = newton_record(&Scene {
        rules: Rules::PAPER,
        ..s
    });
    assert!((rec.d_far - 0.995).abs() < 0.001, "D_far = {}", rec.d_far);
}

#[test]
fn outer_patch_adds_clamped_nodes_beyond_the_ring_only() {
    assert_eq!(patch_side(25.0), 64);
    assert_eq!(patch_side(50.0), 128);
    let disk = Domain::disk(8.0, 0.5);
    let patch = Domain::with_patch(8.0, 0.5);
    // The disk's nodes come first, in the same order; everything after is beyond the ring.
    assert_eq!(&patch.coords[..disk.len()], &disk.coords[..]);
    assert_eq!(
        patch.len(),
        (patch_side(8.0) * patch_side(8.0)) as usize,
        "the patch holds the disk"
    );
    for i in disk.len()..patch.len() {
        assert!(patch.beyond(i) && patch.radius(i) >= 8.5);
    }
    let s = scene(8.0, 0.6, 2, "outer-patch");
    let net = build(&s);
    let paper = build(&Scene {
        rules: Rules::PAPER,
        ..s.clone()
    });
    assert_eq!(net.info.n_domain, paper.info.n_domain);
    assert_eq!(net.ring, {
        let mut r = net.ring.clone();
        r.retain(|i| net.fixed.contains(i));
        r
    });
    assert!(net.fixed.len() > net.ring.len());
    // Every node beyond the ring is clamped and ends a hinge whose middle is on the ring.
    let ring: std::collections::HashSet<u32> = net.ring.iter().copied().collect();
    let fixed: std::collections::HashSet<u32> = net.fixed.iter().copied().collect();
    for &b in fixed.difference(&ring) {
        assert!(net.bonds.iter().all(|x| {
            let (i, j) = (x.i, x.j);
            !(i == b || j == b) || ring.contains(&i) || ring.contains(&j)
        }));
    }
    assert!(net
        .triplets
        .iter()
        .any(|t| ring.contains(&t.i) && (!fixed.contains(&t.j) || !fixed.contains(&t.k))));
}

/// A five-node network by hand: free centre 0 at the origin, ring nodes 1 (1, 0), 2 (-1, 0),
/// 4 (0, 1), a clamped node 3 (2, 0) beyond the ring; bonds 0-1 (rest 0.9), 0-2, 0-4, 1-3;
/// hinge 0-1-3 (middle 1).
fn tiny(rules: &str) -> Network {
    let text = format!(
        r#"{{"nodes": [[0, 0], [1, 0], [-1, 0], [2, 0], [0, 1]], "fixed": [1, 2, 3, 4],
        "bonds": [[0, 1, 0.9, 1], [0, 2, 1, 1], [0, 4, 1, 1], [1, 3, 1, 1]],
        "triplets": [[0, 1, 3, 0.01]], "dipoles": [], "protocol": {{"steps": 1}},
        "rules": "{rules}", "centre": 0, "ring": [1, 2, 4]}}"#
    );
    netjson::from_json(&text).unwrap()
}

#[test]
fn ring_dfar_matches_a_hand_computation() {
    let net = tiny("ring-dfar");
    let terms = Terms::<f64>::new(&net);
    // Centre moved to (0, 0.1); everything else at rest.
    let mut u = vec![0.0; 10];
    u[1] = 0.1;
    let o = observe(&net, &terms, &u);
    // Bond forces on the clamped ends, k (L - r) along the unit vector towards the centre.
    let pull = |x: [f64; 2], rest: f64| {
        let d = [0.0 - x[0], 0.1 - x[1]];
        let l = (d[0] * d[0] + d[1] * d[1]).sqrt();
        [(l - rest) * d[0] / l, (l - rest) * d[1] / l]
    };
    let f1b = pull([1.0, 0.0], 0.9);
    let f2 = pull([-1.0, 0.0], 1.0);
    let f4 = pull([0.0, 1.0], 1.0);
    // Hinge 0-1-3: a = x0 - x1, b = x3 - x1; force on end 3 is c s perp(b)/|b|^2 and on end 0
    // -c s perp(a)/|a|^2, the middle (ring node 1) takes minus their sum.
    let a: [f64; 2] = [-1.0, 0.1];
    let b: [f64; 2] = [1.0, 0.0];
    let la2 = a[0] * a[0] + a[1] * a[1];
    let s = (a[0] * b[1] - a[1] * b[0]) / la2.sqrt();
    let c = 0.01;
    let f0h = [c * s * a[1] / la2, -c * s * a[0] / la2];
    let f3 = [-c * s * b[1], c * s * b[0]];
    let f1 = [f1b[0] - f0h[0] - f3[0], f1b[1] - f0h[1] - f3[1]];
    let xc = [0.0, 0.1];
    let dot = |f: [f64; 2], x: [f64; 2]| f[0] * (xc[0] - x[0]) + f[1] * (xc[1] - x[1]);
    let ring = dot(f1, [1.0, 0.0]) + dot(f2, [-1.0, 0.0]) + dot(f4, [0.0, 1.0]);
    let clamped = -(f1[0] - f2[0] + f3[0] * 2.0 + f4[1]);
    assert!((o.d_far - ring).abs() < 1e-15, "{} vs {ring}", o.d_far);
    assert!(
        (o.d_far_other - clamped).abs() < 1e-15,
        "{} vs {clamped}",
        o.d_far_other
    );
    assert!(
        (ring - clamped).abs() > 1e-4,
        "the two definitions differ here"
    );
    // Under the paper's rules the two swap places.
    let o2 = observe(&tiny("paper"), &terms, &u);
    assert_eq!((o2.d_far, o2.d_far_other), (o.d_far_other, o.d_far));
}

#[test]
fn ring_dfar_alone_changes_nothing_on_the_paper_domain() {
    // Without outer-patch the ring is the clamped set, and at equilibrium the ring forces sum
    // to zero, so the reference point does not matter: the two D_far agree to round-off (why
    // the ablation reads the ring-dfar arm off the paper records' d_far_other).
    let rec = newton_record(&scene(8.0, 0.6, 2, "paper"));
    assert!(rec.converged);
    assert!(((rec.d_far - rec.d_far_other) / rec.d_far).abs() < 1e-9);
}

/// Energy of a single hinge j-i-k (i the middle) with the outer nodes at `xj`, `xk` and the
/// middle at the origin, through a three-node network.
fn hinge_net(rules: &str, xj: [f64; 2], xk: [f64; 2]) -> Network {
    let text = format!(
        r#"{{"nodes": [[0, 0], [{}, {}], [{}, {}], [9, 9]], "fixed": [3],
        "bonds": [], "triplets": [[1, 0, 2, 0.7]], "dipoles": [], "rules": "{rules}"}}"#,
        xj[0], xj[1], xk[0], xk[1]
    );
    netjson::from_json(&text).unwrap()
}

#[test]
fn authors_bending_gradient_differs_from_finite_differences_by_the_documented_terms() {
    // A strongly bent hinge (about 35 degrees) with unequal arms.
    let (xj, xk) = ([-1.3, 0.2], [0.9, 0.55]);
    let exact_net = hinge_net("paper", xj, xk);
    let wrong_net = hinge_net("sign-error", xj, xk);
    let te = Terms::<f64>::new(&exact_net);
    let tw = Terms::<f64>::new(&wrong_net);
    let u = vec![0.0; 8];
    let mut fe = vec![0.0; 8];
    let mut fw = vec![0.0; 8];
    forces(&te, &te.rest_final, &u, &mut fe);
    forces(&tw, &tw.rest_final, &u, &mut fw);
    // Central finite differences of the energy.
    let h = 1e-6;
    let mut grad = [0.0; 8];
    for q in 0..6 {
        let mut up = u.clone();
        let mut dn = u.clone();
        up[q] += h;
        dn[q] -= h;
        grad[q] = (energy(&te, &te.rest_final, &up).total()
            - energy(&te, &te.rest_final, &dn).total())
            / (2.0 * h);
    }
    let scale = grad.iter().fold(0.0f64, |m, g| m.max(g.abs()));
    for q in 0..6 {
        assert!((fe[q] + grad[q]).abs() < 1e-8 * scale, "exact force {q}");
    }
    // The authors' gradient is the exact one plus 2 E'(s) s (a/|a|^2, b/|b|^2) on the ends and
    // minus their sum on the middle, E'(s) = c s / sqrt(1 - s^2): written out here from the
    // formula, not from the library.
    let (a, b) = (xj, xk);
    let (la2, lb2) = (a[0] * a[0] + a[1] * a[1], b[0] * b[0] + b[1] * b[1]);
    let s = (a[0] * b[1] - a[1] * b[0]).abs() / (la2 * lb2).sqrt();
    let ep = 0.7 * s / (1.0 - s * s).sqrt();
    let gj = [2.0 * ep * s * a[0] / la2, 2.0 * ep * s * a[1] / la2];
    let gk = [2.0 * ep * s * b[0] / lb2, 2.0 * ep * s * b[1] / lb2];
    let delta_grad = [
        -(gj[0] + gk[0]),
        -(gj[1] + gk[1]),
        gj[0],
        gj[1],
        gk[0],
        gk[1],
    ];
    let mut worst = 0.0f64;
    for q in 0..6 {
        // force = -gradient
        let authors_grad = -fw[q];
        assert!(
            (authors_grad - (grad[q] + delta_grad[q])).abs() < 1e-8 * scale,
            "component {q}: {authors_grad} vs {}",
            grad[q] + delta_grad[q]
        );
        worst = worst.max((authors_grad - grad[q]).abs() / scale);
    }
    assert!(
        worst > 0.05,
        "the sign error is large at 35 degrees: {worst}"
    );
    // The library's delta is the same thing.
    let (dj, dk) = sign_error_delta(te.e0a[0], te.e0b[0], 0.7, [0.0; 2], [0.0; 2]).unwrap();
    assert!((dj[0] + gj[0]).abs() < 1e-14 && (dk[1] + gk[1]).abs() < 1e-14);
}

#[test]
fn sign_error_newton_converges_to_a_zero_of_the_authors_force() {
    let s = scene(8.0, 0.6, 2, "sign-error");
    let net = build(&s);
    let opts = SolveOptions {
        stop: Stop::Force(1e-11),
        ..SolveOptions::default_for::<f64>(Method::Newton)
    };
    let r = relax::<f64>(&net, &opts);
    assert!(
        r.steps.iter().all(|st| st.status == Status::Converged),
        "{:?}",
        r.steps
    );
    // Its residual is that of the authors' force; the exact force is not zero there.
    let terms = Terms::<f64>::new(&net);
    let o = observe(&net, &terms, &r.u);
    assert!(o.residual <= 1e-11);
    let exact = Terms {
        sign_error: false,
        ..terms.clone()
    };
    let oe = observe(&net, &exact, &r.u);
    assert!(oe.residual > 10.0 * o.residual);
    // CG on the authors' force reaches the same state.
    let cg = relax::<f64>(
        &net,
        &SolveOptions {
            stop: Stop::Force(1e-9),
            ..SolveOptions::default_for::<f64>(Method::Cg)
        },
    );
    let oc = observe(&net, &terms, &cg.u);
    assert!(((oc.d_far - o.d_far) / o.d_far).abs() < 1e-5);
}

#[test]
fn rules_flag_is_recorded_and_bad_values_name_the_flag() {
    let bin = env!("CARGO_BIN_EXE_fibernet");
    let out = Command::new(bin)
        .args([
            "run",
            "--r2",
            "8",
            "--r1",
            "4",
            "--rules",
            "second-shell+ring-dfar",
            "--backend",
            "cpu",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["rules"], "second-shell+ring-dfar");
    assert!(v["d_far_other"].as_f64().is_some());
    let out = Command::new(bin)
        .args(["run", "--rules", "second-shel"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--rules") && err.contains("second-shel") && err.contains("authors-code"),
        "{err}"
    );
}

#[test]
fn a_sweep_folder_refuses_records_of_other_rules() {
    let bin = env!("CARGO_BIN_EXE_fibernet");
    let dir = std::env::temp_dir().join(format!("fibernet-rules-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let sweep = |rules: &str| {
        Command::new(bin)
            .args([
                "sweep",
                "--out",
                dir.to_str().unwrap(),
                "--size",
                "3:6",
                "--p",
                "0.6",
                "--placements",
                "1",
                "--annuli",
                "2",
                "--resamples",
                "200",
                "--quiet",
                "--rules",
                rules,
            ])
            .output()
            .unwrap()
    };
    assert!(sweep("second-shell").status.success());
    let text = std::fs::read_to_string(dir.join("records.jsonl")).unwrap();
    assert!(text
        .lines()
        .all(|l| l.contains(r#""rules":"second-shell""#)));
    let out = sweep("paper");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("rules"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_poisoned_state_is_reported_as_diverged_not_converged() {
    // A hinge at exactly 90 degrees: the authors' dE/ds is infinite there, the force NaN. The
    // residual must see the NaN (a plain max over norms skips it and calls the state converged).
    let net = hinge_net("sign-error", [1.0, 0.0], [0.0, 1.0]);
    for method in [Method::Cg, Method::Fire, Method::Newton] {
        let r = relax::<f64>(&net, &SolveOptions::default_for::<f64>(method));
        assert!(
            r.steps.iter().any(|s| s.status == Status::Diverged),
            "{method:?}: {:?}",
            r.steps
        );
        assert!(!r.converged());
    }
}
