//! `cargo bench`: a short speed-against-error run on the CPU (and the GPU when a hardware adapter
//! is present) through the same code as `fibernet bench`. The full study is
//! `fibernet bench [--quick]`, whose outputs are committed under results/bench/.

use fibernet::tools::bench::{plan, run_plan, write_report};

fn main() {
    let gpu = fibernet::gpu::Gpu::open().ok().filter(|g| !g.desc.software);
    let f64_ok = gpu.as_ref().is_some_and(|g| g.desc.f64);
    let mut p = plan(true, true, gpu.is_some(), f64_ok);
    // Keep `cargo bench` short: the conventional rule, Newton and the tightest f64 iterative
    // settings, on the quick workload, without the size study.
    p.settings.retain(|s| {
        s.stop.describe().starts_with("energy-rel")
            || s.method == fibernet::solve::Method::Newton
            || s.stop.describe() == "force:1e-10"
            || (s.backend == "gpu" && s.stop.describe() == "force:1e-5")
    });
    p.scaling_r2.clear();
    p.repeats = 3;
    let rep = run_plan(&p, gpu.as_ref(), "cargo bench").expect("the benchmark runs");
    write_report(&rep, std::path::Path::new("target/cargo-bench")).expect("writes the report");
    print!("{}", fibernet::tools::bench::markdown(&rep));
}
