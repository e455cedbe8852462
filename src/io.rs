//! The one way fibernet writes a result file: through a temporary file in the same folder,
//! renamed into place, so that a killed run leaves either the old file or the new one, never a
//! torn one. The temporary name carries the process id, so two processes writing the same file
//! (two shards of a sweep, a bench and a replot) cannot rename each other's half-written data.

use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` atomically (see the module doc).
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = temporary(path);
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

/// [`write_atomic`] with the path in the error (for the commands' `anyhow` errors).
pub fn write(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    use anyhow::Context;
    write_atomic(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// `path` with `.tmp<pid>` appended (same folder, so the rename stays on one file system).
fn temporary(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(format!(".tmp{}", std::process::id()));
    PathBuf::from(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("fibernet-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("a.json");
        write_atomic(&f, b"one").unwrap();
        write_atomic(&f, b"two").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"two");
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(left.len(), 1, "only the file itself: {left:?}");
        assert!(write_atomic(&dir.join("missing/a.json"), b"x").is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
