use super::*;

#[test]
fn regression_the_learned_transport_stalled_on_the_long_way_round_the_corner_door() {
    // The corner-door layout's transport planned 122 s of the demos' motion; at twice
    // their speed (61 s) it ran past the 60 s every action has, and 39 of 50 stalled.
    let cfg = ControllersConfig::default();
    assert_eq!((cfg.time_budget, cfg.settle_timeout), (50.0, 9.0));
    assert_eq!(budget_factor(40.0, &cfg), 1.0);
    // Fits at twice the speed: that floor holds (SeR and VeR routes are unchanged).
    assert_eq!(budget_factor(80.0, &cfg), 50.0 / 80.0);
    assert_eq!(budget_factor(108.0, &cfg), MIN_BUDGET_FACTOR);
    // Would end after 55 s even at twice the speed: fast enough to fit the budget. The
    // longer settle timeout does not move that line.
    assert_eq!(MAX_ROUTE_OVERRUN, 5.0);
    assert!(budget_factor(112.0, &cfg) < MIN_BUDGET_FACTOR);
    let f = budget_factor(121.7, &cfg);
    assert!((121.7 * f - 50.0).abs() < 1e-9, "{f}");
    assert_eq!(budget_factor(300.0, &cfg), MIN_LONG_ROUTE_FACTOR);
    let mut none = cfg.clone();
    none.time_budget = 0.0;
    assert_eq!(budget_factor(300.0, &none), 1.0);
}

/// Regression (session 18's trace): the eight-step task's `move_2` used its whole 50 s route
/// (the transport's, reversed) and stood 3.5 cm beside TableA's work pose, but a re-approach no
/// longer fitted the 5 s settle time: 11 of seed 0's 50 eight-step executions ended it off
/// target. With 9 s it fits.
#[test]
fn regression_move_2_had_no_time_left_to_re_approach() {
    let cfg = ControllersConfig::default();
    let goal = [2.0, 0.0, 0.0];
    let pose = [2.0, 0.035, 0.0];
    let d = Reapproach::new(pose, goal, track::reapproach_back(0.035, &cfg)).duration();
    // Decided half a second after the route ended at 49.8 s.
    let elapsed = 49.8 + REAPPROACH_AFTER_S;
    assert!(
        track::reapproach_in_time(elapsed, d, &cfg),
        "{d} s from {elapsed} s"
    );
    let five = ControllersConfig {
        settle_timeout: 5.0,
        ..cfg.clone()
    };
    assert!(
        !track::reapproach_in_time(elapsed, d, &five),
        "{d} s from {elapsed} s"
    );
    // Without a budget, always.
    let none = ControllersConfig {
        time_budget: 0.0,
        ..five
    };
    assert!(track::reapproach_in_time(1e6, d, &none));
}

#[test]
fn tangent_reference_heads_along_sideways_motion() {
    // Moving along +y at 0.3 m/s with the DMP heading 0: the reference turns to +y.
    let (p, _) = tangent_reference([0.0, 0.0, 0.0], [0.0, 0.3, 0.0], [0.0; 3]);
    assert!((p[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    // Backing up keeps the heading (the tangent is flipped to the closer direction).
    let (p, _) = tangent_reference([0.0, 0.0, 0.1], [-0.3, 0.0, 0.0], [0.0; 3]);
    assert!(p[2].abs() < 1e-12);
    // Standing (turning in place): the DMP's heading and turn rate are kept.
    let (p, v) = tangent_reference([1.0, 2.0, 0.4], [0.01, 0.0, 0.7], [0.0; 3]);
    assert_eq!((p[2], v[2]), (0.4, 0.7));
}

/// Backs a unicycle along -x at 0.12 m/s for 6 s after a reference with heading 0, from a
/// 0.05 rad heading error; returns the final heading and position error.
fn back_up(choose: impl Fn([f64; 3], [f64; 3], bool) -> bool) -> (f64, f64) {
    let dt = 0.02;
    let mut pose = [0.0, 0.0, 0.05];
    let mut rev = false;
    for k in 1..=300 {
        let t = k as f64 * dt;
        let (r, v) = ([-0.12 * t, 0.0, 0.0], [-0.12, 0.0, 0.0]);
        rev = choose(r, v, rev);
        let l = if rev { -0.15 } else { 0.15 };
        let (lin, ang) = point_tracking(r, v, pose, l, 2.0);
        pose = [
            pose[0] + lin * pose[2].cos() * dt,
            pose[1] + lin * pose[2].sin() * dt,
            pose[2] + ang * dt,
        ];
    }
    let err = (pose[0] + 0.12 * 6.0).hypot(pose[1]);
    (wrap_angle(pose[2]), err)
}

#[test]
fn regression_reversing_after_a_point_ahead_jackknifed() {
    // The bug: the point ahead, tracked while reversing, lets the heading run away.
    let (yaw, _) = back_up(|_, _, _| false);
    assert!(
        yaw.abs() > 0.5,
        "expected the heading to diverge, got {yaw}"
    );
    // The fix: a point behind while the reference backs up.
    let (yaw, err) = back_up(reversing);
    assert!(yaw.abs() < 0.01 && err < 0.01, "yaw {yaw} err {err}");
    // Hysteresis: creeping keeps the previous choice.
    assert!(reversing([0.0; 3], [-0.005, 0.0, 0.0], true));
    assert!(!reversing([0.0; 3], [-0.005, 0.0, 0.0], false));
    assert!(!reversing([0.0, 0.0, 3.0], [-0.3, 0.0, 0.0], true));
}

#[test]
fn regression_doorway_frames_swung_with_the_target_table() {
    // The inside waypoint's frame looked at the approach pose, which moves with the target
    // table in VeR: the doorway segment swung about the waypoint into the door jamb.
    let sc = planguard_sim::Scenario::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/scenarios/ser.toml"),
    )
    .expect("scenario");
    let draw = sc.draw(0);
    let from = [1.26, 0.0];
    let a = route_frames(&draw, from, [5.5, 0.2, 0.0], Some([-0.4, 0.0, 0.0]));
    let b = route_frames(&draw, from, [5.6, -0.6, 0.0], Some([-0.4, 0.0, 0.0]));
    assert_eq!(a.len(), 4, "two doorway waypoints, approach, goal: {a:?}");
    assert_eq!(a[..2], b[..2], "doorway frames must not depend on the goal");
    // Both look along the crossing (the door is in the x_min wall: +x).
    for f in &a[..2] {
        assert!(f[2].abs() < 1e-12, "{f:?}");
    }
    assert_ne!(a[2], b[2]);
}

/// A unicycle following a reference that drives along +x at 0.3 m/s for 2 s, then turns in
/// place to -pi/2 in 1.5 s while creeping on along +x (sideways to its new heading) at
/// 0.04 m/s for 4 s, then stands: a doorway waypoint reached from the side, as seed 1's
/// learned transport met it in the north-door layout. Tracked as `BaseController::track`
/// does with `cfg`; returns the final heading error and distance to the reference.
fn turn_at_a_waypoint(cfg: &ControllersConfig) -> (f64, f64) {
    let dt = 0.02;
    let kanayama = UnicycleTracker::default();
    let (mut pose, mut turn) = ([-0.05, 0.0, 0.0], false);
    let mut reference = [0.0; 3];
    let w_ref = -std::f64::consts::FRAC_PI_2 / 1.5;
    for k in 1..=500 {
        let t = k as f64 * dt;
        let velocity = match t {
            t if t < 2.0 => [0.3, 0.0, 0.0],
            t if t < 3.5 => [0.04, 0.0, w_ref],
            t if t < 6.0 => [0.04, 0.0, 0.0],
            _ => [0.0; 3],
        };
        for (r, v) in reference.iter_mut().zip(velocity) {
            *r += v * dt;
        }
        turn = turning(reference, velocity, pose, cfg, turn);
        let (v, w) = if turn {
            let c = kanayama.command(reference, velocity, pose);
            (c.linear, c.angular)
        } else {
            point_tracking(reference, velocity, pose, cfg.lookahead, cfg.point_gain)
        };
        let (v, w) = (
            v.clamp(-cfg.max_linear, cfg.max_linear),
            w.clamp(-cfg.max_angular, cfg.max_angular),
        );
        pose = [
            pose[0] + v * pose[2].cos() * dt,
            pose[1] + v * pose[2].sin() * dt,
            pose[2] + w * dt,
        ];
    }
    (
        wrap_angle(reference[2] - pose[2]).abs(),
        (reference[0] - pose[0]).hypot(reference[1] - pose[1]),
    )
}

#[test]
fn regression_the_base_reached_a_turning_reference_still_facing_the_old_way() {
    // The bug: the tracked point ahead of the base can be brought onto the reference's
    // point with the base still facing the old way, beside the reference (seed 1's learned
    // transport at the north-door layout's doorway: 11 of 20 ended off target).
    let off = ControllersConfig {
        turn_in_place_yaw: 0.0,
        ..ControllersConfig::default()
    };
    let (yaw, dist) = turn_at_a_waypoint(&off);
    assert!(
        yaw > 0.5 && dist > 0.05,
        "expected the heading left behind: yaw {yaw} dist {dist}"
    );
    // The fix: turn towards the heading while the reference stands. The sideways offset
    // the creep left is the next segment's to remove (its point tracking, driving).
    let (yaw, _) = turn_at_a_waypoint(&ControllersConfig::default());
    assert!(yaw < 0.16, "yaw {yaw}");
}

#[test]
fn turning_needs_a_standing_reference_and_has_hysteresis() {
    let cfg = ControllersConfig::default();
    let pose = [0.0; 3];
    assert!(turning([0.0, 0.0, 0.4], [0.0; 3], pose, &cfg, false));
    assert!(!turning([0.0, 0.0, 0.2], [0.0; 3], pose, &cfg, false));
    // Once turning, until half the threshold.
    assert!(turning([0.0, 0.0, 0.2], [0.0; 3], pose, &cfg, true));
    assert!(!turning([0.0, 0.0, 0.1], [0.0; 3], pose, &cfg, true));
    // A moving reference is tracked by its point, whatever the heading error.
    assert!(!turning([0.0, 0.0, 1.0], [0.1, 0.0, 0.0], pose, &cfg, true));
    // Off.
    let off = ControllersConfig {
        turn_in_place_yaw: 0.0,
        ..cfg
    };
    assert!(!turning([0.0, 0.0, 1.0], [0.0; 3], pose, &off, false));
}

#[test]
fn point_tracking_corrects_a_sideways_error_at_rest() {
    // Reference 5 cm to the left of a robot at rest, same heading: the robot turns left
    // (a Kanayama law with zero reference speed would not react to the sideways error).
    let (v, w) = point_tracking([0.0, 0.05, 0.0], [0.0; 3], [0.0; 3], 0.15, 2.0);
    assert!(v.abs() < 1e-12 && w > 0.5, "v {v} w {w}");
    // On the reference and moving with it: feed-forward only.
    let (v, w) = point_tracking(
        [1.0, 2.0, 0.3],
        [0.3 * 0.3f64.cos(), 0.3 * 0.3f64.sin(), 0.0],
        [1.0, 2.0, 0.3],
        0.15,
        2.0,
    );
    assert!((v - 0.3).abs() < 1e-12 && w.abs() < 1e-12);
}

#[test]
fn approach_split_ignores_standing_noise() {
    // 1 m straight at 1 cm per sample, then 100 samples of 5 mm jitter at the end.
    let mut poses: Vec<[f64; 3]> = (0..=100).map(|i| [i as f64 * 0.01, 0.0, 0.0]).collect();
    for k in 0..100 {
        let j = if k % 2 == 0 { 0.005 } else { -0.005 };
        poses.push([1.0, j, 0.0]);
    }
    let i = approach_split(&poses, 0, 0.4).expect("split");
    assert_eq!(i, 60, "the last sample 0.4 m before the end");
    assert_eq!(approach_split(&poses, 0, 0.0), None);
    assert_eq!(approach_split(&poses, 0, 5.0), None);
}

/// The acceleration `t` adds at frame-local position `p` and velocity `v`.
fn avoidance_at(t: &TableAvoidance, p: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    let mut out = [0.0; 3];
    let (pos, vel) = (p.to_vec(), v.to_vec());
    let c = planguard_dmp::CouplingContext {
        t: 0.0,
        phase: 1.0,
        tau: 1.0,
        position: &pos,
        velocity: &vel,
        start: &pos,
        goal: &pos,
    };
    planguard_dmp::CouplingTerm::add_acceleration(t, &c, &mut out);
    out
}

#[test]
fn table_avoidance_pushes_away_only_near_a_table() {
    let t = TableAvoidance {
        frame: [0.0, 0.0, std::f64::consts::FRAC_PI_2],
        rects: vec![[1.0, -0.5, 2.0, 0.5]],
        clearance: 0.45,
        gain: 6.0,
        damping: 4.0,
        steer: 0.0,
    };
    // Frame turned by 90 degrees: local (0, -0.8) is map (0.8, 0), 0.2 m from the table.
    let a = avoidance_at(&t, [0.0, -0.8, 0.0], [0.0; 3]);
    // Pushed towards map -x, i.e. local +y.
    assert!(a[1] > 1.0 && a[0].abs() < 1e-9, "{a:?}");
    // Far away: nothing.
    assert_eq!(avoidance_at(&t, [0.0, 2.0, 0.0], [0.0; 3]), [0.0; 3]);
}

/// Regression (session 5): VeR's learned transports hit TableA (13 of 50 at tuning seed
/// 2000) or stalled beside it, the push straight out of the table standing against the
/// DMP's pull to its goal behind it. The steering part slides the reference along the edge.
#[test]
fn table_avoidance_steers_along_the_edge_towards_the_goal() {
    // Unrotated frame at the goal (3, 3), up and right of a table at x 1..2; local
    // coordinates are the map's minus (3, 3).
    let t = TableAvoidance {
        frame: [3.0, 3.0, 0.0],
        rects: vec![[1.0, -0.5, 2.0, 0.5]],
        clearance: 0.55,
        gain: 20.0,
        damping: 4.0,
        steer: 10.0,
    };
    let beside = [0.8 - 3.0, -3.0, 0.0];
    // 0.2 m left of the table, standing: out (-x) and along the edge towards the goal (+y).
    let a = avoidance_at(&t, beside, [0.0; 3]);
    assert!(a[0] < 0.0 && a[1] > 0.0, "{a:?}");
    // Already sliding down (-y): it keeps sliding that way rather than reversing.
    let b = avoidance_at(&t, beside, [0.0, -0.3, 0.0]);
    assert!(b[1] < 0.0, "{b:?}");
    // Without steering, no push along the edge.
    let plain = TableAvoidance { steer: 0.0, ..t };
    let out = avoidance_at(&plain, beside, [0.0; 3]);
    assert!(out[1].abs() < 1e-12, "{out:?}");
}

/// A synthetic base fragment in SeR's map: the base drives along a straight line from
/// `from` to `to` (x, y) in 200 steps of 0.02 s, facing its way, arm swaying a little,
/// gripper open. `k` varies the demos slightly.
fn line_fragment(draw: &EpisodeDraw, k: usize, from: [f64; 2], to: [f64; 2]) -> ActionFragment {
    let cfg = ControllersConfig::default();
    let mut names = cfg.base_features.clone();
    names.extend(cfg.arm_features.iter().cloned());
    names.extend(cfg.finger_features.iter().cloned());
    let n = 200;
    let yaw = (to[1] - from[1]).atan2(to[0] - from[0]);
    let wobble = 0.01 * k as f64;
    let rows = (0..n)
        .map(|i| {
            let u = i as f64 / (n - 1) as f64;
            // Smooth start and stop, and a slight bow that differs per demo.
            let s = u * u * (3.0 - 2.0 * u);
            let bow = wobble * (std::f64::consts::PI * u).sin();
            let mut r = vec![
                from[0] + s * (to[0] - from[0]),
                from[1] + s * (to[1] - from[1]) + bow,
                yaw,
            ];
            r.push(0.3);
            r.extend((0..7).map(|j| 0.1 * j as f64 + 0.05 * (u + wobble).sin()));
            r.extend([0.05, 0.05]);
            r
        })
        .collect();
    ActionFragment {
        label: "move".into(),
        source: format!("demo {k}"),
        names,
        times: (0..n).map(|i| i as f64 * 0.02).collect(),
        rows,
        targets: ActionTargets {
            kind: planguard_sim::ActionKind::Move,
            name: "move".into(),
            target: "TableB".into(),
            table: "TableB".into(),
            base_goal: Pose2 {
                x: to[0],
                y: to[1],
                yaw,
            },
            cube: None,
            cube_pos: None,
            cube_yaw: 0.0,
            cube_size: 0.05,
            place_point: None,
        },
        draw: draw.clone(),
    }
}

fn ser_draw() -> EpisodeDraw {
    planguard_sim::Scenario::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/scenarios/ser.toml"),
    )
    .expect("scenario")
    .draw(0)
}

// SeR's room spans x 4..8 with the door in the x_min wall at y = 0.8: a line along y = 0.8
// from x = 2 to x = 6.5 enters the room through both doorway waypoints.
const OUTSIDE: [f64; 2] = [2.0, 0.8];
const INSIDE: [f64; 2] = [6.5, 0.8];

#[test]
fn regression_one_demo_with_another_route_failed_the_whole_base_fit() {
    // Fitting a base action failed with "has 1 route segments but the first demo has 4"
    // when one demo's route had another structure (here it starts inside the room, so it
    // never crosses the doorway). Now the majority's route is fitted and the odd demo is
    // left out, named in `skipped`, even when it is the first one.
    let draw = ser_draw();
    let cfg = ControllersConfig::default();
    let odd = line_fragment(&draw, 0, [5.0, -0.5], INSIDE);
    let crossing: Vec<ActionFragment> = (1..=3)
        .map(|k| line_fragment(&draw, k, OUTSIDE, INSIDE))
        .collect();
    let mut frags = vec![odd];
    frags.extend(crossing.iter().cloned());
    let m = BaseModel::fit("move", &frags, &cfg).expect("the majority's route fits");
    assert_eq!(
        m.skipped,
        vec!["demo 0: route goal (not crossing the doorway)".to_string()]
    );
    assert_eq!(m.enters_room, Some(true));
    let kinds: Vec<SegmentFrame> = m.segments.iter().map(|s| s.frame).collect();
    assert_eq!(kinds.len(), 4, "{kinds:?}");
    assert_eq!(kinds[0], SegmentFrame::Waypoint { index: 0 });
    assert_eq!(kinds[3], SegmentFrame::Goal);
    assert!(!m.reverse_segments.is_empty());
    // Exactly the model of the crossing demos alone: the odd one left no trace.
    let alone = BaseModel::fit("move", &crossing, &cfg).expect("crossing demos fit");
    assert_eq!(
        m,
        BaseModel {
            skipped: m.skipped.clone(),
            ..alone
        }
    );
}

#[test]
fn a_demo_crossing_the_doorway_the_other_way_is_skipped() {
    // Same segment count, other direction: its waypoint frames are the other way round, so
    // it must not be averaged into the entering route.
    let draw = ser_draw();
    let mut frags: Vec<ActionFragment> = (0..2)
        .map(|k| line_fragment(&draw, k, OUTSIDE, INSIDE))
        .collect();
    frags.push(line_fragment(&draw, 2, INSIDE, OUTSIDE));
    let m = BaseModel::fit("move", &frags, &ControllersConfig::default()).expect("fits");
    assert_eq!(m.skipped.len(), 1, "{:?}", m.skipped);
    assert!(
        m.skipped[0].starts_with("demo 2: route waypoint,waypoint,")
            && m.skipped[0].ends_with("(leaving the room)"),
        "{:?}",
        m.skipped
    );
    assert_eq!(m.enters_room, Some(true));
}

#[test]
fn a_tie_between_route_structures_is_an_error_naming_every_demo() {
    let draw = ser_draw();
    let frags = vec![
        line_fragment(&draw, 0, OUTSIDE, INSIDE),
        line_fragment(&draw, 1, [5.0, -0.5], INSIDE),
        line_fragment(&draw, 2, [5.0, -0.4], INSIDE),
        line_fragment(&draw, 3, OUTSIDE, INSIDE),
    ];
    let e = BaseModel::fit("move", &frags, &ControllersConfig::default()).unwrap_err();
    assert!(
        matches!(
            &e,
            ControllersError::NoMajorityStructure { what: "route", .. }
        ),
        "{e:?}"
    );
    let msg = e.to_string();
    for k in 0..4 {
        assert!(msg.contains(&format!("demo {k}")), "{msg}");
    }
    assert!(
        msg.contains("goal (not crossing the doorway) in demo 1, demo 2"),
        "{msg}"
    );
}
