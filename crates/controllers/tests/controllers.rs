//! Learned DMP controllers in the world: a base controller reaches a moved goal, a learned pick
//! picks the cube, the file round-trips, bad input is refused with a clear error.
//!
//! Demonstrations are successful nominal scripted-skill episodes in SeR (recorded once and
//! shared by the tests); the 4-step counts are measured by the `controllers_check` example.

use planguard_controllers::{
    fragments_from_records, ControllersConfig, ControllersError, FragmentSet, LearnedController,
    LearnedControllers, LearnedFactory, CONTROLLERS_VERSION, MAX_GRIP_FORCE,
};
use planguard_sim::{
    run_draw, run_episode, EpisodeConfig, EpisodeRecord, RobotModel, Scenario, ScriptedFactory,
    Task, DEFAULT_ROBOT,
};
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Fixture {
    model: RobotModel,
    records: Vec<EpisodeRecord>,
    frags: FragmentSet,
    learned: Arc<LearnedControllers>,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let model = RobotModel::load(root().join(DEFAULT_ROBOT)).expect("robot");
        let ser = Scenario::load(root().join("assets/scenarios/ser.toml")).expect("ser");
        let task = Task::load_for(root().join("assets/tasks/pick_place.toml"), &ser).expect("task");
        let cfg = EpisodeConfig::default();
        let dt = cfg.world.control_dt();
        let mut records = Vec::new();
        let mut s = 10_000u64;
        while records.len() < 3 && s < 10_030 {
            let mut f = ScriptedFactory::new(model.clone(), cfg.skills.clone(), 0.0, s, dt);
            let r = run_episode(&model, &ser, &task, s, &cfg, &mut f, None).expect("episode");
            if !r.any_failure() {
                records.push(r);
            }
            s += 1;
        }
        assert_eq!(records.len(), 3, "not enough successful scripted demos");
        let frags = fragments_from_records(&records, true);
        let learned =
            LearnedControllers::fit(&frags, &model, &ControllersConfig::default()).expect("fit");
        Fixture {
            model,
            records,
            frags,
            learned: Arc::new(learned),
        }
    })
}

fn task(text: &str) -> Task {
    Task::from_toml_str(text, Path::new("test-task.toml")).expect("task")
}

/// Move to TableA, pick cube1.
fn move_and_pick() -> Task {
    task(
        "name = \"mp\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n\
         [[actions]]\nkind = \"pick\"\ntarget = \"cube1\"\n",
    )
}

/// SeR with the physical parameters fixed at their nominal values (median friction, nominal
/// grip gain, mean mass): a pick that fails here is the controller's fault.
fn nominal_ser() -> Scenario {
    ser_with(0.35, 1.0, 0.3)
}

/// SeR with the grip friction, the finger gain and the cube mass fixed.
fn ser_with(friction: f64, gain: f64, mass: f64) -> Scenario {
    let text = std::fs::read_to_string(root().join("assets/scenarios/ser.toml")).expect("read");
    let mut out = String::new();
    for line in text.lines() {
        let l = if line.starts_with("grip_friction") {
            format!("grip_friction = {friction}")
        } else if line.starts_with("grip_force_gain") {
            format!("grip_force_gain = {gain}")
        } else if line.starts_with("cube_mass") {
            format!("cube_mass = {mass}")
        } else {
            line.to_string()
        };
        out.push_str(&l);
        out.push('\n');
    }
    Scenario::from_toml_str(&out, Path::new("nominal-ser.toml")).expect("scenario")
}

#[test]
fn learned_base_controller_reaches_a_moved_goal() {
    let fx = fixture();
    let ver = Scenario::load(root().join("assets/scenarios/ver.toml")).expect("ver");
    let t = task("name = \"m\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n");
    let demo_goal = fx.records[0].actions[0].targets.base_goal;
    let cfg = EpisodeConfig::default();
    for seed in [1u64, 2] {
        let mut f =
            LearnedFactory::new(fx.learned.clone(), fx.model.clone(), cfg.world.control_dt());
        let r = run_episode(&fx.model, &ver, &t, seed, &cfg, &mut f, None).expect("episode");
        let a = &r.actions[0];
        let g = a.targets.base_goal;
        let moved = (g.x - demo_goal.x).hypot(g.y - demo_goal.y);
        assert!(
            moved > 0.05,
            "seed {seed}: goal only {moved:.3} m from the demos'"
        );
        let end = r.truth_base.last().expect("steps");
        let err = (end[0] - g.x).hypot(end[1] - g.y);
        assert!(
            a.success,
            "seed {seed}: move failed ({:?}), ends {err:.3} m from a goal moved by {moved:.2} m",
            a.reason
        );
        assert!(err <= cfg.tolerances.base_pos);
    }
}

#[test]
fn learned_pick_picks_the_cube_in_ser_with_nominal_friction() {
    let fx = fixture();
    let t = move_and_pick();
    let cfg = EpisodeConfig::default();
    let mut f = LearnedFactory::new(fx.learned.clone(), fx.model.clone(), cfg.world.control_dt());
    let r = run_episode(&fx.model, &nominal_ser(), &t, 3, &cfg, &mut f, None).expect("episode");
    assert!(r.actions[0].success, "move: {:?}", r.actions[0].reason);
    assert!(r.actions[1].success, "pick: {:?}", r.actions[1].reason);
    // The cube is held at the end (ground truth).
    assert!(r.truth_held.last().expect("steps").is_some());
}

#[test]
fn regression_a_weak_finger_gain_slipped_the_learned_pick() {
    // Fingers at 0.35 of their command: the demos' 20 N push 7 N, and a 0.6 kg cube at grip
    // friction 0.35 needs 8.4 N per finger. The grip feedback reads the weak effort and closes
    // harder; without it the cube stays on the table.
    let fx = fixture();
    let target = fx
        .learned
        .grip_effort
        .expect("the scripted demos hold with effort readings");
    assert!(target > 0.5, "holding effort {target}");
    let t = move_and_pick();
    let cfg = EpisodeConfig::default();
    let weak = ser_with(0.35, 0.35, 0.6);
    let mut without = (*fx.learned).clone();
    without.grip_effort = None;
    let mut outcomes = Vec::new();
    for learned in [fx.learned.clone(), Arc::new(without)] {
        let mut f = LearnedFactory::new(learned, fx.model.clone(), cfg.world.control_dt());
        let r = run_episode(&fx.model, &weak, &t, 3, &cfg, &mut f, None).expect("episode");
        assert!(r.actions[0].success, "move: {:?}", r.actions[0].reason);
        outcomes.push(r.actions[1].reason);
    }
    assert_eq!(
        outcomes[0], None,
        "with the grip feedback: {:?}",
        outcomes[0]
    );
    assert!(
        outcomes[1].is_some(),
        "without it the pick held, so this test shows nothing"
    );
}

#[test]
fn regression_a_pick_whose_cube_slid_out_of_the_fingers_gave_up() {
    // A slippery pad (friction 0.16) and a 0.6 kg cube need 18.4 N per finger, more than the
    // scripted demos' 10 N at a nominal gain: the cube slides out during the lift. The pick
    // then grasps again, firmer (the grip feedback's slip boost), and holds it.
    let fx = fixture();
    let t = move_and_pick();
    let cfg = EpisodeConfig::default();
    let slippery = ser_with(0.16, 1.0, 0.6);
    assert_eq!(fx.learned.config.regrasps, 1, "the default re-grasps once");
    let mut once = (*fx.learned).clone();
    once.config.regrasps = 0;
    let mut outcomes = Vec::new();
    for learned in [fx.learned.clone(), Arc::new(once)] {
        let mut f = LearnedFactory::new(learned, fx.model.clone(), cfg.world.control_dt());
        let r = run_episode(&fx.model, &slippery, &t, 3, &cfg, &mut f, None).expect("episode");
        assert!(r.actions[0].success, "move: {:?}", r.actions[0].reason);
        let pick = &r.actions[1];
        outcomes.push((pick.reason, pick.end_time - pick.start_time));
    }
    assert_eq!(outcomes[0].0, None, "with a re-grasp: {outcomes:?}");
    assert!(
        outcomes[1].0.is_some(),
        "without it the pick held, so this test shows nothing: {outcomes:?}"
    );
    assert!(
        outcomes[0].1 > outcomes[1].1 + 3.0,
        "no second grasp: {outcomes:?}"
    );
}

#[test]
fn learned_structure_follows_the_demos() {
    let fx = fixture();
    match &fx.learned.actions["transport"] {
        LearnedController::Base(b) => {
            // Two doorway waypoints, the approach, the goal; the reversed route likewise.
            assert_eq!(b.segments.len(), 4);
            assert_eq!(b.enters_room, Some(true));
            assert_eq!(b.reverse_segments.len(), 4);
            assert!(b.gripper_closed);
            assert!(
                (b.grip_force - 10.0).abs() < 1e-9,
                "the demos' commanded force: {}",
                b.grip_force
            );
        }
        _ => panic!("transport is a base action"),
    }
    match &fx.learned.actions["pick"] {
        LearnedController::Arm(a) => {
            let names: Vec<&str> = a.phases.iter().map(|p| p.name.as_str()).collect();
            assert_eq!(names, ["reach", "descend", "grip", "lift"]);
            let closed: Vec<bool> = a.phases.iter().map(|p| p.gripper_closed).collect();
            assert_eq!(closed, [false, false, true, true]);
        }
        _ => panic!("pick is an arm action"),
    }
}

#[test]
fn controllers_file_round_trips() {
    let fx = fixture();
    let dir = std::env::temp_dir().join(format!("planguard-controllers-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("controllers.json");
    fx.learned.save_json(&path).expect("save");
    let back = LearnedControllers::load_json(&path).expect("load");
    assert_eq!(&back, fx.learned.as_ref());
    assert_eq!(back.to_json_string(), fx.learned.to_json_string());
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        !names.iter().any(|n| planguard_util::is_temp_name(n)),
        "{names:?}"
    );

    let text = fx.learned.to_json_string();
    // A file written before the grip feedback existed loads and runs without it.
    let mut old: serde_json::Value = serde_json::from_str(&text).expect("json");
    old.as_object_mut().expect("object").remove("grip_effort");
    let c = old["config"].as_object_mut().expect("config");
    assert!(c.remove("grip_feedback").is_some() && c.remove("finger_effort_features").is_some());
    let old = serde_json::to_string(&old).expect("json");
    let back = LearnedControllers::from_json_str(&old, &path).expect("an older file");
    assert_eq!(back.grip_effort, None);
    assert_eq!(back.config, fx.learned.config);
    let bad_version = text.replacen(
        &format!("\"version\": {CONTROLLERS_VERSION}"),
        "\"version\": 99",
        1,
    );
    let e = LearnedControllers::from_json_str(&bad_version, &path).unwrap_err();
    assert!(matches!(e, ControllersError::Format { .. }), "{e}");
    assert!(e.to_string().contains("version 99"), "{e}");
    let bad_format = text.replacen("planguard-controllers", "planguard-dmp", 1);
    let e = LearnedControllers::from_json_str(&bad_format, &path).unwrap_err();
    assert!(matches!(e, ControllersError::Format { .. }), "{e}");
    let e = LearnedControllers::from_json_str(&text[..text.len() / 2], &path).unwrap_err();
    assert!(matches!(e, ControllersError::Parse { .. }), "{e}");
    assert!(e.to_string().contains("controllers.json"), "{e}");
    let e = LearnedControllers::load_json(dir.join("missing.json")).unwrap_err();
    assert!(matches!(e, ControllersError::Io { .. }), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn no_fragments_for_an_action_is_an_error() {
    let fx = fixture();
    let mut frags = fx.frags.clone();
    frags.insert("pick".into(), Vec::new());
    let e = LearnedControllers::fit(&frags, &fx.model, &ControllersConfig::default()).unwrap_err();
    assert!(
        matches!(&e, ControllersError::NoFragments { action } if action == "pick"),
        "{e}"
    );
    let e = LearnedControllers::fit(
        &FragmentSet::new(),
        &fx.model,
        &ControllersConfig::default(),
    )
    .unwrap_err();
    assert!(matches!(e, ControllersError::NoFragments { .. }), "{e}");
}

#[test]
fn nan_in_a_fragment_is_an_error_naming_row_and_feature() {
    let fx = fixture();
    let mut frags = fx.frags.clone();
    let f = &mut frags.get_mut("move").expect("move")[0];
    let c = f.column("loc_y").expect("loc_y");
    f.rows[7][c] = f64::NAN;
    let e = LearnedControllers::fit(&frags, &fx.model, &ControllersConfig::default()).unwrap_err();
    match &e {
        ControllersError::NonFinite { row, column, .. } => {
            assert_eq!(*row, 7);
            assert_eq!(column, "loc_y");
        }
        other => panic!("expected NonFinite, got {other}"),
    }
}

#[test]
fn unknown_feature_names_are_an_error() {
    let fx = fixture();
    let cfg = ControllersConfig {
        base_features: vec!["amcl_x".into(), "loc_y".into(), "loc_yaw".into()],
        ..ControllersConfig::default()
    };
    let e = LearnedControllers::fit(&fx.frags, &fx.model, &cfg).unwrap_err();
    assert!(
        matches!(&e, ControllersError::UnknownFeature { name, .. } if name == "amcl_x"),
        "{e}"
    );
    assert!(e.to_string().contains("amcl_x"), "{e}");
}

#[test]
fn unknown_labels_and_uncovered_tasks_are_errors() {
    let fx = fixture();
    let mut frags = FragmentSet::new();
    frags.insert("wave".into(), fx.frags["move"].clone());
    let e = LearnedControllers::fit(&frags, &fx.model, &ControllersConfig::default()).unwrap_err();
    assert!(matches!(e, ControllersError::UnknownAction { .. }), "{e}");

    let mut only_move = FragmentSet::new();
    only_move.insert("move".into(), fx.frags["move"].clone());
    let learned =
        LearnedControllers::fit(&only_move, &fx.model, &ControllersConfig::default()).expect("fit");
    let t = Task::load(root().join("assets/tasks/pick_place.toml")).expect("task");
    let e = learned.check_task(&t).unwrap_err();
    assert!(
        matches!(&e, ControllersError::UnknownAction { label, .. } if label == "pick"),
        "{e}"
    );
}

#[test]
fn a_pick_without_a_gripper_event_is_an_error() {
    let fx = fixture();
    let mut frags = FragmentSet::new();
    // A move fragment labelled pick: the fingers never move.
    let mut f = fx.frags["move"].clone();
    for x in f.iter_mut() {
        x.label = "pick".into();
    }
    frags.insert("pick".into(), f);
    let e = LearnedControllers::fit(&frags, &fx.model, &ControllersConfig::default()).unwrap_err();
    assert!(matches!(e, ControllersError::MissingEvent { .. }), "{e}");
}

#[test]
fn controllers_from_teleoperated_demos_complete_the_task_in_ser() {
    use planguard_collect::{record_demos, DemoConfig};
    use planguard_controllers::{fragments_from_dataset, LabelSource};
    let fx = fixture();
    let ser = Scenario::load(root().join("assets/scenarios/ser.toml")).expect("ser");
    let t = Task::load_for(root().join("assets/tasks/pick_place.toml"), &ser).expect("task");
    let dir = std::env::temp_dir().join(format!("planguard-ctl-demos-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let cfg = DemoConfig {
        count: 5,
        seed: 0,
        jobs: 1,
        ..DemoConfig::default()
    };
    record_demos(&fx.model, &ser, &t, &dir, &cfg, &|_, _| {}).expect("demos");
    let frags = fragments_from_dataset(&dir, LabelSource::Truth, &t, &fx.model, Some(5), true)
        .expect("frags");
    assert_eq!(frags["move"].len(), 5);
    // None, or more than there are, is refused with the dataset named (it used what there was).
    let n = planguard_data::Dataset::open(&dir).expect("open").len();
    for asked in [0, n + 1] {
        let e = fragments_from_dataset(&dir, LabelSource::Truth, &t, &fx.model, Some(asked), true)
            .expect_err("asked too many or none")
            .to_string();
        assert!(
            e.contains(&dir.display().to_string()) && e.contains(&format!("has {n}")),
            "{e}"
        );
    }
    let learned = Arc::new(
        LearnedControllers::fit(&frags, &fx.model, &ControllersConfig::default()).expect("fit"),
    );
    let ecfg = EpisodeConfig::default();
    // Four nominal episodes: the measured SeR completion of such controllers is about 90%
    // (docs/controllers.md), so at least three must complete.
    let mut failed = Vec::new();
    for seed in 1u64..=4 {
        let mut f = LearnedFactory::new(learned.clone(), fx.model.clone(), ecfg.world.control_dt());
        let r = run_episode(&fx.model, &nominal_ser(), &t, seed, &ecfg, &mut f, None).expect("run");
        if r.any_failure() {
            let reasons: Vec<_> = r
                .actions
                .iter()
                .map(|a| (a.name.clone(), a.reason))
                .collect();
            failed.push((seed, reasons));
        }
    }
    assert!(failed.len() <= 1, "failed episodes: {failed:?}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn time_budget_speeds_up_a_base_action_that_would_take_too_long() {
    // The learned move takes its demos' time; with a budget of half of it, every segment is
    // played faster together and the move still arrives.
    let fx = fixture();
    let ser = nominal_ser();
    let t = task("name = \"m\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n");
    let cfg = EpisodeConfig::default();
    let Some(LearnedController::Base(b)) = fx.learned.actions.get("move") else {
        panic!("no learned move");
    };
    let planned: f64 = b.segments.iter().map(|s| s.dmp.default_duration()).sum();
    let run = |budget: f64| {
        let mut c = (*fx.learned).clone();
        c.config.time_budget = budget;
        let mut f = LearnedFactory::new(Arc::new(c), fx.model.clone(), cfg.world.control_dt());
        let r = run_episode(&fx.model, &ser, &t, 3, &cfg, &mut f, None).expect("episode");
        let a = r.actions[0].clone();
        assert!(a.success, "budget {budget}: move failed ({:?})", a.reason);
        a.end_time - a.start_time
    };
    let free = run(0.0);
    let fast = run(0.5 * planned);
    assert!(
        fast < free - 0.15 * planned,
        "budgeted move took {fast:.1} s, unbudgeted {free:.1} s (planned {planned:.1} s)"
    );
}

#[test]
fn regression_move_2_cut_through_the_wall_returning_from_table_b() {
    // The eight-step task's move_2 goes from TableB back to TableA through the doorway, which
    // the demos' move never crossed: only its goal segment was reused and the base drove into
    // the wall (50 of 50 runs). Now it runs the transport's reversed route.
    let fx = fixture();
    let t = task("name = \"back\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n");
    let cfg = EpisodeConfig::default();
    let at_b = fx.records[0].actions[2].targets.base_goal;
    let mut successes = 0;
    for seed in [3u64, 4] {
        let mut draw = nominal_ser().draw(seed);
        draw.start = at_b;
        let mut f =
            LearnedFactory::new(fx.learned.clone(), fx.model.clone(), cfg.world.control_dt());
        let r = run_draw(&fx.model, draw, &t, &cfg, &mut f, None).expect("episode");
        let a = &r.actions[0];
        let g = a.targets.base_goal;
        let end = r.truth_base.last().expect("steps");
        let err = (end[0] - g.x).hypot(end[1] - g.y);
        assert!(
            a.collision_at.is_none(),
            "seed {seed}: collision at {:?} s",
            a.collision_at
        );
        // Back at TableA's work pose (a few cm off is a physical failure, not this bug).
        assert!(
            err < 0.05,
            "seed {seed}: ends {err:.3} m from the goal ({:?})",
            a.reason
        );
        successes += usize::from(a.success);
    }
    assert!(successes >= 1, "no return succeeded");
}

#[test]
fn regression_one_demo_with_other_arm_phases_failed_the_whole_fit() {
    // `planguard reproduce` stopped with "action `place`: ... has 4 phases but the first demo
    // has 3" when one segmented demo was cut differently. Now the majority's phases are fitted
    // and the odd fragment is left out, named in `skipped`, even when it is the first one.
    let fx = fixture();
    let mut picks = fx.frags["pick"].clone();
    assert!(picks.len() >= 3, "fixture has {} picks", picks.len());
    let odd = &mut picks[0];
    let fr = odd.names.iter().position(|n| n == "finger_r_pos").unwrap();
    let fl = odd.names.iter().position(|n| n == "finger_l_pos").unwrap();
    let width = |r: &Vec<f64>| 0.5 * (r[fr] + r[fl]);
    let w0 = width(&odd.rows[0]);
    let e = odd
        .rows
        .iter()
        .position(|r| (width(r) - w0).abs() > ControllersConfig::default().gripper_event)
        .expect("the scripted pick closes its gripper");
    // Cut right after the grasp: no lift phase in this one.
    odd.rows.truncate(e + 5);
    odd.times.truncate(e + 5);
    let odd_source = odd.source.clone();
    let mut frags = FragmentSet::new();
    frags.insert("pick".into(), picks.clone());
    let learned = LearnedControllers::fit(&frags, &fx.model, &ControllersConfig::default())
        .expect("the majority's phases fit");
    let LearnedController::Arm(arm) = &learned.actions["pick"] else {
        panic!("pick is an arm action");
    };
    assert_eq!(arm.skipped.len(), 1, "{:?}", arm.skipped);
    assert!(arm.skipped[0].starts_with(&odd_source), "{:?}", arm.skipped);
    assert_eq!(learned.fragments_used["pick"], picks.len() - 1);
    let LearnedController::Arm(full) = &fx.learned.actions["pick"] else {
        panic!("pick is an arm action");
    };
    assert_eq!(arm.phases.len(), full.phases.len());
}

#[test]
fn grip_margin_scales_the_learned_grip_force_up_to_the_fingers_limit() {
    let fx = fixture();
    let force = |l: &LearnedControllers, label: &str| match &l.actions[label] {
        LearnedController::Arm(a) => a.grip_force,
        LearnedController::Base(b) => b.grip_force,
    };
    let fit = |label: &str, margin: f64| {
        let cfg = ControllersConfig {
            grip_margin: margin,
            ..ControllersConfig::default()
        };
        let mut frags = FragmentSet::new();
        frags.insert(label.into(), fx.frags[label].clone());
        LearnedControllers::fit(&frags, &fx.model, &cfg).expect("fit")
    };
    for (margin, label) in [(2.0, "pick"), (2.0, "transport"), (10.0, "pick")] {
        let firm = fit(label, margin);
        let demos = force(&fit(label, 1.0), label);
        let want = (demos * margin).min(MAX_GRIP_FORCE);
        assert!(
            (force(&firm, label) - want).abs() < 1e-9,
            "{label} x{margin}: {} vs {want} (demos {demos})",
            force(&firm, label)
        );
    }
    let bad = ControllersConfig {
        grip_margin: 0.0,
        ..ControllersConfig::default()
    };
    assert!(bad.validate().is_err());
}

#[test]
fn regression_learned_transport_hit_table_a_in_the_heldout_layout() {
    // The held-out layout's doorway lies on the other side of TableA than in the demos: the
    // learned transport replayed the demos' way round TableA and cut its corner. With the
    // route split at via-points (`via_clearance`) it goes round; without, it hits TableA.
    let fx = fixture();
    let layout =
        Scenario::load(root().join("assets/scenarios/heldout/layout.toml")).expect("layout");
    let t = Task::load_for(root().join("assets/tasks/pick_place.toml"), &layout).expect("task");
    let cfg = EpisodeConfig::default();
    let hits = |controllers: &LearnedControllers| -> usize {
        let learned = Arc::new(controllers.clone());
        [3u64, 4]
            .iter()
            .filter(|&&seed| {
                let mut f =
                    LearnedFactory::new(learned.clone(), fx.model.clone(), cfg.world.control_dt());
                let r =
                    run_episode(&fx.model, &layout, &t, seed, &cfg, &mut f, None).expect("episode");
                r.actions
                    .iter()
                    .any(|a| a.name == "transport" && a.collision_with.as_deref() == Some("TableA"))
            })
            .count()
    };
    let mut without = (*fx.learned).clone();
    without.config.via_clearance = 0.0;
    assert_eq!(hits(&fx.learned), 0, "the transport went round TableA");
    assert!(
        hits(&without) > 0,
        "without via-points it hits TableA (the bug)"
    );
}

/// Runs the task's first actions with `controllers` in `scenario` at each of `seeds`; returns
/// the records.
fn learned_episodes(
    controllers: &LearnedControllers,
    scenario: &Scenario,
    task: &Task,
    seeds: &[u64],
) -> Vec<EpisodeRecord> {
    let fx = fixture();
    let cfg = EpisodeConfig::default();
    let learned = Arc::new(controllers.clone());
    seeds
        .iter()
        .map(|&seed| {
            let mut f =
                LearnedFactory::new(learned.clone(), fx.model.clone(), cfg.world.control_dt());
            run_episode(&fx.model, scenario, task, seed, &cfg, &mut f, None).expect("episode")
        })
        .collect()
}

#[test]
fn regression_the_learned_move_ended_beside_a_goal_off_to_the_side() {
    // A base at rest cannot move sideways: with TableA 0.45 m to the side of where the demos
    // had it, the learned move ended a few centimetres beside its work pose. The re-approach
    // (back up, drive in again) removes that.
    let fx = fixture();
    let text = std::fs::read_to_string(root().join("assets/scenarios/ser.toml")).expect("read");
    let marker = "name = \"TableA\"";
    let at = text.find(marker).expect("TableA") + marker.len();
    let moved = format!(
        "{}{}",
        &text[..at],
        text[at..].replacen("y = 0.0", "y = -0.45", 1)
    );
    let scenario =
        Scenario::from_toml_str(&moved, Path::new("ser-tablea-moved.toml")).expect("scn");
    let t = task("name = \"move\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n");
    let sideways = |c: &LearnedControllers| -> f64 {
        learned_episodes(c, &scenario, &t, &[1, 2, 3])
            .iter()
            .map(|r| {
                let a = &r.actions[0];
                let b = r.truth_base[a.end_step - 1];
                let g = a.targets.base_goal;
                (-g.yaw.sin() * (b[0] - g.x) + g.yaw.cos() * (b[1] - g.y)).abs()
            })
            .fold(0.0, f64::max)
    };
    let mut without = (*fx.learned).clone();
    without.config.reapproach_distance = 0.0;
    let (with, before) = (sideways(&fx.learned), sideways(&without));
    assert!(
        with < 0.015 && with < before,
        "largest sideways error at the goal: {with:.4} m with the re-approach, {before:.4} without"
    );
}

#[test]
fn regression_a_move_started_at_its_goal_drove_into_the_table() {
    // A move re-attempted where it already stands (recovery after a false alarm) replayed the
    // demos' way in from far off and drove into TableA: 50 of 50 collided in VeR. It docks now.
    let fx = fixture();
    let ser = Scenario::load(root().join("assets/scenarios/ser.toml")).expect("ser");
    let t = task(
        "name = \"move_twice\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n",
    );
    for r in learned_episodes(&fx.learned, &ser, &t, &[1, 2, 3]) {
        let (first, again) = (&r.actions[0], &r.actions[1]);
        assert!(
            first.success,
            "seed {}: the first move {:?}",
            r.seed, first.reason
        );
        assert!(
            again.success && again.collision_at.is_none(),
            "seed {}: the move started at its goal: {:?}, collision with {:?}",
            r.seed,
            again.reason,
            again.collision_with
        );
        // How far it strayed from where it started (truth).
        let b0 = r.truth_base[again.start_step];
        let strayed = r.truth_base[again.start_step..again.end_step]
            .iter()
            .map(|b| (b[0] - b0[0]).hypot(b[1] - b0[1]))
            .fold(0.0, f64::max);
        assert!(strayed < 0.05, "seed {}: strayed {strayed:.3} m", r.seed);
    }
}
