//! Integration tests of the simulated world: determinism, grasp physics, base collisions,
//! sensors and bad input. Each runs in well under a few seconds in release.

use planguard_sim::*;
use std::path::{Path, PathBuf};

#[path = "common/grip.rs"]
mod grip;

fn asset(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets")
        .join(p)
}

fn setup() -> (Scenario, Task, RobotModel) {
    let s = Scenario::load(asset("scenarios/ser.toml")).unwrap();
    let t = Task::load_for(asset("tasks/pick_place.toml"), &s).unwrap();
    let m = RobotModel::load(asset("robots/fetch.urdf")).unwrap();
    (s, t, m)
}

fn move_pick_task() -> Task {
    Task::from_toml_str(
        "name = \"mp\"\n[[actions]]\nkind = \"move\"\ntarget = \"TableA\"\n[[actions]]\nkind = \"pick\"\ntarget = \"cube1\"\n",
        Path::new("mp.toml"),
    )
    .unwrap()
}

fn run(model: &RobotModel, draw: EpisodeDraw, task: &Task) -> EpisodeRecord {
    let cfg = EpisodeConfig::default();
    let mut f = ScriptedFactory::new(
        model.clone(),
        cfg.skills.clone(),
        0.0,
        draw.seed,
        cfg.world.control_dt(),
    );
    run_draw(model, draw, task, &cfg, &mut f, None).unwrap()
}

/// A draw with perfect localisation, the given grip friction and the tests' 0.3 kg cube.
fn clean_draw(s: &Scenario, friction: f64) -> EpisodeDraw {
    grip::clean_draw(s, friction, 0.3)
}

#[test]
fn same_seed_gives_bit_identical_trajectories() {
    let (s, t, m) = setup();
    let cfg = EpisodeConfig::default();
    let go = || {
        let mut f = ScriptedFactory::new(
            m.clone(),
            cfg.skills.clone(),
            0.3,
            11,
            cfg.world.control_dt(),
        );
        run_episode(&m, &s, &t, 11, &cfg, &mut f, None).unwrap()
    };
    let a = go();
    let b = go();
    assert!(a.steps > 1000, "episode too short: {}", a.steps);
    assert_eq!(a.states.len(), b.states.len());
    for (x, y) in a.states.iter().zip(&b.states) {
        assert!(x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()));
    }
    for (x, y) in a.truth_cubes.iter().zip(&b.truth_cubes) {
        assert!(x
            .iter()
            .flatten()
            .zip(y.iter().flatten())
            .all(|(p, q)| p.to_bits() == q.to_bits()));
    }
    assert_eq!(a.actions, b.actions);
    // A different seed gives a different trajectory.
    let mut f = ScriptedFactory::new(
        m.clone(),
        cfg.skills.clone(),
        0.3,
        12,
        cfg.world.control_dt(),
    );
    let c = run_episode(&m, &s, &t, 12, &cfg, &mut f, None).unwrap();
    assert_ne!(a.states.last(), c.states.last());
}

#[test]
fn high_friction_pick_succeeds_and_the_load_shows_in_the_sensors() {
    let (s, _, m) = setup();
    let r = run(&m, clean_draw(&s, 1.0), &move_pick_task());
    assert!(r.actions[0].success, "move: {:?}", r.actions[0].reason);
    assert!(r.actions[1].success, "pick: {:?}", r.actions[1].reason);
    // The held cube (0.3 kg) shows in the wrist force along the gripper's approach axis.
    let fx = r
        .feature_names
        .iter()
        .position(|n| n == "wrist_fx")
        .unwrap();
    let before = r.states[r.actions[1].start_step][fx];
    let after = r.states[r.actions[1].end_step - 1][fx];
    assert!(before.abs() < 1.5, "no load before the pick: {before}");
    assert!(after > 0.5 * 0.3 * 9.81, "held cube load: {after}");
    // The pair of fingers stays centred on the cube (regression: equal-force mirror finger let
    // the cube and both fingers drift sideways together).
    let rp = r
        .feature_names
        .iter()
        .position(|n| n == "finger_r_pos")
        .unwrap();
    let last = &r.states[r.actions[1].end_step - 1];
    assert!(
        (last[rp] - last[rp + 1]).abs() < 0.005,
        "fingers off centre: {} {}",
        last[rp],
        last[rp + 1]
    );
}

#[test]
fn very_low_friction_pick_slips() {
    let (s, _, m) = setup();
    let r = run(&m, clean_draw(&s, 0.05), &move_pick_task());
    assert!(r.actions[0].success);
    assert!(!r.actions[1].success);
    assert_eq!(r.actions[1].reason, Some(FailureReason::Slipped));
}

#[test]
fn driving_into_a_table_is_a_collision_that_stalls_the_base() {
    let (s, _, m) = setup();
    let draw = s.draw(0);
    let mut w = World::new(m.clone(), draw, WorldConfig::default()).unwrap();
    let mut cmd = RobotCommand::hold(WORK_TORSO, STOW_ARM);
    cmd.base_v = 0.5;
    let mut xs = Vec::new();
    for _ in 0..300 {
        w.step(&cmd).unwrap();
        xs.push(w.truth().base.x);
    }
    let c = w.collisions();
    assert!(!c.is_empty(), "no collision recorded");
    assert_eq!(c[0].obstacle, "TableA");
    let edge = 2.0 - 0.3 - m.base_radius;
    let last = *xs.last().unwrap();
    assert!(
        (last - edge).abs() < 0.01,
        "base at {last}, table edge contact at {edge}"
    );
    assert!(
        (xs[299] - xs[250]).abs() < 1e-6,
        "base still moving: stalled expected"
    );
    assert_eq!(w.truth().base_contact.as_deref(), Some("TableA"));
    // The wheels keep turning: odometry runs past the obstacle (drift), localisation does not.
    let obs = w.observe();
    assert!(obs.odom[0] > edge + 0.5, "odometry {}", obs.odom[0]);
    assert!((obs.loc[0] - last).abs() < 0.1);
}

#[test]
fn driving_into_a_wall_is_a_collision() {
    let (s, _, m) = setup();
    let mut draw = s.draw(0);
    draw.start = Pose2 {
        x: 3.0,
        y: -0.8,
        yaw: 0.0,
    };
    let mut w = World::new(m.clone(), draw, WorldConfig::default()).unwrap();
    let mut cmd = RobotCommand::hold(WORK_TORSO, STOW_ARM);
    cmd.base_v = 0.6;
    for _ in 0..250 {
        w.step(&cmd).unwrap();
    }
    assert_eq!(w.collisions()[0].obstacle, "wall_x_min_a");
    assert!(w.truth().base.x < 4.0 - 0.05 - m.base_radius + 0.005);
}

#[test]
fn non_finite_command_is_an_error_not_a_panic() {
    let (s, _, m) = setup();
    let mut w = World::new(m, s.draw(0), WorldConfig::default()).unwrap();
    let mut cmd = RobotCommand::hold(WORK_TORSO, STOW_ARM);
    cmd.arm[2] = f64::NAN;
    assert!(w.step(&cmd).is_err());
    cmd.arm[2] = 0.0;
    cmd.gripper = GripperCommand::Close {
        force: f64::INFINITY,
    };
    assert!(w.step(&cmd).is_err());
}

#[test]
fn observation_matches_layout_and_perception_is_optional() {
    let (s, _, m) = setup();
    let mut w = World::new(m.clone(), s.draw(0), WorldConfig::default()).unwrap();
    let o = w.observe();
    assert_eq!(o.to_vec(w.layout()).len(), w.layout().len());
    assert!(o.perception.is_none());
    let cfg = WorldConfig {
        object_perception: true,
        ..Default::default()
    };
    let mut w = World::new(m, s.draw(0), cfg).unwrap();
    let o = w.observe();
    assert_eq!(o.to_vec(w.layout()).len(), 45);
    let p = o.perception.unwrap();
    // The cube is 1.88 m ahead of the start: visible, roughly there.
    assert_eq!(p[4], 1.0);
    assert!((p[0] - 1.88).abs() < 0.2, "perceived x {}", p[0]);
}

/// The head camera read outside the state (recovery's lookup): the observation carries the
/// cube estimate, the state vector and every other sensor read exactly as with it off.
#[test]
fn head_camera_outside_the_state_changes_no_other_sensor() {
    let (s, t, m) = setup();
    let draw = s.draw(3);
    let cfg = EpisodeConfig::default();
    let mut cam = cfg.clone();
    cam.world.head_camera = true;
    let mut states = Vec::new();
    let mut seen = 0;
    for c in [&cfg, &cam] {
        let mut f = ScriptedFactory::new(
            m.clone(),
            c.skills.clone(),
            0.0,
            draw.seed,
            c.world.control_dt(),
        );
        let mut perceptions = 0;
        let mut hook = |v: &StepView| {
            if v.observation.perception.is_some() {
                perceptions += 1;
            }
            StepDecision::Continue
        };
        let rec = run_draw(&m, draw.clone(), &t, c, &mut f, Some(&mut hook)).unwrap();
        assert_eq!(
            rec.feature_names.len(),
            40,
            "the camera stays out of the state"
        );
        states.push(rec.states);
        seen = perceptions;
    }
    assert_eq!(
        states[0], states[1],
        "no sensor reads differently with the camera on"
    );
    assert!(seen > 100, "the camera was read: {seen} steps");
    // Serialised settings are unchanged while the camera is off.
    let json = serde_json::to_string(&cfg.world).unwrap();
    assert!(!json.contains("head_camera"), "{json}");
}

#[test]
fn regression_transport_route_drove_through_table_a() {
    let (s, _, m) = setup();
    let d = s.draw(0);
    let route = plan_path(&d, [0.9, 0.0], [5.0, 0.2], m.base_radius, 0.12);
    let mut prev = [0.9, 0.0];
    let t = d.table("TableA").unwrap();
    for p in route {
        // Sample the segment: never within the base radius of TableA.
        for k in 0..=50 {
            let a = k as f64 / 50.0;
            let x = prev[0] + a * (p[0] - prev[0]);
            let y = prev[1] + a * (p[1] - prev[1]);
            let cx = x.clamp(t.x - t.length / 2.0, t.x + t.length / 2.0);
            let cy = y.clamp(t.y - t.width / 2.0, t.y + t.width / 2.0);
            assert!(
                ((x - cx).powi(2) + (y - cy).powi(2)).sqrt() > m.base_radius,
                "route touches TableA at ({x}, {y})"
            );
        }
        prev = p;
    }
}

#[test]
fn summary_and_map_of_a_short_batch() {
    let (s, _, m) = setup();
    let task = move_pick_task();
    let cfg = EpisodeConfig::default();
    let recs = run_batch(&m, &s, &task, 3, 2, &cfg).unwrap();
    let sum = RunSummary::from_records(&task, &recs);
    assert_eq!(sum.episodes, 2);
    assert_eq!(sum.actions[0].attempts, 2);
    let svg = render_map(&recs, &m);
    assert!(svg.starts_with("<svg") && svg.contains("TableA") && svg.contains("<path"));
    let dir = std::env::temp_dir().join("planguard_sim_map_test.svg");
    write_map(&recs, &m, &dir).unwrap();
    assert!(std::fs::read_to_string(&dir).unwrap().ends_with("</svg>\n"));
}

#[test]
fn robot_without_finger_joints_is_rejected_with_the_file_name() {
    let text = std::fs::read_to_string(asset("robots/fetch.urdf")).unwrap();
    let cut = text.find("<joint name=\"r_gripper_finger_joint\"").unwrap();
    let end = text.find("</robot>").unwrap();
    let bad = format!("{}{}", &text[..cut], &text[end..]);
    let e = RobotModel::from_urdf_str(&bad, Path::new("nofingers.urdf"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nofingers.urdf") && e.contains("finger"), "{e}");
}

#[test]
fn unreachable_target_marks_the_episode_invalid() {
    let (s, t, m) = setup();
    let mut d = s.draw(0);
    // A cube on a 2 m high table cannot be picked from the floor.
    for tb in d.tables.iter_mut().filter(|tb| tb.name == "TableA") {
        tb.height = 2.0;
    }
    d.cubes[0].z = 2.025;
    let msg = unreachable_target(&t, &d, &m, &SkillParams::default()).expect("unreachable");
    assert!(
        msg.contains("pick") && msg.contains("out of reach"),
        "{msg}"
    );
    let r = run(&m, d, &t);
    assert!(r
        .invalid
        .as_deref()
        .is_some_and(|w| w.contains("out of reach")));
    assert!(r.actions.is_empty());
    // The shipped scenarios are reachable.
    assert!(unreachable_target(&t, &s.draw(0), &m, &SkillParams::default()).is_none());
}

#[test]
fn regression_speculative_contacts_counted_as_touching() {
    // Open fingers hovering 1.5 cm from the sides of a 7 cm cube: rapier reports speculative
    // contacts for the pads, but nothing touches until the fingers close.
    let (s, _, m) = setup();
    let mut d = clean_draw(&s, 0.8);
    d.cubes[0].size = 0.07;
    d.cubes[0].z = 0.72 + 0.035;
    d.start = Pose2 {
        x: 1.26,
        y: 0.0,
        yaw: 0.0,
    };
    let mut w = World::new(m.clone(), d.clone(), WorldConfig::default()).unwrap();
    let c = &d.cubes[0];
    let target = Iso3::new(
        robot::top_down(std::f64::consts::FRAC_PI_2),
        [c.x - 1.26, 0.0, c.z + 0.01],
    );
    let (q, err) = m.ik(WORK_TORSO, &target, &STOW_ARM, &STOW_ARM);
    assert!(err < 1e-3);
    // Arrive from above: first hover high, then descend.
    let mut above = target;
    above.trans[2] += 0.15;
    let (qa, _) = m.ik(WORK_TORSO, &above, &STOW_ARM, &STOW_ARM);
    for (goal, n) in [(qa, 200), (q, 150)] {
        for _ in 0..n {
            w.step(&RobotCommand::hold(WORK_TORSO, goal)).unwrap();
        }
    }
    let t = w.truth();
    let cube = t.cube("cube1").unwrap();
    assert!(
        !cube.touch_r && !cube.touch_l,
        "open pads 1.5 cm away reported as touching"
    );
    assert_eq!(cube.support, Support::Table("TableA".into()));
    let mut cmd = RobotCommand::hold(WORK_TORSO, q);
    cmd.gripper = GripperCommand::Close { force: 20.0 };
    for _ in 0..75 {
        w.step(&cmd).unwrap();
    }
    let t = w.truth();
    let cube = t.cube("cube1").unwrap();
    assert!(cube.pinched(), "closed fingers should touch the cube");
}

#[test]
fn corrupt_draw_is_an_error_naming_the_field() {
    let (s, _, m) = setup();
    let mut d = s.draw(0);
    d.cubes[0].mass = f64::NAN;
    let e = World::new(m.clone(), d, WorldConfig::default())
        .err()
        .expect("NaN mass rejected")
        .to_string();
    assert!(e.contains("cubes.cube1") && e.contains("finite"), "{e}");
    let mut d = s.draw(0);
    d.tables[1].width = -1.0;
    assert!(World::new(m, d, WorldConfig::default()).is_err());
}

/// A world with the SeR cube (0.3 kg) grasped top-down (20 N) and lifted 15 cm, the robot at
/// its work pose in front of TableA; returns the world and the lifted arm posture.
fn holding_a_cube(friction: f64) -> (World, [f64; 7]) {
    let (s, _, m) = setup();
    let grip = grip::Grip {
        friction,
        force: 20.0,
        cube_mass: 0.3,
    };
    let (w, lifted) = grip::holding_a_cube(&s, &m, grip);
    assert!(grip::cube_held(&w), "cube not lifted");
    (w, lifted)
}

#[test]
fn regression_recycled_grip_contacts_let_the_cube_creep_out() {
    // 20 s of turning in place at 0.8 rad/s, the direction reversed every 4 s, with a grip
    // (20 N, friction 1) that holds the 0.3 kg cube with a wide margin. Rapier's recycled
    // contacts kept the pads' solver arms frozen in world space while the cube turned with the
    // gripper: it crept 3 cm in 20 s (with friction 1 it was lost).
    let (mut w, lifted) = holding_a_cube(1.0);
    let before = grip::cube_in_gripper(&w);
    grip::turn_in_place(&mut w, lifted, 20.0, 0.8, 1000, |_, _| {});
    let after = grip::cube_in_gripper(&w);
    let moved = (0..3)
        .map(|i| (after[i] - before[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(w.truth().cube("cube1").unwrap().held(), "cube lost");
    assert!(moved < 0.003, "cube crept {moved:.4} m in the grip");
}

#[test]
fn regression_palm_quaternion_flip_threw_the_held_cube() {
    // A held cube carried through a full in-place turn of the base. Over a full turn the palm's
    // rotation quaternion, converted afresh from its matrix every substep, must change sign at
    // least once; rapier then gave the kinematic palm a spurious ~2 pi turn in one substep and
    // the cube was thrown out of the fingers at 2-4 m/s (most drops of the learned transport).
    let (mut w, lifted) = holding_a_cube(1.0);
    let close = GripperCommand::Close { force: 20.0 };
    // One full turn at 0.5 rad/s (about 12.6 s), then stop.
    let mut cmd = RobotCommand::hold(WORK_TORSO, lifted);
    cmd.gripper = close;
    cmd.base_omega = 0.5;
    let (mut top_speed, mut turned) = (0.0f64, 0.0f64);
    for k in 0..760 {
        if k == 660 {
            cmd.base_omega = 0.0;
        }
        w.step(&cmd).unwrap();
        let t = w.truth();
        turned += t.base_twist[1] * w.config().control_dt();
        top_speed = top_speed.max(t.cube("cube1").unwrap().speed());
    }
    assert!(
        turned > std::f64::consts::TAU,
        "turned only {turned:.2} rad"
    );
    let t = w.truth();
    let cube = t.cube("cube1").unwrap();
    // 0.5 rad/s at about 0.6 m gives 0.3 m/s; a thrown cube flies at metres per second.
    assert!(top_speed < 0.6, "cube thrown at {top_speed:.2} m/s");
    assert!(cube.held(), "cube lost during the turn: {cube:?}");
}

#[test]
fn regression_learned_transport_cut_table_a_in_the_heldout_layout() {
    // The held-out layout's doorway lies across TableA's line: from TableA's work pose the
    // straight way to the outside door waypoint runs through TableA.
    let s = Scenario::load(asset("scenarios/heldout/layout.toml")).unwrap();
    let d = s.draw(0);
    let t = d.table("TableA").unwrap();
    let from = [t.x - t.length / 2.0 - 0.34, t.y];
    let wp = door_route(&d, from, [6.0, 0.0])[0];
    let stand = t.distance_to(from);
    let via = via_points(&d, from, wp, 0.55, 0.3);
    assert!(
        !via.is_empty(),
        "the straight way is blocked, so there are via-points"
    );
    let mut prev = from;
    for p in via.iter().copied().chain([wp]) {
        for k in 0..=50 {
            let a = k as f64 / 50.0;
            let (x, y) = (
                prev[0] + a * (p[0] - prev[0]),
                prev[1] + a * (p[1] - prev[1]),
            );
            assert!(
                t.distance_to([x, y]) >= stand - 1e-2,
                "the way out cuts closer to TableA than the robot stood, at ({x}, {y}): {via:?}"
            );
        }
        prev = p;
    }
    // Where the straight line is free, nothing is added.
    assert!(via_points(&d, from, [from[0] - 1.0, from[1]], 0.55, 0.3).is_empty());
}

#[test]
fn regression_learned_transport_hit_the_walls_in_the_south_door_layout() {
    // With the doorway in the room's south wall, the way from TableA's work pose to the
    // outside door waypoint passes the room's south-west corner within centimetres; the
    // learned transport's shape hit the walls (38 of 50), and via-points went round tables
    // only. Walls are via-point obstacles too now.
    let s = Scenario::load(asset("scenarios/heldout/layout_south_door.toml")).unwrap();
    let d = s.draw(0);
    let t = d.table("TableA").unwrap();
    let from = [t.x - t.length / 2.0 - 0.34, t.y];
    let wp = door_route(&d, from, [6.7, -0.5])[0];
    let clearance = 0.55;
    let via = via_points(&d, from, wp, clearance, clearance);
    assert!(
        !via.is_empty(),
        "the straight way passes the corner too close"
    );
    let walls: Vec<_> = base_obstacles(&d).into_iter().filter(|o| o.wall).collect();
    let mut prev = from;
    for p in via.iter().copied().chain([wp]) {
        for k in 0..=50 {
            let a = k as f64 / 50.0;
            let q = [
                prev[0] + a * (p[0] - prev[0]),
                prev[1] + a * (p[1] - prev[1]),
            ];
            for w in &walls {
                // The door jambs beside the waypoint are kept at the distance it stands.
                let keep = clearance
                    .min(w.distance_to(wp) - 1e-3)
                    .min(w.distance_to(from));
                assert!(
                    w.distance_to(q) >= keep - 1e-2,
                    "the way passes {} at {:.3} m at {q:?}: {via:?}",
                    w.name,
                    w.distance_to(q)
                );
            }
        }
        prev = p;
    }
}

#[test]
fn regression_the_camera_followed_the_first_cube_only() {
    // Recovery could not look for the eight-step task's second cube: the head camera's one
    // estimate followed the first cube. Now it follows the cube it is pointed at.
    let (s, _, m) = setup();
    let cfg = WorldConfig {
        object_perception: true,
        ..Default::default()
    };
    let draw = s.draw(0);
    let (c1, c2) = (&draw.cubes[0], &draw.cubes[1]);
    assert!(
        (c1.y - c2.y).abs() > 0.1,
        "the cubes stand apart: {c1:?} {c2:?}"
    );
    let mut w = World::new(m, draw.clone(), cfg).unwrap();
    assert_eq!(w.tracked_cube(), Some(c1.name.as_str()));
    // Lateral offsets in the base frame (the robot starts facing +x with yaw 0), averaged
    // over a few frames against the camera's noise and dropouts.
    let lateral = |w: &mut World| {
        let ys: Vec<f64> = (0..20)
            .filter_map(|_| w.observe().perception.filter(|p| p[4] == 1.0).map(|p| p[1]))
            .collect();
        ys.iter().sum::<f64>() / ys.len() as f64
    };
    let first = lateral(&mut w);
    assert!(w.track_cube(&c2.name));
    let second = lateral(&mut w);
    assert!(
        ((second - first) - (c2.y - c1.y)).abs() < 0.05,
        "camera moved {} for cubes {} apart",
        second - first,
        c2.y - c1.y
    );
    assert!(!w.track_cube("no_such_cube"));
    assert_eq!(w.tracked_cube(), Some(c2.name.as_str()));
}
