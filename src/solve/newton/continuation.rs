//! Uses of the exact Hessian outside the Newton iteration, each one factorisation at a given
//! point: the tangent predictor between protocol steps ([`tangent_step`]), the chord iteration
//! that drives the authors' non-conservative force to zero from an exact-energy minimum
//! ([`polish_nonconservative`]), and the first-order estimate of the D_far error of an
//! unconverged answer ([`d_far_correction`]).

use super::hessian::hess_vec;
use super::pattern::{solve_in_place, Pattern};
use super::FLOOR_PATIENCE;
use crate::model::energy::{bond_stretch, forces, Terms};
use crate::model::network::Network;
use crate::real::Real;
use crate::solve::{Problem, SolveOptions, StepStats};

/// The tangent (first-order continuation) predictor between protocol steps: at a minimum `u`
/// of the rest lengths `before`, the minimum of `after` is u + du with H du = dF, H the Hessian
/// at u (smallest Levenberg–Marquardt shift that factorises) and dF = sum over bonds whose rest
/// length changes of k n (r_after - r_before) on the end j, minus it on the end i (the force
/// change at fixed positions; n the unit bond vector from i to j). One factorisation; `None`
/// when H cannot be factorised.
pub(crate) fn tangent_step<T: Real>(
    t: &Terms<T>,
    pat: &Pattern,
    u: &[T],
    before: &[T],
    after: &[T],
) -> Option<Vec<T>> {
    if pat.n == 0 {
        return None;
    }
    let mut vals = Vec::new();
    pat.assemble(t, before, u, &mut vals);
    let mut df = vec![T::zero(); u.len()];
    for b in 0..t.n_bonds() {
        let dr = after[b] - before[b];
        if dr == T::zero() {
            continue;
        }
        let (i, j) = (2 * t.bi[b] as usize, 2 * t.bj[b] as usize);
        let du = [u[j] - u[i], u[j + 1] - u[i + 1]];
        let (_, d, len) = bond_stretch(t.e0[b], t.len0[b], before[b], du);
        if !(len > T::zero()) {
            continue;
        }
        let m = t.k[b] * dr / len;
        df[j] += m * d[0];
        df[j + 1] += m * d[1];
        df[i] -= m * d[0];
        df[i + 1] -= m * d[1];
    }
    let mut rhs = Vec::new();
    pat.gather(&df, &mut rhs);
    let mut llt = pat.new_factor()?;
    pat.factor_shifted_solve_into(
        &vals,
        super::LAMBDA_MIN,
        &mut Vec::new(),
        &mut llt,
        &mut rhs,
    )?;
    let mut step = vec![T::zero(); u.len()];
    pat.scatter(&rhs, &mut step);
    Some(u.iter().zip(&step).map(|(&a, &b)| a + b).collect())
}

/// Rule `sign-error`: drives the authors' (non-conservative) force to zero from `u`, a minimum
/// of the exact energy, by the chord iteration u <- u + H^-1 F_authors(u) with H the exact
/// Hessian (the smallest Levenberg–Marquardt shift that factorises). There is no energy to
/// line-search on; the iteration contracts by about the size of the hinge deflections (the
/// authors' extra terms are second order in them), a handful of iterations to 1e-12. Stops at
/// the force tolerance of `opts` (1e-10 for an energy rule), at the iteration cap, or when the
/// residual has not improved for [`FLOOR_PATIENCE`] iterations (`stalled`). `prior` is the
/// exact-energy minimisation that led to `u`; its counts are added in.
pub(crate) fn polish_nonconservative<T: Real>(
    p: &Problem<T>,
    pat: &Pattern,
    mut u: Vec<T>,
    opts: &SolveOptions,
    prior: StepStats,
) -> (Vec<T>, StepStats) {
    let tol = match opts.stop {
        crate::solve::Stop::Force(t) => t,
        crate::solve::Stop::EnergyRel(_) => 1e-10,
    };
    let mut f = vec![T::zero(); u.len()];
    p.eval(&u, &mut f);
    let mut evals = 1;
    let mut r = p.residual(&f).to_f64();
    let (mut best, mut since_best, mut it) = (r, 0, 0);
    let (mut vals, mut work, mut rhs) = (Vec::new(), Vec::new(), Vec::new());
    let mut fac = pat.new_factor();
    let mut du = vec![T::zero(); u.len()];
    let mut status = crate::solve::Status::Converged;
    while !(r <= tol) {
        if !r.is_finite() {
            status = crate::solve::Status::Diverged;
            break;
        }
        if it >= opts.max_iter || since_best >= FLOOR_PATIENCE {
            status = if it >= opts.max_iter {
                crate::solve::Status::MaxIter
            } else {
                crate::solve::Status::Stalled
            };
            break;
        }
        pat.assemble(p.terms, p.rest, &u, &mut vals);
        pat.gather(&f, &mut rhs);
        let solved = fac.as_mut().and_then(|l| {
            pat.factor_shifted_solve_into(&vals, super::LAMBDA_MIN, &mut work, l, &mut rhs)
        });
        if solved.is_none() {
            status = crate::solve::Status::Stalled;
            break;
        }
        pat.scatter(&rhs, &mut du);
        for (x, d) in u.iter_mut().zip(&du) {
            *x += *d;
        }
        p.eval(&u, &mut f);
        evals += 1;
        it += 1;
        r = p.residual(&f).to_f64();
        if r < best {
            best = r;
            since_best = 0;
        } else {
            since_best += 1;
        }
    }
    let stats = StepStats {
        iterations: prior.iterations + it,
        force_evals: prior.force_evals + evals,
        residual: r,
        status: if prior.status == crate::solve::Status::Diverged {
            prior.status
        } else {
            status
        },
        presolve_iterations: prior.presolve_iterations,
        substeps: prior.substeps,
    };
    (u, stats)
}

/// First-order estimate of the error of D_far at displacements `u` (the final protocol step):
/// one Newton correction du = H^-1 F (free DOFs, smallest Levenberg–Marquardt shift that
/// factorises) moves the clamped-node reactions by -H_cf du, so
/// D_far(u + du) - D_far(u) = sum over clamped i of r_i . (H du)_i. Returns
/// `D_far(converged) - D_far(u)` to first order, or None when no shift makes H factorisable.
pub fn d_far_correction(net: &Network, terms: &Terms<f64>, u: &[f64]) -> Option<f64> {
    let pat = Pattern::new(terms);
    if pat.n == 0 {
        return Some(0.0);
    }
    let rest = &terms.rest_final;
    let mut f = vec![0.0; u.len()];
    forces(terms, rest, u, &mut f);
    let mut vals = Vec::new();
    pat.assemble(terms, rest, u, &mut vals);
    let mut work = Vec::new();
    let (mut llt, _) = pat.factor_shifted(&vals, super::LAMBDA_MIN, &mut work)?;
    let mut rhs = Vec::new();
    pat.gather(&f, &mut rhs);
    solve_in_place(&mut llt, &mut rhs);
    let mut du = vec![0.0; u.len()];
    pat.scatter(&rhs, &mut du);
    let mut hdu = vec![0.0; u.len()];
    hess_vec(terms, rest, u, &du, &mut hdu);
    let mut dd = 0.0;
    for &i in &net.fixed {
        let i = i as usize;
        let r = net.nodes[i];
        dd += r[0] * hdu[2 * i] + r[1] * hdu[2 * i + 1];
    }
    dd.is_finite().then_some(dd)
}
