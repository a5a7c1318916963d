use planguard_sim::robot::RobotModel;
use planguard_sim::scenario::Scenario;
use planguard_sim::skills::{ActionController, ActionTargets, ScriptedController, SkillParams};
use planguard_sim::task::Task;
use planguard_sim::world::{World, WorldConfig};

fn main() {
    let seed: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(0);
    let sc = Scenario::load("assets/scenarios/ser.toml").unwrap();
    let task = Task::load_for("assets/tasks/pick_place.toml", &sc).unwrap();
    let model = RobotModel::load("assets/robots/fetch.urdf").unwrap();
    let draw = sc.draw(seed);
    println!("{:?}", draw.physics);
    let cfg = WorldConfig::default();
    let mut w = World::new(model.clone(), draw.clone(), cfg.clone()).unwrap();
    let p = SkillParams::default();
    let t0 = std::time::Instant::now();
    for i in 0..task.actions.len() {
        let tg = ActionTargets::compute(&task, i, &draw, &model, &p);
        let mut c = ScriptedController::new(
            tg.kind,
            p.clone(),
            model.clone(),
            draw.clone(),
            cfg.control_dt(),
        );
        let obs = w.observe();
        c.start(&obs, &tg);
        let mut obs = obs;
        let mut n = 0;
        loop {
            let out = c.step(&obs);
            if out.done {
                break;
            }
            w.step(&out.command).unwrap();
            obs = w.observe();
            n += 1;
            if n % 25 == 0 {
                let tr = w.truth();
                let cb = &tr.cubes[0];
                println!("{} t={:.2} base=({:.3},{:.3},{:.3}) grip=({:.3},{:.3},{:.3}) fingers={:.4},{:.4} cube=({:.3},{:.3},{:.3}) r{} l{} p{} {:?} ft=({:.2},{:.2},{:.2}) fe={:.1},{:.1} eff={:.2},{:.2}",
                  tg.name, tr.time, tr.base.x, tr.base.y, tr.base.yaw, tr.gripper.trans[0], tr.gripper.trans[1], tr.gripper.trans[2], tr.fingers[0], tr.fingers[1], cb.pos[0], cb.pos[1], cb.pos[2], cb.touch_r as u8, cb.touch_l as u8, cb.touch_palm as u8, cb.support,
                  obs.wrist_ft[0], obs.wrist_ft[1], obs.wrist_ft[2], obs.finger_effort[0], obs.finger_effort[1], obs.effort[1], obs.effort[3]);
            }
        }
        let tr = w.truth();
        println!(
            "END {} t={:.2} goal={:?} base={:?} held={:?} coll={:?}",
            tg.name,
            tr.time,
            tg.base_goal,
            tr.base,
            tr.held(),
            w.collisions()
        );
    }
    println!("wall {:?} sim {:.1}", t0.elapsed(), w.time());
}
