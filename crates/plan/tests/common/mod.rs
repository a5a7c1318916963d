//! Shared by the plan crate's integration tests: the repository's assets and the default
//! world (Fetch, SeR, the pick-and-place task).

// Each test binary compiles its own copy and uses only part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use planguard_sim::{RobotModel, Scenario, Task};

/// A file under the repository's `assets/`.
pub fn asset(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets")
        .join(p)
}

/// The robot, SeR and the pick-and-place task from `assets/`.
pub fn world() -> (RobotModel, Scenario, Task) {
    let robot = RobotModel::load(asset("robots/fetch.urdf")).unwrap();
    let s = Scenario::load(asset("scenarios/ser.toml")).unwrap();
    let t = Task::load_for(asset("tasks/pick_place.toml"), &s).unwrap();
    (robot, s, t)
}
