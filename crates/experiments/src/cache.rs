//! The cache under the output folder: JSON files keyed by the settings they were made from.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::error::{ExperimentError, Result};

/// The revision of the reproduction pipeline's code, part of every cache key beside the crate
/// version. Bump it whenever a change to planguard's code changes what a cached stage would
/// compute (the simulator, the collectors, learning, the executor, the rows' protocol), so an
/// output folder made by older code is recomputed instead of silently reused.
///
/// History: 1 = session 1's pipeline (keys without a code version); 2 = code version in the
/// keys, maps of typical failures in the rows, the feature-group ablation; 3 = the main rows
/// also keep probability traces (the report's fallback when the monitoring row has no failed
/// or no completed execution); 4 = the online row's probability traces draw every online check;
/// 5 = the failed trace is the failed execution with the most checks; 6 = an action ended by an
/// online alarm is a segment of its probability trace; 7 = the "Ours+" rows of Table 1 (beyond
/// the paper); 8 = D_M's transport perturbation 0.7 (was 0.45), arm controllers fit the
/// majority's phases and leave odd demos out; 9 = SeR and VeR draw harsher grip physics
/// (slippery pads, heavier cubes, a weaker grip: the learned plan now fails by physics about as
/// often as the paper's), and a failed demonstration is redone (`demo_redos`); 10 = the failed
/// demo attempts are kept (labelled failure) and learned from, D_M is collected in the
/// randomised world, the pre-training's failed ends are categories of their own and the
/// fine-tuning gives failed ends half the negatives' loss, the best held-out step is kept,
/// held-out scenes and learning ablations; 11 = the learned controllers go round walls as
/// well as tables (via-points) and re-approach a goal they ended beside, the completion rows;
/// 12 = a base action started near its goal docks, a route that cannot fit its time at twice
/// the demos' speed may go about three times as fast, the south-corner-door layout; 13 = the
/// learned base turns towards a reference that turns in place instead of tracking the point
/// ahead of it (`ControllersConfig::turn_in_place_yaw`); 14 = the learned controllers servo
/// their grip to the demos' holding effort (`ControllersConfig::grip_feedback`); 15 = a base
/// action may settle or re-approach for 9 s after its route, not 5 (`settle_timeout`).
pub const PIPELINE_REVISION: u32 = 15;

/// The version of recovery's behaviour, in the keys of the rows that recover only (so a change
/// to recovery reruns those rows, not the whole pipeline). History: absent = session 3's first
/// recovery of transports and places (a plan without object perception could not find a lost
/// cube); 2 = the head camera is read outside the plan's state during recovery; 3 = a base
/// action started near its goal docks, each re-grasp squeezes harder than the last, a
/// re-attempted pick aims at the cube where the camera sees it, a cube not seen at rest is
/// searched for, a cube in the hand is never taken for one at rest (session 8); 4 = learned
/// controllers that servo their grip squeeze harder on a re-grasp too (the servo scales its
/// aim instead of reading a force scaled after it as a stronger finger; session 19).
pub const RECOVERY_REVISION: u32 = 4;

/// The code version that every cache key holds: `{"crate_version": .., "pipeline_revision": ..}`.
pub(crate) fn code_version() -> serde_json::Value {
    serde_json::json!({
        "crate_version": env!("CARGO_PKG_VERSION"),
        "pipeline_revision": PIPELINE_REVISION,
    })
}

/// Reads the cached value at `path` if it was made with `key` ([`planguard_util::cache`]). A
/// missing file or another key gives `None` (recompute); a file that does not parse is a
/// [`ExperimentError::CorruptCache`] naming it (never silently recomputed: the user may want to
/// look at it).
pub(crate) fn load<T: DeserializeOwned>(path: &Path, key: &serde_json::Value) -> Result<Option<T>> {
    use planguard_util::cache::{lookup, Lookup};
    match lookup::<T>(path, key).map_err(|e| {
        let (action, path, source) = e.into_parts();
        ExperimentError::Io {
            action,
            path,
            source,
        }
    })? {
        Lookup::Hit(v) => Ok(Some(v)),
        Lookup::Absent | Lookup::Unfinished | Lookup::Stale(_) => Ok(None),
        Lookup::Corrupt(problem) => Err(ExperimentError::CorruptCache {
            path: path.to_path_buf(),
            problem,
        }),
    }
}

/// Writes `value` with its `key` to `path` atomically (temp file + rename).
pub(crate) fn store<T: Serialize>(path: &Path, key: &serde_json::Value, value: &T) -> Result<()> {
    let bytes =
        planguard_util::cache::entry_bytes(key, value).map_err(|e| ExperimentError::Stage {
            stage: format!("serialising {}", path.display()),
            message: e.to_string(),
        })?;
    write_atomic(path, &bytes)
}

/// Writes through a temporary sibling and a rename, creating the parent folder; the temporary
/// file is removed if either fails.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(parent) = path.parent() {
        mkdir(parent)?;
    }
    planguard_util::write_atomic(path, bytes).map_err(|e| {
        let (action, path, source) = e.into_parts();
        ExperimentError::Io {
            action,
            path,
            source,
        }
    })
}

/// Creates a folder and its parents.
pub(crate) fn mkdir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| ExperimentError::Io {
        action: "creating folder",
        path: dir.to_path_buf(),
        source,
    })
}

/// A dataset folder with a key file beside it (`<dir>.key.json`): when the key differs (the
/// settings changed), the folder is removed so the collector starts afresh; when it matches,
/// the collector resumes (it skips the episodes already there).
pub(crate) fn keyed_dir(dir: &Path, key: &serde_json::Value) -> Result<PathBuf> {
    let key_path = key_file(dir);
    let same = load::<()>(&key_path, key)?.is_some();
    if !same {
        if dir.exists() {
            std::fs::remove_dir_all(dir).map_err(|source| ExperimentError::Io {
                action: "removing stale cache folder",
                path: dir.to_path_buf(),
                source,
            })?;
        }
        store(&key_path, key, &())?;
    }
    Ok(dir.to_path_buf())
}

/// `<dir>.key.json`.
pub(crate) fn key_file(dir: &Path) -> PathBuf {
    let mut s = dir.as_os_str().to_owned();
    s.push(".key.json");
    PathBuf::from(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("planguard-exp-cache-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_value_is_reused_only_with_its_key() {
        let d = tmp("key");
        let p = d.join("row.json");
        let k1 = serde_json::json!({"runs": 50});
        let k2 = serde_json::json!({"runs": 10});
        assert_eq!(load::<u32>(&p, &k1).unwrap(), None);
        store(&p, &k1, &7u32).unwrap();
        assert_eq!(load::<u32>(&p, &k1).unwrap(), Some(7));
        assert_eq!(
            load::<u32>(&p, &k2).unwrap(),
            None,
            "another key recomputes"
        );
        std::fs::write(&p, "{\"key\": ").unwrap();
        let e = load::<u32>(&p, &k1).unwrap_err().to_string();
        assert!(e.contains("row.json") && e.contains("corrupt"), "{e}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_dataset_folder_made_with_other_settings_is_removed() {
        let d = tmp("dir");
        let ds = d.join("random");
        let k1 = serde_json::json!({"episodes": 3});
        keyed_dir(&ds, &k1).unwrap();
        std::fs::create_dir_all(&ds).unwrap();
        std::fs::write(ds.join("episode"), "x").unwrap();
        keyed_dir(&ds, &k1).unwrap();
        assert!(
            ds.join("episode").exists(),
            "same settings: resumed, not removed"
        );
        keyed_dir(&ds, &serde_json::json!({"episodes": 4})).unwrap();
        assert!(!ds.exists(), "other settings: removed");
        std::fs::remove_dir_all(&d).ok();
    }
}
