//! Replays of a tiny dataset episode and of a short simulated execution; with the `rerun`
//! feature, their recordings are written and read back with rerun's own decoder.

use planguard_data::{
    ActionOutcome, Dataset, DatasetWriter, EpisodeBuilder, EpisodeKind, EpisodeMeta, Span,
};
use planguard_eval::Judgement;
use planguard_plan::{CheckRecord, ExecutionTrace, StopReason};
use planguard_replay::*;
use planguard_sim::{
    run_episode, ActionKind, EpisodeConfig, FeatureLayout, RobotModel, Scenario, ScriptedFactory,
    Task, STOW_ARM, WORK_TORSO,
};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn robot() -> RobotModel {
    RobotModel::load(root().join("assets/robots/fetch.urdf")).unwrap()
}

fn scenario() -> Scenario {
    Scenario::load(root().join("assets/scenarios/ser.toml")).unwrap()
}

/// With `PLANGUARD_REPLAY_KEEP=DIR`, a copy of `file` goes to DIR (CI checks the copies with
/// rerun's own `rerun rrd verify`).
#[cfg(feature = "rerun")]
fn keep(file: &Path) {
    if let Some(dir) = std::env::var_os("PLANGUARD_REPLAY_KEEP") {
        let dir = PathBuf::from(dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(file, dir.join(file.file_name().unwrap())).unwrap();
    }
}

/// A fresh, empty folder for one test.
fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pg-replay-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A demo dataset of one 30-step episode with the simulator's feature layout: the robot
/// drives along x (localisation), true labels move/pick/transport, a failed pick.
fn tiny_dataset(dir: &Path) -> Dataset {
    let layout = FeatureLayout::new(false);
    let info = planguard_collect::dataset_info(&layout, 10.0, true);
    let w = DatasetWriter::open_or_create(dir, info.clone()).unwrap();
    let mut b = EpisodeBuilder::for_info(&info);
    let idx = |n: &str| layout.index(n).unwrap();
    for t in 0..30 {
        let mut s = vec![0f32; layout.len()];
        s[idx("loc_x")] = 0.05 * t as f32;
        s[idx("loc_yaw")] = 0.1;
        s[idx("torso_lift")] = WORK_TORSO as f32;
        for (k, q) in STOW_ARM.iter().enumerate() {
            s[idx("shoulder_pan_pos") + k] = *q as f32;
        }
        s[idx("finger_r_pos")] = 0.05;
        s[idx("finger_l_pos")] = 0.05;
        let cmd = vec![0f32; info.command_names.len()];
        b.push_with_truth(&s, &cmd, -1, t / 10).unwrap();
    }
    let draw = scenario().draw(3);
    let meta = EpisodeMeta {
        episode_index: 4,
        task: "pick_place".into(),
        scenario: "ser".into(),
        scenario_draw: serde_json::to_value(&draw).unwrap(),
        seed: 3,
        kind: EpisodeKind::Demo,
        outcomes: vec![
            ActionOutcome {
                action: "move".into(),
                span: Span::new(0, 10),
                success: true,
                reason: None,
            },
            ActionOutcome {
                action: "pick".into(),
                span: Span::new(10, 20),
                success: false,
                reason: Some("missed".into()),
            },
        ],
        ..Default::default()
    };
    w.write_episode(&b.finish(meta, 10.0)).unwrap();
    w.finish().unwrap();
    Dataset::open(dir).unwrap()
}

#[test]
fn dataset_episode_has_scene_robot_labels_and_outcomes() {
    let dir = temp_dir("dataset");
    let ds = tiny_dataset(&dir.join("demos"));
    let r = Replay::from_dataset(&ds, 4, &robot(), true).unwrap();
    assert_eq!(r.times.len(), 30);
    assert_eq!(r.poses, PoseSource::Estimated);
    assert_eq!(r.robot.len(), 30);
    let base = r.robot[20].iter().find(|b| b.name == "base").unwrap();
    assert!(
        (base.center[0] - 1.0).abs() < 1e-6,
        "base at loc_x: {:?}",
        base.center
    );
    // The draw's tables and walls, its cube at the start pose on every step.
    assert!(r.scene.iter().any(|b| b.name == "TableA"));
    assert!(r.scene.iter().any(|b| b.name.starts_with("wall")));
    let draw = scenario().draw(3);
    assert_eq!(r.cubes.len(), draw.cubes.len());
    assert_eq!(r.cubes[0].name, draw.cubes[0].name);
    assert_eq!(
        r.cubes[0].positions,
        vec![[draw.cubes[0].x, draw.cubes[0].y, draw.cubes[0].z]; 30]
    );
    // Truth labels (three fragments) and the supervisor's outcomes; the visible labels are
    // unlabelled (an unsegmented demo), so that track is empty.
    let truth: Vec<_> = r.segments.iter().filter(|s| s.track == "truth").collect();
    assert_eq!(truth.len(), 3);
    assert_eq!(
        (
            truth[2].action.as_str(),
            truth[2].span.start,
            truth[2].span.end
        ),
        ("transport", 20, 30)
    );
    let sup: Vec<_> = r
        .segments
        .iter()
        .filter(|s| s.track == "supervisor")
        .collect();
    assert_eq!(sup[1].success, Some(false));
    assert_eq!(sup[1].reason.as_deref(), Some("missed"));
    assert!(!r.segments.iter().any(|s| s.track.starts_with("visible")));
    assert!(r.notes.iter().any(|n| n.contains("localisation estimate")));
    assert_eq!(
        r.state_groups[r.state_names.iter().position(|n| n == "wrist_fx").unwrap()],
        "wrist_ft"
    );
}

#[test]
fn unknown_episode_and_unknown_input_name_the_path() {
    let dir = temp_dir("bad");
    let ds = tiny_dataset(&dir.join("demos"));
    let e = Replay::from_dataset(&ds, 9, &robot(), true)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no episode 9") && e.contains("available: 4"),
        "{e}"
    );
    let e = Input::classify(&dir.join("nothing"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nothing") && e.contains("does not exist"), "{e}");
    std::fs::write(dir.join("x.txt"), "hello").unwrap();
    assert!(Input::classify(&dir.join("x.txt")).is_err());
    std::fs::create_dir_all(dir.join("empty")).unwrap();
    assert!(Input::classify(&dir.join("empty")).is_err());
    assert_eq!(
        Input::classify(&dir.join("demos")).unwrap(),
        Input::Dataset(dir.join("demos"))
    );
    // A report folder without the requested dataset says which there are.
    std::fs::create_dir_all(dir.join("report/data")).unwrap();
    std::fs::rename(dir.join("demos"), dir.join("report/data/demos")).unwrap();
    let req = ReplayRequest {
        input: dir.join("report"),
        robot: root().join("assets/robots/fetch.urdf"),
        ..Default::default()
    };
    let e = build_replay(&req).unwrap_err().to_string();
    assert!(
        e.contains("no dataset `random`") && e.contains("datasets: demos"),
        "{e}"
    );
    let req = ReplayRequest {
        source: "demos".into(),
        episode: 4,
        ..req
    };
    assert_eq!(build_replay(&req).unwrap().times.len(), 30);
    // A corrupt recording file is an error naming it.
    std::fs::write(dir.join("run.json"), "{\"format\": \"other/2\"}").unwrap();
    let e = ExecutionRecording::load(&dir.join("run.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("run.json") && e.contains("other/2"), "{e}");
}

/// A short real execution: the first action (move) of the pick-and-place task with the
/// scripted skills, and a made-up detector verdict on it.
fn short_execution() -> ExecutionRecording {
    let mut task = Task::load(root().join("assets/tasks/pick_place.toml")).unwrap();
    task.actions.truncate(1);
    let cfg = EpisodeConfig::default();
    let model = robot();
    let mut f = ScriptedFactory::new(
        model.clone(),
        cfg.skills.clone(),
        0.0,
        5,
        cfg.world.control_dt(),
    );
    let rec = run_episode(&model, &scenario(), &task, 5, &cfg, &mut f, None).unwrap();
    let a = &rec.actions[0];
    let trace = ExecutionTrace {
        run: 2,
        seed: 5,
        checks: vec![CheckRecord {
            action: a.name.clone(),
            index: 0,
            attempt: 0,
            kind: ActionKind::Move,
            verdict: false,
            probability: 0.25,
            truth_success: a.success,
            truth_reason: None,
            judgement: Judgement::classify(false, a.success),
            online: false,
            time: a.end_time,
            physical_failure_at: None,
            steps: (a.start_step, a.end_step),
        }],
        stop: StopReason::DetectedFailure,
        task_completed: false,
        retries: 0,
        successful_retries: 0,
        sim_seconds: rec.sim_seconds,
        monitored_seconds: 0.0,
        physical_failures: 0,
        invalid: None,
    };
    ExecutionRecording {
        format: RECORDING_FORMAT.into(),
        plan: "test".into(),
        thresholds: [("move".to_string(), 0.5)].into_iter().collect(),
        trace,
        record: rec,
        online_probability: vec![[1.0, 0.75], [2.0, 0.5]],
    }
}

#[test]
fn execution_replay_uses_the_truth_and_the_verdicts() {
    let dir = temp_dir("exec");
    let rec = short_execution();
    let path = dir.join(ExecutionRecording::file_name(2));
    rec.save(&path).unwrap();
    let back = ExecutionRecording::load(&path).unwrap();
    assert_eq!(back, rec);
    let req = ReplayRequest {
        input: dir.clone(),
        episode: 2,
        robot: root().join("assets/robots/fetch.urdf"),
        ..Default::default()
    };
    let r = build_replay(&req).unwrap();
    assert_eq!(r.poses, PoseSource::Truth);
    let n = rec.record.states.len();
    assert!(n > 10);
    assert_eq!(r.robot.len(), n);
    let last = &r.robot[n - 1];
    let base = last.iter().find(|b| b.name == "base").unwrap();
    let tb = rec.record.truth_base[n - 1];
    assert!((base.center[0] - tb[0]).abs() < 1e-9 && (base.center[1] - tb[1]).abs() < 1e-9);
    assert_eq!(
        r.cubes[0].positions,
        rec.record
            .truth_cubes
            .iter()
            .map(|c| c[0])
            .collect::<Vec<_>>()
    );
    assert_eq!(r.checks.len(), 1);
    assert_eq!(r.checks[0].threshold, 0.5);
    // The recorded online checks land under the kind of the action then running (move).
    assert_eq!(r.online.len(), 2);
    assert!(r.online.iter().all(|p| p.detector == "move"));
    assert!(r
        .segments
        .iter()
        .any(|s| s.track == "plan" && s.success == Some(false)));
    // Run 3 is not there: the error lists what is.
    let e = build_replay(&ReplayRequest { episode: 3, ..req })
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no episode 3") && e.contains("available: 2"),
        "{e}"
    );
}

#[cfg(not(feature = "rerun"))]
#[test]
fn without_the_feature_writing_says_how_to_enable_it() {
    let dir = temp_dir("nofeature");
    let ds = tiny_dataset(&dir.join("demos"));
    let r = Replay::from_dataset(&ds, 4, &robot(), true).unwrap();
    let out = dir.join("x.rrd");
    let e = write_rrd(&r, &out).unwrap_err().to_string();
    assert!(e.contains("--features rerun") && e.contains("x.rrd"), "{e}");
    assert!(require_rerun(&out).is_err());
    assert!(!out.exists());
}

#[cfg(feature = "rerun")]
#[test]
fn recordings_read_back_with_every_entity() {
    let dir = temp_dir("rrd");
    let ds = tiny_dataset(&dir.join("demos"));
    let r = Replay::from_dataset(&ds, 4, &robot(), true).unwrap();
    let out = dir.join("demo.rrd");
    let s = write_rrd(&r, &out).unwrap();
    keep(&out);
    assert_eq!(read_rrd_summary(&out).unwrap(), s);
    assert!(s.blueprint_messages > 0, "the viewer layout is in the file");
    // Regression (segment lane resets were null states, which `rerun rrd verify` refuses): the
    // supervisor's outcomes end before the episode does, so its lane has a reset.
    assert_eq!(s.null_values, 0);
    assert_eq!(s.bytes, std::fs::metadata(&out).unwrap().len());
    for e in [
        "world",
        "world/scene/tables",
        "world/scene/walls",
        "world/robot",
        "world/cubes/cube1",
        "state/localization/loc_x",
        "state/arm_position/shoulder_pan_pos",
        "segments/truth",
        "segments/supervisor",
        "events/supervisor",
        "notes",
    ] {
        assert!(
            s.entity_paths
                .iter()
                .any(|p| p == &format!("/{e}") || p == e),
            "{e} missing: {:?}",
            s.entity_paths
        );
    }
    assert!(
        s.timelines.contains(&"step".to_string()) && s.timelines.contains(&"time".to_string()),
        "{:?}",
        s.timelines
    );
    // One state series per feature, each with one row per step (at least).
    let features = r.state_names.len();
    assert!(s.rows >= features * 30, "{} rows", s.rows);
    // No temp file left beside the output; a second write gives the same content.
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
    let s2 = write_rrd(&r, &out).unwrap();
    assert_eq!(
        (s2.entity_paths, s2.rows, s2.chunks),
        (s.entity_paths.clone(), s.rows, s.chunks)
    );
    // An output folder that does not exist is an error naming the file asked for.
    let e = write_rrd(&r, &dir.join("no/such/dir/x.rrd"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no/such/dir/x.rrd"), "{e}");
    // A file that is not a recording is an error naming it.
    std::fs::write(dir.join("bad.rrd"), b"not a recording").unwrap();
    let e = read_rrd_summary(&dir.join("bad.rrd"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.rrd"), "{e}");
}

#[cfg(feature = "rerun")]
#[test]
fn execution_recording_has_detector_probabilities_and_checks() {
    let dir = temp_dir("rrd-exec");
    let rec = short_execution();
    let mut r = Replay::from_execution(
        "exec",
        &rec.record,
        &rec.trace,
        &|k| rec.threshold(k),
        &robot(),
    )
    .unwrap();
    r.add_online_probabilities(&rec.online_probability);
    let out = dir.join("exec.rrd");
    let s = write_rrd(&r, &out).unwrap();
    keep(&out);
    for e in [
        "detector/move/verdict",
        "detector/move/threshold",
        "detector/move/online",
        "events/checks",
        "segments/plan",
    ] {
        assert!(
            s.entity_paths
                .iter()
                .any(|p| p.trim_start_matches('/') == e),
            "{e} missing: {:?}",
            s.entity_paths
        );
    }
}

/// A plan with scripted controllers and tiny random-weight detectors (window 6) for every kind.
fn tiny_plan() -> planguard_plan::FailureAwarePlan {
    use candle_core::DType;
    use planguard_nn::{init_params, DetectModel, DetectModelConfig, Detector, Normalizer, Rng};
    let op = planguard_sim::WorldConfig::default().object_perception;
    let dim = FeatureLayout::new(op).len();
    let task = Task::load_for(root().join("assets/tasks/pick_place.toml"), &scenario()).unwrap();
    let dets = ActionKind::ALL
        .iter()
        .enumerate()
        .map(|(i, k)| {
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
            let p = init_params(&m.specs(), DType::F32, &mut Rng::new(i as u64)).unwrap();
            let d = Detector::new(k.label(), m, p, Normalizer::identity(dim), 0.5).unwrap();
            (*k, d)
        })
        .collect();
    planguard_plan::FailureAwarePlan::new(
        task,
        dets,
        planguard_plan::Controllers::Scripted(planguard_sim::SkillParams::default()),
        op,
        planguard_plan::PlanProvenance {
            tool_version: "test".into(),
            ..Default::default()
        },
    )
    .unwrap()
}

#[test]
fn detector_probabilities_end_in_the_verdict_of_each_fragment() {
    let dir = temp_dir("detprob");
    let ds = tiny_dataset(&dir.join("demos"));
    let mut r = Replay::from_dataset(&ds, 4, &robot(), true).unwrap();
    let plan = tiny_plan();
    r.add_detector_probabilities(&plan, Path::new("tiny"), 3)
        .unwrap();
    // Three truth fragments of 10 steps: probabilities at steps 2, 5, 8 and the last (9).
    assert_eq!(r.checks.len(), 3);
    assert_eq!(r.probabilities.len(), 3 * 4);
    for c in &r.checks {
        let last = r
            .probabilities
            .iter()
            .rfind(|p| p.detector == c.detector)
            .unwrap();
        assert_eq!((last.time, last.probability), (c.time, c.probability));
        assert_eq!(c.verdict, c.probability >= c.threshold);
        assert!((0.0..=1.0).contains(&c.probability));
    }
    // The truth of a verdict is the supervisor outcome over the same steps.
    assert_eq!(r.checks[0].truth_success, Some(true));
    assert_eq!(r.checks[1].truth_success, Some(false));
    assert_eq!(r.checks[2].truth_success, None);
    // A plan reading another state width is refused, naming the plan.
    let mut narrow = r.clone();
    narrow.state_names.pop();
    let e = narrow
        .add_detector_probabilities(&plan, Path::new("tiny"), 3)
        .unwrap_err()
        .to_string();
    assert!(e.contains("tiny") && e.contains("state features"), "{e}");
}

#[test]
fn execute_run_repeats_execution_n_of_planguard_run() {
    let plan = tiny_plan();
    let opts = planguard_plan::ExecuteOptions::default().seed(11).runs(2);
    let all = plan.execute(&robot(), &scenario(), &opts).unwrap();
    let one = execute_run("tiny", &plan, &robot(), &scenario(), &opts, 1).unwrap();
    assert_eq!(one.trace, all.traces[1]);
    assert_eq!(one.record.states.len(), one.record.time.len());
    assert!(!one.record.states.is_empty());
    assert_eq!(one.thresholds.len(), 4);
    // Its replay gets the running probabilities of the supervisor's actions, and keeps the
    // executor's verdicts as they are.
    let mut r = Replay::from_execution(
        "tiny",
        &one.record,
        &one.trace,
        &|k| one.threshold(k),
        &robot(),
    )
    .unwrap();
    let checks = r.checks.clone();
    r.add_detector_probabilities(&plan, Path::new("tiny"), 5)
        .unwrap();
    assert_eq!(r.checks, checks);
    assert!(!r.probabilities.is_empty());
    let first = &one.record.actions[0];
    let steps = first.end_step - first.start_step;
    let of_move = r
        .probabilities
        .iter()
        .filter(|p| p.detector == "move")
        .count();
    assert!(
        of_move >= steps / 5,
        "{of_move} probabilities for {steps} steps"
    );
}

#[test]
fn a_random_execution_is_re_simulated_for_its_truth() {
    use planguard_collect::{collect, CollectConfig};
    let dir = temp_dir("resim");
    let task_file = root().join("assets/tasks/pick_place.toml");
    let task = Task::load_for(&task_file, &scenario()).unwrap();
    let cfg = CollectConfig {
        episodes: 1,
        seed: 4,
        jobs: 1,
        task_file: Some(task_file),
        ..Default::default()
    };
    collect(
        &robot(),
        &scenario(),
        &task,
        &dir.join("random"),
        &cfg,
        &|_, _| {},
    )
    .unwrap();
    let ds = Dataset::open(dir.join("random")).unwrap();
    let r = Replay::from_dataset(&ds, 0, &robot(), true).unwrap();
    assert_eq!(r.poses, PoseSource::Truth, "{:?}", r.notes);
    assert!(r.notes.iter().any(|n| n.contains("bit for bit")));
    assert!(r.held.is_some());
    // The truth is the simulator's: the same run gives the same cube path and base poses.
    let ep = ds.read_episode(0).unwrap();
    let draw: planguard_sim::EpisodeDraw =
        serde_json::from_value(ep.meta.scenario_draw.clone()).unwrap();
    let states: Vec<Vec<f64>> = r.states.clone();
    let rec = resimulate_random(&ep.meta, &states, &draw, &robot()).unwrap();
    assert_eq!(
        r.cubes[0].positions,
        rec.truth_cubes.iter().map(|c| c[0]).collect::<Vec<_>>()
    );
    // Without re-simulation, or when the states do not match, the estimate is shown.
    let est = Replay::from_dataset(&ds, 0, &robot(), false).unwrap();
    assert_eq!(est.poses, PoseSource::Estimated);
    let mut bent = states.clone();
    bent[10][0] += 1.0;
    let e = resimulate_random(&ep.meta, &bent, &draw, &robot()).unwrap_err();
    assert!(e.contains("step 10"), "{e}");
}

#[test]
fn online_monitoring_keeps_the_executors_online_probabilities() {
    let plan = tiny_plan();
    let opts = planguard_plan::ExecuteOptions::default().seed(2).monitor(
        planguard_plan::Monitor::Online {
            period_s: 0.1,
            window_s: 0.5,
        },
    );
    let one = execute_run("tiny", &plan, &robot(), &scenario(), &opts, 0).unwrap();
    assert!(!one.online_probability.is_empty());
    let mut r = Replay::from_execution(
        "tiny",
        &one.record,
        &one.trace,
        &|k| one.threshold(k),
        &robot(),
    )
    .unwrap();
    r.add_online_probabilities(&one.online_probability);
    assert_eq!(r.online.len(), one.online_probability.len());
    let dir = temp_dir("online");
    let back = dir.join("run.json");
    one.save(&back).unwrap();
    assert_eq!(ExecutionRecording::load(&back).unwrap(), one);
}
