//! How closely a fitted DMP reproduces its demo with few basis functions, on the curves
//! `scripts/peer_dmp.py` also fits with movement_primitives, so the two can be compared
//! (docs/controllers.md, "DMP fit quality").
//!
//! The figure is each DoF's RMS error between the rollout and the demo, as a fraction of that
//! DoF's range, worst DoF reported. movement_primitives 0.9.1 with 10 weights per DoF gives
//! 0.13% (min-jerk) and 0.74% (2-D wave) with its Euler integrator, 1.19% and 2.51% with RK4
//! (`python3 scripts/peer_dmp.py`). The last test checks `Dmp::without_forcing`, which goes
//! straight.

use std::f64::consts::PI;

use planguard_dmp::{Dmp, DmpConfig, Formulation, Regression, RolloutSpec, Trajectory};

/// 101 samples over 1 s of `f(t)`, one column per returned value.
fn curve(f: impl Fn(f64) -> Vec<f64>) -> Trajectory {
    let times: Vec<f64> = (0..=100).map(|k| k as f64 * 0.01).collect();
    let rows: Vec<Vec<f64>> = times.iter().map(|&t| f(t)).collect();
    let names = (0..rows[0].len()).map(|d| format!("q{d}")).collect();
    Trajectory::with_source(names, times, rows, "curve").unwrap()
}

/// Minimum jerk 0 -> 1.
fn min_jerk() -> Trajectory {
    curve(|s| vec![s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)])
}

/// The 2-D wave of movement_primitives' examples: `cos(2.5 pi t)`, `0.5 + cos(1.5 pi t)`.
fn wave_2d() -> Trajectory {
    curve(|t| vec![(2.5 * PI * t).cos(), 0.5 + (1.5 * PI * t).cos()])
}

/// Worst DoF's RMS reproduction error as a fraction of its range.
fn reproduction_error(config: &DmpConfig, demo: &Trajectory) -> f64 {
    let dmp = Dmp::fit(config, std::slice::from_ref(demo)).unwrap();
    let out = dmp
        .rollout(&RolloutSpec::new().with_dt(0.01).with_duration(1.0))
        .unwrap();
    assert_eq!(out.len(), demo.len());
    (0..demo.names().len())
        .map(|d| {
            let col = |t: &Trajectory| t.samples().iter().map(|r| r[d]).collect::<Vec<_>>();
            let (a, b) = (col(&out), col(demo));
            let rms = (a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum::<f64>()
                / a.len() as f64)
                .sqrt();
            let range = b.iter().cloned().fold(f64::MIN, f64::max)
                - b.iter().cloned().fold(f64::MAX, f64::min);
            rms / range
        })
        .fold(0.0, f64::max)
}

fn config(regression: Regression, formulation: Formulation) -> DmpConfig {
    DmpConfig::default()
        .with_basis(10)
        .with_regression(regression)
        .with_formulation(formulation)
}

/// movement_primitives' canonical system and widths: the phase decays to 0.01 at the end
/// (`alpha_x = ln 100`), and `h_i = 1 / (c_{i+1} - c_i)^2`, i.e. neighbours meet at `e^(-1/4)`.
fn peer_settings(config: DmpConfig) -> DmpConfig {
    config
        .with_alpha_x(100f64.ln())
        .with_overlap((-0.25f64).exp())
}

#[test]
fn least_squares_with_10_basis_functions_beats_movement_primitives_on_its_settings() {
    for formulation in [Formulation::Park2008, Formulation::Ijspeert] {
        let cfg = peer_settings(config(Regression::LeastSquares, formulation));
        let mj = reproduction_error(&cfg, &min_jerk());
        let wave = reproduction_error(&cfg, &wave_2d());
        println!("least squares, peer settings, {formulation:?}: min-jerk {mj:.5}, wave {wave:.5}");
        // The aims (0.2%, 0.5%) and movement_primitives' figures (0.13%, 0.74%).
        assert!(mj <= 0.0013, "{formulation:?}: min-jerk error {mj}");
        assert!(wave <= 0.005, "{formulation:?}: 2-D wave error {wave}");
    }
}

#[test]
fn least_squares_with_10_basis_functions_on_the_defaults() {
    // The default phase decays further (alpha_x 25/3, so a moved goal is reached on time), which
    // leaves fewer basis functions for the end of the motion: 0.18% and 0.66% here.
    let cfg = config(Regression::LeastSquares, Formulation::Park2008);
    let mj = reproduction_error(&cfg, &min_jerk());
    let wave = reproduction_error(&cfg, &wave_2d());
    println!("least squares, defaults: min-jerk {mj:.5}, 2-D wave {wave:.5}");
    assert!(mj <= 0.002, "min-jerk error {mj}");
    assert!(wave <= 0.0074, "2-D wave error {wave}");
}

#[test]
fn locally_weighted_regression_stays_available_and_smoother() {
    let cfg = config(Regression::LocallyWeighted, Formulation::Park2008);
    let mj = reproduction_error(&cfg, &min_jerk());
    let wave = reproduction_error(&cfg, &wave_2d());
    println!("locally weighted: min-jerk {mj:.5}, 2-D wave {wave:.5}");
    // The blend of wide, separately fitted Gaussians is smoother than the demo: percent-level
    // errors, far above the joint fit's.
    assert!(mj > 0.01 && wave > 0.01, "{mj} {wave}");
    let ls = reproduction_error(
        &config(Regression::LeastSquares, Formulation::Park2008),
        &min_jerk(),
    );
    assert!(
        ls < mj / 10.0,
        "least squares {ls} vs locally weighted {mj}"
    );
}

#[test]
fn more_basis_functions_do_not_hurt_the_joint_fit() {
    for n in [20, 30, 60] {
        let cfg = DmpConfig::default().with_basis(n);
        let err = reproduction_error(&cfg, &wave_2d());
        println!("least squares, {n} basis functions: 2-D wave {err:.5}");
        assert!(err <= 0.001, "{n} basis functions: {err}");
    }
}

#[test]
fn without_forcing_moves_straight_to_any_goal() {
    let dmp = Dmp::fit(&DmpConfig::default(), &[wave_2d()]).unwrap();
    let straight = dmp.without_forcing();
    assert!(straight.weights().iter().flatten().all(|w| *w == 0.0));
    let out = straight
        .rollout(
            &RolloutSpec::new()
                .with_start(vec![0.0, 0.0])
                .with_goal(vec![1.0, 2.0])
                .with_duration(2.0),
        )
        .unwrap();
    for r in out.samples() {
        assert!((r[1] - 2.0 * r[0]).abs() < 1e-9, "off the line: {r:?}");
    }
    let end = out.samples().last().unwrap();
    assert!(
        (end[0] - 1.0).abs() < 0.01 && (end[1] - 2.0).abs() < 0.01,
        "{end:?}"
    );
    // The learned DMP itself does not go straight there.
    let learned = dmp
        .rollout(
            &RolloutSpec::new()
                .with_start(vec![0.0, 0.0])
                .with_goal(vec![1.0, 2.0]),
        )
        .unwrap();
    assert!(learned
        .samples()
        .iter()
        .any(|r| (r[1] - 2.0 * r[0]).abs() > 0.1));
}
