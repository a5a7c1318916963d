//! A base-pose DMP learned from a unicycle demo, generalised to a new goal and tracked in closed
//! loop by a kinematic differential-drive robot through `UnicycleTracker`.

use planguard_dmp::{
    pose_from_frame, pose_to_frame, to_goal_frame, velocity_from_frame, wrap_angle, Dmp, DmpConfig,
    RolloutSpec, Trajectory, UnicycleTracker, BASE_POSE_DOFS,
};

/// Drives a unicycle forward while turning left, over 6 s: yaw from 3.0 through pi.
fn unicycle_demo() -> Trajectory {
    let dt = 0.02;
    let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 3.0f64);
    let mut times = Vec::new();
    let mut rows = Vec::new();
    for k in 0..=300 {
        let t = k as f64 * dt;
        times.push(t);
        rows.push(vec![x, y, wrap_angle(yaw)]);
        let bell = (std::f64::consts::PI * t / 6.0).sin().powi(2);
        let (v, w) = (0.6 * bell, 0.5 * bell);
        x += v * yaw.cos() * dt;
        y += v * yaw.sin() * dt;
        yaw += w * dt;
    }
    let names = BASE_POSE_DOFS.iter().map(|s| s.to_string()).collect();
    Trajectory::new(names, times, rows).unwrap()
}

/// Runs the robot (kinematic unicycle, 100 Hz) along a base DMP towards `goal`, starting
/// slightly off `start`. `goal_frame`: the DMP was fitted in the goal frame (see
/// `to_goal_frame`) and runs there. Returns (final position error, final yaw error, max lag).
fn drive(dmp: &Dmp, start: [f64; 3], goal: [f64; 3], goal_frame: bool) -> (f64, f64, f64) {
    let spec = if goal_frame {
        let local = pose_to_frame(start, goal);
        RolloutSpec::new()
            .with_start(local.to_vec())
            .with_goal(vec![0.0; 3])
    } else {
        RolloutSpec::new()
            .with_start(start.to_vec())
            .with_goal(goal.to_vec())
    };
    let mut run = dmp.runner(&spec).unwrap();
    let tracker = UnicycleTracker::default();
    let mut pose = [start[0] + 0.03, start[1] - 0.04, start[2] + 0.05];
    let dt = 0.01;
    let mut max_lag: f64 = 0.0;
    while run.state().t < dmp.default_duration() + 3.0 {
        let st = run.step(dt).unwrap().clone();
        let (p, v) = (&st.position, &st.velocity);
        let (ref_pose, ref_vel) = if goal_frame {
            (
                pose_from_frame([p[0], p[1], p[2]], goal),
                velocity_from_frame([v[0], v[1], v[2]], goal),
            )
        } else {
            ([p[0], p[1], p[2]], [v[0], v[1], v[2]])
        };
        let cmd = tracker.command(ref_pose, ref_vel, pose);
        assert!(cmd.linear.abs() <= 1.0 && cmd.angular.abs() <= 1.5);
        pose[0] += cmd.linear * pose[2].cos() * dt;
        pose[1] += cmd.linear * pose[2].sin() * dt;
        pose[2] += cmd.angular * dt;
        if st.t > 1.0 {
            max_lag = max_lag.max((ref_pose[0] - pose[0]).hypot(ref_pose[1] - pose[1]));
        }
    }
    let pos_err = (pose[0] - goal[0]).hypot(pose[1] - goal[1]);
    let yaw_err = wrap_angle(pose[2] - goal[2]).abs();
    (pos_err, yaw_err, max_lag)
}

#[test]
fn tracked_base_dmp_reaches_a_moved_goal_in_the_goal_frame() {
    let demo = unicycle_demo();
    let last = demo.samples()[demo.len() - 1].clone();
    let start = demo.samples()[0].clone();
    let start = [start[0], start[1], start[2]];
    // The target table moved: goal 0.3 m further along x and 0.2 m along y, yaw +0.2 rad.
    let goal = [last[0] + 0.3, last[1] + 0.2, wrap_angle(last[2] + 0.2)];

    let local = Dmp::fit(
        &DmpConfig::base_pose(),
        &[to_goal_frame(&demo, [0, 1, 2]).unwrap()],
    )
    .unwrap();
    let (pos_err, yaw_err, lag) = drive(&local, start, goal, true);
    assert!(pos_err < 0.01, "goal frame: position error {pos_err}");
    assert!(yaw_err < 0.05, "goal frame: yaw error {yaw_err}");
    // The lag is the sideways part of the reference early on (the new start, rotated into the
    // goal frame, is absorbed while driving); the robot catches up.
    assert!(lag < 0.3, "goal frame: tracking lag {lag}");

    // The same in map coordinates demands sideways motion near the end and misses the goal:
    // this is why base DMPs should run in the goal frame.
    let map = Dmp::fit(&DmpConfig::base_pose(), &[demo]).unwrap();
    let (map_err, _, _) = drive(&map, start, goal, false);
    assert!(
        map_err > 3.0 * pos_err,
        "map frame {map_err} vs goal frame {pos_err}"
    );
}

#[test]
fn frame_transforms_invert_each_other() {
    let frame = [1.0, -2.0, 2.5];
    let pose = [0.3, 0.7, -3.0];
    let back = pose_from_frame(pose_to_frame(pose, frame), frame);
    for k in 0..3 {
        assert!((back[k] - pose[k]).abs() < 1e-12);
    }
    // A point 1 m ahead of the frame is at local (1, 0).
    let ahead = [1.0 + 2.5f64.cos(), -2.0 + 2.5f64.sin(), 2.5];
    let l = pose_to_frame(ahead, frame);
    assert!((l[0] - 1.0).abs() < 1e-12 && l[1].abs() < 1e-12 && l[2].abs() < 1e-12);
    let demo = unicycle_demo();
    let g = to_goal_frame(&demo, [0, 1, 2]).unwrap();
    assert!(g.samples().last().unwrap().iter().all(|v| v.abs() < 1e-12));
}

#[test]
fn tracker_refuses_bad_settings_and_indices() {
    let bad = UnicycleTracker {
        max_linear: 0.0,
        ..UnicycleTracker::default()
    };
    assert!(bad.validate().is_err());
    assert!(UnicycleTracker::default().validate().is_ok());
    let demo = unicycle_demo();
    let dmp = Dmp::fit(&DmpConfig::base_pose(), &[demo]).unwrap();
    let run = dmp.runner(&RolloutSpec::new()).unwrap();
    assert!(UnicycleTracker::default()
        .command_from_state(run.state(), [0, 1, 3], [0.0; 3])
        .is_err());
}
