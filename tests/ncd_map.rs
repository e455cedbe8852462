//! `fibernet reproduce ncd-map`: the committed scene files are the plan's folders (so the command
//! resumes them), and the whole study — sweeps of both rule sets, the normalisers, the fine p
//! grid, per-inner-network fits through three inversions, the size and rest-length arms, the
//! report and its figures — runs
//! small end to end, reads a torn last line and a partial folder, and refuses an empty one.

use fibernet::ensemble::sweep::SweepSpec;
use fibernet::report::ncdmap::{run, Options, Plan};
use std::path::Path;

#[test]
fn committed_scenes_are_the_plans_folders() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("results/ncd-map");
    for (name, spec) in Plan::full().folders() {
        let f = root.join("scenes").join(format!("{name}.json"));
        let on_disk = SweepSpec::from_file(&f).unwrap_or_else(|e| panic!("{name}: {e:#}"));
        assert_eq!(on_disk.identity(), spec.identity(), "{name}: another sweep");
        assert_eq!(
            (on_disk.inner, on_disk.placements, on_disk.annuli),
            (spec.inner, spec.placements, spec.annuli),
            "{name}: another sample size"
        );
        let folder = root.join("data").join(&name).join("scene.json");
        if folder.exists() {
            let d = SweepSpec::from_file(&folder).unwrap();
            assert_eq!(
                d.identity(),
                spec.identity(),
                "{name}: the folder holds another sweep"
            );
        }
    }
}

#[test]
fn quick_ncd_map_runs_end_to_end() {
    let out = std::env::temp_dir().join(format!("fibernet-ncdmap-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let plan = Plan::quick();
    let opts = |plot_only| Options {
        out: out.clone(),
        plot_only,
        threads: 2,
        quiet: true,
    };
    // Nothing there yet: --plot-only says so.
    let e = run(&plan, &opts(true)).unwrap_err().to_string();
    assert!(e.contains("no records"), "{e}");
    run(&plan, &opts(false)).unwrap();
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    for s in [
        "## `paper` rules",
        "## `authors-code` rules",
        "### n_c^d through fibernet EMT",
        "### n_c^d through authors' curve",
        "### n_c^d through self-calibrated",
        "### Records per point",
        "## System size and dipole strength",
        "## What this says",
        "- **Against κ̃** (paired by inner network",
        "- **All networks** (stretching-dominated realizations counted",
        "- **size-r12:** At R2 = 12",
    ] {
        assert!(report.contains(s), "{s}");
    }
    // The base point has a fit on each inner network through fibernet's EMT (a cell with an
    // interval), and every grid folder is complete.
    let base = report
        .lines()
        .find(|l| l.starts_with("| 0.55 | ") && l.contains("pooled"))
        .expect("a base-point row");
    assert!(
        base.contains(" [") && !base.starts_with("| 0.55 | –"),
        "{base}"
    );
    assert!(
        report.contains("| `data/grid-paper` | 48 | 48 | complete |"),
        "{report}"
    );
    // Each arm has a fit through fibernet's EMT and a difference from the base point: unpaired
    // at another size, paired by inner network at another rest length.
    for (arm, kind) in [("`size-r12`", "(unpaired)"), ("`rest095`", "(paired)")] {
        let row = report
            .lines()
            .find(|l| l.starts_with(&format!("| {arm}, `paper`")))
            .unwrap_or_else(|| panic!("no row for {arm}"));
        let cells: Vec<&str> = row.split(" | ").collect();
        assert!(cells[3].contains(" ["), "{row}");
        assert!(cells[5].contains(kind), "{row}");
    }
    assert!(out.join("figures/arms.svg").exists());
    let headline = std::fs::read_to_string(out.join("headline.md")).unwrap();
    assert!(report.contains(headline.trim()));
    for r in ["paper", "authors-code"] {
        for f in ["nc-vs-p", "nc-vs-kappa", "inversions", "selfcal"] {
            assert!(out.join(format!("figures/{f}-{r}.svg")).exists(), "{f}-{r}");
        }
    }
    // Redrawn from the records: the same report, byte for byte.
    run(&plan, &opts(true)).unwrap();
    assert_eq!(
        std::fs::read_to_string(out.join("REPORT.md")).unwrap(),
        report
    );
    // A partial folder, with a torn last line (a sweep killed mid-write, or one still
    // appending): the complete lines are read, and the folder is counted as partial.
    let log = out.join("data/grid-authors-code/records.jsonl");
    let mut lines: String = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .take(5)
        .map(|l| format!("{l}\n"))
        .collect();
    lines.push_str("{\"source\":\"lattice\",\"r2\":8.0,");
    std::fs::write(&log, lines).unwrap();
    run(&plan, &opts(true)).unwrap();
    let partial = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    assert!(
        partial.contains("| `data/grid-authors-code` | 5 | 48 | partial (resumable) |"),
        "{partial}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
