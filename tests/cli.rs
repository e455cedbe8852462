//! The command line: bad input gives one clear line on stderr and exit code 2, never a panic.

use std::process::Command;

fn fibernet(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_fibernet"))
        .args(args)
        .env("FIBERNET_BACKEND_NOTICE", "0")
        .output()
        .expect("the binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn assert_bad(args: &[&str], needle: &str) {
    let (code, _, err) = fibernet(args);
    assert_eq!(code, 2, "{args:?}: exit {code}, stderr {err}");
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert!(lines[0].starts_with("error"), "{args:?}: {err}");
    assert!(
        err.contains(needle),
        "{args:?}: expected {needle:?} in {err}"
    );
}

#[test]
fn bad_scene_parameters_exit_2_with_the_field_named() {
    assert_bad(&["run", "--p", "1.5"], "p = 1.5");
    assert_bad(&["run", "--p", "-0.1"], "p = -0.1");
    assert_bad(&["run", "--r1", "24", "--r2", "25"], "r1 = 24");
    assert_bad(&["run", "--kappa", "-1e-6"], "kappa");
    assert_bad(&["run", "--kappa", "NaN"], "finite");
    assert_bad(&["run", "--p", "nan"], "finite");
    assert_bad(&["run", "--model", "4"], "model = 4");
    assert_bad(&["run", "--r2", "8", "--r1", "4", "--nd", "50"], "at most");
    assert_bad(&["run", "--stop", "energy:1"], "--stop");
    assert_bad(&["export", "--dr", "0"], "dr");
}

fn with_network(text: &str, needle: &str) {
    let dir = std::env::temp_dir().join(format!("fibernet-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{:x}.json", text.len() * 31 + needle.len()));
    std::fs::write(&path, text).unwrap();
    assert_bad(&["run", "--network", path.to_str().unwrap()], needle);
}

const GOOD: &str = r#"{"nodes": [[0,0],[1,0],[2,0],[1,1]], "fixed": [0, 2],
  "bonds": [[0,1,1,1],[1,2,1,1],[1,3,0.9,1],[0,3,1.4142135623730951,1]],
  "triplets": [[0,1,2,1e-3]], "dipoles": [], "protocol": {"steps": 2}}"#;

#[test]
fn malformed_network_files_exit_2_naming_key_and_index() {
    with_network(
        &GOOD.replace("\"fixed\": [0, 2],", ""),
        "missing key \"fixed\"",
    );
    with_network(
        &GOOD.replace("[1,3,0.9,1]", "[1,7,0.9,1]"),
        "bonds[2][1] (j) = 7 is out of range",
    );
    with_network(
        &GOOD.replace("[1,3,0.9,1]", "[2,1,0.9,1]"),
        "bonds[2] duplicates",
    );
    with_network(
        &GOOD.replace("[1,1]]", "[1,0]]"),
        "bonds[2] has zero initial length",
    );
    with_network(&GOOD.replace("[0, 2]", "[]"), "\"fixed\" is empty");
    with_network(
        &GOOD.replace("[0,1,2,1e-3]", "[0,1,9,1e-3]"),
        "triplets[0][2] (k) = 9",
    );
    with_network(
        &GOOD.replace("[1,1]]", "[1,\"a\"]]"),
        "nodes[3][1] must be a number",
    );
    with_network("{\"nodes\": [[0,0]", "not valid JSON");
    let (code, _, err) = fibernet(&["run", "--network", "/nonexistent/net.json"]);
    assert_eq!(code, 2, "{err}");
}

#[test]
fn a_good_network_file_runs_and_export_output_is_accepted() {
    let dir = std::env::temp_dir().join(format!("fibernet-cli-ok-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("good.json");
    std::fs::write(&path, GOOD).unwrap();
    let (code, out, err) = fibernet(&["run", "--network", path.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let rec: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(rec["converged"], true, "{out}");
    assert!(rec["d_far"].as_f64().unwrap().is_finite());
    let exported = dir.join("exported.json");
    let (code, _, err) = fibernet(&[
        "export",
        "--r2",
        "6",
        "--r1",
        "3",
        "--nd",
        "1",
        "--out",
        exported.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, out, err) = fibernet(&[
        "run",
        "--network",
        exported.to_str().unwrap(),
        "--kappa",
        "1e-3",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("\"d_far\""));
}

#[test]
fn help_explains_every_run_option_with_its_default() {
    let (code, out, _) = fibernet(&["run", "--help"]);
    assert_eq!(code, 0);
    for opt in [
        "--p", "--kappa", "--model", "--nd", "--r2", "--r1", "--method", "--stop", "--count",
    ] {
        assert!(out.contains(opt), "help lacks {opt}");
    }
    assert!(out.contains("[default: 0.55]") && out.contains("[default: 25]"));
}

#[test]
fn bad_bench_options_exit_2_before_anything_runs() {
    assert_bad(
        &["bench", "--quick", "--warmup-budget", "-1"],
        "--warmup-budget -1",
    );
    assert_bad(&["bench", "--quick", "--warmup-budget", "0"], "positive");
    assert_bad(&["bench", "--quick", "--backends", "tpu"], "cpu, gpu, both");
}

#[test]
fn a_reader_that_closes_the_pipe_ends_the_run_quietly() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_fibernet"))
        .args(["run", "--count", "100", "--r2", "6", "--r1", "3"])
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn fibernet");
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .expect("one record");
    // The reader goes away (as `| head -1` does): 100 records are more than a pipe holds,
    // so a later write meets the closed pipe.
    let out = child.wait_with_output().expect("fibernet ends");
    assert!(first.starts_with('{'), "first line: {first}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}: {err}", out.status.code());
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn plot_only_on_a_folder_without_the_papers_records_says_so() {
    let dir = std::env::temp_dir().join(format!("fibernet-plot-only-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (code, _, err) = fibernet(&[
        "reproduce",
        "fig2",
        "--plot-only",
        "--out",
        dir.to_str().unwrap(),
    ]);
    std::fs::remove_dir_all(&dir).ok();
    assert!(!err.contains("panicked"), "{err}");
    assert_ne!(code, 0);
    assert_ne!(code, 101, "a panic's exit code");
    assert!(
        err.contains("holds no records of the paper's plan"),
        "{err}"
    );
    assert!(err.contains("fibernet summarize"), "{err}");
}

#[test]
fn a_study_from_sweep_to_figures_is_told_what_is_missing() {
    let root = std::env::temp_dir().join(format!("fibernet-study-{}", std::process::id()));
    std::fs::remove_dir_all(&root).ok();
    let (study, p1) = (root.join("study"), root.join("p1"));
    let small = [
        "--size",
        "3:6",
        "--placements",
        "2",
        "--annuli",
        "2",
        "--nd",
        "1,2",
    ];
    let sweep = |out: &std::path::Path, extra: &[&str]| {
        let mut args = vec!["sweep", "--quiet", "--out", out.to_str().unwrap()];
        args.extend_from_slice(&small);
        args.extend_from_slice(extra);
        fibernet(&args)
    };
    let (code, _, err) = sweep(&study, &[]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("need the p = 1 network"), "{err}");
    assert!(
        err.contains("fibernet sweep --p 1 --kappa 1e-6 --model 1 --size 3:6 --nd 1,2"),
        "{err}"
    );
    // The command the note gives, then both folders summarized together.
    let (code, _, err) = sweep(&p1, &["--p", "1"]);
    assert_eq!(code, 0, "{err}");
    let pooled = root.join("pooled");
    let (code, _, err) = fibernet(&[
        "summarize",
        study.to_str().unwrap(),
        p1.to_str().unwrap(),
        "--out",
        pooled.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(!err.contains("need the p = 1 network"), "{err}");
    assert!(err.contains("needs p_eff at 3 or more N_d"), "{err}");
    // The figures: without the normaliser p_eff is not drawn and plot.md says why; with it,
    // every figure is there.
    let alone = root.join("plots-alone");
    let (code, _, err) = fibernet(&[
        "plot",
        study.to_str().unwrap(),
        "--out",
        alone.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let md = std::fs::read_to_string(alone.join("plot.md")).unwrap();
    assert!(
        md.contains("## Not drawn") && md.contains("need the p = 1 network"),
        "{md}"
    );
    assert!(!alone.join("p_eff.png").exists());
    let both = root.join("plots");
    let (code, _, err) = fibernet(&[
        "plot",
        study.to_str().unwrap(),
        p1.to_str().unwrap(),
        "--out",
        both.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    for f in ["dfar_vs_nd", "dfar_relative", "p_eff", "energy_ratio"] {
        for ext in ["svg", "png"] {
            let path = both.join(format!("{f}.{ext}"));
            let len = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            assert!(len > 1000, "{} missing or empty", path.display());
        }
    }
    let md = std::fs::read_to_string(both.join("plot.md")).unwrap();
    assert!(
        md.contains("p = 0.55, κ̃ = 1e-6, model 1, R_2 = 6 | 1, 2 | 8 (8)"),
        "{md}"
    );
    std::fs::remove_dir_all(&root).ok();
}
