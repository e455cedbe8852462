//! The band kernels of the device Newton (`gpu::band`) against their CPU twins
//! (`gpu::kernels::band_*`) and the twins against `solve::band` on the realizations' own arrays,
//! in f64 on the same packed batch: small varied networks (R2 = 6..8, models 1-3, kappa 0 to
//! 1e-2, one with a row ordering and one with RCM in one batch of common half-bandwidth) at
//! random displacements and different protocol steps, and one W network (R2 = 25).
//!
//! Tolerance: norm-wise `Tolerance::KERNEL_F64` (1e-12 of the array's largest value; drivers
//! fuse multiply-adds). A GPU test: with `FIBERNET_REQUIRE_GPU=1` a missing f64 adapter fails.

mod support;
use fibernet::gpu::band::{columns_per_dispatch, BandCtl, BandPlan, BandScal, DeviceBand};
use fibernet::gpu::batch::{pack_one, BatchItem};
use fibernet::gpu::device::{DeviceBatch, KernelId};
use fibernet::gpu::kernels::{self, State};
use fibernet::gpu::types::{
    Tolerance, BAND_OP_ASSEMBLE, BAND_OP_FACTOR, BAND_OP_SOLVE, METHOD_FIRE,
};
use fibernet::gpu::{open_for_test, params_for};
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::scene::Model;
use fibernet::solve::band::{self, Band, BandLayout, BandOrdering};
use support::{net, normwise, random};

/// Runs assembly, factorisation (shift: the first rung of the ladder from `lambdas` that factors,
/// times each diagonal scale) and solve on the device and with the twins, and checks each stage;
/// realization r is assembled at ramp fraction `fracs[r]`; `panel` overrides the plan's panel
/// width (Some(0): the factorisation's column path). Returns the device's statuses and the
/// panel width the factorisation ran with.
fn check(
    nets: &[Network],
    panel: Option<u32>,
    orderings: &[BandOrdering],
    fracs: &[f64],
    lambdas: &[f64],
) -> (Vec<bool>, u32) {
    let gpu = open_for_test(true).expect("an f64 adapter");
    let kern = gpu.kernels::<f64>().expect("kernels");
    let terms: Vec<Terms<f64>> = nets.iter().map(Terms::new).collect();
    let layouts: Vec<BandLayout> = nets
        .iter()
        .zip(&terms)
        .zip(orderings)
        .map(|((n, t), &o)| BandLayout::new(&n.nodes, t, o))
        .collect();
    let bw = layouts.iter().map(|l| l.bw).max().unwrap();
    let layouts: Vec<BandLayout> = layouts.into_iter().map(|l| l.widened(bw)).collect();
    let items = BatchItem::all(nets, &terms);
    let mut b = pack_one(&items, (0..nets.len()).collect());
    b.params = params_for(&b, METHOD_FIRE, 100, 1, gpu.wg);
    let tuning = gpu.band_tuning(kern);
    let mut plan = BandPlan::new(&b, &layouts.iter().map(Some).collect::<Vec<_>>(), tuning);
    if let Some(pw) = panel {
        for i in &mut plan.info {
            i.panel = pw;
            i.cols = columns_per_dispatch(i.n as usize, i.bw as usize, pw, tuning);
        }
    }
    let pw = plan.info[0].panel;
    eprintln!(
        "bw {bw}, panel {pw} (capacity {} values), {} columns per dispatch",
        kern.panel_cap, plan.info[0].cols
    );
    let mut s: State<f64> = kernels::init_state(&b, 1e-10);
    s.u = random(s.u.len(), 0.05, 7);
    let db = DeviceBatch::new(&gpu.device, &gpu.queue, kern, &b, b.params, &s);
    let dev = DeviceBand::new(&db, plan.clone());
    let tol = Tolerance::KERNEL_F64.rel;
    let nr = nets.len();
    let mut scal: Vec<BandScal<f64>> = fracs
        .iter()
        .map(|&frac| BandScal {
            frac,
            ..BandScal::default()
        })
        .collect();
    let all = BAND_OP_ASSEMBLE | BAND_OP_FACTOR | BAND_OP_SOLVE;
    let mut ctl = vec![
        BandCtl {
            op: all,
            ..BandCtl::default()
        };
        nr
    ];

    // Assembly and the diagonal scale.
    dev.write_scal(&scal);
    dev.write_ctl(&ctl);
    dev.run(&[KernelId::BandAssemble, KernelId::BandDiag]);
    let hess = dev.read_hess().expect("readback");
    let dscal = dev.read_scal().expect("readback");
    assert!(gpu.failure().is_none(), "device error: {:?}", gpu.failure());
    let mut twin = vec![0.0; plan.band_len];
    kernels::band_assemble(&b, &s, &plan, &scal, &ctl, &mut twin);
    kernels::band_diag(&plan, &twin, &ctl, &mut scal);
    let d = normwise(&hess, &twin);
    eprintln!("band_assemble: {d:.2e}");
    assert!(d <= tol, "band_assemble differs from its twin by {d:e}");
    assert_eq!(dscal, scal, "band_diag differs from its twin");
    // The twin is solve::band::assemble on each realization's own arrays.
    for (r, ((t, l), info)) in terms.iter().zip(&layouts).zip(&plan.info).enumerate() {
        let rg = b.ranges[r];
        let u = s.u[2 * rg.node_off as usize..2 * (rg.node_off + rg.n_nodes) as usize].to_vec();
        let mut h = Band::zeros(l.n, l.bw);
        band::assemble(l, t, &t.rest_at_fraction(fracs[r]), &u, &mut h);
        let o = info.band_off as usize;
        let d = normwise(&twin[o..o + h.a.len()], &h.a);
        assert!(
            d <= 1e-15,
            "realization {r}: twin and solve::band differ by {d:e}"
        );
        assert_eq!(
            scal[r].diag,
            h.diag_scale(),
            "realization {r}: diagonal scale"
        );
    }

    // Factorisation.
    for (r, i) in plan.info.iter().enumerate() {
        let o = i.band_off as usize;
        let h = Band {
            n: i.n as usize,
            bw: i.bw as usize,
            a: twin[o..o + i.n as usize * (i.bw as usize + 1)].to_vec(),
        };
        // A random displacement leaves the Hessian indefinite: climb the shift ladder from
        // `lambdas[r]` (a negative one is used as it is).
        let lam = if lambdas[r] >= 0.0 {
            let mut f = h.clone();
            band::factor_shifted(&h, lambdas[r], &mut f)
                .0
                .expect("a shift that factors")
        } else {
            lambdas[r]
        };
        scal[r].shift = lam * scal[r].diag;
    }
    dev.write_scal(&scal);
    dev.run(&[KernelId::BandShift, KernelId::BandFactor]);
    let fac = dev.read_factors().expect("readback");
    let dctl = dev.read_ctl().expect("readback");
    let mut twin_fac = vec![0.0; plan.band_len];
    kernels::band_shift(&plan, &twin, &scal, &mut ctl, &mut twin_fac);
    kernels::band_factor(&plan, &mut ctl, &mut twin_fac);
    kernels::band_arm::<f64>(&mut ctl);
    let status: Vec<bool> = dctl.iter().map(|c| c.stat == 1).collect();
    assert_eq!(
        status,
        ctl.iter().map(|c| c.stat == 1).collect::<Vec<_>>(),
        "factorisation outcomes differ"
    );
    for (r, i) in plan.info.iter().enumerate() {
        if status[r] {
            let o = i.band_off as usize;
            let len = i.n as usize * (i.bw as usize + 1);
            let d = normwise(&fac[o..o + len], &twin_fac[o..o + len]);
            eprintln!("band_factor realization {r}: {d:.2e}");
            assert!(d <= tol, "band_factor realization {r} differs by {d:e}");
        }
    }

    // Solve (a realization whose factorisation failed is skipped: its vector stays).
    let rhs = random(plan.vec_len, 2.0, 11);
    dev.write_vectors(&rhs);
    dev.run(&[KernelId::BandSolve]);
    let x = dev.read_vectors().expect("readback");
    let mut twin_x = rhs.clone();
    kernels::band_solve(&plan, &ctl, &fac, &mut twin_x);
    for (r, i) in plan.info.iter().enumerate() {
        let v = i.vec_off as usize..(i.vec_off + i.n) as usize;
        let d = normwise(&x[v.clone()], &twin_x[v.clone()]);
        eprintln!("band_solve realization {r}: {d:.2e}");
        assert!(d <= tol, "band_solve realization {r} differs by {d:e}");
        if !status[r] {
            assert_eq!(
                x[v.clone()],
                rhs[v],
                "a failed realization's vector was touched"
            );
        }
    }

    // Ops select the realizations: the first one alone is assembled again, at another fraction.
    for (r, c) in ctl.iter_mut().enumerate() {
        c.op = if r == 0 { BAND_OP_ASSEMBLE } else { 0 };
    }
    scal[0].frac = 1.0;
    dev.write_scal(&scal);
    dev.write_ctl(&ctl);
    dev.run(&[KernelId::BandAssemble, KernelId::BandDiag]);
    let again = dev.read_hess().expect("readback");
    let mut twin_again = twin.clone();
    kernels::band_assemble(&b, &s, &plan, &scal, &ctl, &mut twin_again);
    assert!(
        normwise(&again, &twin_again) <= tol,
        "masked assembly differs"
    );
    let o1 = plan
        .info
        .get(1)
        .map_or(plan.band_len, |i| i.band_off as usize);
    assert_eq!(
        again[o1..],
        hess[o1..],
        "a realization without the op was assembled"
    );
    assert!(gpu.failure().is_none(), "device error: {:?}", gpu.failure());
    (status, pw)
}

fn small_varied() -> (Vec<Network>, [BandOrdering; 4]) {
    let nets = vec![
        net(6.0, 1.0, 1e-2, Model::M3, 1, 0),
        net(7.0, 0.6, 0.0, Model::M1, 2, 1),
        net(8.0, 0.55, 1e-6, Model::M2, 2, 2),
        net(6.5, 0.8, 1e-3, Model::M1, 1, 3),
    ];
    let orderings = [
        BandOrdering::Rows,
        BandOrdering::Rcm,
        BandOrdering::Rows,
        BandOrdering::Rows,
    ];
    (nets, orderings)
}

/// The fourth shift is negative and large: its factorisation must fail, on both sides.
fn check_small_varied(panel: Option<u32>) -> u32 {
    let (nets, orderings) = small_varied();
    let (status, pw) = check(
        &nets,
        panel,
        &orderings,
        &[0.1, 0.4, 0.75, 1.0],
        &[1e-6, 1e-4, 1e-6, -10.0],
    );
    assert_eq!(status, vec![true, true, true, false]);
    pw
}

#[test]
fn band_kernels_match_their_twins_on_small_varied_networks() {
    let pw = check_small_varied(None);
    assert!(pw > 0, "the adapter's panel fits no column of a small band");
}

/// The factorisation's column path (a band wider than the panel), and panels of 1 and 3
/// columns (a width that divides neither n nor the band), give the same factors and solutions.
#[test]
fn band_factor_paths_and_panel_widths_match_the_twins() {
    for pw in [0, 1, 3] {
        assert_eq!(check_small_varied(Some(pw)), pw);
    }
}

#[test]
fn band_kernels_match_their_twins_on_a_w_network() {
    let nets = vec![net(25.0, 0.55, 1e-6, Model::M1, 20, 0)];
    let (status, pw) = check(&nets, None, &[BandOrdering::Rows], &[0.3], &[1e-6]);
    assert_eq!(status, vec![true]);
    assert!(pw > 1, "W's band runs without panels (panel {pw})");
}
