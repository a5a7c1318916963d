//! Shared by the plan crate's integration tests: the repository's assets and the default
//! world (Fetch, SeR, the pick-and-place task).

// Each test binary compiles its own copy and uses only part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use std::collections::BTreeMap;

use candle_core::DType;
use planguard_nn::{init_params, DetectModel, DetectModelConfig, Detector, Normalizer, Rng};
use planguard_plan::Controllers;
use planguard_plan::{FailureAwarePlan, PlanProvenance};
use planguard_sim::{
    ActionKind, FeatureLayout, RobotModel, Scenario, SkillParams, Task, WorldConfig,
};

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

/// A random-weight Detector of `kind` (window 6, a one-layer transformer of width 8): cheap,
/// and its verdicts vary with the window.
pub fn tiny_detector(kind: ActionKind, dim: usize, seed: u64) -> Detector {
    let cfg = DetectModelConfig {
        input_dim: dim,
        window_len: 6,
        d_model: 8,
        heads: 2,
        layers: 1,
        ff_dim: 16,
        num_classes: 2,
    };
    let m = DetectModel::new(cfg, DType::F32).unwrap();
    let p = init_params(&m.specs(), DType::F32, &mut Rng::new(seed)).unwrap();
    Detector::new(kind.label(), m, p, Normalizer::identity(dim), 0.5).unwrap()
}

/// A plan of the pick-and-place task with scripted controllers and a tiny Detector per kind.
pub fn tiny_plan(kinds: &[ActionKind]) -> FailureAwarePlan {
    tiny_plan_with(kinds, WorldConfig::default().object_perception)
}

/// [`tiny_plan`] whose detectors read the state with object perception `op`.
pub fn tiny_plan_with(kinds: &[ActionKind], op: bool) -> FailureAwarePlan {
    let dim = FeatureLayout::new(op).len();
    let s = Scenario::load(asset("scenarios/ser.toml")).unwrap();
    let t = Task::load_for(asset("tasks/pick_place.toml"), &s).unwrap();
    let dets: BTreeMap<_, _> = kinds
        .iter()
        .enumerate()
        .map(|(i, k)| (*k, tiny_detector(*k, dim, i as u64)))
        .collect();
    FailureAwarePlan::new(
        t,
        dets,
        Controllers::Scripted(SkillParams::default()),
        op,
        PlanProvenance {
            tool_version: "test".into(),
            ..Default::default()
        },
    )
    .unwrap()
}
