//! The band structure of the device Newton (`fibernet::solve::band`) on the paper's domains:
//! half-bandwidth under each node ordering, storage and multiply-adds of one factorisation, and
//! one factorisation's time on this CPU against the CPU Newton's own factor of the same matrix;
//! then what one factorisation moves on the device, column by column against panels
//! (`gpu::band::factor_traffic`, counted from the kernel's loops); last, the fill-reducing
//! alternative: the CPU Newton's 2x2-block factor on each realization's pattern and on the
//! undiluted lattice's (`Pattern::factor_profile`).
//!
//!   cargo run --release --example band > results/gpu/band.md
//!
//! Networks: R2 = 10, 25, 35, 50 (r1 = 0.4 R2 rounded down), p = 0.55 and the
//! undiluted lattice (p = 1, every bond and hinge: the batch-wide structure), kappa 1e-6,
//! N_d = 1, seed 0. Times: the median of 5 on one thread, at the reference state with step 1's
//! rest lengths and the shift 1e-6 of the largest diagonal entry.

use fibernet::gpu::band::{
    factor_traffic, panel_capacity, panel_width, BandTuning, PANEL_BYTES_MAX,
};
use fibernet::gpu::sparse::{SlotImage, SlotRoom};
use fibernet::model::energy::Terms;
use fibernet::model::network::Network;
use fibernet::model::scene::Scene;
use fibernet::solve::band::{
    assemble, factor, factor_multiply_adds, shift_into, Band, BandLayout, BandOrdering,
};
use fibernet::solve::newton::{Factorization, Pattern, WIDE_SUPERNODE};
use std::time::Instant;

fn median_ms(mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..5)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[2]
}

/// The example's network of outer radius `r2` (r1 = 0.4 R2 rounded down) and dilution `p`
/// (kappa 1e-6, N_d = 1, seed 0) with its solver arrays.
fn network(r2: f64, p: f64) -> (Network, Terms<f64>) {
    let s = Scene {
        r2,
        r1: (0.4 * r2).floor(),
        p,
        kappa: 1e-6,
        nd: 1,
        ..Scene::default()
    };
    let net = Network::build(&s).expect("network");
    let t = Terms::<f64>::new(&net);
    (net, t)
}

fn main() {
    println!("# The band structure of the device Newton\n");
    println!("Made by `cargo run --release --example band > results/gpu/band.md` (one thread, this machine's CPU).\n");
    println!("The free-DOF Hessian in band storage: lower triangle by columns, (bw + 1) values per column. A hinge couples its two outer nodes, two lattice steps apart, so under the row ordering the half-bandwidth is about four rows of DOFs (two rows of nodes, x and y), not two. One factorisation is sum over columns of m + m(m+1)/2 multiply-adds (m = min(bw, n - 1 - j)); a flop is two. `band ms` is `solve::band::factor` (the kernel's CPU twin, one column at a time, written for the device, not for a CPU); `CPU ms` is the CPU Newton's own numeric factorisation of the same matrix (its default, `node-block-auto`: the 2x2-block simplicial factor where it is sparse, faer's supernodal one on the same ordering where it is dense).\n");
    println!("| R2 | p | free DOFs n | ordering | half-bandwidth bw | band storage MB | flop per factorisation | band ms | CPU ms |");
    println!("|---:|---:|---:|---|---:|---:|---:|---:|---:|");
    for r2 in [10.0f64, 25.0, 35.0, 50.0] {
        for p in [0.55, 1.0] {
            let (net, t) = network(r2, p);
            let rest = t.rest_at(1, 10);
            let u = vec![0.0; 2 * t.n_nodes];
            let cpu_ms = if r2 <= 35.0 {
                let pat = Pattern::with_factorization(&t, Factorization::default());
                let mut vals = Vec::new();
                pat.assemble(&t, &rest, &u, &mut vals);
                let mu = 1e-6 * pat.diag_scale(&vals);
                let mut work = Vec::new();
                let mut f = pat.new_factor().expect("symbolic");
                format!(
                    "{:.2}",
                    median_ms(|| {
                        pat.factor_into(&vals, mu, &mut work, &mut f);
                    })
                )
            } else {
                "-".into()
            };
            for ordering in BandOrdering::ALL {
                let l = BandLayout::new(&net.nodes, &t, ordering);
                let mas = factor_multiply_adds(l.n, l.bw);
                let mb = (l.n * (l.bw + 1) * 8) as f64 / 1e6;
                let band_ms = if r2 <= 25.0 && ordering == BandOrdering::Rows {
                    let mut h = Band::zeros(l.n, l.bw);
                    assemble(&l, &t, &rest, &u, &mut h);
                    let mu = 1e-6 * h.diag_scale();
                    let mut f = h.clone();
                    format!(
                        "{:.1}",
                        median_ms(|| {
                            shift_into(&h, mu, &mut f);
                            factor(&mut f);
                        })
                    )
                } else {
                    "-".into()
                };
                println!(
                    "| {r2} | {p} | {} | {} | {} | {mb:.1} | {:.2e} | {band_ms} | {} |",
                    l.n,
                    ordering.name(),
                    l.bw,
                    2.0 * mas as f64,
                    if ordering == BandOrdering::Rows {
                        cpu_ms.as_str()
                    } else {
                        ""
                    },
                );
            }
        }
    }
    println!("\n## What one factorisation moves on the device\n");
    println!("Counted from `band_factor`'s loops (`gpu::band::factor_traffic`), f64, row ordering, p = 0.55. `column`: the global-memory path, one column at a time (the window read and written once per column); `panel`: panels of pw columns factorised in workgroup memory, then the trailing window read and written once per panel, in 4 x 4 register tiles. pw is what `gpu::band::panel_width` picks at workgroup size 64 on an adapter with 48 KiB of workgroup memory (NVIDIA's Vulkan limit; the panel takes at most 24 KiB). Global and workgroup traffic are in bytes per multiply-add; a barrier is a workgroup barrier. The solves move the factor once each, n (bw + 1) values, and take 2 barriers per block of pw columns (per column on the column path).\n");
    println!("| R2 | n | bw | path | pw | global MB | global B / multiply-add | workgroup B / multiply-add | barriers | solve barriers |");
    println!("|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|");
    let tuning = BandTuning {
        wg: 64,
        software: false,
        panel_cap: panel_capacity(48 * 1024, PANEL_BYTES_MAX, 8, 64),
    };
    for r2 in [10.0f64, 25.0, 35.0, 50.0] {
        let s = Scene {
            r2,
            r1: (0.4 * r2).floor(),
            p: 0.55,
            kappa: 1e-6,
            nd: 1,
            ..Scene::default()
        };
        let net = Network::build(&s).expect("network");
        let t = Terms::<f64>::new(&net);
        let l = BandLayout::new(&net.nodes, &t, BandOrdering::Rows);
        let pw = panel_width(l.bw, tuning) as usize;
        for (path, p) in [("column", 0), ("panel", pw)] {
            let c = factor_traffic(l.n, l.bw, p);
            let mas = c.multiply_adds as f64;
            println!(
                "| {r2} | {} | {} | {path} | {p} | {:.1} | {:.2} | {:.2} | {} | {} |",
                l.n,
                l.bw,
                c.global as f64 * 8.0 / 1e6,
                c.global as f64 * 8.0 / mas,
                c.workgroup as f64 * 8.0 / mas,
                c.barriers,
                4 * l.n.div_ceil(p.max(1)),
            );
        }
    }
    sparse_alternative();
}

/// The fill-reducing alternative to the band: the CPU Newton's 2x2-block Cholesky under AMD on
/// the node graph (`Pattern::factor_profile`), on each realization's own pattern (p = 0.55) and
/// on the undiluted lattice's (p = 1), the structure one batch could share as it shares the
/// band's.
fn sparse_alternative() {
    println!(
        "\n## The sparse alternative: fill-reducing order instead of a band
"
    );
    println!("The CPU Newton's factor (`node-block-simplicial`: AMD on the node graph, 2x2 blocks), counted from its symbolic factorisation (`Pattern::factor_profile`), against the band of the same network under the row ordering. p = 1 is the undiluted lattice, every bond and hinge: a batch of diluted realizations can share its structure (missing terms are zeros), as the device's band batch shares the largest half-bandwidth. Multiply-adds are counted as for the band (m + m (m + 1) / 2 per column with m values below the diagonal); `etree height` is the longest chain of node columns eliminated one after another (a band's chain is all n / 2 of them); `widest` the largest column of L, the largest dense front; `wide share` the share of the multiply-adds in supernodes of at least {WIDE_SUPERNODE} nodes (dense blocks a device could tile); `kernel steps` the blocks of L plus the node columns, the dependent steps (one workgroup barrier each) of an up-looking kernel that takes the rows one after another; `factor steps` the same counted with each block's share of the updates at 64 threads (`BlockImage::row_factor_steps`), and by levels of rows with disjoint subtrees, each level's rows on teams of the size that gives the fewest steps (`BlockImage::level_plan`, what `gpu::sparse` runs); `solve steps` the dependent steps of one forward and backward solve, by columns with the backward pass on one thread (2 n/2 barriers plus n/2 + blocks of L in sequence), by levels of independent rows and columns with a thread each at 64 threads (per pass of 64 one step per block of its longest row or column, and a barrier per level; `BlockImage::f_lvl`, `b_lvl`), with the number of levels, and with teams (`BlockImage::solve_plan`: a level's rows shared by teams whose partial sums a tree adds, what `gpu::sparse` runs); `slot MB` the f64 storage one realization takes in the device Newton's sparse batch (`SlotRoom::bytes`: the Hessian's values, L, the solves' vectors, the terms and the assembly's scratch of their local entries), what the adapter's binding limit divides.\n");
    println!("| R2 | p | free DOFs n | L values MB | flop per factorisation | band flop / this | etree height | widest column | supernodes | wide share | kernel steps | factor steps by rows | by levels | solve steps by columns | by levels (levels) | with teams | slot MB |");
    println!(
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for r2 in [10.0f64, 25.0, 35.0, 50.0] {
        for p in [0.55, 1.0] {
            let (net, t) = network(r2, p);
            let pat = Pattern::with_factorization(&t, Factorization::NodeBlockSimplicial);
            let f = pat.factor_profile().expect("block factor");
            let l = BandLayout::new(&net.nodes, &t, BandOrdering::Rows);
            let band = factor_multiply_adds(l.n, l.bw) as f64;
            let im = pat.block_image().expect("block image");
            let (by_rows, by_levels) = (im.row_factor_steps(64), im.level_plan(64).total());
            let (levels, teams) = (im.solve_plan_with(64, 1).steps, im.solve_plan(64).steps);
            let slot = SlotImage::with_assembly(&pat, &t, 64).expect("block pattern");
            let slot_mb = SlotRoom::of(&slot).bytes() as f64 / 1e6;
            let nb = (f.n / 2) as u64;
            println!(
                "| {r2} | {p} | {} | {:.1} | {:.2e} | {:.1} | {} | {} | {} | {:.2} | {} | {by_rows} | {by_levels} | {} | {levels} ({}, {}) | {teams} | {slot_mb:.2} |",
                f.n,
                (f.l_entries() * 8) as f64 / 1e6,
                2.0 * f.multiply_adds as f64,
                band / f.multiply_adds as f64,
                f.etree_height,
                f.widest,
                f.supernodes,
                f.wide_share,
                f.blocks + (f.n / 2) as u64,
                3 * nb + f.blocks,
                im.f_lvl.len() - 1,
                im.b_lvl.len() - 1,
            );
        }
    }
}
