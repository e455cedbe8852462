//! In-flight refill (`gpu::engine`): a queue of realizations mixing N_d = 1 and N_d = 20 goes
//! through two device slots. Every realization finishes, with the result it has in a sub-batch
//! of its own (bit for bit) and the same device-iteration count (`Ctl::passes`); the device's
//! iteration counter equals the one the realizations' own counts predict for refilled slots
//! (roughly their sum over the slots), where sub-batches cost the slowest of each sub-batch.
//! The slotted packing (padding owned by the empty realization) is checked on the CPU twins.

use fibernet::gpu::batch::{pack_one, pack_slots, BatchItem, Sizes};
use fibernet::gpu::kernels;
use fibernet::gpu::{open_for_test, relax_items_on, BatchOutcome, GpuOptions, Layout};
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::scene::{Model, Scene};
use fibernet::solve::{Method, SolveOptions};

/// Iterations between flag reads in these tests.
const K: u32 = 16;

/// A queue: two N_d = 20 realizations among N_d = 1 ones (R2 = 10, R1 = 7.5, models 1 and 3).
fn queue() -> Vec<Network> {
    [20, 1, 1, 1, 20, 1, 1]
        .iter()
        .enumerate()
        .map(|(i, &nd)| {
            let s = Scene {
                r2: 10.0,
                r1: 7.5,
                p: 0.9,
                kappa: 1e-2,
                model: if i % 2 == 0 { Model::M1 } else { Model::M3 },
                nd,
                placement: i as u64,
                annulus: i as u64,
                inner: i as u64,
                ..Scene::default()
            };
            Network::build(&s).expect("test scene builds")
        })
        .collect()
}

fn opts() -> SolveOptions {
    SolveOptions {
        max_iter: 20_000,
        ..SolveOptions::default_for::<f32>(Method::Fire)
    }
}

/// The loop iterations a refilled run of realizations with device-iteration counts `passes`
/// through `slots` slots takes, by the engine's rules: a realization loaded for chunk e ends in
/// chunk e + ceil(p / K) - 1, whose flags free its slot, in slot order, for the next
/// realization from chunk + 2 on; the loop ends at the flags of the last one, with one more
/// chunk already queued.
fn predicted_refill(passes: &[u64], slots: usize) -> u64 {
    let k = K as u64;
    let end = |i: usize, from: u64| from + passes[i].div_ceil(k) - 1;
    let mut occ: Vec<Option<(usize, u64)>> =
        (0..slots.min(passes.len())).map(|s| Some((s, 0))).collect();
    let mut next = occ.len();
    for chunk in 0.. {
        for o in occ.iter_mut() {
            if let Some((i, from)) = *o {
                if end(i, from) == chunk {
                    *o = (next < passes.len()).then(|| (next, chunk + 2));
                    next += 1;
                }
            }
        }
        if occ.iter().all(Option::is_none) {
            return (chunk + 2) * k;
        }
    }
    unreachable!()
}

/// The same for sub-batches of `slots` realizations run one after another.
fn predicted_sub_batches(passes: &[u64], slots: usize) -> u64 {
    let k = K as u64;
    passes
        .chunks(slots)
        .map(|c| (c.iter().max().unwrap().div_ceil(k) + 1) * k)
        .sum()
}

#[test]
fn refill_finishes_every_realization_and_the_counter_follows_the_sum() {
    let Some(gpu) = open_for_test(false) else {
        return;
    };
    let nets = queue();
    let terms: Vec<Terms<f32>> = nets.iter().map(Terms::new).collect();
    let items: Vec<BatchItem<f32>> = BatchItem::all(&nets, &terms);
    let o = opts();
    let failure = || gpu.failure();
    let on = gpu.ctx::<f32>(&failure).unwrap();
    let run = |refill: bool, slots: usize, layout: Layout| -> BatchOutcome {
        let out = relax_items_on(
            &on,
            &items,
            &o,
            &GpuOptions {
                layout,
                check_every: K,
                slots: Some(slots),
                refill,
                ..GpuOptions::default()
            },
        );
        assert!(out.error.is_none(), "GPU error: {:?}", out.error);
        assert!(
            out.results.iter().all(Option::is_some),
            "a realization did not finish"
        );
        out
    };
    // Each realization alone: its own result and device-iteration count.
    let alone = run(false, 1, Layout::MultiDispatch);
    let passes = &alone.passes;
    eprintln!("passes per realization: {passes:?}");
    assert!(passes.iter().all(|&p| p > 0));
    let sub = run(false, 2, Layout::MultiDispatch);
    let refill = run(true, 2, Layout::MultiDispatch);
    for (name, out) in [("sub-batches", &sub), ("refill", &refill)] {
        for (r, (a, b)) in alone.results.iter().zip(&out.results).enumerate() {
            let (a, b) = (a.as_ref().unwrap(), b.as_ref().unwrap());
            assert_eq!(
                a.u, b.u,
                "{name}: realization {r} differs from its run alone"
            );
            assert_eq!(a.steps, b.steps, "{name}: realization {r}: step statistics");
        }
        assert_eq!(
            &out.passes, passes,
            "{name}: device iterations per realization"
        );
    }
    let busy = alone.busy_iterations();
    let slowest = *passes.iter().max().unwrap();
    eprintln!(
        "device iterations: refill {} (busy {busy} over 2 slots, slowest {slowest}), sub-batches {}, one by one {}",
        refill.iterations, sub.iterations, alone.iterations
    );
    assert_eq!(refill.iterations, predicted_refill(passes, 2));
    assert_eq!(sub.iterations, predicted_sub_batches(passes, 2));
    assert_eq!(alone.iterations, predicted_sub_batches(passes, 1));
    // The refilled slots are busy but for the tail and the refill delays (<= 2 chunks each).
    let idle = refill.slot_iterations - busy;
    assert!(
        idle <= slowest + 2 * (K as u64) * (nets.len() as u64 + 2),
        "idle slot-iterations {idle}"
    );
    assert!(
        refill.iterations < sub.iterations,
        "refill {} is no faster than sub-batches {}",
        refill.iterations,
        sub.iterations
    );
    // The persistent layout refills the same way.
    let pers = run(true, 2, Layout::Persistent);
    assert_eq!(pers.passes, *passes);
    assert_eq!(pers.iterations, refill.iterations);
}

/// More slots than realizations, and no realizations at all.
#[test]
fn refill_with_spare_slots_and_an_empty_queue() {
    let Some(gpu) = open_for_test(false) else {
        return;
    };
    let nets = &queue()[1..3];
    let terms: Vec<Terms<f32>> = nets.iter().map(Terms::new).collect();
    let items: Vec<BatchItem<f32>> = BatchItem::all(nets, &terms);
    let failure = || gpu.failure();
    let on = gpu.ctx::<f32>(&failure).unwrap();
    for n in [items.len(), 0] {
        let out = relax_items_on(
            &on,
            &items[..n],
            &opts(),
            &GpuOptions {
                slots: Some(8),
                ..GpuOptions::default()
            },
        );
        assert!(out.error.is_none(), "{:?}", out.error);
        assert_eq!(out.results.len(), n);
        assert!(out.results.iter().all(Option::is_some));
    }
}

/// On the CPU twins, a batch of slots (every slot padded to the largest realization, the padding
/// owned by the empty realization) gives every realization the state it has in an unpadded
/// batch, bit for bit, after iterations of FIRE and of CG.
#[test]
fn slotted_packing_matches_unpadded_packing_on_the_twins() {
    let nets = queue();
    let terms: Vec<Terms<f64>> = nets.iter().map(Terms::new).collect();
    let items: Vec<BatchItem<f64>> = BatchItem::all(&nets, &terms);
    let room = Sizes::slot(&items);
    for method in [
        fibernet::gpu::types::METHOD_FIRE,
        fibernet::gpu::types::METHOD_CG,
    ] {
        let mut plain = pack_one(&items, (0..items.len()).collect());
        let mut slots = pack_slots(&items, &room, (0..items.len()).collect());
        assert_eq!(
            slots.ranges.len(),
            items.len() + 1,
            "slots and the empty one"
        );
        assert!(slots.params.nn > plain.params.nn, "padding");
        plain.params = fibernet::gpu::params_for(&plain, method, 1000, 1, 16);
        slots.params = fibernet::gpu::params_for(&slots, method, 1000, 1, 16);
        let (mut a, mut b) = (
            kernels::init_state(&plain, 1e-10),
            kernels::init_state(&slots, 1e-10),
        );
        for _ in 0..60 {
            kernels::iterate(&plain, &mut a);
            kernels::iterate(&slots, &mut b);
        }
        for r in 0..items.len() {
            let (ra, rb) = (plain.ranges[r], slots.ranges[r]);
            assert_eq!(ra.n_nodes, rb.n_nodes);
            let ua = &a.u[2 * ra.node_off as usize..][..2 * ra.n_nodes as usize];
            let ub = &b.u[2 * rb.node_off as usize..][..2 * rb.n_nodes as usize];
            assert_eq!(ua, ub, "method {method}: realization {r}");
            assert_eq!(a.ctl[r], b.ctl[r], "method {method}: realization {r}");
            assert!(a.ctl[r].passes == 60, "active in every iteration");
        }
        let empty = b.ctl[items.len()];
        assert_eq!(empty.passes, 0, "the empty realization never runs");
        // Padding nodes never move.
        for r in 0..items.len() {
            let rg = slots.ranges[r];
            let pad = (rg.node_off + rg.n_nodes) as usize..((r as u64 + 1) * room.nn) as usize;
            assert!(pad
                .clone()
                .all(|n| b.u[2 * n] == 0.0 && b.u[2 * n + 1] == 0.0));
        }
    }
}
