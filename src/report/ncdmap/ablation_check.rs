//! The base point of the n_c^d map against the ablation's committed records
//! (`results/ablation/data`): fits of the ablation's realizations sampled as the map samples
//! them, D_far on identical realizations, and the N_d = 1 means.

use super::analysis::{options, Inversion, RuleStudy};
use super::Plan;
use crate::analysis::spread::NcLine;
use crate::analysis::stats::{RatioCi, DEFAULT_LEVEL};
use crate::ensemble::paired::{paired_ratio, At};
use crate::ensemble::summary::{summarize, SummaryOptions};
use crate::ensemble::RealizationId;
use crate::run::record::Record;
use anyhow::Result;
use std::path::Path;

/// The base point of the map against the ablation's committed records (`results/ablation/data`):
/// the same inner network 0 and seed, so realizations with equal ids are identical networks.
pub struct AblationCheck {
    /// (what, n_c^d line through fibernet's EMT).
    pub fits: Vec<(String, Option<NcLine>)>,
    /// Map / ablation D_far on identical realizations per N_d (paired ratio, pairs).
    pub identical: Vec<(usize, RatioCi, usize)>,
    /// <D_far> at N_d = 1 (bending-dominated): the ablation's 1,000, its realizations with the
    /// map's ids, the map's inner network 0 and the map's three pooled.
    pub nd1_means: Vec<(String, f64, f64, f64, usize)>,
}

fn folder(dir: &Path) -> Result<Vec<Record>> {
    Ok(crate::ensemble::read_records(
        &dir.join(crate::ensemble::RECORDS_FILE),
    )?)
}

impl AblationCheck {
    /// None when the ablation's paper-arm folders are not there.
    pub fn read(plan: &Plan, dir: &Path, studies: &[RuleStudy]) -> Result<Option<AblationCheck>> {
        let Some(map) = studies.iter().find(|s| s.rules.is_paper()) else {
            return Ok(None);
        };
        let arm = dir.join("paper");
        if !arm.join("nd1").join(crate::ensemble::RECORDS_FILE).exists() {
            return Ok(None);
        }
        let (p, kappa) = plan.base;
        let mut abl = folder(&arm.join("nd1"))?;
        abl.extend(folder(&arm.join("grid"))?);
        let p1 = folder(&arm.join("p1"))?;
        // The ablation's records were judged at the committed accuracy target.
        let o = SummaryOptions {
            accuracy: crate::report::figures::COMMITTED_ACCURACY,
            ..options(plan)
        };
        let (_, np, na) = plan.grid;
        let in_map = |r: &Record| {
            RealizationId::of_record(r)
                .is_some_and(|id| id.inner == 0 && id.placement < np && id.annulus < na)
        };
        let nd_of = |r: &Record| r.scene.as_ref().map_or(0, |s| s.nd);
        let nc = |recs: Vec<Record>, p1: &[Record]| {
            let mut v = recs;
            v.extend(p1.iter().cloned());
            let s = summarize(&v, &o);
            map.fit(&s, Inversion::Emt, (p, kappa), None)
        };
        let mut fits = Vec::new();
        fits.push((
            "ablation, paper arm: inner network 0, 1,000 realizations at N_d = 1 and 100 at N_d = 5, 10, 20, 30, 40 (its REPORT.md's own-sample fit)".to_string(),
            nc(abl.clone(), &p1),
        ));
        let on_grid: Vec<Record> = abl
            .iter()
            .filter(|r| plan.nds.contains(&nd_of(r)))
            .cloned()
            .collect();
        fits.push((
            format!("ablation, paper arm, only the map's N_d = {:?}", plan.nds),
            nc(on_grid.clone(), &p1),
        ));
        fits.push((
            "ablation, paper arm, the map's N_d, with N_d = 1 from only the map's 10 realization ids".to_string(),
            nc(
                on_grid
                    .iter()
                    .filter(|r| nd_of(r) != 1 || in_map(r))
                    .cloned()
                    .collect(),
                &p1,
            ),
        ));
        fits.push((
            "ablation, paper arm, only the map's 10 realization ids at every N_d of the map"
                .to_string(),
            nc(on_grid.iter().filter(|r| in_map(r)).cloned().collect(), &p1),
        ));
        // Realizations of the base point at N_d = 1 and at the largest N_d (inner network 0, or
        // all of them).
        let count = |nd: usize, inner0: bool| {
            map.grid
                .iter()
                .filter_map(|r| r.scene.as_ref())
                .filter(|s| s.p == p && s.kappa == kappa && s.nd == nd && (!inner0 || s.inner == 0))
                .count()
        };
        let nd_max = plan.nds.iter().copied().max().unwrap_or(1);
        let sizes = |inner0: bool| {
            format!(
                "{} realizations at N_d = 1, {} at N_d = {nd_max}",
                count(1, inner0),
                count(nd_max, inner0)
            )
        };
        for i in map.inner.iter().filter(|i| i.inner == 0) {
            fits.push((
                format!("map, inner network 0 alone ({})", sizes(true)),
                map.fit(&i.summary, Inversion::Emt, (p, kappa), None),
            ));
        }
        fits.push((
            format!("map, three inner networks pooled ({})", sizes(false)),
            map.fit(&map.pooled, Inversion::Emt, (p, kappa), None),
        ));
        let mut identical = Vec::new();
        for &nd in &plan.nds {
            let at = At {
                p,
                kappa: Some(kappa),
                nd,
                bending: false,
            };
            if let Some((r, n)) = paired_ratio(&map.grid, &abl, at, plan.resamples, 51 + nd as u64)
            {
                identical.push((nd, r, n));
            }
        }
        let mean_of = |label: &str, v: Vec<f64>| {
            let c = crate::analysis::stats::bootstrap_mean_ci(&v, plan.resamples, DEFAULT_LEVEL, 7)
                .ok()?;
            Some((label.to_string(), c.mean, c.lo, c.hi, c.n))
        };
        let d1 = |recs: &[Record], f: &dyn Fn(&Record) -> bool| -> Vec<f64> {
            recs.iter()
                .filter(|r| {
                    r.scene
                        .as_ref()
                        .is_some_and(|s| s.nd == 1 && s.p == p && s.kappa == kappa)
                })
                .filter(|r| r.converged && r.regime == "bending" && r.d_far.is_finite())
                .filter(|r| f(r))
                .map(|r| r.d_far)
                .collect()
        };
        let nd1_means = [
            mean_of("ablation, inner network 0, all", d1(&abl, &|_| true)),
            mean_of("ablation, the map's 10 ids", d1(&abl, &in_map)),
            mean_of(
                "map, inner network 0",
                d1(&map.grid, &|r| {
                    RealizationId::of_record(r).is_some_and(|i| i.inner == 0)
                }),
            ),
            mean_of("map, three inner networks", d1(&map.grid, &|_| true)),
        ]
        .into_iter()
        .flatten()
        .collect();
        Ok(Some(AblationCheck {
            fits,
            identical,
            nd1_means,
        }))
    }
}
