//! Atomic file writes: write a hidden temp file next to the target, then rename it over.

use std::fs::File;
use std::path::Path;

use crate::error::{DataError, Result};

pub(crate) use planguard_util::{is_temp_name, temp_path};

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

/// Writes `bytes` to `path` atomically ([`planguard_util::write_atomic`]), creating the
/// parent folder.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    ensure_parent(path)?;
    Ok(planguard_util::write_atomic(path, bytes)?)
}

/// A folder `out` built whole in a hidden sibling ([`temp_path`] of `tag`, for example
/// `.runs.merge.tmp.4242`) and renamed into place by its `commit`; dropped uncommitted, it
/// leaves nothing.
pub(crate) fn staged_dir(out: &Path, tag: &str) -> Result<planguard_util::StagedDir> {
    let staging = temp_path(&out.with_file_name(tag));
    let old = out.with_file_name(format!(".{tag}.old.{}", std::process::id()));
    Ok(planguard_util::StagedDir::new(out, staging, old)?)
}

/// Removes temp files left by an interrupted writer in `dir` (not recursive).
pub(crate) fn remove_stale_temps(dir: &Path) -> Result<()> {
    Ok(planguard_util::remove_stale_temps(dir)?)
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
