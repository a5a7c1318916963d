//! The shipped assets (robot description, scenarios, tasks, the MCAP mapping of planguard's
//! own state layout), built into the binary, so an
//! installed `planguard` works from any folder: a relative path under `assets/` that does not
//! exist where the command runs is read from the built-in copy. A file that exists always wins
//! (edit a copy written by [`export`]); any other missing path is an error as usual. The
//! third-party arms under `assets/robots/third_party/` (for `robot check --tip`, with their
//! reference poses) are not built in: the simulator cannot use them, and they are read from disk.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

/// Every shipped asset: its path under `assets/` and its text.
pub const FILES: &[(&str, &str)] = &[
    (
        "mcap/planguard.toml",
        include_str!("../../../assets/mcap/planguard.toml"),
    ),
    (
        "robots/fetch.urdf",
        include_str!("../../../assets/robots/fetch.urdf"),
    ),
    (
        "scenarios/heldout/layout.toml",
        include_str!("../../../assets/scenarios/heldout/layout.toml"),
    ),
    (
        "scenarios/heldout/layout_corner_door.toml",
        include_str!("../../../assets/scenarios/heldout/layout_corner_door.toml"),
    ),
    (
        "scenarios/heldout/layout_long_room.toml",
        include_str!("../../../assets/scenarios/heldout/layout_long_room.toml"),
    ),
    (
        "scenarios/heldout/layout_north_door.toml",
        include_str!("../../../assets/scenarios/heldout/layout_north_door.toml"),
    ),
    (
        "scenarios/heldout/layout_south_corner_door.toml",
        include_str!("../../../assets/scenarios/heldout/layout_south_corner_door.toml"),
    ),
    (
        "scenarios/heldout/layout_south_door.toml",
        include_str!("../../../assets/scenarios/heldout/layout_south_door.toml"),
    ),
    (
        "scenarios/heldout/layout_wide_room.toml",
        include_str!("../../../assets/scenarios/heldout/layout_wide_room.toml"),
    ),
    (
        "scenarios/heldout/noise.toml",
        include_str!("../../../assets/scenarios/heldout/noise.toml"),
    ),
    (
        "scenarios/heldout/sizes.toml",
        include_str!("../../../assets/scenarios/heldout/sizes.toml"),
    ),
    (
        "scenarios/random.toml",
        include_str!("../../../assets/scenarios/random.toml"),
    ),
    (
        "scenarios/ser.toml",
        include_str!("../../../assets/scenarios/ser.toml"),
    ),
    (
        "scenarios/three_cubes.toml",
        include_str!("../../../assets/scenarios/three_cubes.toml"),
    ),
    (
        "scenarios/ver.toml",
        include_str!("../../../assets/scenarios/ver.toml"),
    ),
    (
        "tasks/pick_place.toml",
        include_str!("../../../assets/tasks/pick_place.toml"),
    ),
    (
        "tasks/three_cubes.toml",
        include_str!("../../../assets/tasks/three_cubes.toml"),
    ),
    (
        "tasks/two_cubes.toml",
        include_str!("../../../assets/tasks/two_cubes.toml"),
    ),
];

/// The built-in text of `path` when it names a shipped asset by a relative path
/// (`assets/scenarios/ser.toml`, `./assets/...`).
pub fn embedded(path: &Path) -> Option<&'static str> {
    if path.is_absolute() {
        return None;
    }
    let p = path.to_string_lossy().replace('\\', "/");
    let rel = p.trim_start_matches("./").strip_prefix("assets/")?;
    FILES.iter().find(|(r, _)| *r == rel).map(|(_, t)| *t)
}

/// Reads `path`, or its built-in copy when it is a shipped asset's relative path and no such
/// file exists here.
pub fn read_to_string(path: &Path) -> std::io::Result<Cow<'static, str>> {
    match std::fs::read_to_string(path) {
        Ok(t) => Ok(Cow::Owned(t)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            embedded(path).map(Cow::Borrowed).ok_or(e)
        }
        Err(e) => Err(e),
    }
}

/// Writes every shipped asset under `dir` (`dir/robots/fetch.urdf`, ...), for editing. A file
/// that exists with other content is left alone and named in the error; returns the files
/// written (identical ones are counted too).
pub fn export(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for (rel, text) in FILES {
        let p = dir.join(rel);
        match std::fs::read_to_string(&p) {
            Ok(t) if t == *text => {}
            Ok(_) => {
                return Err(std::io::Error::other(format!(
                    "{} exists with other content; not replaced (move it away first)",
                    p.display()
                )))
            }
            Err(_) => {
                if let Some(parent) = p.parent() {
                    std::fs::create_dir_all(parent)?;
                }
                std::fs::write(&p, text)?;
            }
        }
        out.push(p);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_file_under_assets_is_built_in_as_it_is_on_disk() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets");
        let mut on_disk = Vec::new();
        let mut stack = vec![root.clone()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap().flatten() {
                let p = e.path();
                if p.is_dir() {
                    // Third-party robots are for `robot check --tip` and are read from disk.
                    if !p.ends_with("robots/third_party") {
                        stack.push(p);
                    }
                } else {
                    let rel = p
                        .strip_prefix(&root)
                        .unwrap()
                        .to_string_lossy()
                        .replace('\\', "/");
                    on_disk.push((rel, std::fs::read_to_string(&p).unwrap()));
                }
            }
        }
        on_disk.sort();
        let built: Vec<(String, String)> = FILES
            .iter()
            .map(|(r, t)| (r.to_string(), t.to_string()))
            .collect();
        assert_eq!(
            built, on_disk,
            "assets/ and the built-in copies differ: add the file to FILES"
        );
    }

    #[test]
    fn only_relative_asset_paths_fall_back() {
        assert!(embedded(Path::new("assets/scenarios/ser.toml")).is_some());
        assert!(embedded(Path::new("./assets/tasks/pick_place.toml")).is_some());
        assert!(embedded(Path::new("/nowhere/assets/scenarios/ser.toml")).is_none());
        assert!(embedded(Path::new("assets/scenarios/mine.toml")).is_none());
        assert!(read_to_string(Path::new("definitely/not/here.toml")).is_err());
    }
}
