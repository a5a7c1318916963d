//! Speed of the world on the 4-step task on one thread (the library twin of `planguard sim
//! bench`, usable while the CLI does not build): control steps/s and real-time factor, by wall
//! clock and by process CPU time.
//!
//! `cargo run --release -p planguard-sim --example bench -- 4`
use planguard_sim::*;

fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let Some(i) = stat.rfind(')') else { return 0.0 };
    let f: Vec<&str> = stat[i + 2..].split_whitespace().collect();
    let p = |k: usize| f.get(k).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (p(11) + p(12)) / 100.0
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(4);
    let sc = Scenario::load("assets/scenarios/ser.toml").unwrap();
    let task = Task::load_for("assets/tasks/pick_place.toml", &sc).unwrap();
    let model = RobotModel::load("assets/robots/fetch.urdf").unwrap();
    let cfg = EpisodeConfig {
        record_steps: false,
        ..Default::default()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let c0 = cpu_seconds();
    let t0 = std::time::Instant::now();
    let recs = pool
        .install(|| run_batch(&model, &sc, &task, 0, n, &cfg))
        .unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let cpu = cpu_seconds() - c0;
    let s = RunSummary::from_records(&task, &recs);
    println!(
        "{} episodes, {} control steps, {:.1} s simulated: wall {:.2} s ({:.0}x), cpu {:.2} s ({:.0}x), {:.0} control steps/s (cpu)",
        n,
        s.steps,
        s.sim_seconds,
        wall,
        s.sim_seconds / wall,
        cpu,
        s.sim_seconds / cpu,
        s.steps as f64 / cpu
    );
}
