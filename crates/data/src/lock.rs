//! One writer per folder: a lock file naming its holder, taken over when the holder is gone.
//!
//! Two `collect` runs into one folder interleaved their episodes and left a dataset whose
//! metadata disagreed with its files. A [`FolderLock`] is held by every command that writes a
//! folder (datasets, learning caches, reproduction folders): a second writer is refused with a
//! message naming the holder, and a lock left by a process that no longer runs (killed) is
//! taken over.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};

/// The lock file's name inside the locked folder.
pub const LOCK_FILE: &str = ".planguard.lock";

/// Who holds a lock (the lock file's content).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LockHolder {
    /// The holder's process id.
    pub pid: u32,
    /// Its command line.
    pub command: String,
    /// When it took the lock (seconds since the Unix epoch).
    pub started: u64,
    /// Unique per acquisition, so a lock is only ever released by the one who took it.
    pub token: String,
}

impl std::fmt::Display for LockHolder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        write!(
            f,
            "process {} (`{}`), started {} s ago",
            self.pid,
            self.command,
            now.saturating_sub(self.started)
        )
    }
}

/// An exclusive lock on a folder, released when dropped.
#[derive(Debug)]
pub struct FolderLock {
    path: PathBuf,
    token: String,
}

impl FolderLock {
    /// Takes the lock of `dir` (which must exist). Refused with [`DataError::Locked`] while
    /// another live process (or another writer in this one) holds it; a lock whose holder no
    /// longer runs is taken over.
    pub fn acquire(dir: &Path) -> Result<FolderLock> {
        let path = dir.join(LOCK_FILE);
        let since_epoch = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        let me = LockHolder {
            pid: std::process::id(),
            command: std::env::args().collect::<Vec<_>>().join(" "),
            started: since_epoch.as_secs(),
            token: format!("{}-{}", std::process::id(), since_epoch.as_nanos()),
        };
        let text = serde_json::to_vec(&me).expect("plain data");
        for _ in 0..3 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut f) => {
                    f.write_all(&text)
                        .and_then(|_| f.sync_all())
                        .map_err(|e| DataError::io(&path, e))?;
                    return Ok(FolderLock {
                        path,
                        token: me.token,
                    });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    match read_holder(&path) {
                        // Being written this instant by its taker: treat as held.
                        None if recently_made(&path) => {
                            return Err(DataError::Locked {
                                path: dir.to_path_buf(),
                                holder: "another process (its lock file is being written)".into(),
                            })
                        }
                        Some(h) if is_running(h.pid) => {
                            return Err(DataError::Locked {
                                path: dir.to_path_buf(),
                                holder: h.to_string(),
                            })
                        }
                        // A dead holder's (or an unreadable, old) lock: take it over. Removing
                        // it can race with another taker; `create_new` decides who wins.
                        _ => {
                            let _ = std::fs::remove_file(&path);
                        }
                    }
                }
                Err(e) => return Err(DataError::io(&path, e)),
            }
        }
        Err(DataError::Locked {
            path: dir.to_path_buf(),
            holder: "another process (it took the lock over at the same time)".into(),
        })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        if read_holder(&self.path).is_some_and(|h| h.token == self.token) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

fn read_holder(path: &Path) -> Option<LockHolder> {
    serde_json::from_slice(&std::fs::read(path).ok()?).ok()
}

/// A lock file younger than a few seconds may still be being written by its taker.
fn recently_made(path: &Path) -> bool {
    std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.elapsed().ok())
        .is_some_and(|age| age.as_secs() < 5)
}

/// Whether process `pid` runs (Linux: `/proc/PID`; elsewhere every process counts as running,
/// so a stale lock there must be removed by hand, as the error says). This process counts as
/// running.
pub fn is_running(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    if cfg!(target_os = "linux") {
        Path::new("/proc").join(pid.to_string()).exists()
    } else {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pg-lock-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_second_writer_is_refused_naming_the_holder_and_the_lock_goes_with_the_first() {
        let d = dir("second");
        let a = FolderLock::acquire(&d).unwrap();
        let e = FolderLock::acquire(&d).unwrap_err().to_string();
        assert!(
            e.contains(&std::process::id().to_string()) && e.contains("is being written by"),
            "{e}"
        );
        drop(a);
        assert!(!d.join(LOCK_FILE).exists());
        let _b = FolderLock::acquire(&d).unwrap();
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_lock_left_by_a_dead_process_is_taken_over() {
        let d = dir("stale");
        // A pid far above any Linux pid_max: no such process.
        let dead = LockHolder {
            pid: 4_000_000_000,
            command: "planguard collect (killed)".into(),
            started: 0,
            token: "old".into(),
        };
        std::fs::write(d.join(LOCK_FILE), serde_json::to_vec(&dead).unwrap()).unwrap();
        let l = FolderLock::acquire(&d).unwrap();
        let now = read_holder(l.path()).unwrap();
        assert_eq!(now.pid, std::process::id());
        drop(l);
        assert!(!d.join(LOCK_FILE).exists());
        std::fs::remove_dir_all(&d).ok();
    }
}
