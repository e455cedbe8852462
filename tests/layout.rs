//! The source layout: the folders of `src/` are declared in `lib.rs` in the order of the data
//! flow, and each uses only the ones declared before it (no cycle, nothing downstream imported
//! upstream); `main.rs` only parses and dispatches; a file over 600 lines says why in its module
//! doc (a paragraph starting "Length:").

use std::path::{Path, PathBuf};

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The top-level modules of `lib.rs`, in declaration order.
fn declared() -> Vec<String> {
    std::fs::read_to_string(src().join("lib.rs"))
        .unwrap()
        .lines()
        .filter_map(|l| l.strip_prefix("pub mod "))
        .map(|l| l.trim_end_matches(';').to_string())
        .collect()
}

/// The top-level modules that `text` names as `crate::X`, outside its `#[cfg(test)]` part.
fn uses(text: &str) -> Vec<String> {
    let code = text.split("#[cfg(test)]").next().unwrap();
    let mut out = Vec::new();
    for (i, _) in code.match_indices("crate::") {
        let rest = &code[i + "crate::".len()..];
        let name: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if !name.is_empty() && !out.contains(&name) {
            out.push(name);
        }
    }
    out
}

#[test]
fn every_folder_uses_only_the_ones_declared_before_it() {
    let order = declared();
    for m in [
        "model", "solve", "run", "gpu", "analysis", "ensemble", "report", "tools",
    ] {
        assert!(order.iter().any(|d| d == m), "lib.rs declares {m}");
    }
    let rank = |m: &str| order.iter().position(|d| d == m);
    let mut violations = Vec::new();
    for (k, m) in order.iter().enumerate() {
        let mut files = Vec::new();
        let dir = src().join(m);
        if dir.is_dir() {
            rust_files(&dir, &mut files);
        } else {
            files.push(src().join(format!("{m}.rs")));
        }
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            for u in uses(&text) {
                if rank(&u).is_some_and(|r| r > k) {
                    violations.push(format!("{} uses crate::{u}", f.display()));
                }
            }
        }
    }
    assert!(violations.is_empty(), "upstream imports: {violations:#?}");
}

#[test]
fn main_only_parses_and_dispatches() {
    let main = std::fs::read_to_string(src().join("main.rs")).unwrap();
    let n = main.lines().count();
    assert!(n <= 100, "main.rs has {n} lines");
}

#[test]
fn a_long_file_says_why() {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let mut unexplained = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        let n = text.lines().count();
        let doc: Vec<&str> = text.lines().take_while(|l| l.starts_with("//!")).collect();
        if n > 600 && !doc.iter().any(|l| l.starts_with("//! Length:")) {
            unexplained.push(format!("{} ({n} lines)", f.display()));
        }
    }
    assert!(
        unexplained.is_empty(),
        "files over 600 lines without a `//! Length:` paragraph: {unexplained:#?}"
    );
}
