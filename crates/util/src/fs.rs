//! Atomic file writes: a hidden temp file next to the target, flushed to disk, then renamed
//! over it, so a reader (or a run resumed after a crash or a full disk) never sees half a file.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{Result, UtilError};

/// The temp file used while writing `path`: hidden, in the same folder (so the rename is
/// atomic), and tagged with the process id so two processes never share one
/// (`out/.results.json.tmp.4242`).
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp.{}", std::process::id()))
}

/// Whether a file name is one of [`temp_path`]'s (left behind by a killed writer).
pub fn is_temp_name(name: &str) -> bool {
    name.starts_with('.') && name.contains(".tmp.")
}

/// Writes `bytes` to `path` whole or not at all: through [`temp_path`], `fsync`ed, then
/// renamed over `path`. The temp file is removed if any step fails; the error names `path`.
/// The parent folder must exist.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = temp_path(path);
    let io = |action: &'static str| {
        move |source| UtilError::Io {
            action,
            path: path.to_path_buf(),
            source,
        }
    };
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io("writing"))?;
        f.write_all(bytes).map_err(io("writing"))?;
        f.sync_all().map_err(io("writing"))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(io("renaming into place"))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Removes the temp files a killed writer left in `dir` (not recursive; a missing folder has
/// none).
pub fn remove_stale_temps(dir: &Path) -> Result<()> {
    let io = |action: &'static str, path: &Path| {
        let path = path.to_path_buf();
        move |source| UtilError::Io {
            action,
            path,
            source,
        }
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io("listing", dir)(e)),
    };
    for entry in entries {
        let entry = entry.map_err(io("listing", dir))?;
        if is_temp_name(&entry.file_name().to_string_lossy()) {
            let p = entry.path();
            std::fs::remove_file(&p).map_err(io("removing", &p))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pg-util-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn writes_whole_files_and_leaves_no_temp() {
        let dir = scratch("write");
        let target = dir.join("x.json");
        write_atomic(&target, b"one").unwrap();
        write_atomic(&target, b"two").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_failed_write_names_the_target_and_leaves_nothing() {
        let dir = scratch("fail");
        // The target is a folder: the rename fails after the temp file was written.
        let target = dir.join("sub");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("keep"), b"k").unwrap();
        let e = write_atomic(&target, b"x").unwrap_err();
        assert_eq!(e.path(), target.as_path());
        assert!(e.to_string().starts_with("renaming into place"), "{e}");
        let names: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(names.len(), 1, "only the folder is left");
        // A missing parent fails at the first step.
        let e = write_atomic(&dir.join("no/such/file"), b"x").unwrap_err();
        assert!(e.to_string().starts_with("writing"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn stale_temps_are_recognised_and_removed() {
        let dir = scratch("stale");
        let t = temp_path(&dir.join("data.parquet"));
        assert!(is_temp_name(&t.file_name().unwrap().to_string_lossy()));
        assert!(!is_temp_name("data.parquet") && !is_temp_name(".hidden"));
        std::fs::write(&t, b"half").unwrap();
        std::fs::write(dir.join("data.parquet"), b"whole").unwrap();
        remove_stale_temps(&dir).unwrap();
        let left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left, vec![std::ffi::OsString::from("data.parquet")]);
        remove_stale_temps(&dir.join("missing")).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
