//! One drawing function per figure of the paper (Figs. 2–6 and A1), each reading the pooled
//! [`Data`] of a reproduction and writing `DIR/figures/<name>.svg|png` with the plotting library
//! (Fig. 5 also draws its three network snapshots), and the helpers they share: the point of a
//! series, the κ̃ label, a summary quantity collected over N_d with its interval, the series
//! style, the bootstrap ratio of two points' D_far, and the log–log slope that Fig. 3 and its
//! table quote. [`draw`] runs the figures a command asked for.

use super::{sci, Data, Plan};
use crate::analysis::stats::{bootstrap_ratio_ci, DEFAULT_LEVEL};
use crate::ensemble::Point;
use crate::model::scene::{Model, Scene};
use crate::model::scene::{BASE_KAPPA, BASE_P, BASE_R1, BASE_R2};
use crate::report::plot::{Figure, Legend, LineStyle, Marker, Panel, Scale, Series, PALETTE};
use crate::report::render::{render_scene, RenderOptions};
use anyhow::Result;
use std::path::Path;

/// A Fig. 5 snapshot: model, bonds stretched and compressed beyond the colour scale's floor,
/// the floor and the top of the scale.
pub(crate) type Snapshot = (u32, usize, usize, f64, f64);

/// Draws the figures into `dir`; returns Fig. 5's strained-bond counts of the snapshots, with
/// their colour scales' floor and top (empty
/// without Fig. 5).
pub(super) fn draw(d: &Data, plan: &Plan, figs: &[&str], dir: &Path) -> Result<Vec<Snapshot>> {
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

fn fig5(d: &Data, plan: &Plan, dir: &Path) -> Result<Vec<Snapshot>> {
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
        let r = render_scene(
            &scene,
            &opts,
            &RenderOptions::default(),
            &dir.join(format!("fig5_model{m}_network")),
        )?;
        let d = r.drawn;
        strained.push((m, d.stretched, d.compressed, d.scale.floor, d.scale.top));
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
