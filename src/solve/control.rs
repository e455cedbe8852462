//! Protocol step control ([`super::SolveOptions::step_control`]): a protocol step whose
//! minimum lies far from the first-order prediction ([`branch_nonlinearity`],
//! [`position_miss`]) is checked by two half steps, and subdivided where the check shows that it
//! jumped branches or that the halves did not follow the branch either ([`controlled_step`]);
//! also the tangent predictor itself ([`tangent`]), its second-order correction where the
//! branch is smooth ([`quadratic`], rule 4) and the first protocol step taken in equal parts
//! ([`FIRST_STEP_PARTS`], rule 4). Measured in `docs/accuracy.md` and
//! `results/accuracy/branch.md`.

use super::{basin, newton, solve_at, Prepared, SolveOptions, Status, StepStats, Stop};
#[cfg(target_arch = "x86_64")]
use crate::model::energy::as_f64;
use crate::model::energy::{bond_stretch, Terms};
use crate::model::network::Network;
use crate::real::Real;

#[cfg(target_arch = "x86_64")]
mod avx2;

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

/// The lowest-energy state at rest lengths `rest` of `u` and the `others` that are given, each
/// evaluated once; the first of equals (`u` before the others).
pub(super) fn lowest<'a, T: Real>(
    terms: &Terms<T>,
    rest: &[T],
    u: &'a [T],
    others: impl IntoIterator<Item = Option<&'a [T]>>,
) -> Vec<T> {
    let e = |v: &[T]| crate::model::energy::energy(terms, rest, v).total();
    let (mut best, mut e_best) = (u, e(u));
    for v in others.into_iter().flatten() {
        let ev = e(v);
        if ev < e_best {
            (best, e_best) = (v, ev);
        }
    }
    best.to_vec()
}

/// The current step-control rule ([`super::SolveOptions::step_rule`]): 4, rule 3 with the first
/// protocol step taken as [`FIRST_STEP_PARTS`] equal parts, each controlled, and every later
/// whole protocol step started from the [`quadratic`] predictor where it is smooth and lowers
/// the energy further (on the branch suite the default then ends on the finer protocols'
/// branch on every counted case, where rule 3 missed 2: `docs/accuracy.md`). Rule 3 is rule 2
/// with every checked (sub-)step solved first to the check's tolerance ([`STEP_CHECK_TOL`]) and
/// polished to the stop rule only if it stands, so that a step that is subdivided never pays for
/// its last digits (W: 13 % fewer iterations; the same minima). Rule 2 is the half-step check
/// of [`controlled_step`] with the position miss, the first step always checked, halves that
/// vouch only when smooth themselves, and deeper levels started from the halves' loose solves,
/// each (sub-)step solved to the stop rule before its check. Rule 1 (folders made before rule
/// 2) checks a step only when its [`branch_nonlinearity`] exceeds [`STEP_CONTROL_RHO`], and lets
/// the halves' agreement alone decide, solving each deeper level from scratch.
pub const STEP_RULE: u32 = 4;

/// The rule of records and sweep folders that name none: they were made before rule 2.
pub const STEP_RULE_UNNAMED: u32 = 1;

/// The rules [`super::SolveOptions::step_rule`] accepts.
pub const STEP_RULES: [u32; 4] = [1, 2, 3, 4];

/// Under rule 4 the first protocol step, from the stress-free reference state, is taken as this
/// many equal parts, one after another, each under step control. The first step's halves are
/// always checked, but on nearly floppy networks (κ̃ = 1e-8) they can land where the whole
/// step lands while a finer start follows another branch: branch-suite case 266 ends in the
/// finer protocols' minimum with the first step in 3 or more parts and not in 1 or 2
/// (`docs/accuracy.md`).
pub const FIRST_STEP_PARTS: u32 = 3;

/// Under rule 4 the [`quadratic`] predictor is tried only where its correction to the tangent
/// predictor is at most this fraction of the tangent's own move (largest over nodes): there
/// the branch is smooth on the step's scale. On a smooth branch (branch-suite case 326) the
/// fraction is 0.02 to 0.08 over its ten steps; where floppy modes stiffen one after another
/// (case 349, κ̃ = 0, 20 steps) it is 0.11 to 9, and the quadratic start, taken there, led to
/// another basin (scratch traces, `docs/accuracy.md`).
pub const QUADRATIC_CAP: f64 = 0.1;

/// The quadratic predictor of a step of length h from `u`, the minimum at its start, given
/// `prev`, the minimum one step length h before it, and `tangent`, the tangent predictor from
/// `u`: the parabola through `prev` and `u` with the tangent's slope at `u`, extended by h,
/// prev + 2 (tangent - u). Its correction to the tangent is of the order of h times the
/// branch's curvature: the first-order predictor's error, which on nearly degenerate minima
/// (κ̃ = 1e-8) decides the basin Newton falls into (case 326 ends on the finer protocols'
/// branch from it, on another from the tangent). None where the correction exceeds
/// [`QUADRATIC_CAP`] of the tangent's move.
pub fn quadratic<T: Real>(prev: &[T], u: &[T], tangent: &[T]) -> Option<Vec<T>> {
    let two = T::from_f64(2.0);
    let q: Vec<T> = prev
        .iter()
        .zip(u.iter().zip(tangent))
        .map(|(&p, (&a, &t))| p + (t - a) * two)
        .collect();
    let (mut corr, mut moved) = (0.0f64, 0.0f64);
    for ((&qv, &t), &a) in q.iter().zip(tangent).zip(u) {
        corr = corr.max((qv - t).to_f64().abs());
        moved = moved.max((t - a).to_f64().abs());
    }
    (corr.is_finite() && moved > 0.0 && corr <= QUADRATIC_CAP * moved).then_some(q)
}

/// The step-control rule that a record or sweep folder with `step_control` and `step_rule`
/// followed: None without step control; one that names no rule was made before rule 2 and
/// followed [`STEP_RULE_UNNAMED`].
pub fn step_rule_followed(step_control: bool, step_rule: Option<u32>) -> Option<u32> {
    step_control.then(|| step_rule.unwrap_or(STEP_RULE_UNNAMED))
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

/// Position miss ([`position_miss`]) above which a (sub-)step is checked by two half steps:
/// the state moved further off the prediction than the prediction moved it. On 60 steps of 6 W
/// realizations it exceeds 1 on 2 (median 0.08; traced with a scratch build, no committed
/// command prints it); on the branch suite it marks the steps where
/// the state slides along a soft mechanism (κ̃ ≤ 1e-6) to another minimum while the tensions
/// hardly change (`docs/accuracy.md`, "Step control").
pub const STEP_CONTROL_MISS: f64 = 1.0;

/// Branch nonlinearity of a whole step above which its tangent predictor says nothing of the
/// branch: a near-singular H sends the predictor far along a soft mode, and the linearised
/// tensions miss by orders more than the tensions change (2e5, 590 and 2e4 in three sub-steps of
/// `hard-dr01-nd10.json`; at most 2.2 where a step truly snaps, branch-suite case 64; scratch
/// traces). There the
/// halves' own nonlinearity says nothing either, and their agreement alone decides.
pub const STEP_CONTROL_WILD: f64 = 10.0;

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
    let (mut miss, mut change, mut first) = (0.0f64, 0.0f64, 0);
    #[cfg(target_arch = "x86_64")]
    if let (Some((t, rf, u0)), Some((_, rt, tg)), Some((_, _, u1))) = (
        as_f64(terms, rest_from, u0),
        as_f64(terms, rest_to, tangent),
        as_f64(terms, rest_to, u1),
    ) {
        // SAFETY: `as_f64` returns Some only where the CPU has AVX2.
        (miss, change, first) = unsafe { avx2::miss_change(t, rf, rt, u0, tg, u1) };
    }
    for b in first..terms.n_bonds() {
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

/// Rule 4's first protocol step, [0, `to`] from the reference state `u`, as
/// [`FIRST_STEP_PARTS`] equal parts one after another, each under step control. Its statistics:
/// the parts' iterations, evaluations and sub-steps summed, the worst status, the last residual.
pub(super) fn first_step_in_parts<T: Real>(
    net: &Network,
    terms: &Terms<T>,
    prep: &Prepared<T>,
    opts: &SolveOptions,
    to: f64,
    mut u: Vec<T>,
) -> (Vec<T>, StepStats) {
    let k = FIRST_STEP_PARTS;
    let mut parts = Vec::with_capacity(k as usize);
    for j in 0..k {
        let part = (to * j as f64 / k as f64, to * (j + 1) as f64 / k as f64);
        let (u1, st) = controlled_step(net, terms, prep, opts, part, u, 0, None);
        u = u1;
        parts.push(st);
        if st.status == Status::Diverged {
            break;
        }
    }
    let none = StepStats {
        iterations: 0,
        force_evals: 0,
        presolve_iterations: 0,
        ..parts[0]
    };
    (u, subdivided(none, &parts))
}

/// `spent` and then the polish `p` of its state: the iterations of both, the polish's verdict.
fn polished(spent: StepStats, p: StepStats) -> StepStats {
    StepStats {
        iterations: spent.iterations + p.iterations,
        force_evals: spent.force_evals + p.force_evals,
        presolve_iterations: spent.presolve_iterations + p.presolve_iterations,
        residual: p.residual,
        status: p.status,
        substeps: spent.substeps,
    }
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
/// `given`: the tangent, already known), or from the [`quadratic`] one where `prev` (the
/// minimum one interval length before `from`) is given and that lowers the energy further.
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
    prev: Option<&[T]>,
) -> Solved<T> {
    let (rest_from, rest_to) = (terms.rest_at_fraction(from), terms.rest_at_fraction(to));
    let tangent = match given {
        Some(t) => Some(t),
        None if opts.predictor || want_tangent => tangent(terms, prep, &rest_from, &rest_to, u),
        None => None,
    };
    let start = if opts.predictor {
        let quad = match (prev, tangent.as_ref()) {
            (Some(p), Some(t)) => quadratic(p, u, t),
            _ => None,
        };
        lowest(terms, &rest_to, u, [tangent.as_deref(), quad.as_deref()])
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

/// How far a step's minimum `u1` lies from the tangent predictor `tangent` made at `u0`, in the
/// displacements: the largest miss over nodes divided by the largest predicted move (0 when the
/// predictor moves nothing). Where the state travels along a soft mechanism, the tensions
/// ([`branch_nonlinearity`]) hardly change, but the miss exceeds the predicted move.
pub fn position_miss<T: Real>(u0: &[T], tangent: &[T], u1: &[T]) -> f64 {
    let (mut miss, mut moved) = (0.0f64, 0.0f64);
    for ((a, t), b) in u0.iter().zip(tangent).zip(u1) {
        miss = miss.max((*b - *t).to_f64().abs());
        moved = moved.max((*t - *a).to_f64().abs());
    }
    if !(miss.is_finite() && moved.is_finite()) {
        f64::INFINITY
    } else if moved <= 1e-14 {
        0.0
    } else {
        miss / moved
    }
}

/// Protocol step control, the half-step check: minimises the ramp interval [from, to] from
/// `u`, the minimum at `from`. A step is smooth when its [`branch_nonlinearity`] is at most
/// [`STEP_CONTROL_RHO`] and its [`position_miss`] at most [`STEP_CONTROL_MISS`]; a step that is
/// not is solved again as two halves, to [`STEP_CHECK_TOL`]. The whole step stands when the
/// halves end in the same minimum (bond tensions within [`basin::BASIN_DT`] of the force scale)
/// and are smooth themselves; otherwise each half is controlled the same way, starting from its
/// loose solve, down to [`STEP_CONTROL_DEPTH`] halvings. Steps from the stress-free reference
/// state are always checked, and there the halves' agreement alone decides: floppy modes
/// stiffen only once stretched, so the response there is not analytic and neither measure falls
/// as the step shrinks (halving to the depth would only spend it). The agreement alone decides
/// also above [`STEP_CONTROL_WILD`]. Under rule 3 a checked (sub-)step is solved to
/// [`STEP_CHECK_TOL`] for its check and polished to the stop rule only where it stands. The
/// check's iterations are counted in the step's; its sub-steps are those of the accepted path.
#[allow(clippy::too_many_arguments)]
pub(super) fn controlled_step<T: Real>(
    net: &Network,
    terms: &Terms<T>,
    prep: &Prepared<T>,
    opts: &SolveOptions,
    interval: (f64, f64),
    u: Vec<T>,
    depth: u32,
    prev: Option<&[T]>,
) -> (Vec<T>, StepStats) {
    controlled(net, terms, prep, opts, interval, u, depth, None, prev)
}

/// [`controlled_step`], the whole interval's solve started from `known` when given (a loose
/// solve of the same interval from the same start, made by the check one level up: its
/// iterations are counted there); otherwise from the predictors, the [`quadratic`] one among
/// them where `prev` is given (the minimum one interval length before `from`).
#[allow(clippy::too_many_arguments)]
fn controlled<T: Real>(
    net: &Network,
    terms: &Terms<T>,
    prep: &Prepared<T>,
    opts: &SolveOptions,
    (from, to): (f64, f64),
    u: Vec<T>,
    depth: u32,
    known: Option<Solved<T>>,
    prev: Option<&[T]>,
) -> (Vec<T>, StepStats) {
    let check = opts.step_control && prep.newton.is_some() && depth < STEP_CONTROL_DEPTH;
    let (rest_from, rest_to) = (terms.rest_at_fraction(from), terms.rest_at_fraction(to));
    let loose = SolveOptions {
        stop: match opts.stop {
            Stop::Force(t) => Stop::Force(t.max(STEP_CHECK_TOL)),
            other => other,
        },
        ..*opts
    };
    // Checked, the whole interval is solved to the check's tolerance and polished to the stop
    // rule only if it stands: a step that is subdivided never pays its last digits.
    let deferred = check && opts.step_rule >= 3 && loose.stop != opts.stop;
    let polish = |u: Vec<T>, spent: StepStats| -> (Vec<T>, StepStats) {
        if !deferred {
            return (u, spent);
        }
        let (u1, p) = solve_at(net, terms, prep, opts, &rest_to, u);
        (u1, polished(spent, p))
    };
    let whole = match known {
        Some(k) if deferred => Solved {
            tangent: k.tangent,
            u: k.u,
            stats: StepStats {
                iterations: 0,
                force_evals: 0,
                presolve_iterations: 0,
                ..k.stats
            },
        },
        Some(k) => {
            let (u1, stats) = solve_at(net, terms, prep, opts, &rest_to, k.u);
            Solved {
                tangent: k.tangent,
                u: u1,
                stats,
            }
        }
        None => {
            let first = if deferred { &loose } else { opts };
            solve_interval(net, terms, prep, first, (from, to), &u, check, None, prev)
        }
    };
    let st = whole.stats;
    if st.status == Status::Diverged {
        return (whole.u, st);
    }
    let Some(tg) = whole.tangent.as_ref().filter(|_| check) else {
        return polish(whole.u, st);
    };
    let scale = prep.force_scale(net);
    let smooth = |r0: &[T], r1: &[T], u0: &[T], t: Option<&Vec<T>>, u1: &[T]| {
        t.is_some_and(|t| {
            branch_nonlinearity(terms, scale, r0, r1, u0, t, u1) <= STEP_CONTROL_RHO
                && position_miss(u0, t, u1) <= STEP_CONTROL_MISS
        })
    };
    let rule2 = opts.step_rule >= 2;
    let at_reference = rule2 && from == 0.0;
    let rho = branch_nonlinearity(terms, scale, &rest_from, &rest_to, &u, tg, &whole.u);
    if !at_reference
        && rho <= STEP_CONTROL_RHO
        && (!rule2 || position_miss(&u, tg, &whole.u) <= STEP_CONTROL_MISS)
    {
        return polish(whole.u, st);
    }
    let mid = 0.5 * (from + to);
    // The predictor is linear in the rest lengths: the first half's is half the whole one's.
    let half: Vec<T> = u
        .iter()
        .zip(tg)
        .map(|(&a, &b)| a + (b - a) * T::from_f64(0.5))
        .collect();
    let a = solve_interval(
        net,
        terms,
        prep,
        &loose,
        (from, mid),
        &u,
        false,
        Some(half),
        None,
    );
    let b = solve_interval(net, terms, prep, &loose, (mid, to), &a.u, rule2, None, None);
    let spent = StepStats {
        iterations: st.iterations + a.stats.iterations + b.stats.iterations,
        force_evals: st.force_evals + a.stats.force_evals + b.stats.force_evals,
        presolve_iterations: st.presolve_iterations
            + a.stats.presolve_iterations
            + b.stats.presolve_iterations,
        ..st
    };
    let diverged = a.stats.status == Status::Diverged || b.stats.status == Status::Diverged;
    let tf = |v: &[T]| basin::tensions_at(terms, &rest_to, v);
    let same = !diverged
        && basin::same_basin(basin::max_tension_difference(
            &tf(&whole.u),
            &tf(&b.u),
            scale,
        ));
    // The halves vouch for the whole step only where they followed the branch themselves.
    let rest_mid = terms.rest_at_fraction(mid);
    let resolved = !rule2
        || at_reference
        || rho > STEP_CONTROL_WILD
        || (smooth(&rest_from, &rest_mid, &u, a.tangent.as_ref(), &a.u)
            && smooth(&rest_mid, &rest_to, &a.u, b.tangent.as_ref(), &b.u));
    if same && resolved {
        return polish(whole.u, spent);
    }
    // Each half, controlled the same way, from its loose solve (none after a divergence).
    let (ka, kb) = if diverged || !rule2 {
        (None, None)
    } else {
        (Some(a), Some(b))
    };
    let (ua, sa) = controlled(net, terms, prep, opts, (from, mid), u, depth + 1, ka, None);
    if sa.status == Status::Diverged {
        return (ua, subdivided(spent, &[sa]));
    }
    // The second half's loose solve started from the first's: it holds while the first half
    // was not subdivided (its minimum is then that loose solve's, polished).
    let kb = kb.filter(|_| sa.substeps == 1);
    let (ub, sb) = controlled(net, terms, prep, opts, (mid, to), ua, depth + 1, kb, None);
    (ub, subdivided(spent, &[sa, sb]))
}
