//! The solver settings of one `fibernet run` (method, precision, stop rule, iteration cap,
//! predictor, step control, presolve, factorisation, accuracy target), their defaults, and the solver options
//! they make. One code path for every front end: the command line's flags and the Python
//! package's keyword arguments carry the same names and defaults and meet the same checks, each
//! refusal a typed [`Error::Param`] naming the field and what is allowed.

use crate::error::{choice, Error, Result};
use crate::run::record::DEFAULT_ACCURACY;
use crate::run::Precision;
use crate::solve::{Method, Presolve, SolveOptions, Stop};

/// The settings of `fibernet run`, by the names of its flags (`--max-iter` is `max_iter`).
#[derive(Clone, Debug, PartialEq)]
pub struct RunSettings {
    /// Minimiser (default newton).
    pub method: Method,
    /// Precision of the solve (default f64; newton runs in f64 only).
    pub precision: Precision,
    /// Stop rule `force:TOL` or `energy-rel:TOL`; None: the precision's and method's default.
    pub stop: Option<String>,
    /// Iteration cap per protocol step, >= 1.
    pub max_iter: usize,
    /// Newton: start each protocol step from the tangent predictor (ignored by cg and fire).
    pub predictor: bool,
    /// Newton: protocol step control (ignored by cg and fire).
    pub step_control: bool,
    /// Newton: the loose FIRE/CG stage before Newton, `METHOD:STOP`; None: none.
    pub presolve: Option<String>,
    /// Newton: the CPU's factorisation by name (`Factorization::name`); None: the default.
    pub factorization: Option<String>,
    /// Accuracy target of the records' verdict, in (0, 1].
    pub accuracy: f64,
}

impl Default for RunSettings {
    fn default() -> RunSettings {
        RunSettings {
            method: Method::Newton,
            precision: Precision::F64,
            stop: None,
            max_iter: 2_000_000,
            predictor: true,
            step_control: true,
            presolve: None,
            factorization: None,
            accuracy: DEFAULT_ACCURACY,
        }
    }
}

/// The message of a parser (`Stop::parse`, `choice`, ...) without its leading "what: " part,
/// which [`Error::Param`] says itself.
fn allowed(msg: String) -> String {
    match msg.split_once(": ") {
        Some((_, rest)) => rest.to_string(),
        None => msg,
    }
}

/// The variant of `E` named `value` (as the flags spell it), or an error naming `field` and
/// every allowed name: methods, precisions and backends given as text.
pub fn named<E: clap::ValueEnum>(field: &'static str, value: &str) -> Result<E> {
    choice(value).map_err(|e| Error::param(field, value, allowed(e)))
}

impl RunSettings {
    /// The solver options and precision of these settings, checked: newton only in f64, a stop
    /// rule and presolve that parse, max_iter >= 1, presolve only before newton, accuracy in
    /// (0, 1].
    pub fn solve_options(&self) -> Result<(SolveOptions, Precision)> {
        let (method, precision) = (self.method, self.precision);
        if method == Method::Newton && precision == Precision::F32 {
            return Err(Error::param(
                "precision",
                precision.name(),
                "method newton runs in f64 only (it is the reference solver): use f64",
            ));
        }
        let mut opts = match precision {
            Precision::F32 => SolveOptions::default_for::<f32>(method),
            Precision::F64 => SolveOptions::default_for::<f64>(method),
        };
        if let Some(s) = &self.stop {
            opts.stop = Stop::parse(s).map_err(|e| Error::param("stop", s, allowed(e)))?;
        }
        if self.max_iter == 0 {
            return Err(Error::param("max_iter", 0, "must be >= 1"));
        }
        opts.max_iter = self.max_iter;
        opts.predictor = method == Method::Newton && self.predictor;
        opts.step_control = method == Method::Newton && self.step_control;
        if let Some(p) = &self.presolve {
            if method != Method::Newton {
                return Err(Error::param(
                    "presolve",
                    p,
                    "needs method newton (it is the loose stage before Newton)",
                ));
            }
            opts.presolve =
                Some(Presolve::parse(p).map_err(|e| Error::param("presolve", p, allowed(e)))?);
        }
        if let Some(f) = &self.factorization {
            if method != Method::Newton {
                return Err(Error::param(
                    "factorization",
                    f,
                    "needs method newton (the factorisation is Newton's)",
                ));
            }
            opts.factorization = crate::solve::newton::Factorization::parse(f)
                .map_err(|e| Error::param("factorization", f, allowed(e)))?;
        }
        if !(self.accuracy > 0.0 && self.accuracy <= 1.0) {
            return Err(Error::param(
                "accuracy",
                self.accuracy,
                "must be a relative D_far error in (0, 1], e.g. 1e-6 (the default)",
            ));
        }
        Ok((opts, precision))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(e: Error) -> &'static str {
        match e {
            Error::Param { field, .. } => field,
            e => panic!("not a parameter error: {e}"),
        }
    }

    #[test]
    fn the_defaults_are_newton_in_f64_with_predictor_and_step_control() {
        let (o, p) = RunSettings::default().solve_options().unwrap();
        assert_eq!(p, Precision::F64);
        assert_eq!(o, {
            let mut d = SolveOptions::default_for::<f64>(Method::Newton);
            d.predictor = true;
            d.step_control = true;
            d
        });
    }

    #[test]
    fn each_bad_setting_names_its_field() {
        let bad = |f: fn(&mut RunSettings)| {
            let mut s = RunSettings::default();
            f(&mut s);
            field_of(s.solve_options().unwrap_err())
        };
        assert_eq!(bad(|s| s.precision = Precision::F32), "precision");
        assert_eq!(bad(|s| s.stop = Some("energy:1".into())), "stop");
        assert_eq!(bad(|s| s.max_iter = 0), "max_iter");
        assert_eq!(
            bad(|s| s.presolve = Some("newton:force:1".into())),
            "presolve"
        );
        assert_eq!(
            bad(|s| {
                s.method = Method::Cg;
                s.presolve = Some("fire:force:1e-4".into())
            }),
            "presolve"
        );
        assert_eq!(bad(|s| s.accuracy = 0.0), "accuracy");
        let e = named::<Method>("method", "lbfgs").unwrap_err().to_string();
        assert_eq!(e, "invalid method = lbfgs: allowed are fire, cg, newton");
    }

    #[test]
    fn the_factorisation_is_named_or_refused_with_the_names() {
        let s = RunSettings {
            factorization: Some("node-block-supernodal".into()),
            ..RunSettings::default()
        };
        let (o, _) = s.solve_options().unwrap();
        assert_eq!(o.factorization.name(), "node-block-supernodal");
        let bad = RunSettings {
            factorization: Some("lu".into()),
            ..RunSettings::default()
        };
        let e = bad.solve_options().unwrap_err().to_string();
        assert!(
            e.contains("factorization") && e.contains("node-block-auto"),
            "{e}"
        );
        let cg = RunSettings {
            method: Method::Cg,
            factorization: Some("auto".into()),
            ..RunSettings::default()
        };
        assert_eq!(field_of(cg.solve_options().unwrap_err()), "factorization");
    }

    #[test]
    fn cg_and_fire_ignore_the_newton_only_settings() {
        let s = RunSettings {
            method: Method::Cg,
            ..RunSettings::default()
        };
        let (o, _) = s.solve_options().unwrap();
        assert!(!o.predictor && !o.step_control);
    }
}
