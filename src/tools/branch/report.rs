//! The branch suite's Markdown report and its CSV of raw numbers.

use super::{
    d_far_unit, judge, run_line, scene_flags, CaseResult, Judgement, Run, Setting, Skipped,
    BRANCH_TOL, CHECK_FACTOR, D_FAR_FLOOR, FINE_FACTOR, KAPPAS, REF_FACTOR, REF_FLAGS,
};
use crate::run::record::DEFAULT_ACCURACY;
use crate::solve::basin::BASIN_DT;
use std::fmt::Write;

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// "total, median" of the runs' wall seconds, iterations and sub-steps.
fn cost<'a>(runs: impl Iterator<Item = &'a Run> + Clone) -> [String; 3] {
    let wall: Vec<f64> = runs.clone().map(|r| r.wall_s).collect();
    let it: Vec<f64> = runs.clone().map(|r| r.iterations as f64).collect();
    let sub: Vec<f64> = runs.map(|r| r.substeps as f64).collect();
    [
        format!("{:.1}, {:.3}", wall.iter().sum::<f64>(), median(wall)),
        format!("{}, {}", it.iter().sum::<f64>(), median(it)),
        format!("{}, {}", sub.iter().sum::<f64>(), median(sub)),
    ]
}

fn sci(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1e}")
    } else {
        "-".into()
    }
}

/// The Markdown report: the command, the per-setting table, the references' cost, off-branch
/// counts by κ̃, then every off-branch, non-converged, unsettled and skipped case with a
/// `fibernet run` line that reproduces it.
pub fn report(
    command: &str,
    wall_s: f64,
    settings: &[Setting],
    results: &[CaseResult],
    skipped: &[Skipped],
) -> String {
    let counted: Vec<&CaseResult> = results.iter().filter(|r| r.unsettled().is_none()).collect();
    let unsettled: Vec<(&CaseResult, String)> = results
        .iter()
        .filter_map(|r| r.unsettled().map(|w| (r, w)))
        .collect();
    let mut s = String::new();
    writeln!(s, "# The quasi-static branch on small networks\n").unwrap();
    writeln!(
        s,
        "Made by `{command}` ({wall_s:.0} s wall on {} threads; the wall seconds below are per \
         run, measured while the cases ran in parallel).\n",
        rayon::current_num_threads()
    )
    .unwrap();
    writeln!(
        s,
        "{} cases: {} counted, {} with an unsettled reference (listed below, not counted); {} drawn \
         scenes could not be built (listed below). Case 0 is the issue's example. The cases: R2 = \
         6..12 with R1 = R2/2, p in 0.5..0.7 and 1, κ̃ in {{0, 1e-8, 1e-6, 1e-5, 1e-4, 1e-3}}, \
         models 1-3, N_d 1..6 (as many as fit in R1), rest 0.8..0.95, dr 0.5 and 0.1, ten \
         protocol steps (`fibernet::tools::branch::cases`).\n",
        results.len(),
        counted.len(),
        unsettled.len(),
        skipped.len()
    )
    .unwrap();
    writeln!(
        s,
        "Reference: Newton with the default options but without step control (f64, force 1e-12, \
         tangent predictor; `{REF_FLAGS}`: the plain fine protocol, which does not depend on the \
         step control under test) on a protocol {REF_FACTOR}x finer (same final rest lengths); it is unsettled on \
         a case when a {CHECK_FACTOR}x or a {FINE_FACTOR}x finer protocol differs from it, or when its own D_far \
         error estimate exceeds {BRANCH_TOL:e} relative (a reference less precise than the test cannot judge \
         it). A setting is **off-branch** \
         when its D_far differs from the reference by more than {BRANCH_TOL:e} relative (relative to \
         max(|D_far|, {D_FAR_FLOOR:e} x force scale x R2): D_far of networks that transmit \
         nothing is rounding-sized); \
         \"another basin\" counts those whose bond tensions also differ by more than {BASIN_DT:e} \
         of the force scale (`solve::basin`); \"flagged\" counts the off-branch runs whose own \
         record says not usable (its D_far error estimate exceeds the default accuracy target \
         {accuracy:e}, `run::record::judge`): fibernet warned of those, the rest are silent. Runs \
         that did not converge are not judged.\n",
        accuracy = DEFAULT_ACCURACY
    )
    .unwrap();
    for st in settings {
        writeln!(s, "- `{}`: {} ({} steps)", st.name, st.what, 10 * st.factor).unwrap();
    }
    writeln!(
        s,
        "\n| setting | cases counted | off-branch | another basin | flagged | worst rel. D_far error | worst \
         tension difference / force scale | not converged | wall s (total, median) | iterations \
         (total, median) | sub-steps (total, median) |\n|---|---|---|---|---|---|---|---|---|---|---|"
    )
    .unwrap();
    for (k, st) in settings.iter().enumerate() {
        let js: Vec<Judgement> = counted.iter().filter_map(|r| r.judgement(k)).collect();
        let flagged = counted
            .iter()
            .filter(|r| r.judgement(k).is_some_and(|j| j.off_branch) && !r.runs[k].usable())
            .count();
        let worst = |f: fn(&Judgement) -> f64| js.iter().map(f).fold(f64::NAN, f64::max);
        let [w, it, sub] = cost(counted.iter().map(|r| &r.runs[k]));
        writeln!(
            s,
            "| `{}` | {} | {} | {} | {} | {} | {} | {} | {w} | {it} | {sub} |",
            st.name,
            counted.len(),
            js.iter().filter(|j| j.off_branch).count(),
            js.iter().filter(|j| j.off_branch && j.other_basin).count(),
            flagged,
            sci(worst(|j| j.rel_d_far)),
            sci(worst(|j| j.max_dt)),
            js.len().abs_diff(counted.len()),
        )
        .unwrap();
    }
    writeln!(
        s,
        "\nThe references' cost (every case):\n\n| reference | not converged | wall s (total, \
         median) | iterations (total, median) | sub-steps (total, median) |\n|---|---|---|---|---|"
    )
    .unwrap();
    for (f, pick) in [
        (
            REF_FACTOR,
            (|r: &CaseResult| &r.ref8) as fn(&CaseResult) -> &Run,
        ),
        (CHECK_FACTOR, |r: &CaseResult| &r.ref16),
        (FINE_FACTOR, |r: &CaseResult| &r.ref32),
    ] {
        let [w, it, sub] = cost(results.iter().map(pick));
        let nc = results.iter().filter(|r| !pick(r).converged()).count();
        writeln!(s, "| {f}x ({} steps) | {nc} | {w} | {it} | {sub} |", 10 * f).unwrap();
    }
    by_kappa(&mut s, settings, &counted);
    listed(&mut s, settings, &counted);
    writeln!(s, "\n## Unsettled references (not counted)\n").unwrap();
    if unsettled.is_empty() {
        writeln!(s, "None.").unwrap();
    }
    for (r, why) in &unsettled {
        writeln!(
            s,
            "- case {}: {why}; D_far {:.9e} ({REF_FACTOR}x), {:.9e} ({CHECK_FACTOR}x), {:.9e} ({FINE_FACTOR}x): `{}` and `--steps {}`, `{}`",
            r.case.id,
            r.ref8.d_far,
            r.ref16.d_far,
            r.ref32.d_far,
            run_line(&r.case.scene, REF_FACTOR, REF_FLAGS),
            CHECK_FACTOR * r.case.scene.steps,
            FINE_FACTOR * r.case.scene.steps
        )
        .unwrap();
    }
    writeln!(s, "\n## Scenes that could not be built\n").unwrap();
    if skipped.is_empty() {
        writeln!(s, "None.").unwrap();
    }
    for sk in skipped {
        writeln!(s, "- `{}`: {}", run_line(&sk.scene, 1, ""), sk.why).unwrap();
    }
    s
}

/// Off-branch counts of every setting by κ̃.
fn by_kappa(s: &mut String, settings: &[Setting], counted: &[&CaseResult]) {
    write!(s, "\nOff-branch cases by κ̃:\n\n| κ̃ | cases counted |").unwrap();
    for st in settings {
        write!(s, " `{}` |", st.name).unwrap();
    }
    writeln!(s, "\n|---|---|{}", "---|".repeat(settings.len())).unwrap();
    for kappa in KAPPAS {
        let rs: Vec<_> = counted
            .iter()
            .filter(|r| r.case.scene.kappa == kappa)
            .collect();
        write!(s, "| {kappa:e} | {} |", rs.len()).unwrap();
        for k in 0..settings.len() {
            let n = rs
                .iter()
                .filter(|r| r.judgement(k).is_some_and(|j| j.off_branch))
                .count();
            write!(s, " {n} |").unwrap();
        }
        writeln!(s).unwrap();
    }
}

/// The off-branch and non-converged runs of the counted cases.
fn listed(s: &mut String, settings: &[Setting], counted: &[&CaseResult]) {
    writeln!(
        s,
        "\n## Off-branch runs\n\nEach with the line that reproduces it; the reference is the same \
         line with `--steps {} {REF_FLAGS}` instead of the setting's flags.\n\n| case | setting | D_far | \
         reference D_far | rel. error | tension difference / force scale | another basin | \
         flagged | reproduce |\n|---|---|---|---|---|---|---|---|---|",
        REF_FACTOR * 10
    )
    .unwrap();
    let mut not_converged = Vec::new();
    for r in counted {
        for (k, st) in settings.iter().enumerate() {
            let line = run_line(&r.case.scene, st.factor, st.flags);
            match r.judgement(k) {
                None => not_converged.push(format!(
                    "- case {}, `{}`: {:?}: `{line}`",
                    r.case.id, st.name, r.runs[k].status
                )),
                Some(j) if j.off_branch => writeln!(
                    s,
                    "| {} | `{}` | {:.9e} | {:.9e} | {:.1e} | {:.1e} | {} | {} | `{line}` |",
                    r.case.id,
                    st.name,
                    r.runs[k].d_far,
                    r.ref8.d_far,
                    j.rel_d_far,
                    j.max_dt,
                    yes_no(j.other_basin),
                    yes_no(!r.runs[k].usable())
                )
                .unwrap(),
                Some(_) => {}
            }
        }
    }
    writeln!(s, "\n## Runs that did not converge (not judged)\n").unwrap();
    if not_converged.is_empty() {
        writeln!(s, "None.").unwrap();
    }
    for l in not_converged {
        writeln!(s, "{l}").unwrap();
    }
}

/// One line per case and run (references first): the raw numbers behind the report.
pub fn csv(settings: &[Setting], results: &[CaseResult]) -> String {
    let mut s = String::from(
        "case,run,steps,status,usable,d_far,d_far_err_est,d_far_unit,rel_d_far_vs_ref8,max_dt_vs_ref8,iterations,substeps,wall_s,scene\n",
    );
    for r in results {
        let named = [
            (format!("ref{REF_FACTOR}x"), REF_FACTOR, &r.ref8),
            (format!("ref{CHECK_FACTOR}x"), CHECK_FACTOR, &r.ref16),
            (format!("ref{FINE_FACTOR}x"), FINE_FACTOR, &r.ref32),
        ];
        let runs = settings
            .iter()
            .zip(&r.runs)
            .map(|(st, run)| (st.name.to_string(), st.factor, run));
        for (name, f, run) in named.into_iter().chain(runs) {
            let j = judge(&r.case.net, run, &r.ref8);
            writeln!(
                s,
                "{},{name},{},{:?},{},{:e},{:e},{:e},{:e},{:e},{},{},{:.4},{}",
                r.case.id,
                f * r.case.scene.steps,
                run.status,
                run.usable(),
                run.d_far,
                run.d_far_err_est,
                d_far_unit(&r.case.net, &r.ref8),
                j.rel_d_far,
                j.max_dt,
                run.iterations,
                run.substeps,
                run.wall_s,
                scene_flags(&r.case.scene)
            )
            .unwrap();
        }
    }
    s
}

fn yes_no(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}
