//! One writer per sweep folder. A sweep (and a merge into a folder) holds an advisory lock on
//! `DIR/.fibernet.lock` for its whole life (`flock` through `File::try_lock`), with the holder's
//! pid, host and start time written into the file. A second writer is refused with an error that
//! names the holder and what to do, instead of splicing its records into the first one's. The
//! operating system releases the lock when its holder dies, so the lock of a killed run is taken
//! over by the next one, with a notice naming the holder that is gone. Refusing was chosen over
//! sharing the folder: two writers on one folder would need a claim protocol for realizations,
//! and the Slurm array already splits a sweep into shard folders that `fibernet merge` joins.
//!
//! Readers (`merge`'s inputs, `summarize`, `check-folder` without `--repair`) take no lock: they
//! read the record log once, up to its last complete line, which is a consistent snapshot since
//! every record is appended whole with one write. [`writer_of`] tells them whether a writer is
//! still at work (merge refuses such an input; the others say they read a snapshot).

use anyhow::{bail, Context, Result};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

/// File name of the lock inside a sweep folder.
pub const LOCK_FILE: &str = ".fibernet.lock";

/// The held lock of a folder; released (and its holder line cleared) when dropped.
pub struct FolderLock {
    file: File,
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        // A clean exit leaves no holder behind; the lock itself goes with the file handle.
        let _ = self.file.set_len(0);
    }
}

fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "an unknown host".into())
}

/// The holder line of a lock file (empty when none was written).
fn holder_of(file: &mut File) -> String {
    let mut text = String::new();
    let _ = file.seek(SeekFrom::Start(0));
    let _ = file.read_to_string(&mut text);
    text.trim().to_string()
}

/// The holder line of a lock held by someone else. The holder writes its line just after taking
/// the lock, so an empty file is read again for a moment before it counts as unknown.
fn busy_holder(file: &mut File) -> String {
    for _ in 0..20 {
        let h = holder_of(file);
        if !h.is_empty() {
            return h;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    "holder unknown".into()
}

/// Whether a writer holds the lock of folder `dir`: its holder line if so. A folder without a
/// lock file has none. The test takes the lock shared for an instant, so a sweep starting in
/// that instant is refused as if the folder were busy (rerunning it resumes).
pub fn writer_of(dir: &Path) -> Result<Option<String>> {
    let path = dir.join(LOCK_FILE);
    let mut file = match File::open(&path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("opening the lock {}", path.display())),
    };
    match file.try_lock_shared() {
        Ok(()) => Ok(None),
        Err(TryLockError::WouldBlock) => Ok(Some(busy_holder(&mut file))),
        Err(TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("testing the lock {}", path.display()))
        }
    }
}

/// Takes the lock of folder `dir` (which must exist), or says who holds it.
pub fn lock_folder(dir: &Path) -> Result<FolderLock> {
    let path = dir.join(LOCK_FILE);
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .with_context(|| format!("opening the lock {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => bail!(
            "{} is being written by another fibernet ({}): wait for it to finish, or use another --out folder; when it is done, rerunning the same command resumes the folder",
            dir.display(),
            busy_holder(&mut file)
        ),
        Err(TryLockError::Error(e)) => {
            return Err(e).with_context(|| format!("locking {}", path.display()))
        }
    }
    // Read under the lock: a line left there is that of a holder that died without clearing it.
    let holder = holder_of(&mut file);
    if !holder.is_empty() {
        eprintln!(
            "fibernet: {}: the writer that held it is gone ({holder}); taking the folder over",
            dir.display()
        );
    }
    let started = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let line = format!(
        "pid {} on {}, started at unix time {started}\n",
        std::process::id(),
        host()
    );
    file.set_len(0)
        .and_then(|_| file.seek(SeekFrom::Start(0)))
        .and_then(|_| file.write_all(line.as_bytes()))
        .and_then(|_| file.sync_data())
        .with_context(|| format!("writing the lock {}", path.display()))?;
    Ok(FolderLock { file })
}
