//! Times fitting and rollout of an 8-DoF (torso + 7 arm joints) DMP and a 3-DoF base DMP.
//!
//! Run: `cargo run --release -p planguard-dmp --example bench`

use std::f64::consts::PI;
use std::time::Instant;

use planguard_dmp::{Dmp, DmpConfig, RolloutSpec, Trajectory, ARM_TORSO_DOFS, BASE_POSE_DOFS};

/// `k` synthetic demos of `names.len()` DoFs, `n` samples over `duration` seconds each.
fn demos(names: &[&str], k: usize, n: usize, duration: f64) -> Vec<Trajectory> {
    (0..k)
        .map(|j| {
            let times: Vec<f64> = (0..n)
                .map(|i| duration * i as f64 / (n - 1) as f64)
                .collect();
            let rows = times
                .iter()
                .map(|t| {
                    let s = t / duration;
                    let mj = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
                    (0..names.len())
                        .map(|d| {
                            let a = 0.3 + 0.1 * d as f64 + 0.01 * j as f64;
                            a * mj + 0.1 * (PI * s).sin().powi(3) * (d as f64 + 1.0).sin()
                        })
                        .collect()
                })
                .collect();
            Trajectory::new(names.iter().map(|s| s.to_string()).collect(), times, rows).unwrap()
        })
        .collect()
}

fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let start = Instant::now();
    let mut out = None;
    for _ in 0..reps {
        out = Some(f());
    }
    (start.elapsed().as_secs_f64() / reps as f64, out.unwrap())
}

fn main() {
    for (label, names, cfg) in [
        (
            "arm+torso (8 DoF)",
            &ARM_TORSO_DOFS[..],
            DmpConfig::arm_torso(),
        ),
        (
            "base pose (3 DoF)",
            &BASE_POSE_DOFS[..],
            DmpConfig::base_pose(),
        ),
    ] {
        let ds = demos(names, 5, 500, 5.0);
        let (t_fit, dmp) = time(20, || Dmp::fit(&cfg, &ds).unwrap());
        let spec = RolloutSpec::new().with_dt(0.01);
        let (t_roll, out) = time(20, || dmp.rollout(&spec).unwrap());
        let mut run = dmp.runner(&spec).unwrap();
        let (t_step, _) = time(500, || run.step(0.01).map(|s| s.t).unwrap());
        println!(
            "{label}: fit 5 demos x 500 samples, {} basis: {:.2} ms | rollout {} samples (5 s at 100 Hz): {:.2} ms | one 10 ms step: {:.1} us",
            dmp.basis().len(),
            1e3 * t_fit,
            out.len(),
            1e3 * t_roll,
            1e6 * t_step
        );
    }
}
