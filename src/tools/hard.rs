//! The hard-case suite: networks that stress the minimisers, each relaxed by every
//! method and precision, with a verdict per run. A run passes when it either converges and agrees
//! with the f64 Newton reference within its tolerance, or ends with an explicit status (iteration
//! cap, stalled, diverged, singular) and a reason. NaN, a panic, or a converged run that
//! disagrees with the reference fail.
//!
//! Agreement tolerance of a converged run: a relative D_far error of 1e-6 in f64 and 1e-3 in f32,
//! plus an absolute floor of 1e-12 * force scale * R2 (for D_far near zero). A converged run
//! whose error is larger is `flagged` (not a failure) when its record's own error estimate
//! (d_far_err_est) shows it, i.e. |estimate| >= |error| / 10 and the estimate itself exceeds the
//! tolerance; it `DISAGREES` (a silent wrong number, a failure) when the estimate misses it.

use crate::model::energy::Terms;
use crate::model::netjson;
use crate::model::network::Network;
use crate::model::observe::observe;
use crate::model::scene::{Model, Scene};
use crate::real::Real;
use crate::run::d_far_error_estimate;
use crate::solve::{relax, Method, SolveOptions, Status, Stop};
use serde_json::{json, Value};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::Instant;

/// One hard case: a name, what makes it hard, and its network (or why it could not be built).
pub struct Case {
    pub name: String,
    pub what: String,
    pub net: Result<Network, String>,
}

/// How one run ended, judged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Converged and agrees with the Newton reference.
    Agrees,
    /// Converged, error above the tolerance, but the record's error estimate says so.
    Flagged,
    /// Converged; no converged reference to compare with.
    Unchecked,
    /// Stopped with an explicit status and reason.
    Explicit,
    /// Converged but disagrees with the reference: a silent wrong number (failure).
    Disagrees,
    /// A NaN in a result not flagged as diverged, or a panic (failure).
    Broken,
}

impl Verdict {
    pub fn ok(self) -> bool {
        !matches!(self, Verdict::Disagrees | Verdict::Broken)
    }
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Agrees => "agrees",
            Verdict::Flagged => "inaccurate, flagged by estimate",
            Verdict::Unchecked => "converged, no reference",
            Verdict::Explicit => "explicit stop",
            Verdict::Disagrees => "DISAGREES",
            Verdict::Broken => "BROKEN",
        }
    }
}

/// One run of one case.
#[derive(Clone, Debug)]
pub struct Row {
    pub case: String,
    pub method: &'static str,
    pub precision: &'static str,
    pub status: String,
    pub reason: String,
    pub residual: f64,
    pub iterations: usize,
    pub d_far: f64,
    pub d_ref: Option<f64>,
    pub err_est: Option<f64>,
    pub verdict: Verdict,
    pub wall_s: f64,
}

fn small(r2: f64) -> Scene {
    Scene {
        r2,
        r1: (r2 / 2.0).max(2.0),
        ..Scene::default()
    }
}

fn build(s: Scene) -> Result<Network, String> {
    Network::build(&s).map_err(|e| e.to_string())
}

/// A lattice network exported to JSON with one bond split by a node 1e-9 from its end: a nearly
/// zero-length bond (stiff and tiny) and a node held transversally by nothing.
fn near_zero_bond(r2: f64) -> Result<Network, String> {
    let net = build(Scene {
        p: 0.8,
        ..small(r2)
    })?;
    let mut v: Value = serde_json::from_str(&netjson::to_json(&net)).map_err(|e| e.to_string())?;
    let fixed = net.fixed_mask();
    let dipole_bonds: Vec<u32> = net.dipoles.iter().flat_map(|d| d.bonds.clone()).collect();
    let b = (0..net.bonds.len())
        .find(|&b| {
            let bd = &net.bonds[b];
            !fixed[bd.i as usize] && !fixed[bd.j as usize] && !dipole_bonds.contains(&(b as u32))
        })
        .ok_or("no interior bond to split")?;
    let bd = net.bonds[b];
    let (xi, xj) = (net.nodes[bd.i as usize], net.nodes[bd.j as usize]);
    let len = net.bond_length(&bd);
    let eps = 1e-9;
    let xm = [
        xi[0] + eps * (xj[0] - xi[0]) / len,
        xi[1] + eps * (xj[1] - xi[1]) / len,
    ];
    let m = net.nodes.len();
    v["nodes"]
        .as_array_mut()
        .unwrap()
        .push(json!([xm[0], xm[1]]));
    let bonds = v["bonds"].as_array_mut().unwrap();
    bonds[b] = json!([bd.i, m, eps, bd.k]);
    bonds.push(json!([m, bd.j, len - eps, bd.k]));
    netjson::from_json(&v.to_string()).map_err(|e| e.to_string())
}

/// The cases. `full` uses the sizes of the issue (R2 = 25 for the workload-like cases, and the
/// R2 = 50 case); otherwise small domains (R2 = 10..12) that run in seconds.
pub fn cases(full: bool) -> Vec<Case> {
    let r2 = if full { 25.0 } else { 10.0 };
    let base = small(r2);
    let mut v = vec![
        Case {
            name: "kappa0".into(),
            what: "kappa = 0 at p = 0.55: floppy, singular Hessian".into(),
            net: build(Scene {
                kappa: 0.0,
                ..base.clone()
            }),
        },
        Case {
            name: "kappa1e-8".into(),
            what: "kappa = 1e-8: condition number ~1e10".into(),
            net: build(Scene {
                kappa: 1e-8,
                ..base.clone()
            }),
        },
        Case {
            name: "p0.45".into(),
            what: "p = 0.45, near the rigidity threshold".into(),
            net: build(Scene {
                p: 0.45,
                ..base.clone()
            }),
        },
        Case {
            name: "p2/3".into(),
            what: "p = 2/3, isostatic".into(),
            net: build(Scene {
                p: 2.0 / 3.0,
                ..base.clone()
            }),
        },
        Case {
            name: "p1".into(),
            what: "p = 1, full lattice".into(),
            net: build(Scene {
                p: 1.0,
                ..base.clone()
            }),
        },
        Case {
            name: "nd40-model3".into(),
            what: if full {
                "N_d = 40, model 3 (R2 = 16, R1 = 12)".into()
            } else {
                "N_d = 20, model 3 (R2 = 12, R1 = 8; 40 do not fit)".into()
            },
            net: build(Scene {
                nd: if full { 40 } else { 20 },
                model: Model::M3,
                r2: if full { 16.0 } else { 12.0 },
                r1: if full { 12.0 } else { 8.0 },
                ..base.clone()
            }),
        },
        Case {
            name: "rest0.5".into(),
            what: "rest length 0.5: bonds buckle, fibers fold".into(),
            net: build(Scene {
                rest: 0.5,
                nd: 2,
                ..base.clone()
            }),
        },
        Case {
            name: "r1=r2-2".into(),
            what: "R1 = R2 - 2: dipoles touching the clamped ring".into(),
            net: build(Scene {
                r1: r2 - 2.0,
                nd: 3,
                ..base.clone()
            }),
        },
        Case {
            name: "json-short-bond".into(),
            what: "JSON network with a 1e-9-long bond".into(),
            net: near_zero_bond(r2),
        },
    ];
    if full {
        v.push(Case {
            name: "r2=50".into(),
            what: "R2 = 50 (about 9300 nodes), N_d = 20".into(),
            net: build(Scene {
                r2: 50.0,
                r1: 24.0,
                nd: 20,
                ..Scene::default()
            }),
        });
    }
    v
}

/// A Newton run that stops at its round-off floor with a residual at most this (relative to the
/// force scale) still serves as the reference; its row says so.
pub(crate) const FLOOR_REF: f64 = 1e-10;

/// The runs of the suite: (method, precision, stop tolerance, iteration cap per step).
pub fn settings(full: bool) -> Vec<(Method, &'static str, f64, usize)> {
    let cap = if full { 5_000 } else { 2_000 };
    vec![
        (Method::Newton, "f64", crate::run::REFERENCE_TOL, 5_000),
        (Method::Cg, "f64", 1e-9, cap),
        (Method::Fire, "f64", 1e-9, cap),
        (Method::Cg, "f32", 2e-5, cap),
        (Method::Fire, "f32", 2e-5, cap),
    ]
}

struct Outcome {
    status: Status,
    residual: f64,
    iterations: usize,
    d_far: f64,
    err_est: Option<f64>,
    steps_done: usize,
    steps: u32,
}

fn solve<T: Real>(net: &Network, opts: &SolveOptions) -> Outcome {
    let r = relax::<T>(net, opts);
    let t = Terms::<f64>::new(net);
    let u: Vec<f64> = r.u.iter().map(|x| x.to_f64()).collect();
    let o = observe(net, &t, &u);
    let status = r.worst_status();
    let err_est = if o.d_far.is_finite() {
        d_far_error_estimate(net, &t, &u)
    } else {
        None
    };
    Outcome {
        status,
        residual: o.residual,
        iterations: r.steps.iter().map(|s| s.iterations).sum(),
        d_far: o.d_far,
        err_est,
        steps_done: r.steps.len(),
        steps: net.steps,
    }
}

fn status_name(s: Status) -> &'static str {
    match s {
        Status::Converged => "converged",
        Status::MaxIter => "max_iter",
        Status::Diverged => "diverged",
        Status::Stalled => "stalled",
        Status::Floor => "floor",
    }
}

/// Runs every setting on one case; the Newton row comes first and is the reference.
pub fn run_case(case: &Case, full: bool) -> Vec<Row> {
    let net = match &case.net {
        Ok(n) => n,
        Err(e) => return vec![not_built(case, e)],
    };
    let mut d_ref: Option<f64> = None;
    let mut rows = Vec::new();
    let r2 = net
        .nodes
        .iter()
        .map(|p| (p[0] * p[0] + p[1] * p[1]).sqrt())
        .fold(0.0, f64::max);
    for setting in settings(full) {
        let (method, prec, tol, cap) = setting;
        let opts = SolveOptions {
            method,
            stop: Stop::Force(tol),
            max_iter: cap,
            predictor: false,
            step_control: false,
            step_rule: crate::solve::STEP_RULE,
            presolve: None,
            factorization: Default::default(),
            params: Default::default(),
        };
        let t0 = Instant::now();
        let out = catch_unwind(AssertUnwindSafe(|| {
            if prec == "f32" {
                solve::<f32>(net, &opts)
            } else {
                solve::<f64>(net, &opts)
            }
        }));
        let wall_s = t0.elapsed().as_secs_f64();
        let mut row = Row {
            case: case.name.clone(),
            method: method.name(),
            precision: prec,
            status: String::new(),
            reason: String::new(),
            residual: f64::NAN,
            iterations: 0,
            d_far: f64::NAN,
            d_ref,
            err_est: None,
            verdict: Verdict::Broken,
            wall_s,
        };
        let o = match out {
            Ok(o) => o,
            Err(_) => {
                row.status = "panic".into();
                row.reason = "the solver panicked".into();
                rows.push(row);
                continue;
            }
        };
        row.status = status_name(o.status).into();
        row.residual = o.residual;
        row.iterations = o.iterations;
        row.d_far = o.d_far;
        row.err_est = o.err_est;
        (row.verdict, row.reason) = judge(&o, setting, d_ref, net, r2);
        let finite = o.d_far.is_finite() && o.residual.is_finite();
        let floor_ref = o.status == Status::Stalled && o.residual <= FLOOR_REF;
        let conv = matches!(o.status, Status::Converged | Status::Floor);
        if method == Method::Newton && (conv || floor_ref) && finite {
            d_ref = Some(o.d_far);
        }
        rows.push(row);
    }
    rows
}

/// The one row of a case whose network could not be built.
fn not_built(case: &Case, why: &str) -> Row {
    Row {
        case: case.name.clone(),
        method: "-",
        precision: "-",
        status: "not built".into(),
        reason: why.to_string(),
        residual: f64::NAN,
        iterations: 0,
        d_far: f64::NAN,
        d_ref: None,
        err_est: None,
        verdict: Verdict::Explicit,
        wall_s: 0.0,
    }
}

/// The verdict on one run of `setting` (method, precision, tolerance, cap) and its reason:
/// a converged run is judged against the Newton reference `d_ref` (none yet: the Newton run is
/// the reference), any other status must be explicit.
fn judge(
    o: &Outcome,
    setting: (Method, &str, f64, usize),
    d_ref: Option<f64>,
    net: &Network,
    r2: f64,
) -> (Verdict, String) {
    let (method, prec, tol, cap) = setting;
    let finite = o.d_far.is_finite() && o.residual.is_finite();
    match o.status {
        Status::Converged | Status::Floor if !finite => {
            (Verdict::Broken, "converged but D_far is NaN".into())
        }
        Status::Converged | Status::Floor => match d_ref {
            None if method == Method::Newton => (
                Verdict::Agrees,
                format!("reference, residual {:.1e}", o.residual),
            ),
            None => (
                Verdict::Unchecked,
                "Newton reference did not converge".into(),
            ),
            Some(d) => against_reference(o, d, prec, net, r2),
        },
        Status::MaxIter => (
            Verdict::Explicit,
            format!(
                "iteration cap {cap}/step reached, residual {:.1e} > {tol:.0e}",
                o.residual
            ),
        ),
        Status::Stalled if method == Method::Newton && finite && o.residual <= FLOOR_REF => (
            Verdict::Explicit,
            format!(
                "energy round-off floor at residual {:.1e} (tolerance {tol:.0e}); used as the reference",
                o.residual
            ),
        ),
        Status::Stalled => (
            Verdict::Explicit,
            format!(
                "no progress above round-off at residual {:.1e} (tolerance {tol:.0e})",
                o.residual
            ),
        ),
        Status::Diverged => (
            Verdict::Explicit,
            format!(
                "non-finite energy or force at protocol step {} of {}",
                o.steps_done, o.steps
            ),
        ),
    }
}

/// A converged run against the reference D_far `d`: agrees within the tolerance of its
/// precision, is flagged when its own error estimate shows the difference, else disagrees.
fn against_reference(o: &Outcome, d: f64, prec: &str, net: &Network, r2: f64) -> (Verdict, String) {
    let rel = if prec == "f32" { 1e-3 } else { 1e-6 };
    let allowed = rel * d.abs() + 1e-12 * net.force_scale() * r2;
    let diff = o.d_far - d;
    let est = o.err_est.map_or(0.0, f64::abs);
    if diff.abs() <= allowed {
        (
            Verdict::Agrees,
            format!("|diff| {:.1e} <= allowed {:.1e}", diff.abs(), allowed),
        )
    } else if est >= 0.1 * diff.abs() && est > allowed {
        (
            Verdict::Flagged,
            format!(
                "|diff| {:.1e} > allowed {:.1e}; estimate {:.1e} flags it",
                diff.abs(),
                allowed,
                est
            ),
        )
    } else {
        (
            Verdict::Disagrees,
            format!("|diff| {:.1e} > allowed {:.1e}", diff.abs(), allowed),
        )
    }
}

/// The suite's table (Markdown).
pub fn table(rows: &[Row]) -> String {
    let mut s = String::from(
        "| case | method | prec | status | residual | iterations | D_far | rel. diff vs Newton | est. rel. err | verdict | reason | wall s |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let rel = r.d_ref.map_or("-".to_string(), |d| {
            format!("{:+.1e}", (r.d_far - d) / d.abs())
        });
        let est = match (r.err_est, r.d_ref) {
            (Some(e), Some(d)) => format!("{:+.1e}", e / d.abs()),
            _ => "-".into(),
        };
        s += &format!(
            "| {} | {} | {} | {} | {:.1e} | {} | {:.6e} | {} | {} | {} | {} | {:.2} |\n",
            r.case,
            r.method,
            r.precision,
            r.status,
            r.residual,
            r.iterations,
            r.d_far,
            rel,
            est,
            r.verdict.name(),
            r.reason,
            r.wall_s
        );
    }
    s
}
