//! Diagnostics for tuning failure rates: per-episode physical draws (grip friction, cube mass,
//! force gain, the resulting friction capacity 2·mu·F/(m·g), localisation bias) and each
//! action's outcome, base error and duration, then the summary.
//!
//! `cargo run --release -p planguard-tools --bin sim_diag -- assets/scenarios/ser.toml 100`
//! (set QUIET=1 for the summary only; SUBSTEPS / ITERS override the physics settings).
use planguard_sim::*;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scen = args
        .get(1)
        .cloned()
        .unwrap_or("assets/scenarios/ser.toml".into());
    let n: usize = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(20);
    let sc = Scenario::load(&scen).unwrap();
    let task = Task::load_for("assets/tasks/pick_place.toml", &sc).unwrap();
    let model = RobotModel::load("assets/robots/fetch.urdf").unwrap();
    let mut cfg = EpisodeConfig {
        stop_on_failure: true,
        ..Default::default()
    };
    if let Ok(v) = std::env::var("SUBSTEPS") {
        cfg.world.substeps = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("PERTURB") {
        cfg.perturb_scale = v.parse().unwrap();
        cfg.stop_on_failure = false;
    }
    if let Ok(v) = std::env::var("ITERS") {
        cfg.world.solver_iterations = v.parse().unwrap();
    }
    let t0 = std::time::Instant::now();
    let recs = run_batch(&model, &sc, &task, 0, n, &cfg).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let quiet = std::env::var("QUIET").is_ok();
    for r in recs.iter().filter(|_| !quiet) {
        let p = &r.draw.physics;
        let m = r.draw.cubes[0].mass;
        let cap = 2.0 * p.grip_friction * 10.0 * p.grip_force_gain / (m * 9.81);
        print!("seed {:>3} mu {:.2} m {:.2} gain {:.2} cap {:.2} rough {:.4} bias ({:+.3},{:+.3},{:+.3}) |", r.seed, p.grip_friction, m, p.grip_force_gain, cap, p.floor_roughness, p.loc_bias[0], p.loc_bias[1], p.loc_bias[2]);
        for a in &r.actions {
            let b = r.truth_base[a.end_step - 1];
            let g = a.targets.base_goal;
            let e = ((b[0] - g.x).powi(2) + (b[1] - g.y).powi(2)).sqrt();
            let held = r.truth_held[a.end_step - 1].is_some();
            print!(
                " {}:{} e={:.3} yaw={:+.3} h={} t={:.1}{}",
                a.name,
                a.reason.map_or("ok".into(), |x| x.to_string()),
                e,
                b[2] - g.yaw,
                held as u8,
                a.end_time - a.start_time,
                a.lost_at
                    .map_or(String::new(), |t| format!(" lost@{:.1}", t - a.start_time))
            );
        }
        println!();
    }
    let s = RunSummary::from_records(&task, &recs);
    for a in &s.actions {
        println!(
            "{:<10} {:>4} {:>4} {:>5.1}% {:?}",
            a.name,
            a.attempts,
            a.failures,
            100.0 * a.failures as f64 / a.attempts.max(1) as f64,
            a.reasons
        );
    }
    println!(
        "episodes {} with failure {} invalid {} sim {:.0}s wall {:.1}s",
        s.episodes, s.episodes_with_failure, s.invalid, s.sim_seconds, wall
    );
}
