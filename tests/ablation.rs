//! `fibernet reproduce ablation`: the committed study's folders are the ones its plan runs (so the
//! command resumes them), and the whole pipeline — sweeps of every arm, reuse of the paper arm's
//! relaxations where a rule cannot change them, paired ratios, the spread, the report and its
//! figures — on a small lattice.

use fibernet::ensemble::sweep::SweepSpec;
use fibernet::report::ablation::{run, Options, Plan};
use std::path::Path;

#[test]
fn committed_folders_are_the_plans_folders() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("results/ablation/data");
    let mut seen = 0;
    for (name, spec) in Plan::paper(false).folders() {
        let f = root.join(&name).join("scene.json");
        if f.exists() {
            let on_disk = SweepSpec::from_file(&f).unwrap();
            assert_eq!(
                on_disk.identity(),
                spec.identity(),
                "{name}: the committed folder holds another sweep"
            );
            seen += 1;
        }
    }
    assert!(
        seen > 0,
        "no committed ablation folder found under {}",
        root.display()
    );
}

#[test]
fn quick_ablation_runs_end_to_end_and_reuses_identical_relaxations() {
    let out = std::env::temp_dir().join(format!("fibernet-ablation-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let plan = Plan::quick();
    let opts = |plot_only| Options {
        out: out.clone(),
        plot_only,
        threads: 2,
        quiet: true,
    };
    run(&plan, &opts(false)).unwrap();
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    for a in &plan.arms {
        assert!(report.contains(&format!("| {} |", a.name)), "{}", a.name);
    }
    // Rules that cannot change a relaxation below p = 1 give exactly the paper's D_far there.
    let row = |name: &str| {
        report
            .lines()
            .rfind(|l| {
                l.starts_with(&format!("| {name} | 1.")) || l.starts_with(&format!("| {name} | 0."))
            })
            .unwrap_or_else(|| panic!("no paired row for {name}"))
            .to_string()
    };
    let p1 = row("p1-transverse");
    assert!(
        p1.starts_with("| p1-transverse | 1.000 [1.000, 1.000]"),
        "{p1}"
    );
    assert!(
        !p1.trim_end().ends_with("1.000 [1.000, 1.000] (2) |"),
        "p = 1 changes: {p1}"
    );
    let ring = row("ring-dfar");
    assert!(
        ring.starts_with("| ring-dfar | 1.000 [1.000, 1.000]"),
        "{ring}"
    );
    for f in [
        "master-curves.svg",
        "master-curves.png",
        "nc-per-arm.svg",
        "nc-per-arm.png",
    ] {
        assert!(out.join("figures").join(f).exists(), "{f}");
    }
    // Redrawing from the records gives the same report, byte for byte.
    run(&plan, &opts(true)).unwrap();
    assert_eq!(
        std::fs::read_to_string(out.join("REPORT.md")).unwrap(),
        report
    );
    let _ = std::fs::remove_dir_all(&out);
}
