//! The learning pipeline end to end on tiny data and tiny models: it writes a loadable plan,
//! reports every stage, and a rerun reuses the cached stages with the same detectors.

use planguard_collect::{collect, CollectConfig};
use planguard_collect::{record_demos, DemoConfig};
use planguard_learn::{
    episode_labels, goal_sequence, learn, open_dataset, ActionModelSettings, ControllerChoice,
    DetectModelSettings, DetectorView, FineTuneSettings, GoalContext, LearnConfig, LearnEvent,
};
use planguard_plan::FailureAwarePlan;
use planguard_plan::{execute, ActionChecker, ExecuteOptions, Monitor};
use planguard_sim::{
    ActionKind, ActionTargets, EpisodeDraw, RobotModel, Scenario, SkillParams, Task, GOAL_FEATURES,
};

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
    // Demonstrations passed as the random executions: refused before any training, naming the
    // folder (it said "episode 0 step 0 has label -1").
    let swapped = LearnConfig::new(
        &demos,
        &demos,
        t.clone(),
        root.join("swapped"),
        robot.clone(),
    );
    let e = learn(&swapped, &mut |_| {}).unwrap_err().to_string();
    assert!(
        e.contains(&demos.display().to_string()) && e.contains("--random needs random executions"),
        "{e}"
    );
    // ... and random executions passed as the demos (issue 16: accepted, their supervisor
    // labels standing in for the segmentation).
    let as_demos = LearnConfig::new(
        &random,
        &random,
        t.clone(),
        root.join("as-demos"),
        robot.clone(),
    );
    let e = learn(&as_demos, &mut |_| {}).unwrap_err().to_string();
    assert!(
        e.contains(&random.display().to_string()) && e.contains("not a demonstration"),
        "{e}"
    );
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
        meta_batch: 2,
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
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let r = one.install(|| {
        learn(&cfg, &mut |e| {
            if let LearnEvent::Done { stage, .. } = e {
                stages.push(*stage)
            }
        })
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

    // Issue 15: the segmentation, the meta-batch's tasks and the per-action fine-tunings run
    // in parallel over the caller's pool; on 2 threads every file of the plan has the same
    // bits as on 1.
    let mut cfg2 = cfg.clone();
    cfg2.out = root.join("plan4-two-threads");
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    two.install(|| learn(&cfg2, &mut |_| {})).unwrap();
    let plan_two = FailureAwarePlan::load(&cfg2.out).unwrap();
    assert_eq!(plan.manifest().files, plan_two.manifest().files);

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

    // Issue 17: the segment stage can decode the votes with Viterbi (off by default); the
    // trained stages come from the shared cache, and plan.json and segmentation.json say which
    // decoding made the fragments and score it under its own name.
    let learning = &plan.manifest().provenance.learning;
    assert!(
        learning.get("segment_decoding").is_none() && learning.get("segmentation_vote").is_some()
    );
    let mut cfg3 = cfg.clone();
    cfg3.out = root.join("plan4-viterbi");
    cfg3.cache = Some(cfg.cache_dir());
    cfg3.segment_decoding = planguard_nn::Decoding {
        method: planguard_nn::DecodeMethod::Viterbi,
        switch_penalty: 4.0,
        min_segment: 0,
    };
    let r3 = learn(&cfg3, &mut |_| {}).unwrap();
    assert!(
        r3.cached.iter().any(|c| c == "action-model"),
        "{:?}",
        r3.cached
    );
    let plan3 = FailureAwarePlan::load(&cfg3.out).unwrap();
    let learning = &plan3.manifest().provenance.learning;
    assert_eq!(learning["segment_decoding"]["method"], "viterbi");
    assert!(learning.get("segmentation_vote").is_none());
    let decoded = &learning["segmentation_decoded"];
    assert!(
        (0.0..=1.0).contains(&decoded["edit"].as_f64().unwrap()),
        "{decoded}"
    );
    let seg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(cfg.cache_dir().join("segmentation.json")).unwrap())
            .unwrap();
    assert_eq!(seg["decoding"]["switch_penalty"], 4.0);
    assert!(seg.get("scores_vote").is_none() && seg.get("scores_decoded").is_some());

    // Issue 16: an interrupted Action Model training resumes from its best checkpoint, which
    // is not an exact resume; the run says so, and so does plan.json.
    let key = cfg.cache_dir().join("action_model.key.json");
    let text = std::fs::read_to_string(&key).unwrap();
    std::fs::write(
        &key,
        text.replace("\"complete\": true", "\"complete\": false"),
    )
    .unwrap();
    let mut resumed = Vec::new();
    learn(&cfg, &mut |e| {
        if let LearnEvent::Stale { stage, reason } = e {
            resumed.push((*stage, reason.clone()))
        }
    })
    .unwrap();
    assert!(
        resumed
            .iter()
            .any(|(s, why)| *s == "action-model" && why.contains("differ from an uninterrupted")),
        "{resumed:?}"
    );
    assert!(FailureAwarePlan::load(&out)
        .unwrap()
        .manifest()
        .provenance
        .notes
        .iter()
        .any(|n| n.contains("resumes from its best checkpoint")));

    // Issue 16: another D_M at the same path (same episode count) reused the cached Action
    // Model and Detect Model, learned from data that no longer exists. The datasets' content
    // is in the key now, and the log says why a stage is recomputed.
    std::fs::remove_dir_all(&random).unwrap();
    collect(
        &robot,
        &s,
        &t,
        &random,
        &CollectConfig {
            episodes: 8,
            seed: 5,
            ..Default::default()
        },
        &|_, _| {},
    )
    .unwrap();
    let mut stale = Vec::new();
    let r3 = learn(&cfg, &mut |e| {
        if let LearnEvent::Stale { stage, reason } = e {
            stale.push((*stage, reason.clone()))
        }
    })
    .unwrap();
    assert!(
        !r3.cached
            .iter()
            .any(|c| c == "action-model" || c == "detect-model"),
        "regression_learn_reused_its_cache_for_another_dataset_at_the_same_path: {:?}",
        r3.cached
    );
    for stage in ["action-model", "detect-model"] {
        assert!(
            stale
                .iter()
                .any(|(s, why)| *s == stage && why.contains("inputs.random_content")),
            "{stage}: {stale:?}"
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

    // Beyond the paper: detectors that also read the action's goal (and monitors with them).
    let out_g = root.join("plan4-goal");
    let mut cg = cfg.clone();
    cg.out = out_g.clone();
    cg.fine_tune.goal_features = true;
    let rg = learn(&cg, &mut |_| {}).unwrap();
    assert!(
        !rg.cached.iter().any(|c| c == "detect-model"),
        "goal features pre-train again: {:?}",
        rg.cached
    );
    let pg = FailureAwarePlan::load(&out_g).unwrap();
    let goal: Vec<String> = GOAL_FEATURES.iter().map(|s| s.to_string()).collect();
    assert_eq!(pg.manifest().detector_view.appended, goal);
    assert!(pg.detectors().goal_features());
    let n = pg.manifest().features.len();
    for k in ActionKind::ALL {
        let d = pg.detector(k).unwrap();
        assert_eq!(d.model().config.input_dim, n + goal.len(), "{k}");
        assert_eq!(d.view().appended, goal, "{k}");
    }
    assert!(pg.describe().contains("goal_dx"), "{}", pg.describe());
    // The executor appends the same goal features learning computed: for every action of a
    // recorded episode, the executor's rows equal the learning sequence's rows.
    let (ds, eps) = open_dataset(&random).unwrap();
    let names = ds.info().action_labels.clone();
    let ep = &eps[0];
    let labels = episode_labels(ep, names.len()).unwrap();
    let g = GoalContext {
        task: &t,
        robot: &robot,
        names: &names,
    };
    let seq = goal_sequence(ep, &labels, &g).unwrap();
    let draw: EpisodeDraw = serde_json::from_value(ep.meta.scenario_draw.clone()).unwrap();
    for (i, sg) in planguard_nn::label_runs(&labels).iter().enumerate() {
        let targets = ActionTargets::compute(&t, i, &draw, &robot, &SkillParams::default());
        let states: Vec<Vec<f64>> = (sg.start()..sg.end())
            .map(|k| ep.state(k).iter().map(|v| f64::from(*v)).collect())
            .collect();
        let rows = planguard_plan::with_goal_features(&states, &targets).unwrap();
        for (k, row) in (sg.start()..sg.end()).zip(&rows) {
            let learned = &seq.data[k * seq.dim..(k + 1) * seq.dim];
            for (a, b) in learned.iter().zip(row) {
                assert_eq!(*a, *b as f32, "episode 0 step {k}");
            }
        }
    }
    // The plan runs with the goal appended at the end of each action and online.
    let opts = ExecuteOptions::default()
        .runs(1)
        .seed(3)
        .monitor(Monitor::Online {
            period_s: 0.5,
            window_s: 1.0,
        });
    let r = execute(
        &robot,
        &s,
        &t,
        pg.controllers(),
        pg.detectors(),
        &opts,
        &|| {},
    )
    .unwrap();
    assert!(!r.traces[0].checks.is_empty());
    // An episode without a map cannot have goal features: a clear error naming it.
    let mut no_map = ep.clone();
    no_map.meta.scenario_draw = serde_json::Value::Null;
    let e = goal_sequence(&no_map, &labels, &g).unwrap_err().to_string();
    assert!(
        e.contains("episode 0") && e.contains("scenario_draw"),
        "{e}"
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
        t.clone(),
        "/nonexistent/plan",
        robot.clone(),
    );
    let e = learn(&cfg, &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("/nonexistent/random"), "{e}");
    // Issue 16: `--out` naming a folder that is not a plan was refused only after the whole
    // training, leaving OUT.cache behind; now before anything is read or written.
    let root = std::env::temp_dir().join(format!("planguard-learn-out-{}", std::process::id()));
    let out = root.join("notes");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("todo.txt"), "mine").unwrap();
    let cfg = LearnConfig::new("/nonexistent/random", "/nonexistent/demos", t, &out, robot);
    let e = learn(&cfg, &mut |_| {}).unwrap_err().to_string();
    assert!(
        e.contains("not a plan bundle") && e.contains("notes"),
        "{e}"
    );
    assert!(!root.join("notes.cache").exists());
    assert_eq!(
        std::fs::read_to_string(out.join("todo.txt")).unwrap(),
        "mine"
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// A file under the repository's `assets/`.
fn asset(p: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets")
        .join(p)
}
