//! The keyed cache that every reusable stage shares: a result is reused only when the key it
//! was computed from (its settings and inputs, as JSON) is the key of this run.
//!
//! One file per cached result, in one of two forms:
//! - an *entry* holds the result itself: `{"key": .., "value": ..}` (a table row, Figure 3);
//! - a *key file* sits beside a result stored elsewhere (a model folder) and says whether it
//!   was finished: `{"key": .., "complete": ..}`. A stage marks it unfinished before it starts,
//!   so a run stopped mid-way is resumed or recomputed, never reused.
//!
//! [`lookup`] reads either form. Writing goes through [`crate::write_atomic`]; the bytes come
//! from [`entry_bytes`] and [`key_file_bytes`], so each crate maps errors into its own enum.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::{Result, UtilError};

/// What a cache file holds against the key of this run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Lookup<T> {
    /// No file: compute.
    Absent,
    /// Made with this key and finished: reuse it.
    Hit(T),
    /// Started with this key and not finished (a stopped run): resume or recompute.
    Unfinished,
    /// Made with another key: recompute. The reason names what differs
    /// (`not reusing the cached result: inputs.seed changed`).
    Stale(String),
    /// The file does not parse (what is wrong with it).
    Corrupt(String),
}

/// The stored form of both kinds of file (fields absent from a form are left out).
#[derive(Serialize, Deserialize)]
struct Stored<T> {
    key: serde_json::Value,
    #[serde(skip_serializing_if = "Option::is_none")]
    complete: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    value: Option<T>,
}

/// Reads the cache file at `path` against `key`. `T` is the entry's value; use `()` for a key
/// file, which has none. Only an I/O failure other than a missing file is an error.
pub fn lookup<T: DeserializeOwned>(path: &Path, key: &serde_json::Value) -> Result<Lookup<T>> {
    let text = match std::fs::read(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Lookup::Absent),
        Err(source) => {
            return Err(UtilError::Io {
                action: "reading",
                path: path.to_path_buf(),
                source,
            })
        }
    };
    // The key first: a large entry made with another key is not parsed whole.
    let head: Stored<serde::de::IgnoredAny> = match serde_json::from_slice(&text) {
        Ok(h) => h,
        Err(e) => return Ok(Lookup::Corrupt(e.to_string())),
    };
    if head.key != *key {
        return Ok(Lookup::Stale(stale_reason(&head.key, key)));
    }
    if head.complete == Some(false) {
        return Ok(Lookup::Unfinished);
    }
    if head.value.is_none() {
        // A key file: its result is stored elsewhere.
        return match serde_json::from_value::<T>(serde_json::Value::Null) {
            Ok(v) => Ok(Lookup::Hit(v)),
            Err(_) => Ok(Lookup::Corrupt("it holds a key but no value".into())),
        };
    }
    match serde_json::from_slice::<Stored<T>>(&text) {
        Ok(Stored { value: Some(v), .. }) => Ok(Lookup::Hit(v)),
        Ok(_) => Ok(Lookup::Corrupt("it holds a key but no value".into())),
        Err(e) => Ok(Lookup::Corrupt(e.to_string())),
    }
}

/// The bytes of an entry: `value` stored with the `key` it was computed from.
pub fn entry_bytes<T: Serialize>(
    key: &serde_json::Value,
    value: &T,
) -> serde_json::Result<Vec<u8>> {
    serde_json::to_vec_pretty(&Stored {
        key: key.clone(),
        complete: None,
        value: Some(value),
    })
}

/// The bytes of a key file: `key`, and whether the result it keys is finished.
pub fn key_file_bytes(key: &serde_json::Value, complete: bool) -> Vec<u8> {
    serde_json::to_vec_pretty(&Stored::<()> {
        key: key.clone(),
        complete: Some(complete),
        value: None,
    })
    .expect("JSON values serialise")
}

/// Why a cached result made with `old` is not reused for `new`: the first four paths at which
/// the keys differ (`inputs.random_content, settings.epochs changed`), and how many more.
pub fn stale_reason(old: &serde_json::Value, new: &serde_json::Value) -> String {
    let mut diffs = Vec::new();
    key_diff(old, new, "", &mut diffs);
    let n = diffs.len();
    diffs.truncate(4);
    format!(
        "not reusing the cached result: {} changed{}",
        diffs.join(", "),
        if n > 4 {
            format!(" (and {} more)", n - 4)
        } else {
            String::new()
        }
    )
}

/// The paths (`inputs.random_content`) at which two keys differ, depth first.
fn key_diff(old: &serde_json::Value, new: &serde_json::Value, at: &str, out: &mut Vec<String>) {
    match (old, new) {
        (serde_json::Value::Object(a), serde_json::Value::Object(b)) => {
            let names: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
            for n in names {
                let path = if at.is_empty() {
                    n.clone()
                } else {
                    format!("{at}.{n}")
                };
                match (a.get(n), b.get(n)) {
                    (Some(x), Some(y)) => key_diff(x, y, &path, out),
                    _ => out.push(path),
                }
            }
        }
        (a, b) if a != b => out.push(if at.is_empty() {
            "the key".into()
        } else {
            at.into()
        }),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("pg-util-cache-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn an_entry_is_reused_only_with_its_key() {
        let d = tmp("entry");
        let p = d.join("row.json");
        let key = json!({"settings": {"seed": 1, "runs": 5}});
        assert_eq!(lookup::<u32>(&p, &key).unwrap(), Lookup::Absent);
        crate::write_atomic(&p, &entry_bytes(&key, &7u32).unwrap()).unwrap();
        assert_eq!(lookup::<u32>(&p, &key).unwrap(), Lookup::Hit(7));
        let other = json!({"settings": {"seed": 2, "runs": 5, "maps": true}});
        assert_eq!(
            lookup::<u32>(&p, &other).unwrap(),
            Lookup::Stale(
                "not reusing the cached result: settings.maps, settings.seed changed".into()
            )
        );
        std::fs::write(&p, b"{\"key\": ").unwrap();
        assert!(matches!(
            lookup::<u32>(&p, &key).unwrap(),
            Lookup::Corrupt(_)
        ));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_key_file_says_whether_its_result_was_finished() {
        let d = tmp("key");
        let p = d.join("model.key.json");
        let key = json!({"inputs": "x"});
        crate::write_atomic(&p, &key_file_bytes(&key, false)).unwrap();
        assert_eq!(lookup::<()>(&p, &key).unwrap(), Lookup::Unfinished);
        crate::write_atomic(&p, &key_file_bytes(&key, true)).unwrap();
        assert_eq!(lookup::<()>(&p, &key).unwrap(), Lookup::Hit(()));
        // The stored forms are the ones older planguard wrote, so their caches stay valid.
        assert_eq!(
            String::from_utf8(key_file_bytes(&key, true)).unwrap(),
            "{\n  \"key\": {\n    \"inputs\": \"x\"\n  },\n  \"complete\": true\n}"
        );
        assert_eq!(
            String::from_utf8(entry_bytes(&key, &1u8).unwrap()).unwrap(),
            "{\n  \"key\": {\n    \"inputs\": \"x\"\n  },\n  \"value\": 1\n}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_long_difference_is_cut_to_four_paths() {
        let old = json!({"a": 1, "b": 1, "c": 1, "d": 1, "e": 1, "f": 1});
        let new = json!({"a": 2, "b": 2, "c": 2, "d": 2, "e": 2, "f": 2});
        assert_eq!(
            stale_reason(&old, &new),
            "not reusing the cached result: a, b, c, d changed (and 2 more)"
        );
        assert_eq!(
            stale_reason(&json!(1), &json!(2)),
            "not reusing the cached result: the key changed"
        );
    }
}
