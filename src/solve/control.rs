//! Protocol step control ([`super::SolveOptions::step_control`]): a protocol step whose
//! minimum lies far from the first-order prediction ([`branch_nonlinearity`]) is checked by two
//! half steps, and subdivided where the check shows that it jumped branches
//! ([`controlled_step`]); also the tangent predictor itself ([`tangent`]). Measured in
//! `docs/accuracy.md` and `results/accuracy/branch.md`.

use super::{basin, newton, solve_at, Prepared, SolveOptions, Status, StepStats, Stop};
use crate::model::energy::{bond_stretch, Terms};
use crate::model::network::Network;
use crate::real::Real;

/// The tangent predictor from `u`, a minimum at rest lengths `before`, to `after`
/// ([`newton::tangent_step`]); None without Newton's pattern or when H cannot be factorised.
pub(super) fn tangent<T: Real>(
    terms: &Terms<T>,
    prep: &Prepared<T>,
    before: &[T],
    after: &[T],
    u: &[T],
) -> Option<Vec<T>> {
    newton::tangent_step(terms, prep.newton.as_ref()?, u, before, after)
}

/// `next` when it has a lower energy than `u` at rest lengths `rest`, else `u`.
pub(super) fn lower_of<T: Real>(
    terms: &Terms<T>,
    rest: &[T],
    u: Vec<T>,
    next: Option<&Vec<T>>,
) -> Vec<T> {
    let e = |v: &[T]| crate::model::energy::energy(terms, rest, v).total();
    match next {
        Some(n) if e(n) < e(&u) => n.clone(),
        _ => u,
    }
}

/// Deepest subdivision of a protocol step under step control: 2^4 = 16 sub-steps, twice as fine
/// as the 8x reference protocol of the branch suite (`results/accuracy/branch.md`).
pub const STEP_CONTROL_DEPTH: u32 = 4;

/// Branch nonlinearity ([`branch_nonlinearity`]) above which a (sub-)step is checked by two
/// half steps. On W its median is 0.09 (60 steps of 6 realizations); on the branch suite's 388
/// counted cases 17 runs end off the branch without the check, 13 with it at 0.25, 11 at 0.2
/// and 10 at 0.15, where it costs W about a third more iterations. These are one-off
/// measurements with scratch builds that changed this constant, against references made before
/// step control existed; no committed command reproduces them (`results/accuracy/branch.md`
/// has the committed run at 0.15).
pub const STEP_CONTROL_RHO: f64 = 0.15;

/// How far a step's minimum `u1` (rest lengths `rest_to`) lies from the first-order prediction
/// made at the previous minimum `u0` (rest lengths `rest_from`, tangent predictor `tangent`), in
/// the bond tensions: with t_b = k (L - r) and its linearisation t_b + k (n_b . (du_j - du_i) -
/// (r_to - r_from)), the largest miss over bonds divided by the largest actual change of a
/// tension over the step. On a smooth branch it is of the order of the step (it halves when the
/// step is halved); a step that jumped to another branch, or across a snap, shows a miss of the
/// order of the change itself. Tensions rather than positions: positions along zero-energy
/// mechanisms are not determined, tensions are (`basin.rs`). Changes below 1e-9 of the force
/// scale count as none (0).
pub fn branch_nonlinearity<T: Real>(
    terms: &Terms<T>,
    scale: f64,
    rest_from: &[T],
    rest_to: &[T],
    u0: &[T],
    tangent: &[T],
    u1: &[T],
) -> f64 {
    let (mut miss, mut change) = (0.0f64, 0.0f64);
    for b in 0..terms.n_bonds() {
        let (i, j) = (2 * terms.bi[b] as usize, 2 * terms.bj[b] as usize);
        let k = terms.k[b].to_f64();
        let d0 = [u0[j] - u0[i], u0[j + 1] - u0[i + 1]];
        let d1 = [u1[j] - u1[i], u1[j + 1] - u1[i + 1]];
        let (s0, dir, len) = bond_stretch(terms.e0[b], terms.len0[b], rest_from[b], d0);
        let (s1, _, _) = bond_stretch(terms.e0[b], terms.len0[b], rest_to[b], d1);
        let (t0, t1) = (k * s0.to_f64(), k * s1.to_f64());
        let len = len.to_f64();
        let dn = if len > 0.0 {
            let w = [
                (tangent[j] - u0[j]) - (tangent[i] - u0[i]),
                (tangent[j + 1] - u0[j + 1]) - (tangent[i + 1] - u0[i + 1]),
            ];
            (dir[0].to_f64() * w[0].to_f64() + dir[1].to_f64() * w[1].to_f64()) / len
        } else {
            0.0
        };
        let lin = t0 + k * (dn - (rest_to[b] - rest_from[b]).to_f64());
        miss = miss.max((t1 - lin).abs());
        change = change.max((t1 - t0).abs());
    }
    if !(miss.is_finite() && change.is_finite()) {
        return f64::INFINITY;
    }
    if change <= 1e-9 * scale {
        0.0
    } else {
        miss / change
    }
}

/// The statistics of a step solved as the sub-steps `parts` after a rejected whole solve
/// `rejected`: its iterations and evaluations are counted (they were spent), its status and
/// residual are the last sub-step's, its sub-steps the sum.
fn subdivided(rejected: StepStats, parts: &[StepStats]) -> StepStats {
    let mut st = rejected;
    for p in parts {
        st.iterations += p.iterations;
        st.force_evals += p.force_evals;
        st.presolve_iterations += p.presolve_iterations;
    }
    let last = parts.last().copied().unwrap_or(rejected);
    st.residual = last.residual;
    st.status = Status::worst(parts.iter().map(|p| p.status));
    st.substeps = parts.iter().map(|p| p.substeps).sum();
    st
}

/// One solve of a ramp interval: the tangent predictor used or computed for the check (None
/// when not asked for or H could not be factorised), the minimum and its statistics.
struct Solved<T> {
    tangent: Option<Vec<T>>,
    u: Vec<T>,
    stats: StepStats,
}

/// Minimises the ramp interval [from, to] from `u`, the minimum at `from`: from the tangent
/// predictor when `opts` asks for it (computed also when `want_tangent`, for the check;
/// `given`: the tangent, already known).
#[allow(clippy::too_many_arguments)]
fn solve_interval<T: Real>(
    net: &Network,
    terms: &Terms<T>,
    prep: &Prepared<T>,
    opts: &SolveOptions,
    (from, to): (f64, f64),
    u: &[T],
    want_tangent: bool,
    given: Option<Vec<T>>,
) -> Solved<T> {
    let (rest_from, rest_to) = (terms.rest_at_fraction(from), terms.rest_at_fraction(to));
    let tangent = match given {
        Some(t) => Some(t),
        None if opts.predictor || want_tangent => tangent(terms, prep, &rest_from, &rest_to, u),
        None => None,
    };
    let start = if opts.predictor {
        lower_of(terms, &rest_to, u.to_vec(), tangent.as_ref())
    } else {
        u.to_vec()
    };
    let (u1, stats) = solve_at(net, terms, prep, opts, &rest_to, start);
    Solved {
        tangent,
        u: u1,
        stats,
    }
}

/// Force tolerance of the half steps of the check: they only have to say which minimum the
/// interval ends in (tensions to 1e-6 of the force scale, [`basin::BASIN_DT`]; a converged
/// state's tensions are off by about its residual).
pub const STEP_CHECK_TOL: f64 = 1e-9;

/// Protocol step control, the half-step check: minimises the ramp interval [from, to] from
/// `u`, the minimum at `from`. When the result's [`branch_nonlinearity`] exceeds
/// [`STEP_CONTROL_RHO`] (the branch bent more than a first-order step follows), the interval is
/// solved again as two halves, to [`STEP_CHECK_TOL`]. When the halves end in the same minimum as
/// the whole step (bond tensions within [`basin::BASIN_DT`] of the force scale) the whole step
/// stands; when they do not, it had jumped branches, and each half is solved and controlled the
/// same way, down to [`STEP_CONTROL_DEPTH`] halvings. The check's iterations are counted in the
/// step's; its sub-steps are those of the accepted path.
pub(super) fn controlled_step<T: Real>(
    net: &Network,
    terms: &Terms<T>,
    prep: &Prepared<T>,
    opts: &SolveOptions,
    (from, to): (f64, f64),
    u: Vec<T>,
    depth: u32,
) -> (Vec<T>, StepStats) {
    let check = opts.step_control && prep.newton.is_some() && depth < STEP_CONTROL_DEPTH;
    let whole = solve_interval(net, terms, prep, opts, (from, to), &u, check, None);
    let st = whole.stats;
    let Some(tg) = whole
        .tangent
        .as_ref()
        .filter(|_| check && st.status != Status::Diverged)
    else {
        return (whole.u, st);
    };
    let scale = net.force_scale();
    let (rest_from, rest_to) = (terms.rest_at_fraction(from), terms.rest_at_fraction(to));
    let rho = branch_nonlinearity(terms, scale, &rest_from, &rest_to, &u, tg, &whole.u);
    if rho <= STEP_CONTROL_RHO {
        return (whole.u, st);
    }
    let mid = 0.5 * (from + to);
    let loose = SolveOptions {
        stop: match opts.stop {
            Stop::Force(t) => Stop::Force(t.max(STEP_CHECK_TOL)),
            other => other,
        },
        ..*opts
    };
    // The predictor is linear in the rest lengths: the first half's is half the whole one's.
    let half: Vec<T> = u
        .iter()
        .zip(tg)
        .map(|(&a, &b)| a + (b - a) * T::from_f64(0.5))
        .collect();
    let a = solve_interval(net, terms, prep, &loose, (from, mid), &u, false, Some(half));
    let b = solve_interval(net, terms, prep, &loose, (mid, to), &a.u, false, None);
    let spent = StepStats {
        iterations: st.iterations + a.stats.iterations + b.stats.iterations,
        force_evals: st.force_evals + a.stats.force_evals + b.stats.force_evals,
        presolve_iterations: st.presolve_iterations
            + a.stats.presolve_iterations
            + b.stats.presolve_iterations,
        ..st
    };
    let tf = |v: &[T]| basin::tensions_at(terms, &rest_to, v);
    let same = b.stats.status != Status::Diverged
        && a.stats.status != Status::Diverged
        && basin::same_basin(basin::max_tension_difference(
            &tf(&whole.u),
            &tf(&b.u),
            scale,
        ));
    if same {
        return (whole.u, spent);
    }
    // The whole step jumped: each half, solved and controlled the same way.
    let (ua, sa) = controlled_step(net, terms, prep, opts, (from, mid), u, depth + 1);
    if sa.status == Status::Diverged {
        return (ua, subdivided(spent, &[sa]));
    }
    let (ub, sb) = controlled_step(net, terms, prep, opts, (mid, to), ua, depth + 1);
    (ub, subdivided(spent, &[sa, sb]))
}
