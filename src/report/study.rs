//! `fibernet plot DIR...`: the figures of a study of one's own, from any sweep folders (pooled,
//! as `summarize` pools them), with `plot.md` saying what each figure shows and from which
//! records:
//!
//! * `dfar_vs_nd`: <D_far> against N_d with 95 % intervals, one series per (p, kappa, model,
//!   size), over the bending-dominated realizations and over all usable ones (log-log);
//! * `dfar_relative`: <D_far>(N_d) / <D_far>(N_d = 1) per series, against the line N_d (the
//!   paper's Fig. 2b view, where cooperative dipoles rise above it);
//! * `p_eff` (only where a p = 1 normaliser is there): mu_m/mu and p_eff against N_d, and the
//!   n_c^d line fits;
//! * `energy_ratio`: histograms of log10(E_stretch / E_bend) per series (bending-dominated to the
//!   left of 0).
//!
//! The paper's own figures stay in `fibernet reproduce`.

use crate::ensemble::summary::{
    explain_missing, read_folders, summarize, PointSummary, Summary, SummaryArgs,
};
use crate::ensemble::Point;
use crate::report::plot::{Figure, Legend, LineStyle, Marker, Panel, Scale, Series, PALETTE};
use anyhow::Result;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// `fibernet plot`.
#[derive(clap::Args, Debug, Clone)]
pub struct PlotArgs {
    /// Sweep folders (their records are pooled; add a p = 1 folder for mu_m/mu and p_eff).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output folder for the figures (SVG and PNG) and plot.md (default: DIR/plots of the first
    /// folder).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub summary: SummaryArgs,
}

/// A series: every point of one (p, kappa, model, size).
type Key = (u64, u64, u32, u64, u64);

fn key(p: &Point) -> Key {
    (
        p.p.to_bits(),
        p.kappa.to_bits(),
        p.model,
        p.r1.to_bits(),
        p.r2.to_bits(),
    )
}

fn label(p: &Point) -> String {
    format!(
        "p = {}, κ̃ = {:e}, model {}, R_2 = {}",
        p.p, p.kappa, p.model, p.r2
    )
}

/// The summary's points grouped into series, in the summary's order, N_d ascending.
fn series_of(s: &Summary) -> Vec<Vec<&PointSummary>> {
    let mut out: Vec<Vec<&PointSummary>> = Vec::new();
    for q in &s.points {
        match out.iter_mut().find(|g| key(&g[0].point) == key(&q.point)) {
            Some(g) => g.push(q),
            None => out.push(vec![q]),
        }
    }
    for g in out.iter_mut() {
        g.sort_by_key(|q| q.point.nd);
    }
    out
}

/// One series of (N_d, value, lo, hi) from `f` (points where it is None are skipped).
fn curve(
    g: &[&PointSummary],
    f: impl Fn(&PointSummary) -> Option<(f64, f64, f64)>,
    name: String,
    colour: usize,
) -> Series {
    let mut x = Vec::new();
    let (mut y, mut lo, mut hi) = (Vec::new(), Vec::new(), Vec::new());
    for q in g {
        if let Some((v, l, h)) = f(q) {
            x.push(q.point.nd as f64);
            y.push(v);
            lo.push(l);
            hi.push(h);
        }
    }
    Series::new(name, x, y)
        .line(LineStyle::Solid)
        .error_bars(lo, hi)
        .color(PALETTE[colour % PALETTE.len()])
}

/// Runs `fibernet plot`.
pub fn cmd_plot(a: &PlotArgs) -> Result<()> {
    let (records, pinned) = read_folders(&a.dirs)?;
    let o = a.summary.options_at(pinned)?;
    let s = summarize(&records, &o);
    let out = a.out.clone().unwrap_or_else(|| a.dirs[0].join("plots"));
    std::fs::create_dir_all(&out)?;
    let groups: Vec<Vec<&PointSummary>> = series_of(&s)
        .into_iter()
        .filter(|g| g[0].point.p < 1.0 || s.points.iter().all(|q| q.point.p >= 1.0))
        .collect();
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Figures of {}\n\nMade by `fibernet plot {}` from {} records ({} points, accuracy target {:e}); \
         each point's statistics are those of `fibernet summarize` on the same folders (95 % bootstrap intervals).\n",
        a.dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", "),
        a.dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(" "),
        records.len(),
        s.points.len(),
        o.accuracy
    );
    let _ = writeln!(
        md,
        "| series | N_d | realizations used (of all) |\n|---|---|---|"
    );
    for g in &groups {
        let nds: Vec<String> = g.iter().map(|q| q.point.nd.to_string()).collect();
        let used: usize = g.iter().map(|q| q.n_used).sum();
        let all: usize = g.iter().map(|q| q.n_all).sum();
        let _ = writeln!(
            md,
            "| {} | {} | {used} ({all}) |",
            label(&g[0].point),
            nds.join(", ")
        );
    }
    md.push('\n');
    dfar_figures(&groups, &out, &mut md)?;
    p_eff_figure(&groups, &s, &out, &mut md)?;
    energy_histograms(&records, &o, &groups, &out, &mut md)?;
    let notes = explain_missing(&s);
    if !notes.is_empty() {
        let _ = writeln!(md, "## Not drawn\n");
        for n in &notes {
            let _ = writeln!(md, "- {n}");
            eprintln!("note: {n}");
        }
    }
    crate::io::write(&out.join("plot.md"), md.as_bytes())?;
    eprintln!("wrote {}/plot.md and its figures", out.display());
    Ok(())
}

fn save(fig: Figure, out: &Path, name: &str) -> Result<()> {
    fig.save(out.join(name))
        .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    Ok(())
}

fn dfar_figures(groups: &[Vec<&PointSummary>], out: &Path, md: &mut String) -> Result<()> {
    let against_nd = |title: &str, y: &str| {
        Panel::new()
            .title(title)
            .x_label("N_d")
            .y_label(y)
            .x_scale(Scale::Log10)
            .y_scale(Scale::Log10)
            .legend(Legend::TopLeft)
    };
    let mut bend = against_nd("⟨D_far⟩, bending-dominated realizations", "⟨D_far⟩");
    let mut all = against_nd("⟨D_far⟩, all usable realizations", "⟨D_far⟩");
    let mut rel = against_nd(
        "⟨D_far⟩ / ⟨D_far(N_d = 1)⟩ (all usable)",
        "⟨D_far⟩ / ⟨D_far⟩(N_d = 1)",
    );
    let mut nd_max = 1.0f64;
    for (i, g) in groups.iter().enumerate() {
        let name = label(&g[0].point);
        bend = bend.series(curve(
            g,
            |q| q.bending.map(|m| (m.d_far.mean, m.d_far.lo, m.d_far.hi)),
            name.clone(),
            i,
        ));
        all = all.series(curve(
            g,
            |q| q.all.map(|m| (m.d_far.mean, m.d_far.lo, m.d_far.hi)),
            name.clone(),
            i,
        ));
        if let Some(base) = g
            .iter()
            .find(|q| q.point.nd == 1)
            .and_then(|q| q.all)
            .map(|m| m.d_far.mean)
            .filter(|b| *b != 0.0)
        {
            rel = rel.series(curve(
                g,
                |q| {
                    q.all
                        .map(|m| (m.d_far.mean / base, m.d_far.lo / base, m.d_far.hi / base))
                },
                name,
                i,
            ));
        }
        nd_max = nd_max.max(g.iter().map(|q| q.point.nd as f64).fold(1.0, f64::max));
    }
    rel = rel.series(
        Series::new("∝ N_d", vec![1.0, nd_max], vec![1.0, nd_max])
            .marker(Marker::None)
            .line(LineStyle::Dashed)
            .color(PALETTE[6]),
    );
    save(
        Figure::with_panels(vec![bend, all])
            .title("Far-field dipole against the number of dipoles"),
        out,
        "dfar_vs_nd",
    )?;
    save(Figure::new(rel), out, "dfar_relative")?;
    let _ = writeln!(
        md,
        "## dfar_vs_nd.svg / .png\n\n⟨D_far⟩ against N_d per series, with 95 % bootstrap intervals: (a) over the bending-dominated realizations (E_stretch < E_bend), (b) over all usable realizations.\n\n\
         ## dfar_relative.svg / .png\n\n⟨D_far⟩ divided by the same series' ⟨D_far⟩ at N_d = 1 (series without N_d = 1 are left out), against the dashed line ∝ N_d: independent dipoles add up to it; a network whose dipoles cooperate rises above it.\n"
    );
    Ok(())
}

fn p_eff_figure(
    groups: &[Vec<&PointSummary>],
    s: &Summary,
    out: &Path,
    md: &mut String,
) -> Result<()> {
    let with: Vec<&Vec<&PointSummary>> = groups
        .iter()
        .filter(|g| g.iter().any(|q| q.mu_ratio_all.is_some()))
        .collect();
    if with.is_empty() {
        let _ = writeln!(
            md,
            "## p_eff (not drawn)\n\nNo series has a p = 1 normaliser (see Not drawn below).\n"
        );
        return Ok(());
    }
    let mut mu = Panel::new()
        .title("μ_m/μ (all usable)")
        .x_label("N_d")
        .y_label("μ_m/μ")
        .legend(Legend::TopLeft);
    let mut pe = Panel::new()
        .title("p_eff (all usable), with the n_c^d line fits")
        .x_label("N_d")
        .y_label("p_eff")
        .legend(Legend::TopLeft);
    for (i, g) in with.iter().enumerate() {
        let name = label(&g[0].point);
        mu = mu.series(curve(
            g,
            |q| q.mu_ratio_all.map(|m| (m.value, m.lo, m.hi)),
            name.clone(),
            i,
        ));
        pe = pe.series(curve(
            g,
            |q| q.p_eff_all.map(|m| (m.value, m.lo, m.hi)),
            name,
            i,
        ));
        let p0 = &g[0].point;
        for f in s.fits.iter().filter(|f| {
            f.over == "all"
                && (f.p, f.kappa, f.model, f.r1, f.r2) == (p0.p, p0.kappa, p0.model, p0.r1, p0.r2)
        }) {
            let xs = vec![f.nd_min as f64, f.nd_max as f64];
            let ys = xs.iter().map(|x| f.intercept + f.slope * x).collect();
            pe = pe.series(
                Series::new(
                    format!("fit: n_c^d = {:.3} ± {:.3}", f.n_c, f.n_c_se),
                    xs,
                    ys,
                )
                .marker(Marker::None)
                .line(LineStyle::Dashed)
                .color(PALETTE[i % PALETTE.len()]),
            );
        }
    }
    save(Figure::with_panels(vec![mu, pe]), out, "p_eff")?;
    let _ = writeln!(
        md,
        "## p_eff.svg / .png\n\n(a) μ_m/μ, the network's far-field stiffness ratio read from ⟨D_far⟩ against the p = 1 normaliser at the same κ̃, model, size and N_d; (b) p_eff, the bond probability of the effective medium with that stiffness, and the weighted line fit of p_eff against N_d whose slope gives the constraints per dipole n_c^d (`fits.csv` of `fibernet summarize` holds the numbers).\n"
    );
    Ok(())
}

fn energy_histograms(
    records: &[crate::run::record::Record],
    o: &crate::ensemble::summary::SummaryOptions,
    groups: &[Vec<&PointSummary>],
    out: &Path,
    md: &mut String,
) -> Result<()> {
    let mut h = Panel::new()
        .title("log10(E_stretch / E_bend) of the usable realizations")
        .x_label("log10(E_stretch / E_bend)")
        .y_label("realizations")
        .legend(Legend::TopRight);
    let width = 0.5;
    for (i, g) in groups.iter().enumerate() {
        let p0 = &g[0].point;
        let ratios: Vec<f64> = records
            .iter()
            .filter(|r| o.usable_record(r))
            .filter(|r| {
                r.scene.as_ref().is_some_and(|sc| {
                    (sc.p, sc.kappa, sc.model, sc.r1, sc.r2)
                        == (p0.p, p0.kappa, p0.model, p0.r1, p0.r2)
                })
            })
            .map(|r| (r.e_stretch / r.e_bend).log10())
            .filter(|x| x.is_finite())
            .collect();
        if ratios.is_empty() {
            continue;
        }
        let lo = (ratios.iter().cloned().fold(f64::INFINITY, f64::min) / width).floor() * width;
        let hi = (ratios.iter().cloned().fold(f64::NEG_INFINITY, f64::max) / width).ceil() * width;
        let bins = (((hi - lo) / width).round() as usize).max(1);
        let mut counts = vec![0.0; bins];
        for x in &ratios {
            let b = (((x - lo) / width) as usize).min(bins - 1);
            counts[b] += 1.0;
        }
        // A step outline: each bin's top edge, joined.
        let (mut xs, mut ys) = (vec![lo], vec![0.0]);
        for (b, c) in counts.iter().enumerate() {
            let x0 = lo + width * b as f64;
            xs.extend([x0, x0 + width]);
            ys.extend([*c, *c]);
        }
        xs.push(hi);
        ys.push(0.0);
        h = h.series(
            Series::new(label(p0), xs, ys)
                .marker(Marker::None)
                .line(LineStyle::Solid)
                .color(PALETTE[i % PALETTE.len()]),
        );
    }
    save(Figure::new(h), out, "energy_ratio")?;
    let _ = writeln!(
        md,
        "## energy_ratio.svg / .png\n\nHistograms (bins of 0.5 in log10) of E_stretch / E_bend over each series' usable realizations, all N_d pooled: left of 0 bending-dominated, right of 0 stretching-dominated (the regime column of the records).\n"
    );
    Ok(())
}
