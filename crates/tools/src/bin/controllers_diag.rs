//! Diagnostics of one learned-controller episode: per action, the outcome, duration and the
//! final base pose against its goal, plus the commanded and true base motion every second.
//!
//! `cargo run --release -p planguard-tools --bin controllers_diag -- [SEED] [ser|ver]`

use planguard_controllers::{
    fragments_from_records, ControllersConfig, LearnedControllers, LearnedFactory,
};
use planguard_sim::{
    run_episode, EpisodeConfig, RobotModel, Scenario, ScriptedFactory, Task, DEFAULT_ROBOT,
};
use std::sync::Arc;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let seed: u64 = args.get(1).map_or(Ok(0), |s| s.parse())?;
    let scen = args.get(2).map_or("ser", |s| s.as_str());
    let model = RobotModel::load(DEFAULT_ROBOT)?;
    let ser = Scenario::load("assets/scenarios/ser.toml")?;
    let sc = Scenario::load(format!("assets/scenarios/{scen}.toml"))?;
    let task = Task::load_for("assets/tasks/pick_place.toml", &ser)?;
    let run_task = match std::env::var("PG_TASK") {
        Ok(t) => Task::load_for(t, &ser)?,
        Err(_) => task.clone(),
    };
    let cfg = EpisodeConfig::default();
    let dt = cfg.world.control_dt();
    let mut records = Vec::new();
    let mut s = 10_000u64;
    while records.len() < 5 {
        let mut f = ScriptedFactory::new(model.clone(), cfg.skills.clone(), 0.0, s, dt);
        let r = run_episode(&model, &ser, &task, s, &cfg, &mut f, None)?;
        if !r.any_failure() {
            records.push(r);
        }
        s += 1;
    }
    let demo = &records[0];
    for a in &demo.actions {
        println!("demo {} {:.1}..{:.1} s", a.name, a.start_time, a.end_time);
    }
    let frags = fragments_from_records(&records, true);
    let learned = Arc::new(if let Some(p) = std::env::var_os("PG_CTL") {
        LearnedControllers::load_json(p)?
    } else {
        LearnedControllers::fit(&frags, &model, &ControllersConfig::default())?
    });
    for (l, c) in &learned.actions {
        match c {
            planguard_controllers::LearnedController::Base(b) => println!(
                "{l}: {} segments, durations {:?}, gripper closed {} force {:.1}",
                b.segments.len(),
                b.segments
                    .iter()
                    .map(|s| s.dmp.default_duration())
                    .collect::<Vec<_>>(),
                b.gripper_closed,
                b.grip_force
            ),
            planguard_controllers::LearnedController::Arm(a) => println!(
                "{l}: phases {:?} force {:.1}",
                a.phases
                    .iter()
                    .map(|p| (
                        p.name.clone(),
                        p.dmp.default_duration(),
                        p.gripper_closed,
                        p.target.position
                    ))
                    .collect::<Vec<_>>(),
                a.grip_force
            ),
        }
    }
    let mut f = LearnedFactory::new(learned, model.clone(), dt);
    let r = run_episode(&model, &sc, &run_task, seed, &cfg, &mut f, None)?;
    let li = r.feature_names.iter().position(|n| n == "loc_x").unwrap();
    for a in &r.actions {
        let tb = r.truth_base[a.end_step.saturating_sub(1).min(r.truth_base.len() - 1)];
        let g = a.targets.base_goal;
        println!(
            "{} {:?} {:.1}..{:.1} s, base end ({:.3},{:.3},{:.3}) goal ({:.3},{:.3},{:.3}) lost {:?} collision {:?}",
            a.name, a.reason, a.start_time, a.end_time, tb[0], tb[1], tb[2], g.x, g.y, g.yaw, a.lost_at, a.collision_at
        );
        if let Some(tc) = a.collision_at {
            if let Some(k) = r.time.iter().position(|&t| t >= tc) {
                let b = r.truth_base[k];
                println!(
                    "   collision at t {tc:.1}: base ({:.3},{:.3},{:.3})",
                    b[0], b[1], b[2]
                );
            }
        }
        if std::env::var_os("PG_CUBE").is_some() && a.name == "transport" {
            for k in (a.start_step..a.end_step.min(a.start_step + 600)).step_by(10) {
                let c = r.truth_cubes[k][0];
                let b = r.truth_base[k];
                let cm = &r.commands[k];
                println!(
                    "   t {:.1} cube ({:.3},{:.3},{:.3}) held {:?} base ({:.2},{:.2},{:.2}) v {:.2} w {:.2} arm [{:.2},{:.2},{:.2},{:.2},{:.2}]",
                    r.time[k], c[0], c[1], c[2], r.truth_held[k], b[0], b[1], b[2], cm[0], cm[1], cm[3], cm[4], cm[5], cm[6], cm[8]
                );
            }
        }
        let se = &r.states[a.end_step.saturating_sub(1).min(r.states.len() - 1)];
        println!(
            "   localisation at the end ({:.3},{:.3},{:.3})",
            se[li],
            se[li + 1],
            se[li + 2]
        );
        if std::env::var_os("PG_QUIET").is_some() {
            continue;
        }
        for k in (a.start_step..a.end_step).step_by(25) {
            let s = &r.states[k];
            let c = &r.commands[k];
            println!(
                "   t {:.1} loc ({:.3},{:.3},{:.3}) cmd v {:.2} w {:.2} torso {:.3} arm [{:.2},{:.2},{:.2},{:.2}] grip {} fingers {:.4}",
                r.time[k], s[li], s[li + 1], s[li + 2], c[0], c[1], c[2], c[3], c[4], c[6], c[8], c[10], s[32]
            );
        }
    }
    Ok(())
}
