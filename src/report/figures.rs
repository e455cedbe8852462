//! The paper's figures from one command (`fibernet reproduce fig2|fig3|fig4|fig5|fig6|figA1|all
//! [--quick]`): runs (or resumes) the sweeps each figure needs under `results/data[-quick]/`,
//! summarises them, draws `results/figures/*.svg|png` and writes `results/REPORT.md` with our
//! numbers beside the paper's, each with the command that made it.

use crate::analysis::stats::{bootstrap_ratio_ci, DEFAULT_LEVEL};
use crate::ensemble::summary::{summarize, PointSummary, Summary, SummaryOptions};
use crate::ensemble::sweep::{run_sweep, RunConfig, SweepSpec};
use crate::ensemble::Point;
use crate::model::scene::{Model, Scene};
use crate::model::scene::{BASE_KAPPA, BASE_P, BASE_R1, BASE_R2};
use crate::report::plot::{Figure, Legend, LineStyle, Marker, Panel, Scale, Series, PALETTE};
use crate::report::render::{render_scene, RenderOptions};
use crate::run::record::Record;
use anyhow::{bail, Result};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The figures `reproduce` knows.
pub const FIGURES: [&str; 6] = ["fig2", "fig3", "fig4", "fig5", "fig6", "figA1"];

/// The realization counts and N_d lists of a reproduction.
#[derive(Clone, Debug)]
pub struct Plan {
    pub quick: bool,
    /// N_d of the R2 = 25 sweeps.
    pub nd: Vec<usize>,
    /// placements x annuli for p = 0.55 (inner networks: 1).
    pub grid: (u64, u64),
    /// placements x annuli for p = 1 (the denominator of mu_m/mu).
    pub grid_p1: (u64, u64),
    /// kappa_tilde values of Figs. 2–4.
    pub kappas: Vec<f64>,
    /// placements x annuli of the N_d = 5 histograms (Fig. 5).
    pub grid_hist: (u64, u64),
    /// N_d of the R2 = 50 sweep (Fig. A1).
    pub nd_large: Vec<usize>,
    pub grid_large: (u64, u64),
    /// p_eff fit range for n_c^d.
    pub fit_nd: (usize, usize),
}

impl Plan {
    /// The paper's counts (10 x 10 per point, 40 x 25 for the histograms) or a quick subset
    /// sized for 10 minutes on 2 cores.
    pub fn new(quick: bool) -> Plan {
        if quick {
            Plan {
                quick,
                nd: vec![1, 5, 10, 20, 40],
                grid: (1, 4),
                grid_p1: (1, 1),
                kappas: vec![1e-6, 1e-5, 1e-4],
                grid_hist: (2, 5),
                nd_large: vec![4, 40],
                grid_large: (1, 1),
                fit_nd: (1, 40),
            }
        } else {
            Plan {
                quick,
                nd: (1..=40).collect(),
                grid: (10, 10),
                grid_p1: (10, 10),
                kappas: vec![1e-6, 1e-5, 1e-4],
                grid_hist: (40, 25),
                nd_large: vec![4, 8, 16, 24, 40, 60, 80, 120, 160],
                grid_large: (10, 10),
                fit_nd: (1, 40),
            }
        }
    }
}

/// One sweep a figure reads.
struct Dataset {
    name: &'static str,
    spec: SweepSpec,
}

fn spec(
    p: f64,
    kappa: Vec<f64>,
    model: Vec<u32>,
    nd: Vec<usize>,
    size: [f64; 2],
    g: (u64, u64),
) -> SweepSpec {
    SweepSpec {
        p: vec![p],
        kappa,
        model,
        nd,
        sizes: vec![size],
        inner: 1,
        placements: g.0,
        annuli: g.1,
        // The committed reproductions were made before the tangent predictor existed; pinned so
        // that they resume and read back as they are.
        predictor: Some(false),
        ..SweepSpec::default()
    }
}

/// The stop rule of a plan: the quick reproduction keeps force:1e-10 (the rule its committed
/// records were made with); the full one takes the solver's default (Newton: 1e-12).
fn stop_rule(plan: &Plan) -> Option<String> {
    plan.quick.then(|| "force:1e-10".to_string())
}

fn datasets(plan: &Plan, figs: &[&str]) -> Vec<Dataset> {
    let need = |f: &[&str]| figs.iter().any(|x| f.contains(x));
    let small = [BASE_R1, BASE_R2];
    let mut v = Vec::new();
    if need(&["fig2", "fig3", "fig4", "fig6"]) {
        v.push(Dataset {
            name: "m1-p055",
            spec: spec(
                BASE_P,
                plan.kappas.clone(),
                vec![1],
                plan.nd.clone(),
                small,
                plan.grid,
            ),
        });
        v.push(Dataset {
            name: "m1-p1",
            spec: spec(
                1.0,
                plan.kappas.clone(),
                vec![1],
                plan.nd.clone(),
                small,
                plan.grid_p1,
            ),
        });
    }
    if !plan.quick && plan.nd.contains(&1) && need(&["fig2", "fig3", "fig4"]) {
        // The paper averages N_d = 1 over 1000 realizations (the normaliser of Figs. 2b and 4);
        // the summary pools them with m1-p055's own N_d = 1 realizations (duplicates dropped).
        v.push(Dataset {
            name: "m1-nd1",
            spec: spec(
                BASE_P,
                plan.kappas.clone(),
                vec![1],
                vec![1],
                small,
                plan.grid_hist,
            ),
        });
    }
    if need(&["fig6"]) {
        v.push(Dataset {
            name: "m23-p055",
            spec: spec(
                BASE_P,
                vec![1e-6],
                vec![2, 3],
                plan.nd.clone(),
                small,
                plan.grid,
            ),
        });
        v.push(Dataset {
            name: "m23-p1",
            spec: spec(
                1.0,
                vec![1e-6],
                vec![2, 3],
                plan.nd.clone(),
                small,
                plan.grid_p1,
            ),
        });
    }
    if need(&["fig5"]) {
        v.push(Dataset {
            name: "hist-nd5",
            spec: spec(
                BASE_P,
                vec![1e-6],
                vec![1, 2, 3],
                vec![5],
                small,
                plan.grid_hist,
            ),
        });
    }
    if need(&["figA1"]) {
        let large = [24.0, 50.0];
        v.push(Dataset {
            name: "large-p055",
            spec: spec(
                BASE_P,
                vec![1e-6],
                vec![1],
                plan.nd_large.clone(),
                large,
                plan.grid_large,
            ),
        });
        v.push(Dataset {
            name: "large-p1",
            spec: spec(
                1.0,
                vec![1e-6],
                vec![1],
                plan.nd_large.clone(),
                large,
                (1, 1),
            ),
        });
    }
    v
}

/// Records and summary of the pooled datasets, with provenance for the report.
pub struct Data {
    pub records: Vec<Record>,
    pub summary: Summary,
    /// The selection rules of the summary.
    pub opts: SummaryOptions,
    /// (dataset, folder, realizations, wall seconds of this invocation, sum of the records'
    /// solve times).
    pub runs: Vec<Run>,
}

impl Data {
    fn point(&self, p: f64, kappa: f64, model: u32, nd: usize, r2: f64) -> Option<&PointSummary> {
        self.summary.point(p, kappa, model, nd, r2)
    }

    /// D_far of the used realizations of a point (bending-dominated only if `bending`), sorted by
    /// realization.
    fn d_far(&self, pt: &Point, bending: bool) -> Vec<f64> {
        crate::ensemble::summary::selected_d_far(&self.records, pt, &self.opts, bending)
            .into_iter()
            .map(|x| x.1)
            .collect()
    }
}

fn pt(p: f64, kappa: f64, model: u32, nd: usize, size: [f64; 2]) -> Point {
    Point {
        p,
        kappa,
        model,
        nd,
        r1: size[0],
        r2: size[1],
    }
}

fn kappa_label(k: f64) -> String {
    format!("κ̃ = {}", sci(k))
}

fn sci(x: f64) -> String {
    let s = format!("{x:e}");
    match s.split_once('e') {
        Some(("1", e)) => format!("1e{e}"),
        _ => s,
    }
}

/// y-series of a summary quantity over N_d: (x, y, lo, hi).
type Xy = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

fn collect<F>(d: &Data, nds: &[usize], f: F) -> Xy
where
    F: Fn(usize, &Data) -> Option<(f64, f64, f64, f64)>,
{
    let mut out: Xy = Default::default();
    for &nd in nds {
        if let Some((x, y, lo, hi)) = f(nd, d) {
            out.0.push(x);
            out.1.push(y);
            out.2.push(lo);
            out.3.push(hi);
        }
    }
    out
}

fn series(label: impl Into<String>, xy: Xy, i: usize) -> Series {
    Series::new(label, xy.0, xy.1)
        .error_bars(xy.2, xy.3)
        .color(PALETTE[i % PALETTE.len()])
        .marker(
            [
                Marker::Circle,
                Marker::Square,
                Marker::Triangle,
                Marker::Diamond,
            ][i % 4],
        )
        .line(LineStyle::Solid)
}

fn ratio_to(
    d: &Data,
    num: &Point,
    den: &Point,
    bending: bool,
    seed: u64,
) -> Option<(f64, f64, f64)> {
    let a = d.d_far(num, bending);
    let b = d.d_far(den, bending);
    let r = bootstrap_ratio_ci(&a, &b, d.summary.resamples, DEFAULT_LEVEL, seed).ok()?;
    Some((r.ratio, r.lo, r.hi))
}

fn fig2(d: &Data, plan: &Plan, dir: &Path) -> Result<()> {
    let s = [BASE_R1, BASE_R2];
    let mut a = Panel::new()
        .title("⟨D_far⟩, bending-dominated, p = 0.55")
        .x_label("N_d")
        .y_label("⟨D_far⟩")
        .x_scale(Scale::Log10)
        .y_scale(Scale::Log10)
        .legend(Legend::TopLeft);
    let mut b = Panel::new()
        .title("⟨D_far⟩ / ⟨D_far(N_d = 1)⟩")
        .x_label("N_d")
        .y_label("⟨D_far⟩ / ⟨D_far⟩(N_d=1)")
        .x_scale(Scale::Log10)
        .y_scale(Scale::Log10)
        .legend(Legend::TopLeft);
    let mut c = Panel::new()
        .title("inset: ⟨D_loc⟩ (bending-dominated)")
        .x_label("N_d")
        .y_label("⟨D_loc⟩")
        .legend(Legend::TopLeft);
    for (i, &k) in plan.kappas.iter().enumerate() {
        let xy = collect(d, &plan.nd, |nd, d| {
            let m = d.point(BASE_P, k, 1, nd, BASE_R2)?.bending?.d_far;
            Some((nd as f64, m.mean, m.lo, m.hi))
        });
        if let (Some(&x0), Some(&y0)) = (xy.0.first(), xy.1.first()) {
            let xs: Vec<f64> = plan.nd.iter().map(|&n| n as f64).collect();
            let ys: Vec<f64> = xs.iter().map(|x| y0 * x / x0).collect();
            a = a.series(
                Series::new("", xs, ys)
                    .marker(Marker::None)
                    .line(LineStyle::Dashed)
                    .color(PALETTE[i]),
            );
        }
        a = a.series(series(kappa_label(k), xy, i));
        let xy = collect(d, &plan.nd, |nd, d| {
            let (r, lo, hi) = ratio_to(
                d,
                &pt(BASE_P, k, 1, nd, s),
                &pt(BASE_P, k, 1, plan.nd[0], s),
                true,
                nd as u64,
            )?;
            Some((nd as f64, r, lo, hi))
        });
        b = b.series(series(format!("p = 0.55, {}", kappa_label(k)), xy, i));
        let xy = collect(d, &plan.nd, |nd, d| {
            let m = d.point(BASE_P, k, 1, nd, BASE_R2)?.bending?.d_loc;
            Some((nd as f64, m.mean, m.lo, m.hi))
        });
        c = c.series(series(kappa_label(k), xy, i));
    }
    let k0 = plan.kappas[0];
    let xy = collect(d, &plan.nd, |nd, d| {
        let (r, lo, hi) = ratio_to(
            d,
            &pt(1.0, k0, 1, nd, s),
            &pt(1.0, k0, 1, plan.nd[0], s),
            false,
            nd as u64,
        )?;
        Some((nd as f64, r, lo, hi))
    });
    b = b.series(series(format!("p = 1, {}", kappa_label(k0)), xy, 6));
    let xs: Vec<f64> = plan.nd.iter().map(|&n| n as f64).collect();
    b = b.series(
        Series::new("∝ N_d", xs.clone(), xs)
            .marker(Marker::None)
            .line(LineStyle::Dashed)
            .color(PALETTE[6]),
    );
    Figure::with_panels(vec![a, b, c])
        .title("Fig. 2: far-field dipole against N_d and κ̃ (dashed: linear in N_d)")
        .save(dir.join("fig2"))?;
    Ok(())
}

fn fig3(d: &Data, plan: &Plan, dir: &Path) -> Result<()> {
    let mut a = Panel::new()
        .title("⟨D_far⟩ against ⟨E_stretch⟩^1/2")
        .x_label("⟨E_stretch⟩^1/2")
        .y_label("⟨D_far⟩")
        .x_scale(Scale::Log10)
        .y_scale(Scale::Log10);
    let mut b = Panel::new()
        .title("⟨D_far⟩ against ⟨E_bend⟩")
        .x_label("⟨E_bend⟩")
        .y_label("⟨D_far⟩")
        .x_scale(Scale::Log10)
        .y_scale(Scale::Log10);
    for (i, &k) in plan.kappas.iter().enumerate() {
        let xy = collect(d, &plan.nd, |nd, d| {
            let m = d.point(BASE_P, k, 1, nd, BASE_R2)?.bending?;
            Some((
                m.e_stretch.mean.sqrt(),
                m.d_far.mean,
                m.d_far.lo,
                m.d_far.hi,
            ))
        });
        let (sl, _) = loglog_slope(&xy.0, &xy.1);
        a = a.series(series(format!("{}: slope {sl:.2}", kappa_label(k)), xy, i));
        let xy = collect(d, &plan.nd, |nd, d| {
            let m = d.point(BASE_P, k, 1, nd, BASE_R2)?.bending?;
            Some((m.e_bend.mean, m.d_far.mean, m.d_far.lo, m.d_far.hi))
        });
        let (sl, _) = loglog_slope(&xy.0, &xy.1);
        b = b.series(series(format!("{}: slope {sl:.2}", kappa_label(k)), xy, i));
    }
    Figure::with_panels(vec![a, b])
        .title("Fig. 3: D_far against stretching and bending energy (p = 0.55, bending-dominated)")
        .save(dir.join("fig3"))?;
    Ok(())
}

/// Least-squares slope and intercept of log10 y against log10 x (positive points only).
pub fn loglog_slope(x: &[f64], y: &[f64]) -> (f64, f64) {
    let pts: Vec<(f64, f64)> = x
        .iter()
        .zip(y)
        .filter(|(a, b)| **a > 0.0 && **b > 0.0)
        .map(|(a, b)| (a.log10(), b.log10()))
        .collect();
    let n = pts.len() as f64;
    if pts.len() < 2 {
        return (f64::NAN, f64::NAN);
    }
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let s = sxy / sxx;
    (s, my - s * mx)
}

fn fig4(d: &Data, plan: &Plan, dir: &Path) -> Result<()> {
    let mut a = Panel::new()
        .title("μ_m/μ = ⟨D_far(0.55)⟩ / ⟨D_far(1)⟩")
        .x_label("N_d")
        .y_label("μ_m/μ")
        .y_scale(Scale::Log10)
        .legend(Legend::BottomRight);
    let mut b = Panel::new()
        .title("p_eff from EMT, with weighted linear fits")
        .x_label("N_d")
        .y_label("p_eff")
        .legend(Legend::TopLeft);
    for (i, &k) in plan.kappas.iter().enumerate() {
        let xy = collect(d, &plan.nd, |nd, d| {
            let r = d.point(BASE_P, k, 1, nd, BASE_R2)?.mu_ratio_bending?;
            Some((nd as f64, r.value, r.lo, r.hi))
        });
        a = a.series(series(kappa_label(k), xy, i));
        let xy = collect(d, &plan.nd, |nd, d| {
            let r = d.point(BASE_P, k, 1, nd, BASE_R2)?.p_eff_bending?;
            Some((nd as f64, r.value, r.lo, r.hi))
        });
        let fit = d.summary.fits.iter().find(|f| {
            f.p == 0.55 && f.kappa == k && f.model == 1 && f.r2 == 25.0 && f.over == "bending"
        });
        let label = match fit {
            Some(f) => format!("{}: n_c^d = {:.1} ± {:.1}", kappa_label(k), f.n_c, f.n_c_se),
            None => kappa_label(k),
        };
        b = b.series(series(label, xy, i).line(LineStyle::None));
        if let Some(f) = fit {
            let xs = vec![f.nd_min as f64, f.nd_max as f64];
            let ys = xs.iter().map(|x| f.intercept + f.slope * x).collect();
            b = b.series(
                Series::new("", xs, ys)
                    .marker(Marker::None)
                    .line(LineStyle::Dashed)
                    .color(PALETTE[i]),
            );
        }
    }
    Figure::with_panels(vec![a, b])
        .title("Fig. 4: effective stiffness and effective bond probability (model 1, bending-dominated)")
        .save(dir.join("fig4"))?;
    Ok(())
}

fn fig5(d: &Data, plan: &Plan, dir: &Path) -> Result<Vec<(u32, usize, usize)>> {
    let mut panels = Vec::new();
    for m in 1..=3u32 {
        let key = pt(BASE_P, BASE_KAPPA, m, 5, [BASE_R1, BASE_R2]).key();
        let logs: Vec<f64> = d
            .records
            .iter()
            .filter(|r| Point::of_record(r).map(|p| p.key()).as_deref() == Some(key.as_str()))
            .filter(|r| d.opts.usable_record(r))
            .filter_map(|r| {
                let (es, eb) = (r.e_stretch, r.e_bend);
                (es > 0.0 && eb > 0.0).then(|| (es / eb).log10())
            })
            .collect();
        let (lo, hi, nb) = (-4.0, 3.0, 28);
        let w = (hi - lo) / nb as f64;
        let mut counts = vec![0usize; nb];
        for &x in &logs {
            let k = (((x - lo) / w).floor().max(0.0) as usize).min(nb - 1);
            counts[k] += 1;
        }
        let max = counts.iter().copied().max().unwrap_or(0).max(1) as f64;
        let (mut xs, mut ys) = (Vec::new(), Vec::new());
        for (k, &c) in counts.iter().enumerate() {
            let x0 = 10f64.powf(lo + k as f64 * w);
            let x1 = 10f64.powf(lo + (k + 1) as f64 * w);
            xs.extend([x0, x0, x1, x1]);
            let y = c as f64 / max;
            ys.extend([0.0, y, y, 0.0]);
        }
        let n_st = logs.iter().filter(|&&x| x > 0.0).count();
        panels.push(
            Panel::new()
                .title(format!(
                    "model {m}: {n_st} of {} stretching-dominated",
                    logs.len()
                ))
                .x_label("E_stretch / E_bend")
                .y_label("count / max")
                .x_scale(Scale::Log10)
                .y_range(0.0, 1.05)
                .legend(Legend::Hidden)
                .series(
                    Series::new("", xs, ys)
                        .marker(Marker::None)
                        .line(LineStyle::Solid)
                        .color(PALETTE[m as usize - 1]),
                )
                .series(
                    Series::new("", vec![1.0, 1.0], vec![0.0, 1.05])
                        .marker(Marker::None)
                        .line(LineStyle::Dotted)
                        .color(PALETTE[6]),
                ),
        );
    }
    Figure::with_panels(panels)
        .title(format!(
            "Fig. 5d–f: E_stretch/E_bend at N_d = 5, p = 0.55, κ̃ = 1e-6 ({} x {} realizations per model)",
            plan.grid_hist.0, plan.grid_hist.1
        ))
        .save(dir.join("fig5"))?;
    // Snapshots (Fig. 5a–c): the first realization of each model.
    let mut strained = Vec::new();
    for m in 1..=3u32 {
        let scene = Scene {
            model: Model::from_number(m)?,
            nd: 5,
            ..Scene::default()
        };
        let opts = crate::solve::SolveOptions::default_for::<f64>(crate::solve::Method::Newton);
        let (up, down, _, _) = render_scene(
            &scene,
            &opts,
            &RenderOptions::default(),
            &dir.join(format!("fig5_model{m}_network")),
        )?;
        strained.push((m, up, down));
    }
    Ok(strained)
}

fn fig6(d: &Data, plan: &Plan, dir: &Path) -> Result<()> {
    let mut a = Panel::new()
        .title("⟨D_far⟩ over all networks, p = 0.55, κ̃ = 1e-6")
        .x_label("N_d")
        .y_label("⟨D_far⟩")
        .y_scale(Scale::Log10)
        .legend(Legend::BottomRight);
    let mut b = Panel::new()
        .title("p_eff (all networks)")
        .x_label("N_d")
        .y_label("p_eff")
        .legend(Legend::TopLeft);
    for m in 1..=3u32 {
        let xy = collect(d, &plan.nd, |nd, d| {
            let x = d.point(BASE_P, BASE_KAPPA, m, nd, BASE_R2)?.all?.d_far;
            Some((nd as f64, x.mean, x.lo, x.hi))
        });
        a = a.series(series(format!("model {m}"), xy, m as usize - 1));
        let xy = collect(d, &plan.nd, |nd, d| {
            let x = d.point(BASE_P, BASE_KAPPA, m, nd, BASE_R2)?.p_eff_all?;
            Some((nd as f64, x.value, x.lo, x.hi))
        });
        b = b.series(series(format!("model {m}"), xy, m as usize - 1));
    }
    let xs: Vec<f64> = vec![plan.nd[0] as f64, *plan.nd.last().unwrap() as f64];
    b = b.series(
        Series::new("p_cf = 2/3", xs, vec![2.0 / 3.0; 2])
            .marker(Marker::None)
            .line(LineStyle::Dotted)
            .color(PALETTE[6]),
    );
    Figure::with_panels(vec![a, b])
        .title("Fig. 6: three dipole models")
        .save(dir.join("fig6"))?;
    Ok(())
}

fn fig_a1(d: &Data, plan: &Plan, dir: &Path) -> Result<()> {
    let mut a = Panel::new()
        .title("⟨D_far⟩ against packing fraction")
        .x_label("φ_d")
        .y_label("⟨D_far⟩")
        .x_scale(Scale::Log10)
        .y_scale(Scale::Log10);
    let mut b = Panel::new()
        .title("normalised ⟨D_far⟩")
        .x_label("φ_d")
        .y_label("⟨D_far⟩ / ⟨D_far⟩(first N_d)")
        .x_scale(Scale::Log10)
        .y_scale(Scale::Log10);
    for (i, (size, nds)) in [
        ([BASE_R1, BASE_R2], &plan.nd),
        ([24.0, 50.0], &plan.nd_large),
    ]
    .into_iter()
    .enumerate()
    {
        let label = format!("R2 = {}", size[1]);
        let xy = collect(d, nds, |nd, d| {
            let q = d.point(BASE_P, BASE_KAPPA, 1, nd, size[1])?;
            let m = q.bending?.d_far;
            Some((q.phi, m.mean, m.lo, m.hi))
        });
        a = a.series(series(label.clone(), xy, i));
        let xy = collect(d, nds, |nd, d| {
            let q = d.point(BASE_P, BASE_KAPPA, 1, nd, size[1])?;
            let (r, lo, hi) = ratio_to(
                d,
                &pt(BASE_P, BASE_KAPPA, 1, nd, size),
                &pt(BASE_P, BASE_KAPPA, 1, nds[0], size),
                true,
                nd as u64,
            )?;
            Some((q.phi, r, lo, hi))
        });
        b = b.series(series(format!("{label} (÷ N_d = {})", nds[0]), xy, i));
    }
    Figure::with_panels(vec![a, b])
        .title("Fig. A1: system size (model 1, p = 0.55, κ̃ = 1e-6, bending-dominated)")
        .save(dir.join("figA1"))?;
    Ok(())
}

/// The summary settings of a reproduction: the fit range of the plan, and realizations whose
/// final residual meets the stop tolerance (1e-10) are averaged even when an intermediate
/// protocol step stalled (they are counted as `n_accepted_by_residual`).
pub fn summary_options(plan: &Plan) -> SummaryOptions {
    SummaryOptions {
        fit_nd: Some(plan.fit_nd),
        accept_residual: Some(1e-10),
        ..SummaryOptions::default()
    }
}

/// `fibernet reproduce`.
#[derive(clap::Args, Debug, Clone)]
pub struct ReproduceArgs {
    /// fig2, fig3, fig4, fig5, fig6, figA1 or all; or ablation: the rules of the authors' code
    /// one at a time on identical realizations, and the inner-network spread of n_c^d
    /// (DIR/ablation/REPORT.md; several core-hours, resumable; --quick: a small version).
    pub which: String,
    /// Fewer realizations and N_d values (about 10 minutes on 2 cores); the report says how many.
    #[arg(long)]
    pub quick: bool,
    /// Root of the outputs: DIR/data[-quick]/, DIR/figures/, DIR/REPORT.md.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
    /// Run no sweep: draw from whatever records the data folders already hold (e.g. merged from
    /// a Slurm array, or a sweep still in progress).
    #[arg(long)]
    pub plot_only: bool,
    /// ablation only: every arm at the paper's sizes (1,000 realizations at N_d = 1, 100 per
    /// other N_d) instead of fewer for the single-rule arms.
    #[arg(long)]
    pub full: bool,
}

/// Runs `fibernet reproduce`.
pub fn cmd_reproduce(a: &ReproduceArgs) -> Result<()> {
    if a.which == "ablation" {
        return reproduce_ablation(a);
    }
    let figs = figures_of(&a.which)?;
    let mut plan = Plan::new(a.quick);
    let t0 = Instant::now();
    let data_root = a.out.join(if a.quick { "data-quick" } else { "data" });
    let fig_dir = a.out.join("figures");
    let (records, runs) = load_datasets(&plan, &figs, a, &data_root)?;
    if a.plot_only {
        // Draw what the folders hold: a partial or reduced run (e.g. N_d in steps of 5) should
        // not fill the tables with empty rows for the plan's other values.
        retain_recorded(&mut plan, &records);
    }
    let opts = summary_options(&plan);
    let summary = summarize(&records, &opts);
    // The combined summary covers every dataset only when every figure was asked for; a single
    // figure leaves the combined one (and the other figures' report) as they were.
    if a.which == "all" {
        summary.write(&data_root)?;
    }
    let data = Data {
        records,
        summary,
        opts,
        runs,
    };
    let strained = draw(&data, &plan, &figs, &fig_dir)?;
    let total = t0.elapsed().as_secs_f64();
    let report = crate::report::figures::report(&data, &plan, &figs, &strained, total, a);
    let path = a
        .out
        .join(report_name(if a.which == "all" { "all" } else { figs[0] }));
    crate::io::write(&path, report.as_bytes())?;
    eprintln!(
        "wrote {} and {} ({total:.0} s)",
        fig_dir.display(),
        path.display()
    );
    Ok(())
}

/// `fibernet reproduce ablation`: the study's plan and folder.
fn reproduce_ablation(a: &ReproduceArgs) -> Result<()> {
    let plan = if a.quick {
        crate::report::ablation::Plan::quick()
    } else {
        crate::report::ablation::Plan::paper(a.full)
    };
    crate::report::ablation::run(
        &plan,
        &crate::report::ablation::Options {
            out: a.out.join(if a.quick {
                "ablation-quick"
            } else {
                "ablation"
            }),
            plot_only: a.plot_only,
            threads: a.threads,
            quiet: a.quiet,
        },
    )
}

/// The figures `which` names: one of [`FIGURES`] (any case) or all of them.
fn figures_of(which: &str) -> Result<Vec<&'static str>> {
    if which == "all" {
        Ok(FIGURES.to_vec())
    } else if let Some(f) = FIGURES.iter().find(|f| f.eq_ignore_ascii_case(which)) {
        Ok(vec![*f])
    } else {
        bail!(
            "unknown figure {:?}: allowed are {}, all and ablation",
            which,
            FIGURES.join(", ")
        );
    }
}

/// A dataset's line in the report's Runs table: (dataset, folder, realizations, wall seconds of
/// this invocation, sum of the records' solve times).
pub type Run = (String, PathBuf, usize, f64, f64);

/// Runs (or, with --plot-only, reads) every dataset the figures need and writes each folder's
/// summary; returns the pooled records and each dataset's line of the Runs table.
fn load_datasets(
    plan: &Plan,
    figs: &[&str],
    a: &ReproduceArgs,
    data_root: &Path,
) -> Result<(Vec<Record>, Vec<Run>)> {
    let mut records = Vec::new();
    let mut runs = Vec::new();
    for mut ds in datasets(plan, figs) {
        ds.spec.stop = stop_rule(plan);
        let dir = data_root.join(ds.name);
        let t = Instant::now();
        eprintln!("sweep {} -> {}", ds.name, dir.display());
        let recs = if a.plot_only {
            crate::ensemble::read_records(&dir.join(crate::ensemble::RECORDS_FILE))?
        } else {
            run_sweep(
                &ds.spec,
                &RunConfig {
                    out: dir.clone(),
                    shard: crate::ensemble::Shard::ALL,
                    threads: a.threads,
                    quiet: a.quiet,
                },
            )?
        };
        if a.plot_only && !dir.exists() {
            eprintln!("{}: no records yet", dir.display());
            runs.push((ds.name.to_string(), dir, 0, 0.0, 0.0));
            continue;
        }
        let opts = summary_options(plan);
        summarize(&recs, &opts).write(&dir)?;
        let solve_s: f64 = recs.iter().map(|r| r.wall_s).sum();
        runs.push((
            ds.name.to_string(),
            dir,
            recs.len(),
            t.elapsed().as_secs_f64(),
            solve_s,
        ));
        records.extend(recs);
    }
    Ok((records, runs))
}

/// Keeps only the plan's N_d and kappa_tilde values that some record has.
fn retain_recorded(plan: &mut Plan, records: &[Record]) {
    let has = |f: &dyn Fn(&crate::run::record::SceneEcho) -> bool| {
        records.iter().any(|r| r.scene.as_ref().is_some_and(f))
    };
    plan.nd.retain(|&n| has(&|s| s.nd == n));
    plan.nd_large.retain(|&n| has(&|s| s.nd == n));
    plan.kappas.retain(|&k| has(&|s| s.kappa == k));
}

/// Draws the figures into `dir`; returns Fig. 5's strained-bond counts of the snapshots (empty
/// without Fig. 5).
fn draw(d: &Data, plan: &Plan, figs: &[&str], dir: &Path) -> Result<Vec<(u32, usize, usize)>> {
    let mut strained = Vec::new();
    for f in figs {
        eprintln!("drawing {f}");
        match *f {
            "fig2" => fig2(d, plan, dir)?,
            "fig3" => fig3(d, plan, dir)?,
            "fig4" => fig4(d, plan, dir)?,
            "fig5" => strained = fig5(d, plan, dir)?,
            "fig6" => fig6(d, plan, dir)?,
            "figA1" => fig_a1(d, plan, dir)?,
            _ => unreachable!(),
        }
    }
    Ok(strained)
}

/// `REPORT.md` for `all`, `REPORT-<figure>.md` for one figure.
pub fn report_name(which: &str) -> String {
    if which == "all" {
        "REPORT.md".into()
    } else {
        format!("REPORT-{which}.md")
    }
}

fn fmt_ci(m: f64, lo: f64, hi: f64) -> String {
    format!("{} [{}, {}]", g3(m), g3(lo), g3(hi))
}

fn g3(x: f64) -> String {
    if !x.is_finite() {
        return "–".into();
    }
    if x != 0.0 && (x.abs() < 1e-2 || x.abs() >= 1e4) {
        format!("{x:.3e}")
    } else {
        format!("{x:.4}")
    }
}

/// The report: our numbers beside the paper's, each with the command that made it.
fn report(
    d: &Data,
    plan: &Plan,
    figs: &[&str],
    strained: &[(u32, usize, usize)],
    total_s: f64,
    a: &ReproduceArgs,
) -> String {
    let mut r = String::new();
    report_intro(&mut r, plan, a, total_s);
    runs_table(&mut r, d);
    solver_and_counts(&mut r, d, plan);
    convergence_counts(&mut r, d);
    let has = |f: &str| figs.contains(&f);
    if has("fig2") || has("fig4") {
        fig2_table(&mut r, d, plan);
        if plan.kappas.len() >= 2 {
            kappa_scaling_table(&mut r, d, plan);
        }
    }
    if has("fig3") {
        fig3_slopes(&mut r, d, plan);
    }
    if has("fig4") {
        fig4_tables(&mut r, d, plan);
    }
    if has("fig5") {
        fig5_fractions(&mut r, d, strained);
    }
    if has("fig6") {
        fig6_table(&mut r, d, plan);
    }
    if has("figA1") {
        fig_a1_table(&mut r, d, plan);
    }
    differences(&mut r);
    r
}

/// The title, the command that made the report and, when the ablation study has been run, its
/// headline.
fn report_intro(r: &mut String, plan: &Plan, a: &ReproduceArgs, total_s: f64) {
    let cmd = format!(
        "fibernet reproduce {}{}{}",
        a.which,
        if a.quick { " --quick" } else { "" },
        if a.plot_only { " --plot-only" } else { "" }
    );
    let _ = writeln!(r, "# fibernet: reproduction of Kumar, Quint & Dasbiswas\n");
    let _ = writeln!(
        r,
        "Generated by `{cmd}` in {total_s:.0} s ({} mode). Every number below was made by that \
         command (with --plot-only: from the records that earlier runs without it made); the sweep behind each table can be rerun alone with \
         `fibernet sweep DIR/scene.json --out DIR` for the folder named, and re-summarised with \
         `fibernet summarize DIR`. Figures: `{}/figures/`.\n",
        if plan.quick { "quick" } else { "full" },
        a.out.display()
    );
    // The ablation study's summary, when it has been run (`fibernet reproduce ablation`).
    if let Ok(h) = std::fs::read_to_string(a.out.join("ablation").join("headline.md")) {
        let _ = writeln!(
            r,
            "## The paper's n_c^d = 17.2 and the two rule sets\n\n{h}"
        );
    }
}

/// The datasets, their folders, realizations and times.
fn runs_table(r: &mut String, d: &Data) {
    let _ = writeln!(r, "## Runs\n\n| dataset | folder | realizations | wall s (this invocation) | solve s (sum over records) |\n|---|---|---|---|---|");
    let mut solve_total = 0.0;
    for (n, dir, k, s, solve) in &d.runs {
        solve_total += solve;
        let _ = writeln!(
            r,
            "| {n} | `{}` | {k} | {s:.0} | {solve:.0} |",
            dir.display()
        );
    }
    let _ = writeln!(r, "\nSum of solve times over all records: {solve_total:.0} s (per-realization wall time on one thread; a resumed invocation reports only its own wall time above).");
}

/// The solver of the records and the realization counts of the plan.
fn solver_and_counts(r: &mut String, d: &Data, plan: &Plan) {
    let mut solvers: Vec<String> = d
        .records
        .iter()
        .map(|rec| format!("{} {} {}", rec.method, rec.precision, rec.stop))
        .collect();
    solvers.sort();
    solvers.dedup();
    let nd1_extra = if d.runs.iter().any(|(n, _, k, _, _)| n == "m1-nd1" && *k > 0) {
        format!(
            " (N_d = 1, model 1: {} x {} = {}, pooled with the point's own realizations, as in the paper)",
            plan.grid_hist.0,
            plan.grid_hist.1,
            plan.grid_hist.0 * plan.grid_hist.1
        )
    } else {
        String::new()
    };
    let _ = writeln!(
        r,
        "\nSolver of the records (method, precision, stop rule): {}; the plan's stop rule is {}. 10 rest-length steps to 0.9; dr = 0.5 (N = 2347 nodes at R2 = 25). Counts per \
         point: p = 0.55: 1 inner x {} placements x {} annuli = {}{nd1_extra}; p = 1: {}; N_d = 5 \
         histograms: {} per model. The paper uses 100 per point (1000 at N_d = 1) and 1000 for the \
         histograms{}. Means are over converged realizations; intervals are 95% percentile \
         bootstrap intervals with 10,000 resamples. Non-converged realizations are counted in \
         `summary.csv` (`n_not_converged`) and excluded.\n",
        solvers.join(", "),
        stop_rule(plan).unwrap_or_else(|| "the solver default (Newton: force:1e-12)".into()),
        plan.grid.0,
        plan.grid.1,
        plan.grid.0 * plan.grid.1,
        plan.grid_p1.0 * plan.grid_p1.1,
        plan.grid_hist.0 * plan.grid_hist.1,
        if plan.quick {
            ": the quick intervals are correspondingly wider, and with so few realizations a \
             percentile interval undercovers — read them as indicative"
        } else {
            ""
        }
    );
}

/// The realizations flagged not converged, and how many of them are averaged.
fn convergence_counts(r: &mut String, d: &Data) {
    let nc: usize = d.summary.points.iter().map(|p| p.n_not_converged).sum();
    let na: usize = d
        .summary
        .points
        .iter()
        .map(|p| p.n_accepted_by_residual)
        .sum();
    let nall: usize = d.summary.points.iter().map(|p| p.n_all).sum();
    let _ = writeln!(
        r,
        "Flagged not converged (some protocol step stalled above the tolerance), all points \
         together: {nc} of {nall}; of these {na} end with a final residual <= 1e-10 and are \
         averaged (`n_accepted_by_residual`), the other {} are excluded and counted. Per point: \
         `summary.csv` columns `n_not_converged`, `n_accepted_by_residual`.\n",
        nc - na
    );
}

/// Fig. 2's table: <D_far> per N_d and kappa_tilde, its linearity, and p = 1.
fn fig2_table(r: &mut String, d: &Data, plan: &Plan) {
    let _ = writeln!(
        r,
        "## Fig. 2: ⟨D_far⟩ against N_d (model 1, p = 0.55, bending-dominated)\n"
    );
    let _ = writeln!(r, "Paper: linear at small N_d, upward curvature (onset of nonlinearity) at N_d ≳ 15 for all κ̃; ⟨D_far⟩ roughly linear in κ̃; p = 1 linear in N_d.\n");
    let mut head = "| N_d |".to_string();
    let mut sep = "|---|".to_string();
    for &k in &plan.kappas {
        let _ = write!(
            head,
            " ⟨D_far⟩ κ̃={} | n_bend/n | ⟨D_far⟩/(N_d ⟨D_far⟩₁) |",
            sci(k)
        );
        sep.push_str("---|---|---|");
    }
    head.push_str(" ⟨D_far⟩ p=1 | D_far/D_loc p=1 |");
    sep.push_str("---|---|");
    let _ = writeln!(r, "{head}\n{sep}");
    for &nd in &plan.nd {
        let mut row = format!("| {nd} |");
        for &k in &plan.kappas {
            let q = d.point(BASE_P, k, 1, nd, BASE_R2);
            let q1 = d.point(BASE_P, k, 1, plan.nd[0], BASE_R2);
            match q.and_then(|q| q.bending.map(|b| (q, b))) {
                Some((q, b)) => {
                    let lin = q1
                        .and_then(|q1| q1.bending)
                        .map(|b1| b.d_far.mean / (nd as f64 * b1.d_far.mean / plan.nd[0] as f64))
                        .unwrap_or(f64::NAN);
                    let _ = write!(
                        row,
                        " {} | {}/{} | {} |",
                        fmt_ci(b.d_far.mean, b.d_far.lo, b.d_far.hi),
                        q.n_bending,
                        q.n_used,
                        g3(lin)
                    );
                }
                None => row.push_str(" – | – | – |"),
            }
        }
        match d
            .point(1.0, plan.kappas[0], 1, nd, BASE_R2)
            .and_then(|q| q.all)
        {
            Some(m) => {
                let _ = write!(
                    row,
                    " {} | {} |",
                    fmt_ci(m.d_far.mean, m.d_far.lo, m.d_far.hi),
                    g3(m.d_far.mean / m.d_loc.mean)
                );
            }
            None => row.push_str(" – | – |"),
        }
        let _ = writeln!(r, "{row}");
    }
    let _ = writeln!(r, "\nThe column ⟨D_far⟩/(N_d ⟨D_far⟩₁) is 1 for a linear response; values above 1 beyond their scatter mark the nonlinearity. p = 1, model 1: D_far/D_loc ≈ 1.6–1.8 is expected, since model 1 removes the six transverse bonds of every dipole from the otherwise full lattice.\n");
}

/// <D_far> against kappa_tilde: the ratio between neighbouring kappa_tilde per N_d.
fn kappa_scaling_table(r: &mut String, d: &Data, plan: &Plan) {
    let _ = writeln!(
        r,
        "### D_far linear in κ̃\n\n| N_d | κ̃₁ → κ̃₂ | ⟨D_far⟩(κ̃₂)/⟨D_far⟩(κ̃₁) |\n|---|---|---|"
    );
    for &nd in &plan.nd {
        for w in plan.kappas.windows(2) {
            let a0 = d
                .point(BASE_P, w[0], 1, nd, BASE_R2)
                .and_then(|q| q.bending);
            let a1 = d
                .point(BASE_P, w[1], 1, nd, BASE_R2)
                .and_then(|q| q.bending);
            if let (Some(a0), Some(a1)) = (a0, a1) {
                let _ = writeln!(
                    r,
                    "| {nd} | {} → {} | {} |",
                    sci(w[0]),
                    sci(w[1]),
                    g3(a1.d_far.mean / a0.d_far.mean)
                );
            }
        }
    }
    let _ = writeln!(
        r,
        "\nPaper: ⟨D_far⟩ increases approximately linearly with κ̃ (ratio ≈ 10 per decade).\n"
    );
}

/// Fig. 3's log-log slopes of <D_far> against the two energies.
fn fig3_slopes(r: &mut String, d: &Data, plan: &Plan) {
    let _ = writeln!(r, "## Fig. 3: ⟨D_far⟩ against ⟨E_stretch⟩^1/2 and ⟨E_bend⟩\n\nPaper: D_far ∝ E_stretch^1/2 and D_far ∝ E_bend (log–log slopes 1 in both panels).\n\n| κ̃ | slope vs E_stretch^1/2 | slope vs E_bend |\n|---|---|---|");
    for &k in &plan.kappas {
        let pick = |f: fn(&crate::ensemble::summary::Means) -> f64| -> (Vec<f64>, Vec<f64>) {
            plan.nd
                .iter()
                .filter_map(|&nd| d.point(BASE_P, k, 1, nd, BASE_R2)?.bending)
                .map(|b| (f(&b), b.d_far.mean))
                .unzip()
        };
        let (x1, y1) = pick(|b| b.e_stretch.mean.sqrt());
        let (x2, y2) = pick(|b| b.e_bend.mean);
        let _ = writeln!(
            r,
            "| {} | {} | {} |",
            sci(k),
            g3(loglog_slope(&x1, &y1).0),
            g3(loglog_slope(&x2, &y2).0)
        );
    }
    let _ = writeln!(r, "\nSlopes: unweighted least squares of log ⟨D_far⟩ on log of the energy means over the N_d values above.\n");
}

/// Fig. 4's mu_m/mu and p_eff per point, the n_c^d fits and the paper's slope check.
fn fig4_tables(r: &mut String, d: &Data, plan: &Plan) {
    let _ = writeln!(r, "## Fig. 4: μ_m/μ, p_eff and n_c^d (model 1, bending-dominated)\n\nPaper: n_c^d = 17.2 ± 0.1 at R2 = 25 (slope 2.44e-3, N = 2347); 16.7 ± 0.5 at R2 = 50; p_eff similar for the three κ̃.\n\n| N_d | κ̃ | μ_m/μ [95% CI] | p_eff [95% CI] |\n|---|---|---|---|");
    for &k in &plan.kappas {
        for &nd in &plan.nd {
            if let Some(q) = d.point(BASE_P, k, 1, nd, BASE_R2) {
                let mu = q
                    .mu_ratio_bending
                    .map(|x| fmt_ci(x.value, x.lo, x.hi))
                    .unwrap_or("–".into());
                let pe = q
                    .p_eff_bending
                    .map(|x| fmt_ci(x.value, x.lo, x.hi))
                    .unwrap_or_else(|| q.note.clone().unwrap_or("–".into()));
                let _ = writeln!(r, "| {nd} | {} | {mu} | {pe} |", sci(k));
            }
        }
    }
    let _ = writeln!(r, "\n### n_c^d (weighted fit of p_eff against N_d over N_d = {}..{}; σ from the p_eff intervals)\n\n| model | R2 | κ̃ | over | points | slope dp_eff/dN_d | n_c^d ± se | reduced χ² |\n|---|---|---|---|---|---|---|---|", plan.fit_nd.0, plan.fit_nd.1);
    for f in &d.summary.fits {
        let _ = writeln!(
            r,
            "| {} | {} | {} | {} | {} | {} ± {} | {:.1} ± {:.1} | {} |",
            f.model,
            f.r2,
            sci(f.kappa),
            f.over,
            f.n_points,
            g3(f.slope),
            g3(f.slope_se),
            f.n_c,
            f.n_c_se,
            f.reduced_chi2.map(g3).unwrap_or("–".into())
        );
    }
    let _ = writeln!(r, "\nn_c^d = 3 N dp_eff/dN_d with N = n_domain of the records (2347 at R2 = 25). The standard error takes the bootstrap intervals as Gaussian σ (half-width / 1.96); a reduced χ² far from 1 says the line or the σ are off.\n");
    paper_slope_check(r, d, plan);
}

/// Fig. 5's stretching-dominated fractions and the snapshots' strained bonds.
fn fig5_fractions(r: &mut String, d: &Data, strained: &[(u32, usize, usize)]) {
    let _ = writeln!(r, "## Fig. 5: stretching-dominated fractions at N_d = 5 (p = 0.55, κ̃ = 1e-6)\n\nPaper (1000 realizations each): model 1 all bending-dominated; model 2 a fraction stretching-dominated; model 3 a majority.\n\n| model | stretching-dominated / used | fraction |\n|---|---|---|");
    for m in 1..=3 {
        if let Some(q) = d.point(BASE_P, BASE_KAPPA, m, 5, BASE_R2) {
            let _ = writeln!(
                r,
                "| {m} | {}/{} | {} |",
                q.n_stretching,
                q.n_used,
                g3(q.frac_stretching)
            );
        }
    }
    for (m, up, down) in strained {
        let _ = writeln!(r, "\nSnapshot `fig5_model{m}_network.svg` (placement 0, annulus 0): {up} bonds stretched and {down} compressed beyond |ε| = 1e-6.");
    }
    let _ = writeln!(r);
}

/// Fig. 6's three models: <D_far> over all networks, stretching fraction, p_eff.
fn fig6_table(r: &mut String, d: &Data, plan: &Plan) {
    let _ = writeln!(r, "## Fig. 6: three models, all networks (p = 0.55, κ̃ = 1e-6)\n\nPaper: models separate from N_d ≈ 10 (model 3 highest), differ by one to two orders of magnitude at 15 ≤ N_d ≤ 35; p_eff starts at p = 0.55 and saturates near p_cf ≈ 2/3 at large N_d.\n\n| N_d | model | ⟨D_far⟩ all | stretching fraction | p_eff (all) |\n|---|---|---|---|---|");
    for &nd in &plan.nd {
        for m in 1..=3 {
            if let Some(q) = d.point(BASE_P, BASE_KAPPA, m, nd, BASE_R2) {
                let df = q
                    .all
                    .map(|x| fmt_ci(x.d_far.mean, x.d_far.lo, x.d_far.hi))
                    .unwrap_or("–".into());
                let pe = q
                    .p_eff_all
                    .map(|x| fmt_ci(x.value, x.lo, x.hi))
                    .unwrap_or_else(|| q.note.clone().unwrap_or("–".into()));
                let _ = writeln!(
                    r,
                    "| {nd} | {m} | {df} | {} | {pe} |",
                    g3(q.frac_stretching)
                );
            }
        }
    }
    let _ = writeln!(r);
}

/// Fig. A1's two system sizes.
fn fig_a1_table(r: &mut String, d: &Data, plan: &Plan) {
    let _ = writeln!(r, "## Fig. A1: system size (model 1, p = 0.55, κ̃ = 1e-6)\n\n| R2 | N_d | φ_d | ⟨D_far⟩ bending | n_bend/n |\n|---|---|---|---|---|");
    for (size, nds) in [(25.0, &plan.nd), (50.0, &plan.nd_large)] {
        for &nd in nds {
            if let Some(q) = d.point(BASE_P, BASE_KAPPA, 1, nd, size) {
                let df = q
                    .bending
                    .map(|x| fmt_ci(x.d_far.mean, x.d_far.lo, x.d_far.hi))
                    .unwrap_or("–".into());
                let _ = writeln!(
                    r,
                    "| {size} | {nd} | {} | {df} | {}/{} |",
                    g3(q.phi),
                    q.n_bending,
                    q.n_used
                );
            }
        }
    }
    let _ = writeln!(r, "\nPaper: the two sizes agree in ⟨D_far⟩ against φ_d and collapse after normalisation (R2 = 25 by N_d = 1, R2 = 50 by N_d = 4).\n");
}

/// Where and why we differ from the paper.
fn differences(r: &mut String) {
    let _ = writeln!(r, "## Where we differ from the paper, and why\n\n\
- Stopping rule: we stop on the largest residual force (1e-10 of the dipole force scale) with a Newton solver; the authors' code stops conjugate gradient on a relative energy change of 1e-7 with no force test, which on nine R2 = 25 realizations left D_far 0.5% to 73% from the converged value, with either sign (results/accuracy/stopping-rules.md). D_far is the hard number to converge; D_loc is not.\n\
- Bending gradient: the authors' code has a sign error in the 1/r terms of the bending force; ours is the exact gradient of Eq. 1 (checked against finite differences in tests/model.rs).\n\
- Geometry: dr = 0.5 (the paper's node counts, N = 2347), not the printed 0.1; floppy clusters that do not reach the boundary are dropped (recorded per realization as dropped_nodes/bonds).\n\
- EMT: the p_eff map is our reconstruction of the Das–MacKintosh–Levine EMT (written out in the docs of src/analysis/emt.rs), not the authors' digitised curves; with `fibernet summarize DIR --g-table KAPPA=FILE` a user can supply their own G(p). The curve is steep between p = 0.6 and 0.7, so small errors in μ_m/μ move p_eff little there but the n_c^d slope is sensitive to the low-N_d points.\n\
- Sample size: see Runs above; the quick mode's intervals are wide, and the fractions of stretching-dominated networks have binomial errors of roughly ±sqrt(f(1-f)/n).\n");
}

/// The paper's slope dp_eff/dN_d (2.44e-3 at R2 = 25) read back through our EMT: the growth of
/// μ_m/μ between the smallest and largest N_d that it needs, beside the growth we measure. It
/// tells whether a difference in n_c^d comes from the EMT curve or from the simulated D_far.
fn paper_slope_check(r: &mut String, d: &Data, plan: &Plan) {
    const PAPER_SLOPE: f64 = 2.44e-3;
    let (Some(&lo), Some(&hi)) = (plan.nd.iter().min(), plan.nd.iter().max()) else {
        return;
    };
    let emt = crate::analysis::emt::Emt::default();
    let mut rows = Vec::new();
    for &k in &plan.kappas {
        let (Some(a), Some(b)) = (
            d.point(BASE_P, k, 1, lo, BASE_R2),
            d.point(BASE_P, k, 1, hi, BASE_R2),
        ) else {
            continue;
        };
        let (Some(mu_a), Some(mu_b)) = (a.mu_ratio_bending, b.mu_ratio_bending) else {
            continue;
        };
        // The paper's p_eff starts at the bare p at small N_d.
        let p0 = a.point.p;
        let p1 = p0 + PAPER_SLOPE * (hi - lo) as f64;
        let needed = emt.mu_ratio(p1, k) / emt.mu_ratio(p0, k);
        rows.push(format!(
            "| {} | {lo} → {hi} | {} | {} → {} | {} |",
            sci(k),
            g3(mu_b.value / mu_a.value),
            g3(p0),
            g3(p1),
            g3(needed)
        ));
    }
    if rows.is_empty() || lo == hi {
        return;
    }
    let _ = writeln!(r, "### The paper's slope read through our EMT

The paper's p_eff starts at the bare p = 0.55 at small N_d and rises with slope 2.44e-3, which puts it at the value in the fourth column at N_d = {hi}; our EMT curve gives the growth of μ_m/μ that this needs (last column), beside the growth of μ_m/μ we measure. When the two differ by much more than the EMT's uncertainty, the difference in n_c^d lies in the simulated D_far, not in the p_eff map.\n\n| κ̃ | N_d | μ_m/μ growth measured | p_eff with the paper's slope | μ_m/μ growth that needs |\n|---|---|---|---|---|");
    for row in rows {
        let _ = writeln!(r, "{row}");
    }
    let _ = writeln!(r);
}

/// Pools several summaries' points by key (used by tests).
pub fn points_by_key(s: &Summary) -> BTreeMap<String, &PointSummary> {
    s.points.iter().map(|p| (p.point().key(), p)).collect()
}
