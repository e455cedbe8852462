//! Ensembles of realizations: realization ids and their seeds, sweep points, sharding, and the
//! append-only record log that makes a sweep resumable.
//!
//! A realization is `(point, inner, placement, annulus)`. The three indices go straight into the
//! [`Scene`] (`inner`, `placement`, `annulus`), whose random streams are keyed by
//! `(master seed, purpose, index)` (`rng.rs`): a realization is reproducible alone, whatever the
//! thread count, shard or order in which it runs.
//!
//! Records live in `DIR/records.jsonl`, one JSON object per line. A line is written whole with one
//! `write_all` on a file opened for appending, then flushed and synced; a run killed mid-write can
//! leave at most one torn last line, which [`RecordLog::open`] cuts off before appending again.

pub mod sweep;
pub mod summary;
pub mod paired;

use crate::model::rng::mix64;
use crate::model::scene::Scene;
use crate::run::record::Record;
use std::collections::BTreeSet;
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// File name of the record log inside a sweep folder.
pub(crate) const RECORDS_FILE: &str = "records.jsonl";

/// One sweep point: everything but the realization indices.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Point {
    pub p: f64,
    pub kappa: f64,
    pub model: u32,
    pub nd: usize,
    pub r1: f64,
    pub r2: f64,
}

impl Point {
    /// A total order: model, size, kappa, p, N_d (numerically).
    pub(crate) fn cmp_key(&self, o: &Point) -> std::cmp::Ordering {
        self.model
            .cmp(&o.model)
            .then(self.r2.total_cmp(&o.r2))
            .then(self.r1.total_cmp(&o.r1))
            .then(self.kappa.total_cmp(&o.kappa))
            .then(self.p.total_cmp(&o.p))
            .then(self.nd.cmp(&o.nd))
    }

    /// The exact identity of the point as text (floats in shortest round-trip form).
    pub fn key(&self) -> String {
        format!(
            "p={:?},kappa={:?},model={},nd={},r1={:?},r2={:?}",
            self.p, self.kappa, self.model, self.nd, self.r1, self.r2
        )
    }

    /// The point of a record, read from its scene (None for a network-file record).
    pub(crate) fn of_record(r: &Record) -> Option<Point> {
        let s = r.scene.as_ref()?;
        Some(Point {
            p: s.p,
            kappa: s.kappa,
            model: s.model,
            nd: s.nd,
            r1: s.r1,
            r2: s.r2,
        })
    }
}

/// Which network and dipole draws a realization uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct RealizationId {
    pub inner: u64,
    pub placement: u64,
    pub annulus: u64,
}

impl RealizationId {
    /// The realization's id as read from a record's scene (None for a network-file record).
    pub(crate) fn of_record(r: &Record) -> Option<RealizationId> {
        let s = r.scene.as_ref()?;
        Some(RealizationId {
            inner: s.inner,
            placement: s.placement,
            annulus: s.annulus,
        })
    }

    /// The scene of this realization at `point`, from a template holding the fixed parameters
    /// (dr, rest, steps, master seed).
    ///
    /// # Errors
    /// If the point's model number is not 1, 2 or 3.
    pub fn scene(&self, point: &Point, template: &Scene) -> crate::error::Result<Scene> {
        Ok(Scene {
            r2: point.r2,
            r1: point.r1,
            p: point.p,
            kappa: point.kappa,
            model: crate::model::scene::Model::from_number(point.model)?,
            nd: point.nd,
            inner: self.inner,
            placement: self.placement,
            annulus: self.annulus,
            ..template.clone()
        })
    }
}

/// The realizations of a grid `inner x placements x annuli`, placements `from..to` only:
/// inner-major, then placement, then annulus. `grid(n_i, 0, n_p, n_a)` is the base ensemble of
/// a point; adaptive sampling extends it one placement at a time (`grid(n_i, k, k + 1, n_a)`).
pub fn grid(inner: u64, from: u64, to: u64, annuli: u64) -> Vec<RealizationId> {
    let mut v = Vec::new();
    for i in 0..inner {
        for pl in from..to {
            for a in 0..annuli {
                v.push(RealizationId {
                    inner: i,
                    placement: pl,
                    annulus: a,
                });
            }
        }
    }
    v
}

/// The identity of one realization as text: point and indices. Two records with the same key
/// describe the same computation.
pub(crate) fn job_key(point: &Point, id: &RealizationId) -> String {
    format!(
        "{},inner={},placement={},annulus={}",
        point.key(),
        id.inner,
        id.placement,
        id.annulus
    )
}

/// The key of a record (None if it has no scene, e.g. a network-file record).
pub(crate) fn record_key(v: &Record) -> Option<String> {
    Some(job_key(
        &Point::of_record(v)?,
        &RealizationId::of_record(v)?,
    ))
}

/// A deterministic slice `index/count` of an ensemble (`--shard 0/4` .. `3/4`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Shard {
    /// The whole ensemble.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parses `i/n` with `0 <= i < n`.
    pub fn parse(s: &str) -> Result<Shard, String> {
        let bad = || format!("invalid --shard {s:?}: expected I/N with 0 <= I < N, e.g. 0/4");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: u64 = i.trim().parse().map_err(|_| bad())?;
        let count: u64 = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// Whether the realization with this key belongs to the shard. The assignment hashes the
    /// key (FNV-1a, then a 64-bit mixer), so it depends on nothing but the realization.
    pub(crate) fn owns(&self, key: &str) -> bool {
        if self.count == 1 {
            return true;
        }
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in key.bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        mix64(h) % self.count == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Errors of the record log.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}: not a JSON record: {reason}")]
    Parse {
        path: PathBuf,
        line: usize,
        reason: String,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> LogError + '_ {
    move |source| LogError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Reads every complete record line of a log into a [`Record`] (a torn last line, with no
/// newline, is ignored).
pub fn read_records(path: &Path) -> Result<Vec<Record>, LogError> {
    Ok(read_record_lines(path)?.into_iter().map(|x| x.1).collect())
}

/// As [`read_records`], with each record's line as written.
pub(crate) fn read_record_lines(path: &Path) -> Result<Vec<(String, Record)>, LogError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io_err(path)(e)),
    };
    parse_lines(path, &text)
}

fn parse_lines(path: &Path, text: &str) -> Result<Vec<(String, Record)>, LogError> {
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    let mut out = Vec::new();
    for (i, line) in complete.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v = Record::from_json(line).map_err(|e| LogError::Parse {
            path: path.to_path_buf(),
            line: i + 1,
            reason: e.to_string(),
        })?;
        out.push((line.to_string(), v));
    }
    Ok(out)
}

/// An append-only record log shared by the worker threads.
pub struct RecordLog {
    path: PathBuf,
    file: Mutex<File>,
}

impl RecordLog {
    /// Opens (creating) `path` for appending; cuts a torn last line off first. Returns the log and
    /// the records already in it. The file is opened in append mode (O_APPEND), so every line
    /// goes to the end of the file as it is when written: a second writer on the same file adds
    /// its lines after the first's instead of overwriting them.
    pub fn open(path: &Path) -> Result<(RecordLog, Vec<Record>), LogError> {
        let mut file = OpenOptions::new()
            .read(true)
            .append(true)
            .create(true)
            .open(path)
            .map_err(io_err(path))?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(io_err(path))?;
        let keep = match bytes.iter().rposition(|&b| b == b'\n') {
            Some(i) => i + 1,
            None => 0,
        };
        if keep < bytes.len() {
            file.set_len(keep as u64).map_err(io_err(path))?;
            file.sync_data().map_err(io_err(path))?;
        }
        file.seek(SeekFrom::End(0)).map_err(io_err(path))?;
        let text = String::from_utf8_lossy(&bytes[..keep]);
        let records = parse_lines(path, &text)?.into_iter().map(|x| x.1).collect();
        Ok((
            RecordLog {
                path: path.to_path_buf(),
                file: Mutex::new(file),
            },
            records,
        ))
    }

    /// Appends one record line: the whole line in one write, then flush and sync.
    pub fn append(&self, json_line: &str) -> Result<(), LogError> {
        let mut buf = String::with_capacity(json_line.len() + 1);
        buf.push_str(json_line.trim_end());
        buf.push('\n');
        let mut f = self.file.lock().unwrap_or_else(|e| e.into_inner());
        f.write_all(buf.as_bytes()).map_err(io_err(&self.path))?;
        f.flush().map_err(io_err(&self.path))?;
        f.sync_data().map_err(io_err(&self.path))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The keys of a set of records (records without scene keys are skipped).
pub(crate) fn done_keys(records: &[Record]) -> BTreeSet<String> {
    records.iter().filter_map(record_key).collect()
}
