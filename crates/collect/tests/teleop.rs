//! Integration tests of the demonstrations: the scripted teleoperator's datasets (hidden truth
//! labels, verdicts, a remote's piecewise-constant commands) and the keyboard session driven by
//! a scripted key sequence through the same loop as the terminal.

use std::path::{Path, PathBuf};

use planguard_collect::{collect, CollectConfig};
use planguard_collect::{
    map_key, run_keyboard, Input, Key, KeyboardSession, ScriptedKeys, SessionPhase,
};
use planguard_collect::{record_demos, DemoConfig};
use planguard_data::{validate, Dataset, DemoVerdict, EpisodeKind, UNLABELLED};
use planguard_sim::{EpisodeConfig, RobotModel, Scenario, Task};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("planguard-teleop-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn setup() -> (RobotModel, Scenario, Task) {
    let r = root();
    let model = RobotModel::load(r.join("assets/robots/fetch.urdf")).unwrap();
    let scenario = Scenario::load(r.join("assets/scenarios/ser.toml")).unwrap();
    let task = Task::load_for(r.join("assets/tasks/pick_place.toml"), &scenario).unwrap();
    (model, scenario, task)
}

/// Indices of the command columns.
const BASE_V: usize = 0;
const SHOULDER_LIFT: usize = 4;

#[test]
fn demos_hide_their_labels_keep_truth_and_carry_a_verdict() {
    let (model, scenario, task) = setup();
    let out = tmp("demos");
    let cfg = DemoConfig {
        count: 2,
        seed: 3,
        jobs: 2,
        ..Default::default()
    };
    let r = record_demos(&model, &scenario, &task, &out, &cfg, &|_, _| {}).unwrap();
    assert_eq!(r.episodes, 2);
    let v = validate(&out);
    assert!(v.is_valid(), "{:?}", v.problems);
    let ds = Dataset::open(&out).unwrap();
    assert!(ds.info().truth_labels);
    for m in ds.episodes() {
        assert_eq!(m.kind, EpisodeKind::Demo);
        let ep = ds.read_episode(m.episode_index).unwrap();
        assert!(
            ep.labels.iter().all(|&l| l == UNLABELLED),
            "visible labels leak"
        );
        assert!(ep.stages.iter().all(|s| s.is_none()));
        let truth = ep.truth_labels.as_ref().expect("truth labels");
        // The truth follows the task's actions in order: move, pick, transport, place.
        let mut runs: Vec<i32> = truth.clone();
        runs.dedup();
        assert_eq!(
            runs,
            vec![0, 1, 2, 3],
            "truth runs of demo {}",
            m.episode_index
        );
        let expected = if m.outcomes.iter().all(|o| o.success) && m.outcomes.len() == 4 {
            DemoVerdict::Success
        } else {
            DemoVerdict::Failure
        };
        assert_eq!(m.verdict, Some(expected), "the supervisor's verdict stands");
        assert_eq!(m.extra["collector"], "scripted_teleoperator");
    }
    // Resuming with the same count simulates nothing.
    let again = record_demos(&model, &scenario, &task, &out, &cfg, &|_, _| {}).unwrap();
    assert_eq!((again.written, again.skipped), (0, 2));
    let _ = std::fs::remove_dir_all(&out);
}

/// Distinct values of a column, rounded to 1e-6.
fn distinct(values: impl Iterator<Item = f32>) -> usize {
    let mut v: Vec<i64> = values.map(|x| (x as f64 * 1e6).round() as i64).collect();
    v.sort();
    v.dedup();
    v.len()
}

#[test]
fn demos_send_remote_commands_unlike_the_smooth_random_skills() {
    let (model, scenario, task) = setup();
    let demos = tmp("look-demo");
    let random = tmp("look-random");
    record_demos(
        &model,
        &scenario,
        &task,
        &demos,
        &DemoConfig {
            count: 1,
            seed: 4,
            jobs: 1,
            ..Default::default()
        },
        &|_, _| {},
    )
    .unwrap();
    collect(
        &model,
        &scenario,
        &task,
        &random,
        &CollectConfig {
            episodes: 1,
            seed: 4,
            jobs: 1,
            ..Default::default()
        },
        &|_, _| {},
    )
    .unwrap();
    let d = Dataset::open(&demos).unwrap().read_episode(0).unwrap();
    let r = Dataset::open(&random).unwrap().read_episode(0).unwrap();
    let col = |ep: &planguard_data::Episode, c: usize| -> Vec<f32> {
        (0..ep.len()).map(|t| ep.command(t)[c]).collect()
    };
    // A remote has a few speed levels; the scripted driver's speeds are continuous.
    let dv = distinct(col(&d, BASE_V).into_iter());
    let rv = distinct(col(&r, BASE_V).into_iter());
    assert!(dv <= 12, "demo base speeds take {dv} values");
    assert!(
        rv > 5 * dv,
        "random base speeds take only {rv} values (demo {dv})"
    );
    // Stop-and-look pauses: runs of at least 0.3 s with the base and every joint still, inside
    // the driving actions.
    let still = |t: usize| {
        let a = d.command(t);
        let b = d.command(t - 1);
        a[0] == 0.0 && a[1] == 0.0 && a.iter().zip(b).all(|(x, y)| x == y)
    };
    let truth = d.truth_labels.as_ref().unwrap();
    let mut pauses = 0;
    let mut run = 0;
    for (t, &label) in truth.iter().enumerate().skip(1) {
        if still(t) && (label == 0 || label == 2) {
            run += 1;
        } else {
            if run >= 15 {
                pauses += 1;
            }
            run = 0;
        }
    }
    assert!(
        pauses >= 2,
        "only {pauses} stop-and-look pauses while driving"
    );
    // Arm joint setpoints move at a constant rate (piecewise linear): the second difference of
    // the shoulder-lift setpoint is zero on most moving steps of the demo, not of the random run.
    let linear_share = |ep: &planguard_data::Episode| {
        let s = col(ep, SHOULDER_LIFT);
        let (mut moving, mut lin) = (0, 0);
        for t in 2..s.len() {
            let d1 = s[t] - s[t - 1];
            if d1.abs() > 1e-5 {
                moving += 1;
                if ((s[t] - s[t - 1]) - (s[t - 1] - s[t - 2])).abs() < 1e-5 {
                    lin += 1;
                }
            }
        }
        lin as f64 / moving.max(1) as f64
    };
    let (ld, lr) = (linear_share(&d), linear_share(&r));
    assert!(
        ld > 0.6 && lr < 0.4,
        "constant-rate share: demo {ld:.2}, random {lr:.2}"
    );
    let _ = std::fs::remove_dir_all(&demos);
    let _ = std::fs::remove_dir_all(&random);
}

#[test]
fn same_seed_same_demo() {
    let (model, scenario, _) = setup();
    let task = Task::from_toml_str(
        "name = \"move_only\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n",
        Path::new("move_only.toml"),
    )
    .unwrap();
    let a = tmp("same-a");
    let b = tmp("same-b");
    for (d, jobs) in [(&a, 1), (&b, 2)] {
        let cfg = DemoConfig {
            count: 2,
            seed: 9,
            jobs,
            ..Default::default()
        };
        record_demos(&model, &scenario, &task, d, &cfg, &|_, _| {}).unwrap();
    }
    let da = Dataset::open(&a).unwrap();
    let db = Dataset::open(&b).unwrap();
    assert_eq!(da.episodes(), db.episodes());
    for i in 0..2 {
        assert_eq!(da.read_episode(i).unwrap(), db.read_episode(i).unwrap());
    }
    // Different demos have different timing.
    assert_ne!(da.episodes()[0].length, da.episodes()[1].length);
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn key_bindings_cover_the_remote() {
    assert_eq!(map_key(Key::Up), Some(Input::Faster));
    assert_eq!(map_key(Key::Char('a')), Some(Input::TurnLeft));
    assert_eq!(map_key(Key::Char('7')), Some(Input::SelectJoint(6)));
    assert_eq!(map_key(Key::Char('+')), Some(Input::JointPlus));
    assert_eq!(map_key(Key::Char('c')), Some(Input::GripClose));
    assert_eq!(map_key(Key::Char('n')), Some(Input::NextAction));
    assert_eq!(map_key(Key::Esc), Some(Input::Quit));
    assert_eq!(map_key(Key::Char('%')), None);
}

#[test]
fn scripted_key_sequence_drives_records_and_saves_a_demo() {
    let (model, scenario, task) = setup();
    let cfg = EpisodeConfig::default();
    let mut s = KeyboardSession::new(&model, &scenario, &task, 0, &cfg).unwrap();
    // Drive forward at level 2 (0.25 m/s) for 2 s, stop; mark the end of "move"; raise the
    // torso, pick joint 2 (shoulder lift) and press + ten times; close the gripper; finish and
    // answer yes.
    let mut keys = vec![(0, Key::Up), (1, Key::Char('w')), (100, Key::Char(' '))];
    keys.push((150, Key::Char('n')));
    keys.push((151, Key::Char('u')));
    keys.push((152, Key::Char('2')));
    for k in 0..10 {
        keys.push((153 + k, Key::Char('+')));
    }
    keys.push((170, Key::Char('c')));
    keys.push((220, Key::Char('f')));
    keys.push((225, Key::Char('%'))); // ignored at the prompt
    keys.push((230, Key::Char('y')));
    let mut screen = Vec::new();
    let phase = run_keyboard(&mut s, &mut ScriptedKeys::new(keys), &mut screen, 10).unwrap();
    assert_eq!(phase, SessionPhase::Saved(DemoVerdict::Success));
    let text = String::from_utf8_lossy(&screen);
    assert!(text.contains("planguard teleop") && text.contains("cube1  on TableA"));
    assert!(text.contains("did the demo succeed?"));
    let rec = s.record();
    // 220 control steps ran before the prompt (the world pauses while asking).
    assert_eq!(rec.steps, 220);
    let x_end = rec.truth_base[149][0];
    assert!(
        (0.35..0.6).contains(&x_end),
        "the base drove {x_end:.2} m in 2 s at 0.25 m/s"
    );
    let ep = s.to_episode(0, DemoVerdict::Success).unwrap();
    assert_eq!(ep.meta.verdict, Some(DemoVerdict::Success));
    assert!(ep.labels.iter().all(|&l| l == UNLABELLED));
    let truth = ep.truth_labels.as_ref().unwrap();
    assert!(truth[..150].iter().all(|&l| l == 0), "move until n");
    assert!(truth[150..].iter().all(|&l| l == 1), "pick after n");
    assert_eq!(ep.meta.outcomes.len(), 2);
    assert_eq!(ep.meta.outcomes[0].action, "move");
    assert_eq!(
        (ep.meta.outcomes[1].span.start, ep.meta.outcomes[1].span.end),
        (150, 220)
    );
    // Commands: base speed 0.25 m/s while driving, torso raised, shoulder lift moved by ten
    // steps, gripper closed.
    assert_eq!(ep.command(50)[0], 0.25);
    assert_eq!(ep.command(120)[0], 0.0);
    let c = ep.command(219);
    assert!((c[2] - 0.32).abs() < 1e-6, "torso {}", c[2]);
    assert!(
        (c[SHOULDER_LIFT] - (-1.2 + 0.4)).abs() < 1e-5,
        "lift {}",
        c[SHOULDER_LIFT]
    );
    assert_eq!((c[10], c[11]), (1.0, 20.0));
    // The dataset accepts it.
    let out = tmp("keyboard");
    let info =
        planguard_collect::dataset_info(&planguard_sim::FeatureLayout::new(false), 50.0, true);
    let w = planguard_data::DatasetWriter::open_or_create(&out, info).unwrap();
    w.write_episode(&ep).unwrap();
    w.finish().unwrap();
    assert!(validate(&out).is_valid());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn quitting_or_a_closed_input_saves_nothing() {
    let (model, scenario, task) = setup();
    let cfg = EpisodeConfig::default();
    for keys in [vec![(5, Key::Up), (20, Key::Esc)], vec![(5, Key::Up)]] {
        let mut s = KeyboardSession::new(&model, &scenario, &task, 0, &cfg).unwrap();
        let mut screen = Vec::new();
        let phase = run_keyboard(&mut s, &mut ScriptedKeys::new(keys), &mut screen, 1).unwrap();
        assert_eq!(phase, SessionPhase::Discarded);
    }
}

/// `redo_failed`: a failed demo is done again with a fresh draw (as a person recording
/// demonstrations would), a successful one is kept as it came out; every failed attempt stays in
/// the dataset, labelled failure with the action that failed, before the attempt that ended the
/// demo (the paper's demos are "labeled as either success or failure"). With
/// `drop_failed_attempts` only the attempt that ended each demo is kept, at index `i` (the
/// behaviour before failed attempts were kept). Slippery, heavy cubes make some attempts fail
/// by physics.
#[test]
fn failed_demo_attempts_are_kept_before_the_redo_and_labelled_failure() {
    use planguard_collect::demo_attempt_seed;
    use planguard_collect::demo_episode_index;
    use planguard_sim::{episode_seed, Dist, DistKind};
    let (model, mut scenario, task) = setup();
    scenario.physics.grip_friction = Dist::Random(DistKind::Lognormal([0.2, 0.6]));
    scenario.physics.cube_mass = Dist::Random(DistKind::Uniform([0.5, 1.0]));
    let plain = tmp("redo-plain");
    let redone = tmp("redo-redone");
    let dropped = tmp("redo-dropped");
    let base = DemoConfig {
        count: 4,
        seed: 7,
        jobs: 2,
        ..Default::default()
    };
    let redo = DemoConfig {
        redo_failed: 3,
        ..base.clone()
    };
    let drop = DemoConfig {
        drop_failed_attempts: true,
        ..redo.clone()
    };
    let a = record_demos(&model, &scenario, &task, &plain, &base, &|_, _| {}).unwrap();
    let b = record_demos(&model, &scenario, &task, &redone, &redo, &|_, _| {}).unwrap();
    let c = record_demos(&model, &scenario, &task, &dropped, &drop, &|_, _| {}).unwrap();
    assert!(
        a.successful_demos < 4,
        "the slippery scene should fail some first attempts ({} of 4 succeeded)",
        a.successful_demos
    );
    assert!(b.successful_demos > a.successful_demos, "{b:?} vs {a:?}");
    assert_eq!(c.successful_demos, b.successful_demos);
    assert_eq!(c.episodes, 4, "only the attempt that ended each demo");
    let (pa, pb, pc) = (
        Dataset::open(&plain).unwrap(),
        Dataset::open(&redone).unwrap(),
        Dataset::open(&dropped).unwrap(),
    );
    let mut failed_kept = 0;
    for i in 0..4u64 {
        let first = episode_seed(7, i as usize);
        let ma = pa.episode_meta(i).unwrap();
        assert_eq!(ma.seed, first);
        assert!(ma.extra.get("redo_attempt").is_none());
        // Attempts 0..=k of demo i: failures, then the one that ended it.
        let attempts: Vec<_> = (0..=3)
            .filter_map(|k| pb.episode_meta(demo_episode_index(i, k, 3)).map(|m| (k, m)))
            .collect();
        let (k_end, m_end) = attempts.last().unwrap();
        assert_eq!(
            attempts.len() as u32,
            k_end + 1,
            "demo {i}: no gap in its attempts"
        );
        for (k, m) in &attempts {
            assert_eq!(m.seed, demo_attempt_seed(first, *k), "demo {i} attempt {k}");
            assert_eq!(m.extra["demo"].as_u64(), Some(i));
            if k < k_end {
                failed_kept += 1;
                assert_eq!(
                    m.verdict,
                    Some(DemoVerdict::Failure),
                    "demo {i} attempt {k}"
                );
                let failed = m.extra["failed_action"].as_str().unwrap();
                let first_failed = m.outcomes.iter().find(|o| !o.success).unwrap();
                assert_eq!(failed, first_failed.action, "demo {i} attempt {k}");
            }
        }
        assert!(
            *k_end == 3 || m_end.verdict == Some(DemoVerdict::Success),
            "demo {i}"
        );
        // Attempt 0 is the demo recorded without redos, bit for bit.
        assert_eq!(
            pa.read_episode(i).unwrap().states,
            pb.read_episode(demo_episode_index(i, 0, 3)).unwrap().states
        );
        // Dropping the failed attempts keeps the same final attempt, at index i.
        let md = pc.episode_meta(i).unwrap();
        assert_eq!(md.seed, m_end.seed, "demo {i}");
        assert_eq!(
            pc.read_episode(i).unwrap().states,
            pb.read_episode(m_end.episode_index).unwrap().states
        );
    }
    assert!(failed_kept > 0, "some failed attempt should have been kept");
    assert_eq!(b.episodes, 4 + failed_kept);
    // The index gaps are by design: validation passes without a warning about them.
    let v = planguard_data::validate(&redone);
    assert!(v.is_valid() && v.warnings.is_empty(), "{v:?}");
    // A rerun finds every demo ended and simulates nothing.
    let again = record_demos(&model, &scenario, &task, &redone, &redo, &|_, _| {}).unwrap();
    assert_eq!((again.written, again.episodes), (0, b.episodes));
    // Resuming with another redo setting is refused (the demos would differ).
    let err = record_demos(&model, &scenario, &task, &plain, &redo, &|_, _| {}).unwrap_err();
    assert!(err.to_string().contains("redo_failed"), "{err}");
    let err = record_demos(&model, &scenario, &task, &redone, &drop, &|_, _| {}).unwrap_err();
    assert!(err.to_string().contains("failed_attempts_kept"), "{err}");
    for d in [&plain, &redone, &dropped] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_grip_range_changes_only_the_operators_grip() {
    use planguard_collect::{TeleopStyle, DEFAULT_GRIP_RANGE, FIRM_GRIP_RANGE};
    use planguard_sim::Rng;
    for seed in 0..20 {
        let light = TeleopStyle::draw(&mut Rng::new(seed));
        let firm = TeleopStyle::draw_with_grip(&mut Rng::new(seed), FIRM_GRIP_RANGE);
        let [lo, hi] = FIRM_GRIP_RANGE;
        assert!((lo..=hi).contains(&firm.grip_force), "{}", firm.grip_force);
        let [dlo, dhi] = DEFAULT_GRIP_RANGE;
        assert!((dlo..=dhi).contains(&light.grip_force));
        // The same person otherwise: every other habit drawn from the same numbers.
        assert_eq!(
            TeleopStyle {
                grip_force: light.grip_force,
                ..firm.clone()
            },
            light
        );
        assert_eq!(
            TeleopStyle::draw_with_grip(&mut Rng::new(seed), DEFAULT_GRIP_RANGE),
            light,
            "the default range is the default style"
        );
    }
}

#[test]
fn firm_grip_demos_record_their_range_and_refuse_bad_or_mixed_ranges() {
    let (model, scenario, _) = setup();
    let task = Task::from_toml_str(
        "name = \"move_only\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n",
        Path::new("move_only.toml"),
    )
    .unwrap();
    let out = tmp("grip-range");
    let cfg = |grip| DemoConfig {
        count: 1,
        seed: 3,
        grip_force: grip,
        ..Default::default()
    };
    for bad in [[0.0, 10.0], [30.0, 20.0], [30.0, 61.0], [f64::NAN, 40.0]] {
        let e = record_demos(&model, &scenario, &task, &out, &cfg(Some(bad)), &|_, _| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("--grip-force") && e.contains("60"), "{e}");
        assert!(!out.exists(), "nothing written for {bad:?}");
    }
    record_demos(
        &model,
        &scenario,
        &task,
        &out,
        &cfg(Some([32.0, 44.0])),
        &|_, _| {},
    )
    .unwrap();
    let ds = Dataset::open(&out).unwrap();
    let m = ds.episode_meta(0).unwrap();
    assert_eq!(m.extra["grip_force"], serde_json::json!([32.0, 44.0]));
    let f = m.extra["teleop_style"]["grip_force"].as_f64().unwrap();
    assert!((32.0..=44.0).contains(&f), "{f}");
    // Appending demos of another grip to the same dataset is refused, naming the setting.
    let e = record_demos(
        &model,
        &scenario,
        &task,
        &out,
        &DemoConfig {
            count: 2,
            ..cfg(None)
        },
        &|_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("grip_force"), "{e}");
    let _ = std::fs::remove_dir_all(&out);
}
