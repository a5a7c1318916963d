//! Atomic file writes: a hidden temp file next to the target, flushed to disk, then renamed
//! over it, so a reader (or a run resumed after a crash or a full disk) never sees half a file.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{Result, UtilError};

/// An OS error while doing `action` on `path`, as the error of this crate.
fn io(action: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> UtilError {
    let path = path.to_path_buf();
    move |source| UtilError::Io {
        action,
        path,
        source,
    }
}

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
    let io = |action| io(action, path);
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

/// A folder built whole or not at all: written at a hidden `staging` sibling, then put in
/// `dir`'s place by [`StagedDir::commit`]. Dropped before `commit` (a write failed, an early
/// return), it removes the staging folder and leaves `dir` as it was, so a reader never sees
/// half a bundle or half a dataset.
///
/// The caller names the staging folder (and the `old` one an existing `dir` is moved to while
/// it is swapped) so that each kind of folder keeps its own recognisable names for cleaning
/// up after a killed run.
#[derive(Debug)]
pub struct StagedDir {
    dir: PathBuf,
    staging: PathBuf,
    old: PathBuf,
    committed: bool,
}

impl StagedDir {
    /// Starts a staged `dir`: a `staging` folder a killed run left is removed first. The
    /// staging folder is not created (a writer that creates its own folder can be given it).
    pub fn new(dir: &Path, staging: PathBuf, old: PathBuf) -> Result<Self> {
        if staging.exists() {
            std::fs::remove_dir_all(&staging).map_err(io("removing a left-over", &staging))?;
        }
        Ok(StagedDir {
            dir: dir.to_path_buf(),
            staging,
            old,
            committed: false,
        })
    }

    /// The folder to write into.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// Puts the staging folder in `dir`'s place. An empty `dir` is removed first; any other
    /// is moved to `old`, replaced, then removed (moved back if the replacing rename fails).
    /// On failure the staging folder is removed and the error names `dir` (or `old`).
    pub fn commit(mut self) -> Result<()> {
        let empty = std::fs::read_dir(&self.dir).map(|mut d| d.next().is_none());
        match empty {
            Err(_) => std::fs::rename(&self.staging, &self.dir)
                .map_err(io("renaming into place", &self.dir))?,
            Ok(true) => {
                std::fs::remove_dir(&self.dir).map_err(io("replacing", &self.dir))?;
                std::fs::rename(&self.staging, &self.dir)
                    .map_err(io("renaming into place", &self.dir))?
            }
            Ok(false) => {
                if self.old.exists() {
                    std::fs::remove_dir_all(&self.old)
                        .map_err(io("removing a left-over", &self.old))?;
                }
                std::fs::rename(&self.dir, &self.old).map_err(io("replacing", &self.dir))?;
                if let Err(e) = std::fs::rename(&self.staging, &self.dir) {
                    let _ = std::fs::rename(&self.old, &self.dir);
                    return Err(io("renaming into place", &self.dir)(e));
                }
                self.committed = true;
                std::fs::remove_dir_all(&self.old)
                    .map_err(io("removing the replaced", &self.old))?;
            }
        }
        self.committed = true;
        Ok(())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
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

    #[test]
    fn a_staged_dir_replaces_whole_or_not_at_all() {
        let root = scratch("staged");
        let dir = root.join("bundle");
        let (staging, old) = (root.join(".bundle.tmp"), root.join(".bundle.old"));
        // A new folder.
        let s = StagedDir::new(&dir, staging.clone(), old.clone()).unwrap();
        std::fs::create_dir(s.path()).unwrap();
        std::fs::write(s.path().join("a"), b"1").unwrap();
        s.commit().unwrap();
        assert_eq!(std::fs::read(dir.join("a")).unwrap(), b"1");
        // A failed write (dropped before commit) leaves the old folder and no staging.
        let s = StagedDir::new(&dir, staging.clone(), old.clone()).unwrap();
        std::fs::create_dir(s.path()).unwrap();
        std::fs::write(s.path().join("a"), b"half").unwrap();
        drop(s);
        assert_eq!(std::fs::read(dir.join("a")).unwrap(), b"1");
        // A replacement, over a left-over staging folder of a killed run.
        std::fs::create_dir(&staging).unwrap();
        std::fs::write(staging.join("stale"), b"x").unwrap();
        let s = StagedDir::new(&dir, staging.clone(), old.clone()).unwrap();
        assert!(!staging.exists());
        std::fs::create_dir(s.path()).unwrap();
        std::fs::write(s.path().join("b"), b"2").unwrap();
        s.commit().unwrap();
        assert!(!dir.join("a").exists() && dir.join("b").exists());
        let left: Vec<_> = std::fs::read_dir(&root)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left, vec![std::ffi::OsString::from("bundle")]);
        // An empty folder is replaced; a staging folder never written fails naming `dir`.
        std::fs::remove_dir_all(&dir).unwrap();
        std::fs::create_dir(&dir).unwrap();
        let s = StagedDir::new(&dir, staging.clone(), old.clone()).unwrap();
        std::fs::create_dir(s.path()).unwrap();
        s.commit().unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        let e = StagedDir::new(&dir, staging, old)
            .unwrap()
            .commit()
            .unwrap_err();
        assert_eq!(e.path(), dir.as_path());
        std::fs::remove_dir_all(&root).unwrap();
    }
}
