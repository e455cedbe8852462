//! The size and rest-length arms of the n_c^d map: each arm's study and its difference from the
//! grid's base point, paired by inner network where the arm relaxes the grid's own networks,
//! else Welch's unpaired interval.

use super::analysis::{paired_by_inner, pool_nd1, records_of, Inversion, RuleStudy};
use super::{Arm, Folder, Plan};
use crate::analysis::spread::{t975, GroupSpread};
use crate::model::rules::Rules;

/// A difference of n_c^d with its 95% interval.
#[derive(Clone, Copy, Debug)]
pub struct Difference {
    pub mean: f64,
    pub lo: f64,
    pub hi: f64,
    /// Paired by inner network (a t-interval of the per-network differences), else unpaired
    /// (Welch's t-interval of the difference of the two inner-network means).
    pub paired: bool,
}

impl Difference {
    /// Whether the interval excludes zero.
    pub fn excludes_zero(&self) -> bool {
        self.lo > 0.0 || self.hi < 0.0
    }
}

impl std::fmt::Display for Difference {
    /// `+1.23 [+0.45, +2.01] (paired)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:+.2} [{:+.2}, {:+.2}] ({})",
            self.mean,
            self.lo,
            self.hi,
            if self.paired { "paired" } else { "unpaired" }
        )
    }
}

/// Welch's 95% t-interval of `a.mean - b.mean` (Welch-Satterthwaite degrees of freedom,
/// rounded down).
fn welch(a: &GroupSpread, b: &GroupSpread) -> Option<Difference> {
    let (va, vb) = (a.sd * a.sd / a.n as f64, b.sd * b.sd / b.n as f64);
    let se = (va + vb).sqrt();
    let dof = (va + vb).powi(2) / (va * va / (a.n - 1) as f64 + vb * vb / (b.n - 1) as f64);
    let h = t975(dof.floor().max(1.0) as usize) * se;
    let mean = a.mean - b.mean;
    h.is_finite().then_some(Difference {
        mean,
        lo: mean - h,
        hi: mean + h,
        paired: false,
    })
}

/// One control arm under one rule set, against the map's base point.
pub struct ArmStudy {
    pub arm: Arm,
    pub rules: Rules,
    pub study: RuleStudy,
    /// Arm minus the map's base point through fibernet's EMT: paired by inner network for a
    /// rest-length arm (the grid's networks and placements), unpaired for a size arm.
    pub difference: Option<Difference>,
}

impl ArmStudy {
    /// Every arm of the plan under each of its rule sets that has a study of the grid.
    pub fn all(plan: &Plan, folders: &[Folder], studies: &[RuleStudy]) -> Vec<ArmStudy> {
        let mut v = Vec::new();
        for main in studies {
            let rules = main.rules;
            for arm in plan.arms.iter().filter(|a| a.rules.contains(&rules)) {
                let [a, low, p1] = arm.folders(rules);
                let mut grid = records_of(folders, &a);
                pool_nd1(&mut grid, records_of(folders, &low));
                let study =
                    RuleStudy::of_records(plan, rules, grid, records_of(folders, &p1), Vec::new());
                let difference = if !arm.on_grid_networks(plan.size) {
                    let own = study.spread(Inversion::Emt, plan.base, None);
                    let base = main.spread(Inversion::Emt, plan.base, None);
                    own.zip(base).and_then(|(x, y)| welch(&x, &y))
                } else {
                    paired_by_inner(
                        &study.inner_fits(Inversion::Emt, plan.base, None),
                        &main.inner_fits(Inversion::Emt, plan.base, None),
                    )
                    .map(|g| Difference {
                        mean: g.mean,
                        lo: g.lo,
                        hi: g.hi,
                        paired: true,
                    })
                };
                v.push(ArmStudy {
                    arm: arm.clone(),
                    rules,
                    study,
                    difference,
                });
            }
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn welch_interval_has_the_satterthwaite_degrees_of_freedom() {
        let g = |mean: f64, sd: f64| GroupSpread {
            n: 3,
            mean,
            sd,
            lo: f64::NAN,
            hi: f64::NAN,
        };
        // Equal variances and sizes: se = sqrt(2/3), 4 degrees of freedom.
        let d = welch(&g(5.0, 1.0), &g(3.0, 1.0)).unwrap();
        let h = t975(4) * (2.0f64 / 3.0).sqrt();
        assert!((d.mean - 2.0).abs() < 1e-12 && !d.paired);
        assert!((d.hi - 2.0 - h).abs() < 1e-12 && (2.0 - d.lo - h).abs() < 1e-12);
        // One group without spread: the other's 2 degrees of freedom.
        let d = welch(&g(5.0, 1.0), &g(3.0, 0.0)).unwrap();
        assert!((d.hi - d.mean - t975(2) / 3f64.sqrt()).abs() < 1e-12);
    }
}
