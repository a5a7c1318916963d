//! Looks at one carried cube closely: runs one episode with learned controllers (or the
//! scripted skills) and prints, every few control steps of the chosen action, the cube in the
//! gripper frame (position, tilt), the fingers (positions, motor forces, pad contacts), the
//! base twist and the cube's speed, so a drop can be traced to its physical cause.
//!
//! `cargo run --release -p planguard-tools --bin controllers_drop -- CONTROLLERS|scripted SCENARIO SEED [ACTION] [EVERY]`
//! e.g. `... -- /tmp/c1.json assets/scenarios/ser.toml 0 transport 5`

use planguard_controllers::{
    BaseController, BaseProgress, LearnedController, LearnedControllers, LearnedFactory,
};
use planguard_sim::{
    run_episode, ActionController, ActionTargets, ControlOutput, ControllerFactory, EpisodeConfig,
    EpisodeDraw, Observation, RobotModel, Scenario, ScriptedFactory, StepDecision, StepView, Task,
    DEFAULT_ROBOT,
};
use std::sync::{Arc, Mutex};

/// The learned controllers, with the base controllers shared so the hook can read their
/// progress.
struct Watched {
    inner: LearnedFactory,
    controllers: Arc<LearnedControllers>,
    dt: f64,
    base: Arc<Mutex<Option<BaseProgress>>>,
}

struct Shared(BaseController, Arc<Mutex<Option<BaseProgress>>>);

impl ActionController for Shared {
    fn start(&mut self, obs: &Observation, targets: &ActionTargets) {
        self.0.start(obs, targets);
    }
    fn step(&mut self, obs: &Observation) -> ControlOutput {
        let out = self.0.step(obs);
        *self.1.lock().expect("lock") = Some(self.0.progress());
        out
    }
}

impl ControllerFactory for Watched {
    fn make(
        &mut self,
        index: usize,
        targets: &ActionTargets,
        draw: &EpisodeDraw,
    ) -> Box<dyn ActionController> {
        match self.controllers.actions.get(targets.kind.label()) {
            Some(LearnedController::Base(b)) => {
                *self.base.lock().expect("lock") = None;
                let grip = self.inner.grip_estimate().clone();
                let c = Box::new(Shared(
                    BaseController::new(
                        b.clone(),
                        self.controllers.config.clone(),
                        draw.clone(),
                        self.dt,
                    )
                    .with_routes(self.controllers.base_routes(targets.kind.label())),
                    self.base.clone(),
                ));
                self.controllers.with_grip_feedback(c, &grip)
            }
            _ => self.inner.make(index, targets, draw),
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 4 {
        return Err(
            "usage: controllers_drop CONTROLLERS|scripted SCENARIO SEED [ACTION] [EVERY]".into(),
        );
    }
    let model = RobotModel::load(DEFAULT_ROBOT)?;
    let sc = Scenario::load(&a[2])?;
    let seed: u64 = a[3].parse()?;
    let action = a.get(4).cloned().unwrap_or_else(|| "transport".into());
    let every: usize = a.get(5).map_or(Ok(5), |s| s.parse())?;
    let task_file =
        std::env::var("PG_TASK").unwrap_or_else(|_| "assets/tasks/pick_place.toml".into());
    let task = Task::load_for(&task_file, &sc)?;
    let cfg = EpisodeConfig::default();
    let dt = cfg.world.control_dt();
    let progress: Arc<Mutex<Option<BaseProgress>>> = Arc::new(Mutex::new(None));
    let mut factory: Box<dyn ControllerFactory> = if a[1] == "scripted" {
        Box::new(ScriptedFactory::new(
            model.clone(),
            cfg.skills.clone(),
            0.0,
            seed,
            dt,
        ))
    } else {
        let c = Arc::new(LearnedControllers::load_json(&a[1])?);
        Box::new(Watched {
            inner: LearnedFactory::new(c.clone(), model.clone(), dt),
            controllers: c,
            dt,
            base: progress.clone(),
        })
    };
    let mut prev_g: Option<[f64; 3]> = None;
    let mut held_before = false;
    let mut contacts: Vec<(f64, String)> = Vec::new();
    let mut touching: Option<String> = None;
    let mut hook = |v: &StepView| {
        if v.truth.base_contact != touching {
            touching = v.truth.base_contact.clone();
            if let Some(o) = &touching {
                contacts.push((v.time, o.clone()));
            }
        }
        let g = v.truth.gripper;
        let gv = prev_g.map_or([0.0; 3], |p| {
            [
                (g.trans[0] - p[0]) / dt,
                (g.trans[1] - p[1]) / dt,
                (g.trans[2] - p[2]) / dt,
            ]
        });
        prev_g = Some(g.trans);
        if v.targets.name != action {
            return StepDecision::Continue;
        }
        let Some(c) = v.truth.cubes.first() else {
            return StepDecision::Continue;
        };
        let held = c.held();
        let inv = g.inverse();
        let rel = inv.apply(c.pos);
        let rrot = g.rot.transpose().mul(&c.rot);
        // Tilt of the cube in the gripper frame: the largest |cos| between a cube axis and a
        // gripper axis, per gripper axis (1 = aligned).
        let align: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| rrot.0[i][j].abs()).fold(0.0, f64::max))
            .collect();
        let changed = held != held_before;
        held_before = held;
        if v.step.is_multiple_of(every) || changed {
            if let Some(p) = *progress.lock().expect("lock") {
                let b = v.truth.base;
                let (dx, dy) = (p.reference[0] - b.x, p.reference[1] - b.y);
                let (s, c) = b.yaw.sin_cos();
                println!(
                    "   ref seg {}/{} t {:.1}/{:.1} ref ({:.3},{:.3},{:.2}) vel ({:+.2},{:+.2},{:+.2}) base ({:.3},{:.3},{:.2}) err along {:+.3} side {:+.3} yaw {:+.3} rev {} done {}",
                    p.segment, p.segments, p.t, p.duration, p.reference[0], p.reference[1], p.reference[2],
                    p.velocity[0], p.velocity[1], p.velocity[2], b.x, b.y, b.yaw,
                    c * dx + s * dy, -s * dx + c * dy,
                    planguard_sim::wrap_angle(p.reference[2] - b.yaw), p.reversing as u8, p.done as u8
                );
            }
            let o = v.observation;
            println!(
                "t {:6.2} base v {:+.3} w {:+.3} | grip v ({:+.2},{:+.2},{:+.2}) | cube in grip ({:+.4},{:+.4},{:+.4}) align ({:.3},{:.3},{:.3}) speed {:.3} angvel ({:+.2},{:+.2},{:+.2}) | fingers {:.4} {:.4} eff {:5.1} {:5.1} touch r{} l{} palm{} | held {} {:?} cmd {:?}",
                v.time,
                v.truth.base_twist[0],
                v.truth.base_twist[1],
                gv[0],
                gv[1],
                gv[2],
                rel[0],
                rel[1],
                rel[2],
                align[0],
                align[1],
                align[2],
                c.speed(),
                c.angvel[0],
                c.angvel[1],
                c.angvel[2],
                v.truth.fingers[0],
                v.truth.fingers[1],
                o.finger_effort[0],
                o.finger_effort[1],
                c.touch_r as u8,
                c.touch_l as u8,
                c.touch_palm as u8,
                held as u8,
                c.support,
                v.command.gripper,
            );
        }
        StepDecision::Continue
    };
    let r = run_episode(
        &model,
        &sc,
        &task,
        seed,
        &cfg,
        factory.as_mut(),
        Some(&mut hook),
    )?;
    let c = &r.draw.cubes[0];
    println!(
        "cube size {:.4} mass {:.3}; grip friction {:.3}, grip force gain {:.3}",
        c.size, c.mass, r.draw.physics.grip_friction, r.draw.physics.grip_force_gain
    );
    let cols = contacts.iter().map(|(t, o)| format!("{o} at {t:.1} s"));
    println!("collisions: {}", cols.collect::<Vec<_>>().join(", "));
    for x in &r.actions {
        let b = r.truth_base[x.end_step.saturating_sub(1).min(r.truth_base.len() - 1)];
        let g = x.targets.base_goal;
        println!(
            "{} {:?} {:.1}..{:.1} s lost {:?} collision {:?} end off goal {:.3} m {:.3} rad",
            x.name,
            x.reason,
            x.start_time,
            x.end_time,
            x.lost_at,
            x.collision_at,
            (b[0] - g.x).hypot(b[1] - g.y),
            planguard_sim::wrap_angle(b[2] - g.yaw)
        );
    }
    Ok(())
}
