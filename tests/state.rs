//! `run --save-state` / `--start-from`: a saved state restarts to the same record, with zero
//! iterations when it was converged; a state from the middle of the protocol resumes it exactly;
//! a state of another network is refused with the key named.

use serde_json::Value;
use std::process::Command;

fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_fibernet"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn tmp(name: &str) -> String {
    std::env::temp_dir()
        .join(format!("fibernet-state-{}-{name}", std::process::id()))
        .to_string_lossy()
        .into_owned()
}

const SCENE: [&str; 8] = ["--r2", "8", "--r1", "4", "--nd", "2", "--backend", "cpu"];

fn with<'a>(extra: &[&'a str]) -> Vec<&'a str> {
    let mut v: Vec<&str> = vec!["run"];
    v.extend(SCENE);
    v.extend(extra);
    v
}

/// The record without the keys that describe the work done rather than the result.
fn result_keys(text: &str) -> Value {
    let mut v: Value = serde_json::from_str(text).unwrap();
    let m = v.as_object_mut().unwrap();
    for k in ["iterations", "substeps", "force_evals", "wall_s"] {
        m.remove(k);
    }
    v
}

#[test]
fn converged_state_restarts_to_the_same_record_with_zero_iterations() {
    for rules in ["paper", "authors-code"] {
        let f = tmp(&format!("final-{rules}"));
        let (c, first, e) = run(&with(&["--rules", rules, "--save-state", &f]));
        assert_eq!(c, 0, "{e}");
        let (c, again, e) = run(&with(&["--rules", rules, "--start-from", &f]));
        assert_eq!(c, 0, "{e}");
        assert_eq!(result_keys(&first), result_keys(&again), "{rules}");
        let v: Value = serde_json::from_str(&again).unwrap();
        assert_eq!(v["iterations"], serde_json::json!([0]), "{rules}");
        let s: Value = serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
        assert_eq!(s["format"], "fibernet-state");
        assert_eq!(s["states"].as_array().unwrap().len(), 1);
        // x = reference + u, node by node.
        let st = &s["states"][0];
        assert_eq!(
            st["u"].as_array().unwrap().len(),
            st["x"].as_array().unwrap().len()
        );
        let _ = std::fs::remove_file(&f);
    }
}

#[test]
fn a_state_from_the_middle_of_the_protocol_resumes_it_exactly() {
    let f = tmp("steps");
    let (c, whole, e) = run(&with(&["--save-state", &f, "--save-steps"]));
    assert_eq!(c, 0, "{e}");
    let mut s: Value = serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
    let states = s["states"].as_array_mut().unwrap();
    assert_eq!(states.len(), 10);
    // Keep the states up to step 6: the protocol resumes at step 6 (converged: 0 iterations)
    // and runs 7..10 exactly as the uninterrupted run did.
    states.truncate(6);
    std::fs::write(&f, s.to_string()).unwrap();
    let (c, resumed, e) = run(&with(&["--start-from", &f]));
    assert_eq!(c, 0, "{e}");
    assert_eq!(result_keys(&whole), result_keys(&resumed));
    let w: Value = serde_json::from_str(&whole).unwrap();
    let r: Value = serde_json::from_str(&resumed).unwrap();
    let wi = w["iterations"].as_array().unwrap();
    let ri = r["iterations"].as_array().unwrap();
    assert_eq!(ri.len(), 5);
    assert_eq!(ri[0], 0);
    assert_eq!(&ri[1..], &wi[6..]);
    // Step control subdivides the resumed steps exactly as it did the uninterrupted ones.
    let (ws, rs) = (
        w["substeps"].as_array().unwrap(),
        r["substeps"].as_array().unwrap(),
    );
    assert_eq!(&rs[1..], &ws[6..]);
    let _ = std::fs::remove_file(&f);
}

#[test]
fn a_state_of_another_network_is_refused_with_the_key_named() {
    let f = tmp("other");
    let (c, _, e) = run(&with(&["--save-state", &f]));
    assert_eq!(c, 0, "{e}");
    let (c, _, e) = run(&with(&["--start-from", &f, "--placement", "3"]));
    assert_eq!(c, 2);
    assert!(e.contains("--start-from") && e.contains("network."), "{e}");
    std::fs::write(&f, r#"{"format": "something else"}"#).unwrap();
    let (c, _, e) = run(&with(&["--start-from", &f]));
    assert_eq!(c, 2);
    assert!(e.contains("format"), "{e}");
    let (c, _, e) = run(&with(&["--save-state", &f, "--count", "2"]));
    assert_eq!(c, 2);
    assert!(e.contains("--count 1"), "{e}");
    let _ = std::fs::remove_file(&f);
}
