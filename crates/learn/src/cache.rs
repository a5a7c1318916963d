//! The stages' cache folder: one key file per stage ([`planguard_util::cache`]).

use crate::*;
use planguard_util::cache::{lookup, Lookup};

/// A stage's cache key file.
pub(crate) struct Cache {
    pub(crate) dir: PathBuf,
}

impl Cache {
    pub(crate) fn key_path(&self, stage: &str) -> PathBuf {
        self.dir.join(format!("{stage}.key.json"))
    }
    /// What the cache holds for `stage` against `key`, from one read of its key file
    /// ([`planguard_util::cache::lookup`]). A key file that does not parse is stale (recomputed
    /// with a reason); one that cannot be read is absent.
    pub(crate) fn state(&self, stage: &str, key: &serde_json::Value) -> Lookup<()> {
        match lookup::<()>(&self.key_path(stage), key) {
            Ok(Lookup::Corrupt(_)) => {
                Lookup::Stale("not reusing the cached result: its key file does not parse".into())
            }
            Ok(l) => l,
            Err(_) => Lookup::Absent,
        }
    }
    pub(crate) fn mark(&self, stage: &str, key: &serde_json::Value, complete: bool) -> Result<()> {
        std::fs::create_dir_all(&self.dir).map_err(|e| LearnError::io(&self.dir, e))?;
        let p = self.key_path(stage);
        let text = planguard_util::cache::key_file_bytes(key, complete);
        planguard_util::write_atomic(&p, &text).map_err(|e| LearnError::io(&p, e.into_io()))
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
