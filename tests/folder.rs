//! One sweep folder, many hands, through the binary on small domains (R2 = 8): rounds of two
//! sweeps started at once on one folder (one refuses, naming the other; nothing spliced, nothing
//! lost, and the folder ends as an undisturbed sweep's); a killed sweep's lock taken over by the
//! next; `check-folder` finding each kind of bad line, and `--repair` moving exactly those aside
//! and keeping every good line byte for byte; merge refusing an input still being written.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_fibernet");

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fibernet-folder-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// 2 p x 2 N_d x 3 x 3 realizations of R2 = 8 on one thread: 36 records, about a second.
fn sweep_args(out: &Path, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = [
        "sweep",
        "--out",
        out.to_str().unwrap(),
        "--size",
        "4:8",
        "--p",
        "0.6,1",
        "--nd",
        "1,2",
        "--placements",
        "3",
        "--annuli",
        "3",
        "--resamples",
        "500",
        "--threads",
        "1",
        "--quiet",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}
const RECORDS: usize = 36;

fn run(args: &[String]) -> (i32, String, String) {
    let out = Command::new(BIN).args(args).output().expect("binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn spawn(args: &[String]) -> Child {
    Command::new(BIN)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn check(dir: &Path, extra: &[&str]) -> (i32, String) {
    let mut a = vec![
        "check-folder".to_string(),
        dir.to_str().unwrap().to_string(),
    ];
    a.extend(extra.iter().map(|s| s.to_string()));
    let (code, out, err) = run(&a);
    (code, out + &err)
}

/// The undisturbed sweep's folder, made once per test that needs it.
fn reference(name: &str) -> PathBuf {
    let d = tmp(name);
    let (code, _, err) = run(&sweep_args(&d, &[]));
    assert_eq!(code, 0, "{err}");
    d
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap()
}

/// The realization key of a record line, which must parse.
fn key(l: &str) -> String {
    let v: serde_json::Value =
        serde_json::from_str(l).unwrap_or_else(|e| panic!("a spliced or corrupt line ({e}): {l}"));
    ["p", "nd", "inner", "placement", "annulus"]
        .map(|k| v[k].to_string())
        .join(",")
}

/// The realization keys of a folder's record lines; every line must parse.
fn keys(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("records.jsonl")).unwrap();
    assert!(text.is_empty() || text.ends_with('\n'), "a torn last line");
    text.lines().map(key).collect()
}

#[test]
fn two_sweeps_at_once_on_one_folder_splice_and_lose_nothing() {
    let reference = reference("ref-pair");
    let mut refused = 0;
    for round in 0..3 {
        let dir = tmp(&format!("pair{round}"));
        let args = sweep_args(&dir, &[]);
        let (a, b) = (spawn(&args), spawn(&args));
        let pids = [a.id(), b.id()];
        let outs = [a.wait_with_output().unwrap(), b.wait_with_output().unwrap()];
        let codes: Vec<i32> = outs.iter().map(|o| o.status.code().unwrap_or(-1)).collect();
        for (k, o) in outs.iter().enumerate() {
            let err = String::from_utf8_lossy(&o.stderr);
            match codes[k] {
                0 => {}
                2 => {
                    // Refused, with the other process named and the way out said.
                    let other = format!("pid {} on ", pids[1 - k]);
                    assert!(
                        err.contains("is being written by another fibernet")
                            && err.contains(&other)
                            && err.contains("resumes"),
                        "round {round}: {err}"
                    );
                    refused += 1;
                }
                c => panic!("round {round}: exit {c}: {err}"),
            }
        }
        assert!(codes.contains(&0), "round {round}: neither ran: {codes:?}");
        // Nothing spliced, nothing twice, nothing lost.
        let k = keys(&dir);
        let unique: BTreeSet<&String> = k.iter().collect();
        assert_eq!(unique.len(), k.len(), "round {round}: a realization twice");
        assert_eq!(k.len(), RECORDS, "round {round}: records lost");
        let (code, out) = check(&dir, &["--complete"]);
        assert_eq!(code, 0, "round {round}: {out}");
        // The refused command, rerun, finds the folder done and leaves it as the undisturbed
        // sweep's.
        let before = read(&dir.join("records.jsonl"));
        let (code, _, err) = run(&args);
        assert_eq!(code, 0, "{err}");
        assert_eq!(
            read(&dir.join("records.jsonl")),
            before,
            "the rerun added lines"
        );
        assert_eq!(
            read(&dir.join("summary.json")),
            read(&reference.join("summary.json")),
            "round {round}: summary differs from the undisturbed sweep's"
        );
    }
    // A second started while the first ran: the lock was exercised, not only the order.
    assert!(refused >= 1, "no round overlapped: the test proves nothing");
}

#[test]
fn a_killed_sweeps_lock_is_taken_over_and_its_folder_completed() {
    let reference = reference("ref-kill");
    let dir = tmp("killed");
    let args = sweep_args(&dir, &[]);
    let mut child = spawn(&args);
    let pid = child.id();
    let rec = dir.join("records.jsonl");
    let t0 = Instant::now();
    while std::fs::read_to_string(&rec).map_or(0, |t| t.lines().count()) < 3 {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "sweep made no records"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the sweep ended before the kill"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL: no clean exit, the holder line stays
    child.wait().unwrap();
    let holder = std::fs::read_to_string(dir.join(".fibernet.lock")).unwrap();
    assert!(holder.starts_with(&format!("pid {pid} on ")), "{holder}");
    assert!(
        keys(&dir).len() < RECORDS,
        "the kill came after the sweep ended"
    );
    // While nobody holds it, merge and summarize read it; the next sweep takes it over.
    let (code, _, err) = run(&args);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains(&format!("is gone (pid {pid} on ")) && err.contains("taking the folder over"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join(".fibernet.lock")).unwrap(),
        ""
    );
    let (code, out) = check(&dir, &["--complete"]);
    assert_eq!(code, 0, "{out}");
    assert_eq!(
        read(&dir.join("summary.json")),
        read(&reference.join("summary.json"))
    );
}

/// Replaces `"key":old` by `"key":new` in a record line (the first occurrence).
fn edit(line: &str, key: &str, old: &str, new: &str) -> String {
    let from = format!("\"{key}\":{old}");
    assert!(line.contains(&from), "{from} in {line}");
    line.replacen(&from, &format!("\"{key}\":{new}"), 1)
}

#[test]
fn check_finds_each_kind_of_bad_line_and_repair_keeps_every_good_one() {
    let reference = reference("ref-check");
    let dir = tmp("check");
    std::fs::create_dir_all(&dir).unwrap();
    for f in ["scene.json", "shard.txt", "records.jsonl"] {
        std::fs::copy(reference.join(f), dir.join(f)).unwrap();
    }
    let good = std::fs::read_to_string(dir.join("records.jsonl")).unwrap();
    let g: Vec<&str> = good.lines().collect();
    // The bad lines, each after a good one, with the line number it gets and the kind the check
    // must name.
    let bad: Vec<(String, &str)> = vec![
        (format!("{}{}", &g[1][..g[1].len() / 2], g[2]), "corrupt"),
        (g[0].to_string(), "duplicate: line 1 holds"),
        (edit(g[3], "p", "0.6", "0.7"), "of another scene: p 0.7"),
        (edit(g[3], "seed", "0", "5"), "of another scene: seed 5"),
        (
            edit(g[4], "method", "\"newton\"", "\"cg\""),
            "of another solver setting: method cg",
        ),
        (
            edit(g[4], "predictor", "true", "false"),
            "of another solver setting: predictor off",
        ),
        (String::new(), "corrupt: an empty line"),
    ];
    let mut text = String::new();
    let mut expect = Vec::new();
    let mut n = 0;
    for (k, l) in g.iter().enumerate() {
        text.push_str(l);
        text.push('\n');
        n += 1;
        if let Some((b, kind)) = bad.get(k) {
            text.push_str(b);
            text.push('\n');
            n += 1;
            expect.push((n, *kind));
        }
    }
    // A torn last line, as a kill mid-write leaves it.
    let torn = &g[5][..40];
    text.push_str(torn);
    expect.push((n + 1, "torn last line"));
    std::fs::write(dir.join("records.jsonl"), &text).unwrap();

    let (code, out) = check(&dir, &[]);
    assert_eq!(code, 1, "{out}");
    for (line, kind) in &expect {
        assert!(
            out.contains(&format!("line {line}: {kind}")),
            "line {line} not reported as {kind}:\n{out}"
        );
    }
    assert_eq!(
        out.matches("\n  line ").count(),
        expect.len(),
        "a good line was reported:\n{out}"
    );
    assert!(out.contains("--repair"), "{out}");
    assert_eq!(
        read(&dir.join("records.jsonl")),
        text.as_bytes(),
        "a check without --repair wrote"
    );

    let (code, out) = check(&dir, &["--repair"]);
    assert_eq!(code, 0, "{out}");
    assert_eq!(
        std::fs::read_to_string(dir.join("records.jsonl")).unwrap(),
        good,
        "the repaired log is not the good lines as they were"
    );
    let mut moved: String = bad.iter().map(|(b, _)| format!("{b}\n")).collect();
    moved.push_str(torn);
    moved.push('\n');
    assert_eq!(
        std::fs::read_to_string(dir.join("rejected.jsonl")).unwrap(),
        moved
    );
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|f| f.contains(".tmp"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
    let (code, out) = check(&dir, &["--complete"]);
    assert_eq!(code, 0, "{out}");
    // The repaired folder resumes to nothing new and the undisturbed summary.
    let (code, _, err) = run(&sweep_args(&dir, &[]));
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.join("records.jsonl")).unwrap(),
        good
    );
    assert_eq!(
        read(&dir.join("summary.json")),
        read(&reference.join("summary.json"))
    );

    // Missing realizations count only with --complete.
    let short: String = g[2..].iter().map(|l| format!("{l}\n")).collect();
    std::fs::write(dir.join("records.jsonl"), short).unwrap();
    assert_eq!(check(&dir, &[]).0, 0);
    let (code, out) = check(&dir, &["--complete"]);
    assert_eq!(code, 1, "{out}");
    assert!(
        out.contains(&format!("2 of {RECORDS} realizations missing")),
        "{out}"
    );
}

#[test]
fn a_record_of_another_shard_is_foreign_and_a_folder_being_written_is_not_merged() {
    use fibernet::ensemble::sweep::lock_folder;
    let whole = reference("ref-shard");
    let dir = tmp("shard0");
    let (code, _, err) = run(&sweep_args(&dir, &["--shard", "0/2", "--no-summary"]));
    assert_eq!(code, 0, "{err}");
    let mine: BTreeSet<String> = keys(&dir).into_iter().collect();
    let whole_text = std::fs::read_to_string(whole.join("records.jsonl")).unwrap();
    let theirs = whole_text
        .lines()
        .zip(keys(&whole))
        .find(|(_, k)| !mine.contains(k))
        .expect("the other shard owns a realization")
        .0;
    let before = std::fs::read_to_string(dir.join("records.jsonl")).unwrap();
    std::fs::write(dir.join("records.jsonl"), format!("{before}{theirs}\n")).unwrap();
    let (code, out) = check(&dir, &[]);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("another shard than the folder's 0/2"), "{out}");
    std::fs::write(dir.join("records.jsonl"), &before).unwrap();

    // A sweep holds the folder (here: this process): merge refuses it, summarize and check say
    // they read a snapshot.
    let held = lock_folder(&dir).unwrap();
    let me = format!("pid {} on ", std::process::id());
    let merged = tmp("merged");
    let (code, _, err) = run(&[
        "merge".into(),
        dir.to_str().unwrap().into(),
        "--out".into(),
        merged.to_str().unwrap().into(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("still being written") && err.contains(&me),
        "{err}"
    );
    assert!(!merged.join("records.jsonl").exists());
    let (code, _, err) = run(&["summarize".into(), dir.to_str().unwrap().into()]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("records written so far") && err.contains(&me),
        "{err}"
    );
    let (code, out) = check(&dir, &[]);
    assert_eq!(code, 0, "{out}");
    assert!(
        out.contains("a sweep is writing it") && out.contains(&me),
        "{out}"
    );
    drop(held);
}
