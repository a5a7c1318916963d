//! Atomic file writes: write a hidden temp file next to the target, then rename it over.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{DataError, Result};

/// The temp file used while writing `path`: hidden, in the same folder (so rename is atomic),
/// and tagged with the process id so two processes never share one.
pub(crate) fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp.{}", std::process::id()))
}

/// Whether a file name is one of our temp files (left behind by a crash).
pub(crate) fn is_temp_name(name: &str) -> bool {
    name.starts_with('.') && name.contains(".tmp.")
}

/// Creates the parent folder of `path`.
pub(crate) fn ensure_parent(path: &Path) -> Result<()> {
    if let Some(parent) = path.parent() {
        if !parent.as_os_str().is_empty() {
            std::fs::create_dir_all(parent).map_err(|e| DataError::io(parent, e))?;
        }
    }
    Ok(())
}

/// Writes `path` through `fill`, which gets an open temp file; renames into place only if `fill`
/// succeeded, so readers never see a half-written file.
pub(crate) fn write_with<F>(path: &Path, fill: F) -> Result<()>
where
    F: FnOnce(File, &Path) -> Result<()>,
{
    ensure_parent(path)?;
    let tmp = temp_path(path);
    let file = File::create(&tmp).map_err(|e| DataError::io(&tmp, e))?;
    if let Err(e) = fill(file, &tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        DataError::io(path, e)
    })
}

/// Writes `bytes` to `path` atomically.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_with(path, |mut f, tmp| {
        f.write_all(bytes).map_err(|e| DataError::io(tmp, e))?;
        f.sync_all().map_err(|e| DataError::io(tmp, e))
    })
}

/// Removes temp files left by an interrupted writer in `dir` (not recursive).
pub(crate) fn remove_stale_temps(dir: &Path) -> Result<()> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(DataError::io(dir, e)),
    };
    for entry in entries {
        let entry = entry.map_err(|e| DataError::io(dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if is_temp_name(&name) {
            let p = entry.path();
            std::fs::remove_file(&p).map_err(|e| DataError::io(&p, e))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_fill_leaves_nothing_behind() {
        let dir = std::env::temp_dir().join(format!("pg-fsutil-{}", std::process::id()));
        let target = dir.join("x.bin");
        let r = write_with(&target, |_f, _| {
            Err(DataError::InvalidArgument("boom".into()))
        });
        assert!(r.is_err());
        assert!(!target.exists());
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
        write_atomic(&target, b"ok").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"ok");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
