//! The stages' cache folder: one key file per stage ([`planguard_util::cache`]).

use crate::*;

/// A stage's cache key file.
pub(crate) struct Cache {
    pub(crate) dir: PathBuf,
}

/// A stage's cache against the key of this run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum KeyState {
    /// Nothing cached.
    Absent,
    /// Cached with this key, finished: reuse it.
    Complete,
    /// Started with this key and interrupted: resume it.
    Incomplete,
    /// Cached from other inputs or settings (the reason names what differs): recompute.
    Stale(String),
}

impl Cache {
    pub(crate) fn key_path(&self, stage: &str) -> PathBuf {
        self.dir.join(format!("{stage}.key.json"))
    }
    /// What the cache holds for `stage` against `key`, from one read of its key file
    /// ([`planguard_util::cache`]).
    pub(crate) fn state(&self, stage: &str, key: &serde_json::Value) -> KeyState {
        use planguard_util::cache::{lookup, Lookup};
        match lookup::<()>(&self.key_path(stage), key) {
            Ok(Lookup::Hit(())) => KeyState::Complete,
            Ok(Lookup::Unfinished) => KeyState::Incomplete,
            Ok(Lookup::Stale(reason)) => KeyState::Stale(reason),
            Ok(Lookup::Corrupt(_)) => {
                KeyState::Stale("not reusing the cached result: its key file does not parse".into())
            }
            Ok(Lookup::Absent) | Err(_) => KeyState::Absent,
        }
    }
    pub(crate) fn mark(&self, stage: &str, key: &serde_json::Value, complete: bool) -> Result<()> {
        std::fs::create_dir_all(&self.dir).map_err(|e| PlanError::io(&self.dir, e))?;
        let p = self.key_path(stage);
        let text = planguard_util::cache::key_file_bytes(key, complete);
        planguard_util::write_atomic(&p, &text).map_err(|e| PlanError::io(&p, e.into_io()))
    }
}

pub(crate) fn json<T: Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).expect("plain data serialises")
}

pub(crate) fn canon(p: &Path) -> String {
    std::fs::canonicalize(p)
        .unwrap_or_else(|_| p.to_path_buf())
        .display()
        .to_string()
}
