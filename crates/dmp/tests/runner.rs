//! Step-wise execution: agreement with whole rollouts, re-targeting, measured-state feedback,
//! phase stopping, coupling terms and argument checks.

use planguard_dmp::{
    CouplingContext, Dmp, DmpConfig, DmpError, ObstacleAvoidance, RolloutSpec, Trajectory,
};

fn min_jerk(s: f64) -> f64 {
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// A planar straight-line base motion from (0, 0) to (2, 0) over 2 s.
fn line_dmp() -> Dmp {
    let times: Vec<f64> = (0..=100).map(|k| k as f64 * 0.02).collect();
    let rows = times
        .iter()
        .map(|t| vec![2.0 * min_jerk(t / 2.0), 0.0])
        .collect();
    let demo = Trajectory::new(vec!["x".into(), "y".into()], times, rows).unwrap();
    Dmp::fit(&DmpConfig::default(), &[demo]).unwrap()
}

fn run_until(run: &mut planguard_dmp::DmpRunner, t_end: f64, dt: f64) {
    while run.state().t < t_end - 1e-9 {
        run.step(dt).unwrap();
    }
}

#[test]
fn stepping_equals_the_whole_rollout_for_any_dt() {
    let dmp = line_dmp();
    for dt in [0.01, 0.033, 0.25] {
        let out = dmp.rollout(&RolloutSpec::new().with_dt(dt)).unwrap();
        let mut run = dmp.runner(&RolloutSpec::new().with_dt(dt)).unwrap();
        for (k, row) in out.samples().iter().enumerate().skip(1) {
            let h = out.times()[k] - out.times()[k - 1];
            run.step(h).unwrap();
            assert_eq!(&run.state().position, row, "dt {dt}, sample {k}");
        }
        assert_eq!(*out.times().last().unwrap(), 2.0);
    }
    // A coarse dt (10 Hz) still tracks the fine one: accuracy comes from the substeps.
    let fine = dmp.rollout(&RolloutSpec::new().with_dt(0.001)).unwrap();
    let coarse = dmp.rollout(&RolloutSpec::new().with_dt(0.1)).unwrap();
    for (t, row) in coarse.times().iter().zip(coarse.samples()) {
        let f = fine.sample_at(*t);
        assert!(
            (row[0] - f[0]).abs() < 1e-6,
            "t {t}: {} vs {}",
            row[0],
            f[0]
        );
    }
}

#[test]
fn retargeting_mid_way_reaches_the_new_goal_without_a_jump() {
    let dmp = line_dmp();
    let mut run = dmp.runner(&RolloutSpec::new()).unwrap();
    run_until(&mut run, 1.0, 0.01);
    let before = run.state().position.clone();
    run.set_goal(&[3.0, 1.0]).unwrap();
    assert_eq!(run.state().position, before, "re-targeting moved the state");
    // The motion stays continuous: the step right after re-targeting moves almost exactly as
    // far as the one before (only the acceleration changes), and it then reaches the new goal.
    let mut run_ref = dmp.runner(&RolloutSpec::new()).unwrap();
    run_until(&mut run_ref, 0.99, 0.01);
    let step_before =
        (before[0] - run_ref.state().position[0]).hypot(before[1] - run_ref.state().position[1]);
    run.step(0.01).unwrap();
    let p = &run.state().position;
    let step_after = (p[0] - before[0]).hypot(p[1] - before[1]);
    assert!(
        (step_after - step_before).abs() < 0.01,
        "{step_before} -> {step_after}"
    );
    run_until(&mut run, 3.0, 0.01);
    assert!(run.distance_to_goal() < 1e-2, "{}", run.distance_to_goal());
}

#[test]
fn goal_filter_removes_the_acceleration_step_of_a_retarget() {
    let dmp = line_dmp();
    let peak_accel_after_retarget = |filter: Option<f64>| {
        let mut run = dmp.runner(&RolloutSpec::new()).unwrap();
        run.set_goal_filter(filter).unwrap();
        run_until(&mut run, 1.0, 0.01);
        let before = run.state().acceleration[1];
        run.set_goal(&[2.0, 1.0]).unwrap();
        let mut peak: f64 = (run.state().acceleration[1] - before).abs();
        while run.state().t < 4.0 - 1e-9 {
            run.step(0.01).unwrap();
            peak = peak.max(run.state().acceleration[1].abs());
        }
        assert_eq!(run.goal_target(), &[2.0, 1.0]);
        (peak, run.distance_to_goal())
    };
    let (snap, end_snap) = peak_accel_after_retarget(None);
    let (glide, end_glide) = peak_accel_after_retarget(Some(12.5));
    assert!(glide < 0.5 * snap, "filtered peak {glide} vs {snap}");
    assert!(
        end_snap < 1e-2 && end_glide < 2e-2,
        "{end_snap} {end_glide}"
    );
}

#[test]
fn measured_state_feedback_continues_from_where_the_robot_is() {
    let dmp = line_dmp();
    let mut run = dmp.runner(&RolloutSpec::new()).unwrap();
    run_until(&mut run, 0.8, 0.01);
    // The robot was pushed sideways by 0.3 m and stopped.
    let p = run.state().position.clone();
    run.set_measured_state(&[p[0], 0.3], Some(&[0.0, 0.0]))
        .unwrap();
    assert_eq!(run.state().position[1], 0.3);
    run_until(&mut run, 4.0, 0.01);
    assert!(run.distance_to_goal() < 1e-3, "{}", run.distance_to_goal());
    // Wrong lengths and NaN are refused, naming the argument.
    let e = run.set_measured_state(&[0.0], None).unwrap_err();
    assert!(
        matches!(
            e,
            DmpError::DimensionMismatch {
                what: "measured position",
                expected: 2,
                found: 1
            }
        ),
        "{e}"
    );
    let e = run.set_measured_state(&[0.0, f64::NAN], None).unwrap_err();
    assert!(matches!(e, DmpError::InvalidArgument { .. }), "{e}");
}

#[test]
fn phase_stopping_waits_for_a_lagging_robot() {
    let dmp = line_dmp();
    let phase_after_lag = |gain: f64| {
        let mut run = dmp.runner(&RolloutSpec::new()).unwrap();
        run.set_phase_stop_gain(gain).unwrap();
        for _ in 0..50 {
            // The robot stays at the start: every tick it reports being back there.
            run.set_measured_state(&[0.0, 0.0], Some(&[0.0, 0.0]))
                .unwrap();
            run.step(0.01).unwrap();
        }
        run.state().phase
    };
    let free = phase_after_lag(0.0);
    let stopped = phase_after_lag(50.0);
    assert!(stopped > free, "phase {stopped} should lag {free}");
    assert!(run_err(&dmp));
}

fn run_err(dmp: &Dmp) -> bool {
    let mut run = dmp.runner(&RolloutSpec::new()).unwrap();
    matches!(
        run.set_phase_stop_gain(-1.0),
        Err(DmpError::InvalidArgument {
            what: "phase_stop_gain",
            ..
        })
    )
}

#[test]
fn obstacle_avoidance_bends_the_path_around_the_obstacle() {
    let dmp = line_dmp();
    let obstacle = [1.0, 0.02];
    let min_distance = |with: bool| {
        let mut run = dmp.runner(&RolloutSpec::new()).unwrap();
        if with {
            run.add_coupling(ObstacleAvoidance::new(vec![0, 1], obstacle.to_vec()));
        }
        let mut best = f64::INFINITY;
        while run.state().t < 4.0 {
            run.step(0.01).unwrap();
            let p = &run.state().position;
            best = best.min((p[0] - obstacle[0]).hypot(p[1] - obstacle[1]));
        }
        (best, run.distance_to_goal())
    };
    let (without, _) = min_distance(false);
    let (with, end) = min_distance(true);
    assert!(without < 0.03, "{without}");
    assert!(
        with > 3.0 * without && with > 0.08,
        "with {with}, without {without}"
    );
    assert!(end < 0.02, "still reaches the goal: {end}");
}

#[test]
fn closure_coupling_terms_are_applied() {
    let dmp = line_dmp();
    let mut run = dmp.runner(&RolloutSpec::new()).unwrap();
    // Push y upwards during the first half: the path leaves the line (the spring holds it at
    // about 2 / (K / tau^2) = 0.05), then returns to the goal.
    run.add_coupling(|c: &CouplingContext, out: &mut [f64]| {
        if c.t < 0.5 * c.tau {
            out[1] += 2.0;
        }
    });
    let mut peak: f64 = 0.0;
    while run.state().t < 4.0 {
        run.step(0.01).unwrap();
        peak = peak.max(run.state().position[1]);
    }
    assert!(peak > 0.03, "{peak}");
    assert!(run.distance_to_goal() < 0.01);
    run.clear_couplings();
}

#[test]
fn bad_rollout_arguments_are_refused() {
    let dmp = line_dmp();
    let e = dmp
        .rollout(&RolloutSpec::new().with_goal(vec![1.0]))
        .unwrap_err();
    assert!(
        matches!(e, DmpError::DimensionMismatch { what: "goal", .. }),
        "{e}"
    );
    let e = dmp
        .rollout(&RolloutSpec::new().with_duration(0.0))
        .unwrap_err();
    assert!(
        matches!(
            e,
            DmpError::InvalidArgument {
                what: "duration",
                ..
            }
        ),
        "{e}"
    );
    let e = dmp
        .rollout(&RolloutSpec::new().with_dt(f64::NAN))
        .unwrap_err();
    assert!(
        matches!(e, DmpError::InvalidArgument { what: "dt", .. }),
        "{e}"
    );
    let e = dmp
        .rollout(&RolloutSpec::new().with_start(vec![0.0, f64::INFINITY]))
        .unwrap_err();
    assert!(
        matches!(e, DmpError::InvalidArgument { what: "start", .. }),
        "{e}"
    );
    let mut run = dmp.runner(&RolloutSpec::new()).unwrap();
    assert!(run.step(-0.1).is_err() && run.set_duration(f64::NAN).is_err());
}

#[test]
fn same_inputs_give_bit_identical_results() {
    let a = line_dmp()
        .rollout(&RolloutSpec::new().with_goal(vec![1.0, 2.0]))
        .unwrap();
    let b = line_dmp()
        .rollout(&RolloutSpec::new().with_goal(vec![1.0, 2.0]))
        .unwrap();
    assert_eq!(a, b);
}
