//! Sweeps end to end through the binary, on small domains (R2 = 6): a killed sweep resumes to a
//! summary byte-identical to an uninterrupted one; records do not depend on the thread count;
//! shards merge to the unsharded result and merge refuses inconsistent inputs; scene files are
//! validated with the field named; adaptive sampling adds realizations deterministically.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_fibernet");

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fibernet-ens-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A small sweep: R2 = 6, two p, two N_d, 2 x 3 realizations: 24 records.
fn small_args(out: &Path) -> Vec<String> {
    [
        "sweep",
        "--out",
        out.to_str().unwrap(),
        "--size",
        "3:6",
        "--p",
        "0.6,1",
        "--nd",
        "1,2",
        "--placements",
        "2",
        "--annuli",
        "3",
        "--resamples",
        "500",
        "--quiet",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn run(args: &[String]) -> (i32, String) {
    let out = Command::new(BIN).args(args).output().expect("binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A sweep folder's pinned scene, as JSON.
fn scene_of(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("scene.json")).unwrap()).unwrap()
}

fn run_ok(args: &[String]) {
    let (code, err) = run(args);
    assert_eq!(code, 0, "{args:?}: {err}");
}

fn with(mut a: Vec<String>, extra: &[&str]) -> Vec<String> {
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

/// Record lines with the run-time field removed, sorted.
fn records_sans_wall(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("records.jsonl")).unwrap();
    let mut v: Vec<String> = text
        .lines()
        .map(|l| {
            let mut x: serde_json::Value = serde_json::from_str(l).unwrap();
            x.as_object_mut().unwrap().remove("wall_s");
            x.to_string()
        })
        .collect();
    v.sort();
    v
}

fn summary(dir: &Path) -> Vec<u8> {
    std::fs::read(dir.join("summary.json")).unwrap()
}

fn lines(path: &Path) -> usize {
    std::fs::read_to_string(path)
        .map(|t| t.matches('\n').count())
        .unwrap_or(0)
}

#[test]
fn killed_sweep_resumes_to_an_identical_summary() {
    let a = tmp("kill");
    let b = tmp("whole");
    // Killed run: one thread, so it is still running after its first records.
    let args = with(small_args(&a), &["--threads", "1"]);
    let mut child = Command::new(BIN)
        .args(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let rec = a.join("records.jsonl");
    while lines(&rec) < 3 {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "sweep made no records"
        );
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let finished_early = child.try_wait().unwrap().is_some();
    child.kill().ok();
    child.wait().unwrap();
    let done = lines(&rec);
    assert!(
        !finished_early && done < 24,
        "the kill came after the sweep ended ({done} records)"
    );
    // A torn last line, as a kill mid-write leaves it.
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new().append(true).open(&rec).unwrap();
    f.write_all(b"{\"source\":\"lattice\",\"r2\":6.0,\"r1\"")
        .unwrap();
    drop(f);
    run_ok(&args);
    assert_eq!(lines(&rec), 24, "resumed run did not complete the sweep");
    // Rerunning a complete sweep does nothing new.
    run_ok(&args);
    assert_eq!(lines(&rec), 24);
    run_ok(&with(small_args(&b), &["--threads", "2"]));
    assert_eq!(records_sans_wall(&a), records_sans_wall(&b));
    assert_eq!(summary(&a), summary(&b), "summaries differ");
    assert_eq!(
        std::fs::read(a.join("summary.csv")).unwrap(),
        std::fs::read(b.join("summary.csv")).unwrap()
    );
}

#[test]
fn thread_count_changes_no_record() {
    let a = tmp("t1");
    let b = tmp("t2");
    run_ok(&with(small_args(&a), &["--threads", "1", "--nd", "3"]));
    run_ok(&with(small_args(&b), &["--threads", "2", "--nd", "3"]));
    assert_eq!(records_sans_wall(&a), records_sans_wall(&b));
    assert_eq!(summary(&a), summary(&b));
}

#[test]
fn shards_merge_to_the_unsharded_sweep_and_merge_refuses_bad_inputs() {
    let whole = tmp("sh-whole");
    let s0 = tmp("sh0");
    let s1 = tmp("sh1");
    let m = tmp("sh-merged");
    run_ok(&small_args(&whole));
    run_ok(&with(small_args(&s0), &["--shard", "0/2"]));
    run_ok(&with(small_args(&s1), &["--shard", "1/2"]));
    let (n0, n1) = (
        lines(&s0.join("records.jsonl")),
        lines(&s1.join("records.jsonl")),
    );
    assert_eq!(n0 + n1, 24);
    assert!(n0 > 0 && n1 > 0, "one shard is empty: {n0} + {n1}");
    let ms = |ins: &[&Path], out: &Path| -> Vec<String> {
        let mut v = vec!["merge".to_string()];
        v.extend(ins.iter().map(|p| p.to_str().unwrap().to_string()));
        v.extend(["--out", out.to_str().unwrap(), "--resamples", "500"].map(String::from));
        v
    };
    run_ok(&ms(&[&s0, &s1], &m));
    assert_eq!(records_sans_wall(&m), records_sans_wall(&whole));
    assert_eq!(summary(&m), summary(&whole));
    // Duplicates.
    let (code, err) = run(&ms(&[&s0, &s0], &tmp("dup")));
    assert_eq!(code, 2);
    assert!(err.contains("duplicate"), "{err}");
    // Different scenes.
    let other = tmp("sh-other");
    run_ok(&with(
        small_args(&other),
        &["--shard", "1/2", "--kappa", "1e-5"],
    ));
    let (code, err) = run(&ms(&[&s0, &other], &tmp("diff")));
    assert_eq!(code, 2);
    assert!(
        err.contains("different scenes") && err.contains("kappa"),
        "{err}"
    );
    // Resuming into a folder of another scene is refused too.
    let (code, err) = run(&with(small_args(&whole), &["--p", "0.7"]));
    assert_eq!(code, 2);
    assert!(err.contains("different scene"), "{err}");
    // And a shard folder must stay the same shard.
    let (code, err) = run(&with(small_args(&s0), &["--shard", "1/2"]));
    assert_eq!(code, 2);
    assert!(err.contains("shard"), "{err}");
}

#[test]
fn scene_files_are_validated_with_the_field_named() {
    let d = tmp("scenes");
    std::fs::create_dir_all(&d).unwrap();
    let cases = [
        (r#"{"p": [0.5, 1.5]}"#, "p[1]"),
        (r#"{"pp": [0.5]}"#, "unknown field `pp`"),
        (r#"{"model": [4]}"#, "model[0]"),
        (r#"{"sizes": [[24, 25]]}"#, "sizes[0]"),
        (r#"{"kappa": []}"#, "kappa"),
        (r#"{"method": "bfgs"}"#, "method"),
        (r#"{"placements": 0}"#, "placements"),
        (r#"{"stop": "force:-1"}"#, "stop"),
        (r#"{"target_ci": 2}"#, "target_ci"),
        (r#"{"sizes": [[3, 6]], "nd": [500]}"#, "nd"),
        (r#"{"p": "0.5"}"#, "invalid type"),
    ];
    for (i, (text, needle)) in cases.iter().enumerate() {
        let f = d.join(format!("s{i}.json"));
        std::fs::write(&f, text).unwrap();
        let (code, err) = run(&[
            "sweep".into(),
            f.to_str().unwrap().into(),
            "--out".into(),
            d.join(format!("o{i}")).to_str().unwrap().into(),
        ]);
        assert_eq!(code, 2, "{text}: {err}");
        assert!(err.starts_with("error"), "{text}: {err}");
        assert!(err.contains(needle), "{text}: expected {needle:?} in {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    // A valid file and the equivalent flags give the same records.
    let f = d.join("good.json");
    std::fs::write(
        &f,
        r#"{"p": [0.6], "nd": [1, 2], "sizes": [[3, 6]], "placements": 1, "annuli": 2, "method": "newton"}"#,
    )
    .unwrap();
    let (a, b) = (d.join("file"), d.join("flags"));
    run_ok(&[
        "sweep".into(),
        f.to_str().unwrap().into(),
        "--out".into(),
        a.to_str().unwrap().into(),
        "--no-summary".into(),
    ]);
    run_ok(
        &[
            "sweep",
            "--out",
            b.to_str().unwrap(),
            "--p",
            "0.6",
            "--nd",
            "1..2",
            "--size",
            "3:6",
            "--placements",
            "1",
            "--annuli",
            "2",
            "--no-summary",
        ]
        .map(String::from),
    );
    assert_eq!(records_sans_wall(&a), records_sans_wall(&b));
}

#[test]
fn adaptive_sampling_adds_placements_until_precise_or_capped() {
    let a = tmp("adapt");
    let b = tmp("adapt2");
    let args = |d: &Path| {
        [
            "sweep",
            "--out",
            d.to_str().unwrap(),
            "--size",
            "3:6",
            "--p",
            "0.6",
            "--nd",
            "1",
            "--placements",
            "1",
            "--annuli",
            "2",
            "--target-ci",
            "0.01",
            "--max-realizations",
            "8",
            "--resamples",
            "200",
            "--quiet",
        ]
        .map(String::from)
        .to_vec()
    };
    run_ok(&args(&a));
    // Scatter of D_far at p = 0.6 is far above 1%: the cap (8 = 4 placements x 2) is reached.
    assert_eq!(lines(&a.join("records.jsonl")), 8);
    run_ok(&with(args(&b), &["--threads", "1"]));
    assert_eq!(records_sans_wall(&a), records_sans_wall(&b));
    // A loose target stops at the base ensemble or soon after.
    let c = tmp("adapt3");
    let mut loose = args(&c);
    let i = loose.iter().position(|x| x == "0.01").unwrap();
    loose[i] = "0.99".into();
    run_ok(&loose);
    assert!(lines(&c.join("records.jsonl")) <= 8);
    // Adaptive sampling needs whole points: refused on a shard.
    let (code, err) = run(&with(args(&tmp("adapt4")), &["--shard", "0/2"]));
    assert_eq!(code, 2);
    assert!(err.contains("--target-ci"), "{err}");
}

#[test]
fn gpu_sweep_agrees_with_the_cpu_sweep() {
    // Newton has no GPU version: the scene error names the field.
    let d = tmp("gpu");
    let (code, err) = run(&with(
        small_args(&d.join("newton")),
        &["--backend", "gpu", "--method", "newton"],
    ));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("backend"), "{err}");
    // Fails (does not skip) under FIBERNET_REQUIRE_GPU=1 when no adapter is found.
    if fibernet::gpu::open_for_test(false).is_none() {
        return;
    }
    let (g, c) = (d.join("gpu"), d.join("cpu"));
    let fire = ["--method", "fire", "--precision", "f32", "--no-summary"];
    run_ok(&with(
        small_args(&g),
        &[&fire[..], &["--backend", "gpu"]].concat(),
    ));
    run_ok(&with(
        small_args(&c),
        &[&fire[..], &["--backend", "cpu"]].concat(),
    ));
    let read = |dir: &Path| -> Vec<serde_json::Value> {
        let mut v: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("records.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let key = |r: &serde_json::Value| {
            ["p", "nd", "placement", "annulus"]
                .map(|k| r[k].to_string())
                .join("/")
        };
        v.sort_by_key(key);
        v
    };
    let (rg, rc) = (read(&g), read(&c));
    assert_eq!(rg.len(), 24);
    assert_eq!(rc.len(), 24);
    for (a, b) in rg.iter().zip(&rc) {
        assert_eq!(a["backend"], "gpu", "{a}");
        assert_eq!(b["backend"], "cpu", "{b}");
        assert_eq!(a["converged"], b["converged"], "{a}\n{b}");
        let (x, y) = (a["d_far"].as_f64().unwrap(), b["d_far"].as_f64().unwrap());
        // f32 FIRE on both sides, trajectories parting in the last bits: the solve tolerance
        // of the GPU suite.
        assert!(
            fibernet::gpu::types::Tolerance::SOLVE_F32.check(x, y),
            "gpu {x} cpu {y}\n{a}"
        );
    }
}

#[test]
fn a_folder_keeps_its_predictor_setting() {
    let d = tmp("predictor");
    let mut a = small_args(&d);
    a.extend(["--no-summary".to_string()]);
    run_ok(&with(a.clone(), &["--predictor", "false"]));
    let scene = scene_of(&d);
    assert_eq!(scene["predictor"], serde_json::Value::Bool(false), "pinned");
    let text = std::fs::read_to_string(d.join("records.jsonl")).unwrap();
    assert!(
        !text.contains("\"predictor\""),
        "records made without it say nothing"
    );
    // The default (the predictor on) is another solver: refused, with the field named.
    let (code, err) = run(&a);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("predictor"), "{err}");
    // The same setting resumes (nothing to do).
    run_ok(&with(a.clone(), &["--predictor", "false"]));
    // A new folder pins the default, and its Newton records say so.
    let e = tmp("predictor-default");
    let mut b = small_args(&e);
    b.extend(["--no-summary".to_string()]);
    run_ok(&b);
    let scene = scene_of(&e);
    assert_eq!(scene["predictor"], serde_json::Value::Bool(true));
    let text = std::fs::read_to_string(e.join("records.jsonl")).unwrap();
    assert!(
        text.lines().all(|l| l.contains("\"predictor\":true")),
        "{text}"
    );
}

/// Rewrites folder `d` as a version before `key` existed would have written it: `key` gone
/// from its scene, and `fragment` (the key as its records write it) from every record.
fn as_if_older(d: &Path, key: &str, fragment: &str) {
    let scene = std::fs::read_to_string(d.join("scene.json")).unwrap();
    let old: String = scene
        .lines()
        .filter(|l| !l.contains(&format!("\"{key}\"")))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(d.join("scene.json"), old).unwrap();
    let text = std::fs::read_to_string(d.join("records.jsonl")).unwrap();
    let records: String = text
        .lines()
        .map(|l| format!("{}\n", l.replace(fragment, "")))
        .collect();
    std::fs::write(d.join("records.jsonl"), records).unwrap();
}

#[test]
fn a_folder_keeps_its_factorisation() {
    let d = tmp("factorization");
    let mut a = small_args(&d);
    a.extend(["--no-summary".to_string()]);
    let other = ["--factorization", "node-block-supernodal"];
    run_ok(&with(a.clone(), &other));
    let scene = scene_of(&d);
    assert_eq!(scene["factorization"], "node-block-supernodal", "pinned");
    let text = std::fs::read_to_string(d.join("records.jsonl")).unwrap();
    assert!(
        text.lines()
            .all(|l| l.contains("\"factorization\":\"node-block-supernodal\"")),
        "{text}"
    );
    // The default is another factorisation: refused, with the field named.
    let (code, err) = run(&a);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("factorization"), "{err}");
    run_ok(&with(a.clone(), &other));
    // A name that does not exist is refused with what is allowed.
    let (code, err) = run(&with(
        small_args(&tmp("factorization-bad")),
        &["--factorization", "lu"],
    ));
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("factorization") && err.contains("allowed"),
        "{err}"
    );
    // A folder begun before the factorisation was pinned (none in its scene, nor in its
    // records) takes the resuming sweep's, and pins it from then on.
    as_if_older(
        &d,
        "factorization",
        ",\"factorization\":\"node-block-supernodal\"",
    );
    run_ok(&a);
    assert_eq!(scene_of(&d)["factorization"], "node-block-auto");
}

#[test]
fn a_folder_keeps_its_step_control_rule() {
    let d = tmp("step-rule");
    let mut a = small_args(&d);
    a.extend(["--no-summary".to_string()]);
    run_ok(&with(a.clone(), &["--step-rule", "1"]));
    let scene = scene_of(&d);
    assert_eq!(scene["step_rule"], 1, "pinned");
    let text = std::fs::read_to_string(d.join("records.jsonl")).unwrap();
    assert!(
        text.lines().all(|l| l.contains("\"step_rule\":1")),
        "{text}"
    );
    // The default rule is another solver: refused, with the field named.
    let (code, err) = run(&a);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("step_rule"), "{err}");
    run_ok(&with(a.clone(), &["--step-rule", "1"]));
    // A rule that does not exist is refused with what is allowed.
    let (code, err) = run(&with(
        small_args(&tmp("step-rule-5")),
        &["--step-rule", "5"],
    ));
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("step_rule") && err.contains("allowed"),
        "{err}"
    );
    // A folder begun before rule 2 (no `step_rule` in its scene and records) is rule 1's.
    as_if_older(&d, "step_rule", ",\"step_rule\":1");
    // check-folder reads it as rule 1's, and finds nothing wrong.
    let (code, err) = run(&["check-folder".to_string(), d.to_str().unwrap().to_string()]);
    assert_eq!(code, 0, "{err}");
    let (code, err) = run(&a);
    assert_eq!(code, 2, "{err}");
    run_ok(&with(a, &["--step-rule", "1"]));
    // A new folder pins the current rule, and its records say so.
    let e = tmp("step-rule-default");
    let mut b = small_args(&e);
    b.extend(["--no-summary".to_string()]);
    run_ok(&b);
    let scene = scene_of(&e);
    assert_eq!(scene["step_rule"], fibernet::solve::STEP_RULE);
}

#[test]
fn two_writers_of_one_log_never_overwrite_each_other() {
    use fibernet::ensemble::RecordLog;
    use fibernet::model::network::Network;
    use fibernet::model::scene::Scene;
    use fibernet::run::record::Provenance;
    use fibernet::run::{run_cpu, Precision};
    use fibernet::solve::{Method, SolveOptions};
    let line = |placement: u64| {
        let s = Scene {
            r2: 6.0,
            r1: 3.0,
            nd: 1,
            placement,
            ..Scene::default()
        };
        let net = Network::build(&s).unwrap();
        let opts = SolveOptions::default_for::<f64>(Method::Newton);
        run_cpu(
            &net,
            &Provenance::cpu("lattice", Some(s)),
            &opts,
            Precision::F64,
        )
        .to_json()
    };
    let dir = tmp("two-writers");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("records.jsonl");
    // Both open the empty log, as two sweeps started at once do, then write in turn.
    let (a, _) = RecordLog::open(&path).unwrap();
    let (b, _) = RecordLog::open(&path).unwrap();
    let lines: Vec<String> = (0..4).map(line).collect();
    for (k, l) in lines.iter().enumerate() {
        if k % 2 == 0 { a.append(l) } else { b.append(l) }.unwrap();
    }
    let text = std::fs::read_to_string(&path).unwrap();
    let got: Vec<&str> = text.lines().collect();
    assert_eq!(got.len(), 4, "{text}");
    for l in &lines {
        assert!(
            got.contains(&l.as_str()),
            "a line was overwritten or spliced"
        );
    }
    // And the log reads back whole.
    let (_, records) = RecordLog::open(&path).unwrap();
    assert_eq!(records.len(), 4);
}

#[test]
fn one_writer_per_folder_and_a_dead_writers_lock_is_taken_over() {
    use fibernet::ensemble::sweep::{lock_folder, LOCK_FILE};
    let dir = tmp("lock");
    std::fs::create_dir_all(&dir).unwrap();
    let held = lock_folder(&dir).unwrap();
    // A second writer, in this process or another, is refused with the holder named.
    let again = lock_folder(&dir)
        .err()
        .expect("second lock refused")
        .to_string();
    let pid = format!("pid {}", std::process::id());
    assert!(
        again.contains(&pid) && again.contains("another --out"),
        "{again}"
    );
    let (code, err) = run(&small_args(&dir));
    assert_ne!(code, 0);
    assert!(
        err.contains("being written by another fibernet") && err.contains(&pid),
        "{err}"
    );
    assert!(
        !dir.join("records.jsonl").exists(),
        "the refused sweep wrote records"
    );
    drop(held);
    // A clean exit leaves no holder; a holder line without a living holder is taken over.
    assert_eq!(std::fs::read_to_string(dir.join(LOCK_FILE)).unwrap(), "");
    std::fs::write(
        dir.join(LOCK_FILE),
        "pid 1 on elsewhere, started at unix time 0\n",
    )
    .unwrap();
    let (code, err) = run(&small_args(&dir));
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("is gone (pid 1 on elsewhere"), "{err}");
    assert_eq!(lines(&dir.join("records.jsonl")), 24);
}
