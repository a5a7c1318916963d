//! Prints ground truth around a chosen time window of one episode (debugging aid).
//! `cargo run --release -p planguard-tools --bin sim_trace -- assets/scenarios/ver.toml 9 transport 0 1.0`
use planguard_sim::*;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let sc = Scenario::load(&a[1]).unwrap();
    let seed: u64 = a[2].parse().unwrap();
    let action = a[3].clone();
    let t0: f64 = a[4].parse().unwrap();
    let t1: f64 = a[5].parse().unwrap();
    let task = Task::load_for("assets/tasks/pick_place.toml", &sc).unwrap();
    let model = RobotModel::load("assets/robots/fetch.urdf").unwrap();
    let cfg = EpisodeConfig::default();
    let mut f = ScriptedFactory::new(
        model.clone(),
        cfg.skills.clone(),
        0.0,
        seed,
        cfg.world.control_dt(),
    );
    let mut start: Option<f64> = None;
    let mut hook = |v: &StepView| {
        if v.targets.name == action {
            let s = *start.get_or_insert(v.time);
            let dt = v.time - s;
            if dt >= t0 && dt <= t1 {
                let c = &v.truth.cubes[0];
                let g = v.truth.gripper.trans;
                println!(
                    "t+{dt:.2} cyaw {:.3} gyaw {:.3} grip ({:.3},{:.3},{:.3}) cube ({:.3},{:.3},{:.3}) up {} r{} l{} palm{} {:?} fingers {:.4} {:.4} q {:?}",
                    c.rot.yaw(), v.truth.gripper.rot.col(1)[1].atan2(v.truth.gripper.rot.col(1)[0]), g[0], g[1], g[2], c.pos[0], c.pos[1], c.pos[2], c.upright(), c.touch_r as u8, c.touch_l as u8, c.touch_palm as u8, c.support,
                    v.truth.fingers[0], v.truth.fingers[1], v.observation.q.map(|x| (x * 100.0).round() / 100.0)
                );
            }
        }
        StepDecision::Continue
    };
    let r = run_episode(
        &model,
        &sc,
        &task,
        episode_seed(0, seed as usize),
        &cfg,
        &mut f,
        Some(&mut hook),
    )
    .unwrap();
    println!(
        "cube size {:.4} mass {:.3} yaw {:.3}",
        r.draw.cubes[0].size, r.draw.cubes[0].mass, r.draw.cubes[0].yaw
    );
    for x in &r.actions {
        println!("{} {:?}", x.name, x.reason);
    }
}
