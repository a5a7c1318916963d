//! The learning pipeline end to end on tiny data and tiny models: it writes a loadable plan,
//! reports every stage, and a rerun reuses the cached stages with the same detectors.

mod common;
use common::asset;

use planguard_plan::bundle::FailureAwarePlan;
use planguard_plan::collect::{collect, CollectConfig};
use planguard_plan::learn::{
    learn, ActionModelSettings, ControllerChoice, DetectModelSettings, DetectorView,
    FineTuneSettings, LearnConfig, LearnEvent,
};
use planguard_plan::teleop::{record_demos, DemoConfig};
use planguard_sim::{ActionKind, RobotModel, Scenario, Task};

#[test]
fn tiny_pipeline_writes_a_plan_and_resumes_from_the_cache() {
    let root = std::env::temp_dir().join(format!("planguard-learn-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let robot = RobotModel::load(asset("robots/fetch.urdf")).unwrap();
    let s = Scenario::load(asset("scenarios/ser.toml")).unwrap();
    let t = Task::load_for(asset("tasks/pick_place.toml"), &s).unwrap();
    let random = root.join("random");
    let demos = root.join("demos");
    collect(
        &robot,
        &s,
        &t,
        &random,
        &CollectConfig {
            episodes: 8,
            seed: 1,
            ..Default::default()
        },
        &|_, _| {},
    )
    .unwrap();
    // The random executions double as "demos" with visible labels; plus real teleop demos.
    record_demos(
        &robot,
        &s,
        &t,
        &demos,
        &DemoConfig {
            count: 2,
            seed: 2,
            ..Default::default()
        },
        &|_, _| {},
    )
    .unwrap();
    let out = root.join("plan4");
    let mut cfg = LearnConfig::new(&random, &demos, t.clone(), &out, robot.clone());
    cfg.action = ActionModelSettings {
        hidden: 16,
        window: 20,
        stride: 10,
        epochs: 3,
        ..Default::default()
    };
    cfg.detect = DetectModelSettings {
        window: 8,
        d_model: 8,
        heads: 2,
        layers: 1,
        ff: 16,
        iterations: 4,
        meta_batch: 1,
        shots: 2,
        queries: 2,
        val_tasks: 2,
        val_every: 2,
        ..Default::default()
    };
    cfg.fine_tune = FineTuneSettings {
        steps: 2,
        crops: 1,
        ..Default::default()
    };
    cfg.controllers = ControllerChoice::Scripted;
    // --alpha: the monitors' thresholds from their held-out healthy windows.
    cfg.fine_tune.alpha = Some(0.2);
    let mut stages = Vec::new();
    let r = learn(&cfg, &mut |e| {
        if let LearnEvent::Done { stage, .. } = e {
            stages.push(*stage)
        }
    });
    let r = r.unwrap();
    assert_eq!(
        stages,
        [
            "action-model",
            "segment",
            "controllers",
            "detect-model",
            "detectors",
            "monitors",
            "bundle"
        ]
    );
    let seg = r.segmentation.expect("teleop demos carry truth labels");
    assert!((0.0..=1.0).contains(&seg.frame_accuracy));
    let plan = FailureAwarePlan::load(&out).unwrap();
    for k in ActionKind::ALL {
        assert!(plan.detector(k).is_some(), "{k}");
    }
    assert!(plan
        .manifest()
        .provenance
        .timings_s
        .contains_key("detect_model"));
    let mc = &plan.manifest().provenance.learning["monitor_conformal"];
    let calibrated = mc.as_object().unwrap();
    assert!(!calibrated.is_empty(), "{mc}");
    for (k, c) in calibrated {
        let rate = c["heldout_false_alarm_rate"].as_f64().unwrap();
        if c["threshold"].is_number() {
            assert!(rate <= 0.2 + 1e-12, "{k}: {c}");
        }
    }
    assert!(plan
        .manifest()
        .provenance
        .notes
        .iter()
        .any(|n| n.contains("scripted")));

    // Rerun: the trained stages come from the cache; the detectors are the same bits.
    let r2 = learn(&cfg, &mut |_| {}).unwrap();
    assert!(
        r2.cached.iter().any(|c| c == "action-model"),
        "{:?}",
        r2.cached
    );
    assert!(
        r2.cached.iter().any(|c| c == "detect-model"),
        "{:?}",
        r2.cached
    );
    let plan2 = FailureAwarePlan::load(&out).unwrap();
    for k in ActionKind::ALL {
        assert_eq!(
            plan.manifest()
                .files
                .get(&format!("detectors/{k}/weights.safetensors")),
            plan2
                .manifest()
                .files
                .get(&format!("detectors/{k}/weights.safetensors")),
        );
    }

    // Beyond the paper: the no-pose view, D_M fragments with failed ends weighted, thresholds
    // calibrated on other D_M fragments, augmented windows. Recorded in plan.json and the detectors; same
    // settings, same bits.
    let out_v = root.join("plan4-view");
    let mut cv = cfg.clone();
    cv.out = out_v.clone();
    cv.fine_tune = FineTuneSettings {
        steps: 2,
        crops: 1,
        dm_fragments: 2,
        view: DetectorView::NoPose,
        failed_share: 0.5,
        calibrate: 2,
        augment: 1,
        alpha: Some(0.1),
        ..Default::default()
    };
    cv.monitors.enabled = false;
    let rv = learn(&cv, &mut |_| {}).unwrap();
    assert!(
        !rv.cached.iter().any(|c| c == "detect-model"),
        "another view pre-trains again: {:?}",
        rv.cached
    );
    let pv = FailureAwarePlan::load(&out_v).unwrap();
    assert!(pv
        .manifest()
        .detector_view
        .dropped
        .contains(&"loc_x".to_string()));
    let loc_x = pv
        .manifest()
        .features
        .iter()
        .position(|f| f == "loc_x")
        .unwrap();
    for k in ActionKind::ALL {
        assert!(
            pv.detector(k).unwrap().view().dropped.contains(&loc_x),
            "{k}"
        );
    }
    let learning = &pv.manifest().provenance.learning;
    assert_eq!(learning["detector_view"], "no_pose");
    assert!(learning["calibration"].is_object());
    // --alpha without held-out demos: no threshold is set, and the plan says why.
    let why = learning["conformal"]["pick"]["why"].as_str().unwrap();
    assert!(why.contains("no held-out demos"), "{why}");
    assert!(pv
        .manifest()
        .provenance
        .notes
        .iter()
        .any(|n| n.starts_with("warning: Detector_pick keeps threshold")));
    let files_v = pv.manifest().files.clone();
    learn(&cv, &mut |_| {}).unwrap();
    assert_eq!(
        FailureAwarePlan::load(&out_v).unwrap().manifest().files,
        files_v
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn missing_and_mismatched_inputs_are_clear_errors() {
    let robot = RobotModel::load(asset("robots/fetch.urdf")).unwrap();
    let s = Scenario::load(asset("scenarios/ser.toml")).unwrap();
    let t = Task::load_for(asset("tasks/pick_place.toml"), &s).unwrap();
    let cfg = LearnConfig::new(
        "/nonexistent/random",
        "/nonexistent/demos",
        t,
        "/tmp/x",
        robot,
    );
    let e = learn(&cfg, &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("/nonexistent/random"), "{e}");
}
