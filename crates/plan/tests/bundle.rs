//! Plan bundles: round trip, integrity (checksums, partial bundles, versions, feature layout),
//! composition of the 8-step plan (paper section 4.5) and the refusal of unknown kinds.

mod common;
use common::{asset, tiny_detector as detector, tiny_plan as plan};
use std::collections::BTreeMap;
use std::path::PathBuf;

use planguard_nn::Detector;
use planguard_plan::{end_window, Controllers};
use planguard_plan::{FailureAwarePlan, PlanError, PlanProvenance, PLAN_FILE};
use planguard_sim::{ActionKind, FeatureLayout, Scenario, SkillParams, Task, WorldConfig};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("planguard-bundle-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn save_load_round_trip_gives_the_same_verdicts() {
    let p = plan(&ActionKind::ALL);
    let dir = tmp("roundtrip");
    p.save(&dir).unwrap();
    let q = FailureAwarePlan::load(&dir).unwrap();
    assert_eq!(p.manifest().actions, q.manifest().actions);
    assert_eq!(q.manifest().files.len(), 8, "{:?}", q.manifest().files);
    let dim = p.manifest().features.len();
    let states: Vec<Vec<f64>> = (0..30)
        .map(|t| (0..dim).map(|j| ((t * j) as f64 * 0.01).sin()).collect())
        .collect();
    let w = end_window(&states, 6).unwrap();
    for k in ActionKind::ALL {
        let a = p.detector(k).unwrap().check(&w).unwrap();
        let b = q.detector(k).unwrap().check(&w).unwrap();
        assert_eq!(a.probability.to_bits(), b.probability.to_bits());
    }
    // Saving again over a bundle replaces it; the text mentions every action.
    q.save(&dir).unwrap();
    assert!(q.describe().contains("Detector_transport"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn tampered_partial_and_mismatched_bundles_are_clear_errors() {
    let p = plan(&ActionKind::ALL);
    let dir = tmp("tamper");
    p.save(&dir).unwrap();
    let w = dir.join("detectors/pick/weights.safetensors");
    let mut bytes = std::fs::read(&w).unwrap();
    let n = bytes.len();
    bytes[n - 3] ^= 0x55;
    std::fs::write(&w, &bytes).unwrap();
    let e = FailureAwarePlan::load(&dir).unwrap_err();
    assert!(matches!(e, PlanError::Checksum { .. }), "{e}");
    assert!(
        e.to_string().contains("detectors/pick/weights.safetensors"),
        "{e}"
    );

    p.save(&dir).unwrap();
    std::fs::remove_file(dir.join("detectors/place/config.json")).unwrap();
    let e = FailureAwarePlan::load(&dir).unwrap_err();
    assert!(matches!(e, PlanError::Missing { .. }), "{e}");

    p.save(&dir).unwrap();
    let mpath = dir.join(PLAN_FILE);
    let text = std::fs::read_to_string(&mpath).unwrap();
    std::fs::write(&mpath, text.replace("\"version\": 1", "\"version\": 99")).unwrap();
    let e = FailureAwarePlan::load(&dir).unwrap_err().to_string();
    assert!(e.contains("99") && e.contains("plan.json"), "{e}");

    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["features"][0] = serde_json::json!("not_a_feature");
    // As a bundle written before plan.json carried its own checksum (an edit is refused
    // otherwise, before anything else is checked).
    v.as_object_mut().unwrap().remove("checksum");
    std::fs::write(&mpath, serde_json::to_string(&v).unwrap()).unwrap();
    let e = FailureAwarePlan::load(&dir).unwrap_err();
    assert!(matches!(e, PlanError::FeatureLayout { .. }), "{e}");
    assert!(e.to_string().contains("not_a_feature"), "{e}");

    std::fs::write(&mpath, "{ truncated").unwrap();
    let e = FailureAwarePlan::load(&dir).unwrap_err().to_string();
    assert!(e.contains("plan.json") && e.contains("JSON"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();

    let e = FailureAwarePlan::load(tmp("nothing"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("plan.json"), "{e}");
}

#[test]
fn save_refuses_to_replace_a_folder_that_is_not_a_plan() {
    let dir = tmp("notaplan");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("precious.txt"), "keep me").unwrap();
    let e = plan(&ActionKind::ALL).save(&dir).unwrap_err().to_string();
    assert!(e.contains("not a plan bundle"), "{e}");
    assert!(dir.join("precious.txt").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn compose_reuses_per_kind_detectors_for_the_eight_step_task() {
    let p = plan(&ActionKind::ALL);
    let s = Scenario::load(asset("scenarios/ser.toml")).unwrap();
    let t8 = Task::load_for(asset("tasks/two_cubes.toml"), &s).unwrap();
    let p8 = p.compose(&t8, "plan4").unwrap();
    assert_eq!(p8.manifest().actions.len(), 8);
    let moves: Vec<_> = p8
        .manifest()
        .actions
        .iter()
        .filter(|a| a.kind == ActionKind::Move)
        .map(|a| a.detector.clone())
        .collect();
    assert!(moves.len() >= 2 && moves.iter().all(|d| d == "detectors/move"));
    assert_eq!(
        p8.manifest().provenance.composed_from.as_deref(),
        Some("plan4")
    );
    let dir = tmp("compose");
    p8.save(&dir).unwrap();
    assert_eq!(
        FailureAwarePlan::load(&dir)
            .unwrap()
            .manifest()
            .actions
            .len(),
        8
    );
    std::fs::remove_dir_all(&dir).unwrap();

    // A plan without a place detector cannot serve a task with a place.
    let op = WorldConfig::default().object_perception;
    let dim = FeatureLayout::new(op).len();
    let dets: BTreeMap<_, _> = [ActionKind::Move, ActionKind::Pick]
        .iter()
        .map(|k| (*k, detector(*k, dim, 0)))
        .collect();
    let e = FailureAwarePlan::new(
        t8,
        dets,
        Controllers::Scripted(SkillParams::default()),
        op,
        PlanProvenance::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("transport") && e.contains("move, pick"), "{e}");
}

#[test]
fn detectors_of_the_wrong_width_are_refused() {
    let op = WorldConfig::default().object_perception;
    let dim = FeatureLayout::new(op).len();
    let s = Scenario::load(asset("scenarios/ser.toml")).unwrap();
    let t = Task::load_for(asset("tasks/pick_place.toml"), &s).unwrap();
    let dets: BTreeMap<_, _> = ActionKind::ALL
        .iter()
        .map(|k| (*k, detector(*k, dim + 1, 0)))
        .collect();
    let e = FailureAwarePlan::new(
        t,
        dets,
        Controllers::Scripted(SkillParams::default()),
        op,
        PlanProvenance::default(),
    )
    .unwrap_err();
    assert!(matches!(e, PlanError::FeatureLayout { .. }), "{e}");
}

#[test]
fn detector_view_is_recorded_and_a_mismatch_is_refused() {
    use planguard_nn::{load_detector, save_detector, InputView};
    let op = WorldConfig::default().object_perception;
    let layout = FeatureLayout::new(op);
    let dim = layout.len();
    let (lx, ly) = (
        layout.index("loc_x").unwrap(),
        layout.index("loc_y").unwrap(),
    );
    let view = InputView::relative(vec![lx, ly], vec![]);
    let s = Scenario::load(asset("scenarios/ser.toml")).unwrap();
    let t = Task::load_for(asset("tasks/pick_place.toml"), &s).unwrap();
    let dets = |v: &InputView| -> BTreeMap<ActionKind, Detector> {
        ActionKind::ALL
            .iter()
            .enumerate()
            .map(|(i, k)| {
                (
                    *k,
                    detector(*k, dim, i as u64).with_view(v.clone()).unwrap(),
                )
            })
            .collect()
    };
    let prov = PlanProvenance {
        tool_version: "test".into(),
        ..Default::default()
    };
    let ctl = Controllers::Scripted(SkillParams::default());
    let p = FailureAwarePlan::new(t.clone(), dets(&view), ctl.clone(), op, prov.clone()).unwrap();
    assert_eq!(
        p.manifest().detector_view.relative_to_window_end,
        vec!["loc_x".to_string(), "loc_y".to_string()]
    );
    assert!(p
        .describe()
        .contains("relative to the window's end: loc_x, loc_y"));
    let dir = tmp("view");
    p.save(&dir).unwrap();
    let q = FailureAwarePlan::load(&dir).unwrap();
    assert_eq!(q.detector(ActionKind::Move).unwrap().view(), &view);
    assert_eq!(q.manifest().detector_view, p.manifest().detector_view);

    // Detectors with different views cannot form one plan.
    let mut mixed = dets(&view);
    mixed.insert(ActionKind::Pick, detector(ActionKind::Pick, dim, 9));
    let e = FailureAwarePlan::new(t, mixed, ctl, op, prov).unwrap_err();
    assert!(matches!(e, PlanError::FeatureLayout { .. }), "{e}");

    // A detector folder swapped for one with another view (checksums updated, as a careless
    // copy would) is refused with the folder named.
    let ddir = dir.join("detectors/pick");
    let raw = load_detector(&ddir)
        .unwrap()
        .with_view(InputView::identity())
        .unwrap();
    save_detector(&raw, &ddir).unwrap();
    let mpath = dir.join(PLAN_FILE);
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(&mpath).unwrap()).unwrap();
    for f in ["config.json", "weights.safetensors"] {
        let bytes = std::fs::read(ddir.join(f)).unwrap();
        m["files"][format!("detectors/pick/{f}")] =
            serde_json::Value::String(planguard_plan::fnv1a64(&bytes));
    }
    // ... and plan.json's own checksum resealed.
    let mut sealed: planguard_plan::PlanManifest = serde_json::from_value(m).unwrap();
    sealed.checksum = Some(planguard_plan::manifest_checksum(&sealed).unwrap());
    std::fs::write(&mpath, serde_json::to_vec_pretty(&sealed).unwrap()).unwrap();
    let e = FailureAwarePlan::load(&dir).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, PlanError::FeatureLayout { .. }), "{msg}");
    assert!(msg.contains("detectors/pick"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 16: `plan show` printed a threshold edited in plan.json, but `run` used the detector
/// folder's own copy.
#[test]
fn regression_an_edited_threshold_in_plan_json_was_shown_but_not_used() {
    let p = plan(&ActionKind::ALL);
    let dir = tmp("thresholds");
    p.save(&dir).unwrap();
    let dim = p.manifest().features.len();
    let states: Vec<Vec<f64>> = (0..30)
        .map(|t| (0..dim).map(|j| ((t * j) as f64 * 0.01).cos()).collect())
        .collect();
    let w = end_window(&states, 6).unwrap();
    // Set through the bundle: used by the detector, written to plan.json, loaded back.
    let mut q = FailureAwarePlan::load(&dir).unwrap();
    q.set_threshold(ActionKind::Pick, 1.0).unwrap();
    assert!(
        !q.detector(ActionKind::Pick)
            .unwrap()
            .check(&w)
            .unwrap()
            .success
    );
    q.save(&dir).unwrap();
    let r = FailureAwarePlan::load(&dir).unwrap();
    assert_eq!(r.manifest().thresholds["pick"], 1.0);
    assert_eq!(r.detector(ActionKind::Pick).unwrap().threshold, 1.0);
    assert!(
        !r.detector(ActionKind::Pick)
            .unwrap()
            .check(&w)
            .unwrap()
            .success
    );
    assert_eq!(r.detector(ActionKind::Move).unwrap().threshold, 0.5);
    for bad in [1.5, -0.1, f64::NAN] {
        let e = q
            .set_threshold(ActionKind::Move, bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("probability"), "{e}");
    }

    // Edited by hand: refused, naming plan.json and the way to change a threshold.
    let mpath = dir.join(PLAN_FILE);
    let text = std::fs::read_to_string(&mpath).unwrap();
    std::fs::write(&mpath, text.replace("\"pick\": 1.0", "\"pick\": 0.0")).unwrap();
    let e = FailureAwarePlan::load(&dir).unwrap_err();
    assert!(matches!(e, PlanError::ManifestEdited { .. }), "{e}");
    assert!(e.to_string().contains("plan thresholds"), "{e}");

    // A bundle without the manifest checksum (older ones): the threshold is used as stored.
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v.as_object_mut().unwrap().remove("checksum");
    v["thresholds"]["pick"] = serde_json::json!(0.0);
    std::fs::write(&mpath, serde_json::to_string(&v).unwrap()).unwrap();
    let old = FailureAwarePlan::load(&dir).unwrap();
    assert!(
        old.detector(ActionKind::Pick)
            .unwrap()
            .check(&w)
            .unwrap()
            .success
    );

    // Unknown keys, unknown kinds, thresholds outside [0, 1] and missing ones are errors.
    type Edit = fn(&mut serde_json::Value);
    let edits: [(&str, Edit); 5] = [
        ("thresold", |v| v["thresold"] = serde_json::json!({})),
        ("pik", |v| v["thresholds"]["pik"] = serde_json::json!(0.5)),
        ("1.5", |v| v["thresholds"]["move"] = serde_json::json!(1.5)),
        ("none for `place`", |v| {
            v["thresholds"].as_object_mut().unwrap().remove("place");
        }),
        ("detectr", |v| {
            v["actions"][0]["detectr"] = serde_json::json!("x")
        }),
    ];
    for (needle, edit) in edits {
        let mut e = v.clone();
        edit(&mut e);
        std::fs::write(&mpath, serde_json::to_string(&e).unwrap()).unwrap();
        let err = FailureAwarePlan::load(&dir).unwrap_err().to_string();
        assert!(
            err.contains(needle) && err.contains("plan.json"),
            "{needle}: {err}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Issue 16: a save killed half-way left `.NAME.tmp-PID` (and `.NAME.old-PID`) folders beside
/// the bundle for good; the next save removes those whose process is gone.
#[test]
fn regression_a_save_killed_half_way_left_hidden_folders() {
    let p = plan(&ActionKind::ALL);
    let root = tmp("stale-save");
    let dir = root.join("plan4");
    // A pid far above any Linux pid_max: no such process.
    for stale in [".plan4.tmp-4000000000", ".plan4.old-4000000001"] {
        std::fs::create_dir_all(root.join(stale)).unwrap();
    }
    // Another bundle's, and a name that only looks alike, are not touched.
    std::fs::create_dir_all(root.join(".other.tmp-4000000000")).unwrap();
    std::fs::create_dir_all(root.join(".plan4.tmp-notapid")).unwrap();
    p.save(&dir).unwrap();
    let mut left: Vec<String> = std::fs::read_dir(&root)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(
        left,
        [".other.tmp-4000000000", ".plan4.tmp-notapid", "plan4"]
    );
    FailureAwarePlan::load(&dir).unwrap();
    std::fs::remove_dir_all(&root).unwrap();
}
