//! The DMP properties the issue asks for: reproduction, generalisation to new start/goal,
//! temporal scaling, pooling of several demos, bad input and yaw unwrapping.

use std::f64::consts::PI;

use planguard_dmp::{
    wrap_angle, Dmp, DmpConfig, DmpError, Formulation, RolloutSpec, Trajectory, BASE_POSE_DOFS,
};

/// Minimum-jerk blend 0 -> 1 over s in [0, 1].
fn min_jerk(s: f64) -> f64 {
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// A 3-DoF demo over `duration` seconds with `n` samples, starting at time `t0`:
/// x goes 0 -> 1 with a bump, y goes -0.5 -> 0.8 with a wiggle, z leaves and returns to 0.2.
fn demo(n: usize, duration: f64, t0: f64, perturb: f64) -> Trajectory {
    let times: Vec<f64> = (0..n)
        .map(|k| t0 + duration * k as f64 / (n - 1) as f64)
        .collect();
    let rows = times
        .iter()
        .map(|t| {
            let s = (t - t0) / duration;
            let bump = (PI * s).sin();
            vec![
                min_jerk(s) + (0.3 + perturb) * bump * bump,
                -0.5 + 1.3 * min_jerk(s) + 0.2 * (2.0 * PI * s).sin() * bump,
                0.2 + (0.5 - perturb) * bump * bump,
            ]
        })
        .collect();
    Trajectory::with_source(
        vec!["x".into(), "y".into(), "z".into()],
        times,
        rows,
        "synthetic",
    )
    .unwrap()
}

fn range(col: &[f64]) -> f64 {
    let lo = col.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = col.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    hi - lo
}

/// RMS over the reference's samples of (a(t) - reference(t)) for DoF d, `a` interpolated.
fn rms(a: &Trajectory, reference: &Trajectory, d: usize) -> f64 {
    let t0 = reference.times()[0];
    let sum: f64 = reference
        .times()
        .iter()
        .zip(reference.samples())
        .map(|(t, row)| (a.sample_at(t - t0)[d] - row[d]).powi(2))
        .sum();
    (sum / reference.len() as f64).sqrt()
}

#[test]
fn fitted_dmp_reproduces_its_demo_within_one_percent_of_range() {
    let demo = demo(201, 2.0, 0.0, 0.0);
    for (formulation, dofs) in [
        (Formulation::Park2008, vec![0, 1, 2]),
        // Ijspeert cannot represent z (g == y0 there): its forcing is scaled by zero.
        (Formulation::Ijspeert, vec![0, 1]),
    ] {
        let cfg = DmpConfig::default().with_formulation(formulation);
        let dmp = Dmp::fit(&cfg, std::slice::from_ref(&demo)).unwrap();
        let out = dmp.rollout(&RolloutSpec::new()).unwrap();
        assert_eq!(out.duration(), 2.0);
        for d in dofs {
            let err = rms(&out, &demo, d) / range(&demo.column(d));
            assert!(err < 0.01, "{formulation:?} dof {d}: RMS/range = {err}");
        }
    }
}

#[test]
fn ijspeert_new_start_and_goal_is_an_exact_affine_map_of_the_original() {
    let demo = demo(201, 2.0, 0.0, 0.0);
    let cfg = DmpConfig::default().with_formulation(Formulation::Ijspeert);
    let dmp = Dmp::fit(&cfg, &[demo]).unwrap();
    let (y0, g) = (dmp.default_start().to_vec(), dmp.default_goal().to_vec());
    let orig = dmp.rollout(&RolloutSpec::new()).unwrap();
    let (ny0, ng) = (vec![2.0, 1.0, -3.0], vec![0.5, 4.0, 1.0]);
    let moved = dmp
        .rollout(
            &RolloutSpec::new()
                .with_start(ny0.clone())
                .with_goal(ng.clone()),
        )
        .unwrap();
    assert_eq!(orig.times(), moved.times());
    // z has g == y0 in the demo, so its scale factor is undefined: check x and y.
    for d in 0..2 {
        let s = (ng[d] - ny0[d]) / (g[d] - y0[d]);
        for (a, b) in orig.samples().iter().zip(moved.samples()) {
            let mapped = ny0[d] + s * (a[d] - y0[d]);
            assert!(
                (b[d] - mapped).abs() < 1e-9,
                "dof {d}: {} vs {mapped}",
                b[d]
            );
        }
    }
}

#[test]
fn park_rollout_is_translation_invariant_and_reaches_a_new_goal() {
    let demo = demo(201, 2.0, 0.0, 0.0);
    let dmp = Dmp::fit(&DmpConfig::default(), &[demo]).unwrap();
    let orig = dmp.rollout(&RolloutSpec::new()).unwrap();
    let c = [1.5, -2.0, 0.25];
    let shift = |v: &[f64]| v.iter().zip(c).map(|(a, b)| a + b).collect::<Vec<_>>();
    let moved = dmp
        .rollout(
            &RolloutSpec::new()
                .with_start(shift(dmp.default_start()))
                .with_goal(shift(dmp.default_goal())),
        )
        .unwrap();
    for (a, b) in orig.samples().iter().zip(moved.samples()) {
        for d in 0..3 {
            assert!((b[d] - a[d] - c[d]).abs() < 1e-9);
        }
    }
    // A different goal (and start): the rollout starts there, keeps the demo's bump and ends
    // at the goal. The demo's z does not end at rest (its acceleration is 2.5 m/s^2 at the last
    // sample), so the forcing term still acts a little after tau: allow until 2 tau to settle.
    let (ny0, ng) = (vec![0.5, 0.0, 0.0], vec![2.0, 0.3, 0.0]);
    let spec = RolloutSpec::new()
        .with_start(ny0.clone())
        .with_goal(ng.clone())
        .with_duration(3.0);
    let out = dmp.rollout(&spec).unwrap();
    assert_eq!(out.samples()[0], ny0);
    let mut run = dmp.runner(&spec).unwrap();
    let mut at_tau = f64::NAN;
    while run.state().t < 6.0 - 1e-9 {
        run.step(0.01).unwrap();
        if (run.state().t - 3.0).abs() < 1e-6 {
            at_tau = run.distance_to_goal();
        }
    }
    assert!(at_tau < 0.03, "{at_tau}");
    assert!(run.distance_to_goal() < 2e-3, "{}", run.distance_to_goal());
    // z keeps its excursion of the demo (about 0.5 up and back), absolute in the Park form.
    let z_peak = out
        .column(2)
        .iter()
        .cloned()
        .fold(f64::NEG_INFINITY, f64::max);
    assert!((z_peak - 0.5).abs() < 0.03, "z peak {z_peak}");
}

#[test]
fn double_duration_matches_original_at_half_speed() {
    let demo = demo(201, 2.0, 0.0, 0.0);
    for formulation in [Formulation::Park2008, Formulation::Ijspeert] {
        let cfg = DmpConfig::default().with_formulation(formulation);
        let dmp = Dmp::fit(&cfg, std::slice::from_ref(&demo)).unwrap();
        let fast = dmp.rollout(&RolloutSpec::new().with_dt(0.01)).unwrap();
        // Same dt, so the integrator takes different substeps: differences are integration error.
        let slow = dmp
            .rollout(&RolloutSpec::new().with_duration(4.0).with_dt(0.01))
            .unwrap();
        assert_eq!(slow.len(), 401);
        let mut worst: f64 = 0.0;
        for (t, row) in slow.times().iter().zip(slow.samples()) {
            let expect = fast.sample_at(t / 2.0);
            // Compare only on the fast grid's exact sample times (no interpolation error).
            if ((t / 2.0) / 0.01 - ((t / 2.0) / 0.01).round()).abs() > 1e-6 {
                continue;
            }
            for d in 0..3 {
                worst = worst.max((row[d] - expect[d]).abs());
            }
        }
        assert!(worst < 1e-6, "{formulation:?}: worst difference {worst}");
    }
}

#[test]
fn k_demos_of_the_same_motion_fit_their_mean_motion() {
    // Three demos: different sample counts, time offsets and amplitudes whose mean is the
    // unperturbed demo. Perturbations are +0.1, -0.04, -0.06 (mean 0).
    let demos = [
        demo(101, 2.0, 0.0, 0.1),
        demo(161, 2.0, 5.0, -0.04),
        demo(257, 2.0, 11.3, -0.06),
    ];
    let mean = demo(201, 2.0, 0.0, 0.0);
    let pooled = Dmp::fit(&DmpConfig::default(), &demos).unwrap();
    assert_eq!(pooled.demo_count(), 3);
    let of_mean = Dmp::fit(&DmpConfig::default(), std::slice::from_ref(&mean)).unwrap();
    let a = pooled.rollout(&RolloutSpec::new()).unwrap();
    let b = of_mean.rollout(&RolloutSpec::new()).unwrap();
    for d in 0..3 {
        let err = rms(&a, &mean, d) / range(&mean.column(d));
        assert!(err < 0.01, "dof {d}: pooled vs mean demo RMS/range = {err}");
        let gap = rms(&a, &b, d) / range(&mean.column(d));
        assert!(gap < 0.005, "dof {d}: pooled vs mean-fitted DMP = {gap}");
        // And it is not just reproducing one of the demos.
        let err0 = rms(&a, &demos[0], d) / range(&demos[0].column(d));
        if d != 1 {
            assert!(err0 > 2.0 * err, "dof {d}: {err0} vs {err}");
        }
    }
}

#[test]
fn fragments_of_different_durations_are_time_normalised() {
    // The same path demonstrated fast (1 s) and slow (3 s): the fit is the path at the mean
    // duration of 2 s.
    let demos = [demo(81, 1.0, 0.0, 0.0), demo(241, 3.0, 7.0, 0.0)];
    let dmp = Dmp::fit(&DmpConfig::default(), &demos).unwrap();
    assert!((dmp.default_duration() - 2.0).abs() < 1e-12);
    let out = dmp.rollout(&RolloutSpec::new()).unwrap();
    let reference = demo(201, 2.0, 0.0, 0.0);
    for d in 0..3 {
        let err = rms(&out, &reference, d) / range(&reference.column(d));
        assert!(err < 0.01, "dof {d}: {err}");
    }
}

#[test]
fn yaw_is_unwrapped_across_plus_minus_pi() {
    // The base turns from yaw 2.8 through pi to -2.9 (wrapped), i.e. +0.58 rad, while moving.
    let n = 151;
    let times: Vec<f64> = (0..n).map(|k| 3.0 * k as f64 / (n - 1) as f64).collect();
    let rows: Vec<Vec<f64>> = times
        .iter()
        .map(|t| {
            let s = min_jerk(t / 3.0);
            vec![2.0 * s, 0.5 * s, wrap_angle(2.8 + (2.0 * PI - 5.7) * s)]
        })
        .collect();
    let demo = Trajectory::new(
        BASE_POSE_DOFS.iter().map(|s| s.to_string()).collect(),
        times,
        rows,
    )
    .unwrap();
    assert!(demo
        .samples()
        .windows(2)
        .any(|w| (w[1][2] - w[0][2]).abs() > 6.0));
    let dmp = Dmp::fit(&DmpConfig::base_pose(), std::slice::from_ref(&demo)).unwrap();
    let out = dmp.rollout(&RolloutSpec::new()).unwrap();
    let yaw = out.column(2);
    assert!(
        yaw.windows(2).all(|w| (w[1] - w[0]).abs() < 0.05),
        "yaw jumps"
    );
    let turn = yaw.last().unwrap() - yaw[0];
    assert!((turn - (2.0 * PI - 5.7)).abs() < 0.01, "turned {turn}");
    assert!((wrap_angle(*yaw.last().unwrap()) - (-2.9)).abs() < 0.01);
    // A wrapped goal given by the caller is resolved to the nearby representative.
    let spec = RolloutSpec::new()
        .with_start(vec![0.0, 0.0, 3.0])
        .with_goal(vec![1.0, 1.0, -3.0]);
    let out = dmp.rollout(&spec).unwrap();
    let yaw = out.column(2);
    assert!(
        yaw.iter().all(|y| *y > 2.9 && *y < 3.4),
        "yaw left (2.9, 3.4)"
    );
    // Without declaring yaw angular the same demo gives a near-full spin: the test can fail.
    let naive = Dmp::fit(&DmpConfig::default(), &[demo]).unwrap();
    let spin = naive.rollout(&RolloutSpec::new()).unwrap().column(2);
    assert!((spin.last().unwrap() - spin[0]).abs() > 5.0);
}

#[test]
fn fit_rejects_bad_demos_clearly() {
    assert!(matches!(
        Dmp::fit(&DmpConfig::default(), &[]),
        Err(DmpError::NoDemos)
    ));
    let two =
        Trajectory::new(vec!["x".into()], vec![0.0, 1.0], vec![vec![0.0], vec![1.0]]).unwrap();
    let e = Dmp::fit(&DmpConfig::default(), &[two]).unwrap_err();
    assert!(
        matches!(
            e,
            DmpError::TooFewSamples {
                found: 2,
                needed: 3,
                ..
            }
        ),
        "{e}"
    );
    let other = Trajectory::with_source(
        vec!["x".into(), "q".into(), "z".into()],
        vec![0.0, 1.0, 2.0],
        vec![vec![0.0; 3]; 3],
        "b.csv",
    )
    .unwrap();
    let e = Dmp::fit(&DmpConfig::default(), &[demo(11, 1.0, 0.0, 0.0), other]).unwrap_err();
    assert!(e.to_string().starts_with("b.csv: columns"), "{e}");
    let e = Dmp::fit(&DmpConfig::base_pose(), &[demo(11, 1.0, 0.0, 0.0)]).unwrap_err();
    assert!(
        matches!(e, DmpError::UnknownDof { ref name, .. } if name == "yaw"),
        "{e}"
    );
}

#[test]
fn bad_csv_files_give_errors_naming_file_and_line() {
    let dir = std::env::temp_dir().join(format!("planguard-dmp-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("noheader.csv", "0,1\n1,2\n", "noheader.csv: no header"),
        (
            "ragged.csv",
            "t,x,y\n0,1,2\n1,2\n",
            "ragged.csv: line 3: 2 fields",
        ),
        (
            "nan.csv",
            "t,x\n0,1\n1,nan\n",
            "nan.csv: line 3, column `x`",
        ),
        ("single.csv", "t,x\n0,1\n", "single.csv: 1 sample(s)"),
        (
            "order.csv",
            "t,x\n0,1\n1,2\n0.5,3\n",
            "order.csv: line 4: t = 0.5",
        ),
    ];
    for (name, text, expect) in cases {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        let e = Trajectory::read_csv(&path).unwrap_err().to_string();
        assert!(e.contains(expect), "{name}: `{e}` lacks `{expect}`");
    }
    let e = Trajectory::read_csv(dir.join("missing.csv")).unwrap_err();
    assert!(matches!(e, DmpError::Io { .. }) && e.to_string().contains("missing.csv"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn model_file_roundtrip_is_bit_exact_and_bad_files_are_rejected() {
    let dmp = Dmp::fit(
        &DmpConfig::base_pose(),
        &[{
            let d = demo(51, 1.0, 0.0, 0.0);
            let names = BASE_POSE_DOFS.iter().map(|s| s.to_string()).collect();
            Trajectory::new(names, d.times().to_vec(), d.samples().to_vec()).unwrap()
        }],
    )
    .unwrap();
    let dir = std::env::temp_dir().join(format!("planguard-dmp-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("dmp.json");
    dmp.save_json(&path).unwrap();
    let back = Dmp::load_json(&path).unwrap();
    assert_eq!(back, dmp);
    let a = dmp.rollout(&RolloutSpec::new()).unwrap();
    let b = back.rollout(&RolloutSpec::new()).unwrap();
    assert_eq!(a.samples(), b.samples());

    let text = std::fs::read_to_string(&path).unwrap();
    let load = |name: &str, body: String| {
        let p = dir.join(name);
        std::fs::write(&p, body).unwrap();
        Dmp::load_json(&p).unwrap_err()
    };
    let e = load("garbage.json", "{not json".into());
    assert!(matches!(e, DmpError::ModelParse { .. }), "{e}");
    let e = load("format.json", text.replace("planguard-dmp", "other"));
    assert!(matches!(e, DmpError::ModelFormat { .. }), "{e}");
    let e = load(
        "version.json",
        text.replace("\"version\": 1", "\"version\": 99"),
    );
    assert!(
        matches!(
            e,
            DmpError::ModelVersion {
                found: 99,
                supported: 1,
                ..
            }
        ),
        "{e}"
    );
    let e = load("missing.json", text.replace("\"duration\"", "\"durashun\""));
    assert!(matches!(e, DmpError::ModelParse { .. }), "{e}");
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["dmp"]["weights"][0].as_array_mut().unwrap().pop();
    let e = load("shape.json", v.to_string());
    assert!(matches!(e, DmpError::InvalidModel { .. }), "{e}");
    assert!(e.to_string().contains("shape.json"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn smoothing_window_makes_noisy_demos_fit() {
    // 1 mm uniform pseudo-noise (fixed LCG seed) on a 4 s demo sampled at 100 Hz.
    let mut state: u64 = 12345;
    let mut noise = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 3.464e-3
    };
    let clean = demo(401, 4.0, 0.0, 0.0);
    let rows = clean
        .samples()
        .iter()
        .map(|r| r.iter().map(|v| v + noise()).collect())
        .collect();
    let noisy = Trajectory::new(clean.names().to_vec(), clean.times().to_vec(), rows).unwrap();
    let error = |window: f64| {
        let cfg = DmpConfig::default().with_smoothing_window(window);
        let dmp = Dmp::fit(&cfg, std::slice::from_ref(&noisy)).unwrap();
        // Roll out between the clean end points, compare with the clean motion.
        let spec = RolloutSpec::new()
            .with_start(clean.samples()[0].clone())
            .with_goal(clean.samples()[400].clone());
        let out = dmp.rollout(&spec).unwrap();
        (0..3)
            .map(|d| rms(&out, &clean, d) / range(&clean.column(d)))
            .fold(0.0, f64::max)
    };
    let raw = error(0.0);
    let smoothed = error(0.2);
    assert!(raw > 0.01, "noise should hurt exact differences: {raw}");
    assert!(smoothed < 0.01, "smoothed fit error {smoothed}");
}

/// Regression: with the once-default `alpha_x = 4.6` (phase 0.01 at `tau`), a Park rollout to a
/// goal moved by 2 m was still 5 cm (2.5% of the move) short at `t = tau`, because the spring
/// lags the `K x (g - y0)` term's still-moving target. The default is now 25/3.
#[test]
fn regression_park_rollout_to_moved_goal_arrives_by_tau() {
    let times: Vec<f64> = (0..=200).map(|k| k as f64 * 0.02).collect();
    let rows = times
        .iter()
        .map(|t| {
            let s = t / 4.0;
            vec![2.0 * min_jerk(s) + 0.3 * (PI * s).sin().powi(3)]
        })
        .collect();
    let demo = Trajectory::new(vec!["x".into()], times, rows).unwrap();
    let end_error = |cfg: DmpConfig| {
        let dmp = Dmp::fit(&cfg, std::slice::from_ref(&demo)).unwrap();
        let out = dmp
            .rollout(&RolloutSpec::new().with_goal(vec![4.0]))
            .unwrap();
        (out.samples().last().unwrap()[0] - 4.0).abs()
    };
    let now = end_error(DmpConfig::default());
    assert!(
        now < 0.005 * 2.0,
        "default: {now} short of the moved goal at tau"
    );
    let old = end_error(DmpConfig::default().with_alpha_x(4.6));
    assert!(old > 0.02, "alpha_x 4.6 was {old} short (the bug)");
}

#[test]
fn regression_a_rollout_of_billions_of_samples_aborted_on_the_allocation() {
    // `dmp rollout --dt 1e-9 --duration 1000` asked for 8 TB and aborted with a backtrace.
    let dmp = Dmp::fit(&DmpConfig::default(), &[demo(100, 2.0, 0.0, 0.0)]).unwrap();
    let spec = RolloutSpec::new().with_duration(1000.0).with_dt(1e-9);
    match dmp.rollout(&spec) {
        Err(DmpError::InvalidArgument { what, message }) => {
            assert_eq!(what, "dt");
            assert!(message.contains("samples"), "{message}");
        }
        r => panic!("expected InvalidArgument, got {:?}", r.map(|t| t.len())),
    }
    // An ordinary rollout is unaffected.
    let ok = dmp.rollout(&RolloutSpec::new().with_dt(0.01)).unwrap();
    assert_eq!(ok.len(), 201);
}
