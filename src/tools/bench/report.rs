//! What a benchmark reports: the [`BenchReport`] with the settings it skipped, the per-target
//! table of the fastest setting within an error target ([`target_rows`]), and its outputs: CSV,
//! the Pareto plot per workload, the markdown summary, and the JSON that [`write_report`] writes
//! and [`read_report`] reads back.

use super::measure::{per_iteration_exponent, BatchPoint, Measurement, SizePoint, ThreadPoint};
use serde::Serialize;

/// CSV of measurements (one header line, one line per measurement).
pub fn to_csv(ms: &[Measurement]) -> String {
    let mut s = String::from(
        "workload,backend,method,precision,stop,realizations,repeats,wall_s_median,wall_s_min,\
         wall_s_max,realizations_per_s,node_iterations_per_s,err_median,err_worst,converged_fraction,\
         setting,basin_fraction,err_worst_in_basin,mean_err_over_ci,ran_on\n",
    );
    for m in ms {
        s += &format!(
            "{},{},{},{},{},{},{},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.3e},{:.3e},{:.3},{},{:.3},{:.3e},{:.3},\"{}\"\n",
            m.workload,
            m.backend,
            m.method,
            m.precision,
            m.stop,
            m.realizations,
            m.repeats,
            m.wall_s_median,
            m.wall_s_min,
            m.wall_s_max,
            m.realizations_per_s,
            m.node_iterations_per_s,
            m.err_median,
            m.err_worst,
            m.converged_fraction,
            m.setting,
            m.basin_fraction,
            m.err_worst_in_basin,
            m.mean_err_over_ci,
            m.ran_on
        );
    }
    s
}

/// The fastest setting with every realization in the reference's basin and a worst error within
/// it of at most `target`, if any.
pub(crate) fn fastest_within(ms: &[Measurement], target: f64) -> Option<&Measurement> {
    ms.iter()
        .filter(|m| {
            m.basin_fraction >= 1.0 && m.err_worst_in_basin <= target && m.converged_fraction > 0.0
        })
        .max_by(|a, b| a.realizations_per_s.total_cmp(&b.realizations_per_s))
}

/// Everything `fibernet bench` measured.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct BenchReport {
    pub command: String,
    pub cpu_threads: usize,
    pub gpu: Option<String>,
    pub measurements: Vec<Measurement>,
    pub size_scaling: Vec<SizePoint>,
    /// NaN (written as null) when no size was measured.
    #[serde(deserialize_with = "null_as_nan")]
    pub size_exponent: f64,
    pub targets: Vec<TargetRow>,
    /// Settings not timed on a workload (over the warm-up budget), with the reason.
    #[serde(default)]
    pub skipped: Vec<Skipped>,
    /// CPU throughput of the default Newton setting against the number of threads.
    #[serde(default)]
    pub thread_scaling: Vec<ThreadPoint>,
    /// GPU throughput against the number of realizations relaxed together.
    #[serde(default)]
    pub batch_scaling: Vec<BatchPoint>,
}

/// A setting that a plan did not time on a workload, and why.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct Skipped {
    pub workload: String,
    pub setting: String,
    pub reason: String,
}

/// The fastest setting that reaches an error target, and its ratio to the conventional
/// approach measured in the same run.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct TargetRow {
    pub workload: String,
    pub target: f64,
    pub fastest: Option<String>,
    pub realizations_per_s: Option<f64>,
    pub speedup_vs_conventional: Option<f64>,
    pub conventional_err_worst: f64,
}

/// Builds the per-target table of a set of measurements.
pub fn target_rows(ms: &[Measurement]) -> Vec<TargetRow> {
    let mut rows = Vec::new();
    let mut names: Vec<&str> = ms.iter().map(|m| m.workload.as_str()).collect();
    names.dedup();
    for w in names {
        let here: Vec<Measurement> = ms.iter().filter(|m| m.workload == w).cloned().collect();
        let conv = here
            .iter()
            .find(|m| m.backend == "cpu" && m.method == "cg" && m.stop.starts_with("energy-rel"));
        for target in [1e-3, 1e-6, 1e-9] {
            let best = fastest_within(&here, target);
            rows.push(TargetRow {
                workload: w.to_string(),
                target,
                fastest: best.map(|b| b.setting.clone()),
                realizations_per_s: best.map(|b| b.realizations_per_s),
                speedup_vs_conventional: match (best, conv) {
                    (Some(b), Some(c)) => Some(b.realizations_per_s / c.realizations_per_s),
                    _ => None,
                },
                conventional_err_worst: conv.map_or(f64::NAN, |c| c.err_worst),
            });
        }
    }
    rows
}

/// The Pareto plot: throughput against worst D_far error, one series per (backend, method,
/// precision), points along the tolerance.
pub(crate) fn pareto_figure(ms: &[Measurement], workload: &str) -> crate::report::plot::Figure {
    use crate::report::plot::{Figure, LineStyle, Panel, Scale, Series};
    let mut panel = Panel::new()
        .title(format!("Speed against error ({workload})"))
        .x_label("worst relative D_far error vs f64 Newton")
        .y_label("realizations per second")
        .x_scale(Scale::Log10)
        .y_scale(Scale::Log10)
        .legend(crate::report::plot::Legend::TopLeft);
    // Head-room above the data for the legend.
    let rates = ms
        .iter()
        .filter(|m| m.workload == workload)
        .map(|m| m.realizations_per_s);
    let (lo, hi) = rates.fold((f64::INFINITY, 0.0f64), |(l, h), r| (l.min(r), h.max(r)));
    if lo.is_finite() && hi > 0.0 {
        panel = panel.y_range(lo / 2.0, hi * 1e3);
    }
    let mut keys: Vec<(String, String, String, bool)> = Vec::new();
    for m in ms.iter().filter(|m| m.workload == workload) {
        let conv = m.stop.starts_with("energy-rel");
        let k = (
            m.backend.clone(),
            m.method.clone(),
            m.precision.clone(),
            conv,
        );
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (backend, method, precision, conv) in keys {
        let pts: Vec<&Measurement> = ms
            .iter()
            .filter(|m| {
                m.workload == workload
                    && m.backend == backend
                    && m.method == method
                    && m.precision == precision
                    && m.stop.starts_with("energy-rel") == conv
            })
            .collect();
        // Errors of exactly zero (the reference itself) sit at the round-off floor.
        let x = pts.iter().map(|m| m.err_worst.max(1e-16)).collect();
        let y = pts.iter().map(|m| m.realizations_per_s).collect();
        let label = if conv {
            format!("{backend} {method} energy-rel 1e-7 (conventional)")
        } else {
            format!("{backend} {method} {precision}")
        };
        panel = panel.series(Series::new(label, x, y).line(LineStyle::Solid));
    }
    Figure::new(panel)
}

/// The markdown summary written to results/bench/README.md.
pub fn markdown(rep: &BenchReport) -> String {
    let mut s = String::new();
    s += "# Speed against error\n\n";
    s += &format!("Produced by `{}`", rep.command);
    s += &format!(
        " on {} CPU thread(s){}.\n\n",
        rep.cpu_threads,
        rep.gpu
            .as_ref()
            .map_or(String::from(", no GPU"), |g| format!(" and GPU {g}"))
    );
    s += "The reference of every realization is its quasi-static minimum: f64 Newton with the \
          tangent predictor on a protocol four times finer, force tolerance 1e-12 (the branch \
          finer protocols converge to; `results/accuracy/basins.md`). A setting's realization is \
          in the reference's basin when every bond tension agrees within 1e-6 of the dipole \
          force scale (`src/solve/basin.rs`). Errors are |D_far - D_far(reference)| / |D_far(reference)|; \
          the fastest setting per target has every realization in the basin and its worst error \
          there within the target. Mean error is (ensemble mean - reference mean) over the \
          half-width of the reference mean's 95% bootstrap interval. Throughput is whole-batch \
          realizations per second (median of the repeats, after a warm-up run of the first \
          realization).\n\n";
    s += "## Fastest setting per error target\n\n";
    s += "| workload | target | fastest setting | realizations/s | x conventional (same run) | conventional worst error |\n|---|---|---|---|---|---|\n";
    for r in &rep.targets {
        s += &format!(
            "| {} | {:.0e} | {} | {} | {} | {:.1e} |\n",
            r.workload,
            r.target,
            r.fastest.as_deref().unwrap_or("none reached it"),
            r.realizations_per_s
                .map_or("-".into(), |v| format!("{v:.3}")),
            r.speedup_vs_conventional
                .map_or("-".into(), |v| format!("{v:.1}")),
            r.conventional_err_worst
        );
    }
    s += "\n## All settings\n\n| workload | setting | realizations/s | node-iterations/s | median error | worst error | in the reference basin | worst error in the basin | mean error / 95% half-width | converged | ran on (records) |\n|---|---|---|---|---|---|---|---|---|---|---|\n";
    for m in &rep.measurements {
        s += &format!(
            "| {} | {} | {:.4} | {:.3e} | {:.1e} | {:.1e} | {:.2} | {:.1e} | {:+.2} | {:.2} | {} |\n",
            m.workload,
            m.setting,
            m.realizations_per_s,
            m.node_iterations_per_s,
            m.err_median,
            m.err_worst,
            m.basin_fraction,
            m.err_worst_in_basin,
            m.mean_err_over_ci,
            m.converged_fraction,
            if m.ran_on.is_empty() { "—" } else { &m.ran_on }
        );
    }
    if !rep.skipped.is_empty() {
        s += "\n## Settings not timed\n\n| workload | setting | reason |\n|---|---|---|\n";
        for k in &rep.skipped {
            s += &format!("| {} | {} | {} |\n", k.workload, k.setting, k.reason);
        }
    }
    if !rep.size_scaling.is_empty() {
        s += &format!(
        "\n## Cost against system size (Newton f64, one realization each)\n\nGrowth exponent of wall time in N: {:.2}; of wall time per Newton iteration: {:.2} (the iteration count depends on the realization's conditioning as much as on its size).\n\n| R2 | nodes | wall s | iterations | ms per iteration |\n|---|---|---|---|---|\n",
        rep.size_exponent,
        per_iteration_exponent(&rep.size_scaling)
    );
        for p in &rep.size_scaling {
            s += &format!(
                "| {} | {} | {:.3} | {} | {:.2} |\n",
                p.r2,
                p.n_nodes,
                p.wall_s,
                p.iterations,
                1e3 * p.wall_s / p.iterations.max(1) as f64
            );
        }
    }
    if !rep.thread_scaling.is_empty() {
        s += "\n## CPU thread scaling (Newton f64, default tolerance, first workload)\n\n| threads | wall s | realizations/s | speed-up vs 1 thread |\n|---|---|---|---|\n";
        for t in &rep.thread_scaling {
            s += &format!(
                "| {} | {:.3} | {:.4} | {:.2} |\n",
                t.threads, t.wall_s, t.realizations_per_s, t.speedup
            );
        }
    }
    if !rep.batch_scaling.is_empty() {
        s += "\n## GPU batch-size scaling and roofline (first workload)\n\nModelled traffic: `bench::modelled_bytes_per_iteration` (every term reads its constants and displacements and writes its forces once per iteration, every node gathers its incident forces) times the iterations, over the wall time. A model, not a counter reading.\n\n| batch | setting | wall s | realizations/s | node-iterations/s | modelled GB/s | peak GB/s | fraction of peak |\n|---|---|---|---|---|---|---|---|\n";
        for b in &rep.batch_scaling {
            s += &format!(
                "| {} | {} | {:.3} | {:.3} | {:.3e} | {:.1} | {} | {} |\n",
                b.batch,
                b.setting,
                b.wall_s,
                b.realizations_per_s,
                b.node_iterations_per_s,
                b.modelled_gb_per_s,
                b.peak_gb_per_s.map_or("-".into(), |p| format!("{p:.0}")),
                b.peak_gb_per_s
                    .map_or("-".into(), |p| format!("{:.3}", b.modelled_gb_per_s / p)),
            );
        }
    }
    s
}

/// A float that JSON may hold as null (serde_json writes NaN so).
fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    use serde::Deserialize;
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Reads the report that [`write_report`] wrote into `dir` (to redraw it).
pub fn read_report(dir: &std::path::Path) -> crate::error::Result<BenchReport> {
    let path = dir.join("speed-vs-error.json");
    let text = std::fs::read_to_string(&path).map_err(|e| io(&path, e))?;
    serde_json::from_str(&text).map_err(|e| io(&path, std::io::Error::other(e.to_string())))
}

/// Writes speed-vs-error.json/.csv, the Pareto plot and README.md into `dir`.
pub fn write_report(rep: &BenchReport, dir: &std::path::Path) -> crate::error::Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let json = serde_json::to_string_pretty(rep).expect("reports serialise");
    crate::io::write_atomic(&dir.join("speed-vs-error.json"), (json + "\n").as_bytes())
        .map_err(|e| io(dir, e))?;
    crate::io::write_atomic(
        &dir.join("speed-vs-error.csv"),
        to_csv(&rep.measurements).as_bytes(),
    )
    .map_err(|e| io(dir, e))?;
    let mut names: Vec<&str> = rep
        .measurements
        .iter()
        .map(|m| m.workload.as_str())
        .collect();
    names.dedup();
    for w in names {
        pareto_figure(&rep.measurements, w)
            .save(dir.join(format!("pareto-{w}")))
            .map_err(|e| crate::error::Error::Io {
                path: dir.display().to_string(),
                source: std::io::Error::other(e.to_string()),
            })?;
    }
    crate::io::write_atomic(&dir.join("README.md"), markdown(rep).as_bytes())
        .map_err(|e| io(dir, e))?;
    Ok(())
}

fn io(dir: &std::path::Path, source: std::io::Error) -> crate::error::Error {
    crate::error::Error::Io {
        path: dir.display().to_string(),
        source,
    }
}
