//! Checking a sweep folder (`fibernet check-folder DIR`): every line of `DIR/records.jsonl` must
//! be one record of the folder's own sweep, once. The check reports the lines that are not:
//! corrupt lines (not a JSON record, e.g. two records spliced together by writers that shared
//! the file, or not UTF-8, or empty), duplicates (a realization recorded again: the first line
//! is kept), records of another scene (a point, fixed parameter, rule set or shard that the
//! folder's `scene.json` and `shard.txt` do not pin) or of another solver setting (method,
//! precision, stop rule, presolve, predictor, step control), and a torn last line (bytes after
//! the last newline, as a kill mid-write leaves them). `--complete` also counts the
//! realizations of the base ensemble still missing.
//!
//! `--repair` takes the folder lock, appends the bad lines as they were to `DIR/rejected.jsonl`
//! (synced), then replaces `records.jsonl` by its good lines, byte for byte and in their order,
//! through a synced temporary file renamed into place (and the folder synced), so that a crash
//! leaves the old log or the new one. A crash between the two steps leaves bad lines in both
//! files; the next check moves them aside again.
//!
//! Without `--repair` the check reads a snapshot (the log once, without a lock); while a sweep
//! is writing the folder, bytes after its last newline are its record in flight, not a torn line.

use super::{writer_of, SweepSpec};
use crate::ensemble::{self, job_key, Point, RealizationId, Shard};
use crate::run::record::Record;
use anyhow::{Context, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::{Path, PathBuf};

/// File name of the lines that `check-folder --repair` moved aside.
pub const REJECTED_FILE: &str = "rejected.jsonl";

/// What is wrong with a line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Problem {
    Corrupt,
    Duplicate,
    OtherScene,
    OtherSolver,
    Torn,
}

impl Problem {
    const ALL: [Problem; 5] = [
        Problem::Corrupt,
        Problem::Duplicate,
        Problem::OtherScene,
        Problem::OtherSolver,
        Problem::Torn,
    ];

    fn name(self) -> &'static str {
        match self {
            Problem::Corrupt => "corrupt",
            Problem::Duplicate => "duplicate",
            Problem::OtherScene => "of another scene",
            Problem::OtherSolver => "of another solver setting",
            Problem::Torn => "torn last line",
        }
    }
}

/// One bad line: its number (1-based), what is wrong, and why.
#[derive(Clone, Debug)]
pub struct BadLine {
    pub line: usize,
    pub problem: Problem,
    pub why: String,
}

/// The check of one folder.
#[derive(Debug, Default)]
pub struct FolderCheck {
    /// Complete lines read (the torn tail not counted).
    pub lines: usize,
    /// Good records.
    pub good: usize,
    pub bad: Vec<BadLine>,
    /// Realizations of the base ensemble (of the folder's shard) not recorded, with `--complete`.
    pub missing: Option<(usize, usize)>,
    /// The holder line of a sweep writing the folder while it was read.
    pub writer: Option<String>,
}

impl FolderCheck {
    pub fn count(&self, p: Problem) -> usize {
        self.bad.iter().filter(|b| b.problem == p).count()
    }
}

/// Why a record is not one of `spec`'s scene and shard (None if it is).
fn scene_difference(spec: &SweepSpec, shard: Shard, r: &Record) -> Option<String> {
    let (Some(s), Some(point), Some(id)) = (
        r.scene.as_ref(),
        Point::of_record(r),
        RealizationId::of_record(r),
    ) else {
        return Some("no scene keys (a network-file record)".into());
    };
    let listed = |name: &str, v: f64, list: &[f64]| {
        (!list.contains(&v)).then(|| format!("{name} {v:?} is not among the scene's {name}"))
    };
    let fixed = |name: &str, got: String, want: String| {
        (got != want).then(|| format!("{name} {got}, not the scene's {want}"))
    };
    listed("p", s.p, &spec.p)
        .or_else(|| listed("kappa", s.kappa, &spec.kappa))
        .or_else(|| {
            (!spec.model.contains(&s.model))
                .then(|| format!("model {} is not among the scene's models", s.model))
        })
        .or_else(|| {
            (!spec.nd.contains(&s.nd)).then(|| format!("nd {} is not among the scene's nd", s.nd))
        })
        .or_else(|| {
            (!spec.sizes.contains(&[s.r1, s.r2]))
                .then(|| format!("size {:?}:{:?} is not among the scene's sizes", s.r1, s.r2))
        })
        .or_else(|| fixed("dr", format!("{:?}", s.dr), format!("{:?}", spec.dr)))
        .or_else(|| fixed("rest", format!("{:?}", s.rest), format!("{:?}", spec.rest)))
        .or_else(|| fixed("seed", s.seed.to_string(), spec.seed.to_string()))
        .or_else(|| fixed("steps", r.steps.to_string(), spec.steps.to_string()))
        .or_else(|| fixed("rules", r.rules.to_string(), spec.rules.to_string()))
        .or_else(|| {
            (!shard.owns(&job_key(&point, &id)))
                .then(|| format!("belongs to another shard than the folder's {shard}"))
        })
}

/// Why a record was not made with `spec`'s solver settings (None if it was).
fn solver_difference(spec: &SweepSpec, r: &Record) -> Result<Option<String>> {
    let opts = spec.solve_options()?;
    let differs = |name: &str, got: &str, want: &str| {
        (got != want).then(|| format!("{name} {got}, not the scene's {want}"))
    };
    let on = |b: bool| if b { "on" } else { "off" };
    Ok(differs("method", &r.method, &spec.method)
        .or_else(|| differs("precision", &r.precision, &spec.precision))
        .or_else(|| differs("stop", &r.stop, &opts.stop.describe()))
        .or_else(|| {
            differs(
                "presolve",
                r.presolve.as_deref().unwrap_or("none"),
                spec.presolve.as_deref().unwrap_or("none"),
            )
        })
        .or_else(|| differs("predictor", on(r.predictor), on(opts.predictor)))
        .or_else(|| differs("step control", on(r.step_control), on(opts.step_control)))
        .or_else(|| {
            let rule = |r: Option<u32>| r.map_or("none".into(), |r| r.to_string());
            differs(
                "step rule",
                &rule(r.step_rule_followed()),
                &rule(opts.step_control.then_some(opts.step_rule)),
            )
        }))
}

/// The folder's bytes split into complete lines and the torn tail after the last newline.
fn split_lines(bytes: &[u8]) -> (Vec<&[u8]>, &[u8]) {
    let end = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let mut lines: Vec<&[u8]> = bytes[..end].split(|&b| b == b'\n').collect();
    lines.pop(); // the empty piece after the last newline
    (lines, &bytes[end..])
}

/// Checks the lines of a record log against the folder's scene; returns the check and, for each
/// complete line, whether it is good.
fn check_lines(
    spec: &SweepSpec,
    shard: Shard,
    lines: &[&[u8]],
    tail: &[u8],
    in_flight: bool,
) -> Result<(FolderCheck, Vec<bool>, BTreeSet<String>)> {
    let mut c = FolderCheck {
        lines: lines.len(),
        ..Default::default()
    };
    let mut good = vec![false; lines.len()];
    let mut first: BTreeMap<String, usize> = BTreeMap::new();
    for (i, bytes) in lines.iter().enumerate() {
        let n = i + 1;
        let mut bad = |problem, why: String| {
            c.bad.push(BadLine {
                line: n,
                problem,
                why,
            })
        };
        let Ok(text) = std::str::from_utf8(bytes) else {
            bad(Problem::Corrupt, "not UTF-8".into());
            continue;
        };
        if text.trim().is_empty() {
            bad(Problem::Corrupt, "an empty line".into());
            continue;
        }
        let r = match Record::from_json(text) {
            Ok(r) => r,
            Err(e) => {
                // The line number of serde's message is always 1 here.
                let e = e.to_string().replace(" at line 1 column ", " at column ");
                bad(Problem::Corrupt, format!("not a JSON record: {e}"));
                continue;
            }
        };
        if let Some(why) = scene_difference(spec, shard, &r) {
            bad(Problem::OtherScene, why);
            continue;
        }
        if let Some(why) = solver_difference(spec, &r)? {
            bad(Problem::OtherSolver, why);
            continue;
        }
        let key = ensemble::record_key(&r).expect("scene keys checked");
        if let Some(&k) = first.get(&key) {
            bad(Problem::Duplicate, format!("line {k} holds {key} already"));
            continue;
        }
        first.insert(key, n);
        good[i] = true;
    }
    if !tail.is_empty() && !in_flight {
        c.bad.push(BadLine {
            line: lines.len() + 1,
            problem: Problem::Torn,
            why: format!("{} bytes without a newline", tail.len()),
        });
    }
    c.good = good.iter().filter(|&&g| g).count();
    Ok((c, good, first.into_keys().collect()))
}

/// Realizations of the base ensemble of the folder's shard, and how many of them `done` lacks.
fn missing(spec: &SweepSpec, shard: Shard, done: &BTreeSet<String>) -> (usize, usize) {
    let keys: Vec<String> = spec
        .points()
        .iter()
        .flat_map(|p| spec.base_ids().into_iter().map(move |id| job_key(p, &id)))
        .filter(|k| shard.owns(k))
        .collect();
    let lack = keys.iter().filter(|k| !done.contains(*k)).count();
    (lack, keys.len())
}

/// Writes `bytes` to `path` through a synced temporary file renamed into place, then syncs the
/// folder so that the rename itself is durable.
fn replace_synced(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".tmp{}", std::process::id()));
    let tmp = PathBuf::from(tmp);
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        if let Some(dir) = path.parent() {
            std::fs::File::open(dir)?.sync_all()?;
        }
        Ok(())
    };
    write().with_context(|| format!("rewriting {}", path.display()))
}

/// Checks folder `dir`; with `repair`, moves the bad lines aside (module doc). With `complete`,
/// also counts the missing realizations of the base ensemble.
pub fn check_folder(dir: &Path, repair: bool, complete: bool) -> Result<FolderCheck> {
    let spec = SweepSpec::from_folder(dir)
        .with_context(|| format!("{} is not a sweep folder", dir.display()))?;
    let shard = match std::fs::read_to_string(dir.join("shard.txt")) {
        Ok(s) => Shard::parse(s.trim()).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?,
        Err(_) => Shard::ALL,
    };
    let _lock = if repair {
        Some(super::lock_folder(dir)?)
    } else {
        None
    };
    let writer = if repair { None } else { writer_of(dir)? };
    let path = dir.join(ensemble::RECORDS_FILE);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let (lines, tail) = split_lines(&bytes);
    let (mut c, good, done) = check_lines(&spec, shard, &lines, tail, writer.is_some())?;
    c.writer = writer;
    if complete {
        c.missing = Some(missing(&spec, shard, &done));
    }
    if repair && !c.bad.is_empty() {
        let mut rejected = Vec::new();
        for b in &c.bad {
            let text = lines.get(b.line - 1).copied().unwrap_or(tail);
            rejected.extend_from_slice(text);
            rejected.push(b'\n');
        }
        let rpath = dir.join(REJECTED_FILE);
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&rpath)
            .with_context(|| format!("opening {}", rpath.display()))?;
        f.write_all(&rejected)
            .and_then(|_| f.sync_all())
            .with_context(|| format!("writing {}", rpath.display()))?;
        let mut kept = Vec::with_capacity(bytes.len());
        for (l, ok) in lines.iter().zip(&good) {
            if *ok {
                kept.extend_from_slice(l);
                kept.push(b'\n');
            }
        }
        replace_synced(&path, &kept)?;
    }
    Ok(c)
}

/// `fibernet check-folder`.
#[derive(clap::Args, Debug, Clone)]
pub struct CheckFolderArgs {
    /// Sweep folders (holding scene.json and records.jsonl).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Move the bad lines into DIR/rejected.jsonl and keep the good ones in records.jsonl as
    /// they were (under the folder lock).
    #[arg(long)]
    pub repair: bool,
    /// Also require every realization of the folder's base ensemble (of its shard) to be
    /// recorded.
    #[arg(long)]
    pub complete: bool,
}

/// Runs `fibernet check-folder`; returns whether problems remain (exit code 1).
pub fn cmd_check_folder(a: &CheckFolderArgs) -> Result<bool> {
    let mut problems = false;
    for dir in &a.dirs {
        let c = check_folder(dir, a.repair, a.complete)?;
        let d = dir.display();
        if let Some(w) = &c.writer {
            println!(
                "{d}: a sweep is writing it ({w}); checking the complete lines written so far"
            );
        }
        println!("{d}: {} lines, {} good records", c.lines, c.good);
        for b in &c.bad {
            println!("  line {}: {}: {}", b.line, b.problem.name(), b.why);
        }
        if !c.bad.is_empty() {
            let counts: Vec<String> = Problem::ALL
                .iter()
                .filter(|&&p| c.count(p) > 0)
                .map(|&p| format!("{} {}", c.count(p), p.name()))
                .collect();
            println!("  bad lines: {}", counts.join(", "));
            if a.repair {
                println!(
                    "  moved {} lines into {}; records.jsonl keeps its {} good lines as they were (summaries written before counted the bad ones: `fibernet summarize {d}` rewrites them)",
                    c.bad.len(),
                    dir.join(REJECTED_FILE).display(),
                    c.good
                );
            } else {
                problems = true;
                println!(
                    "  `fibernet check-folder {d} --repair` moves them into {d}/{REJECTED_FILE}"
                );
            }
        }
        if let Some((lack, of)) = c.missing {
            if lack > 0 {
                problems = true;
                println!("  incomplete: {lack} of {of} realizations missing (rerun its sweep to add them)");
            } else {
                println!("  complete: all {of} realizations recorded");
            }
        }
        if c.bad.is_empty() && c.missing.is_none_or(|m| m.0 == 0) {
            println!("  ok");
        }
    }
    Ok(problems)
}
