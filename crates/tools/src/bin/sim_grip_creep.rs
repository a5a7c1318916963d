//! Measures how far a held cube creeps in the fingers while the base turns in place (debugging
//! aid for the grip physics): grasps the SeR cube with a top-down grasp, lifts it, turns the
//! base at `W` rad/s for `T` seconds and prints the cube's position in the gripper frame.
//! The setup is the one of the grip regression tests (`crates/sim/tests/common/grip.rs`), with a 0.35 kg
//! cube and the friction and force given here.
//! `cargo run --release -p planguard-tools --bin sim_grip_creep -- [W] [T] [FRICTION] [FORCE]`
use planguard_sim::*;

#[path = "../../../sim/tests/common/grip.rs"]
mod grip;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let arg = |i: usize, d: f64| a.get(i).map_or(d, |s| s.parse().unwrap());
    let (omega, secs, friction, force) = (arg(1, 0.8), arg(2, 20.0), arg(3, 0.3), arg(4, 15.0));
    let s = Scenario::load("assets/scenarios/ser.toml").unwrap();
    let m = RobotModel::load(DEFAULT_ROBOT).unwrap();
    let setup = grip::Grip {
        friction,
        force,
        cube_mass: 0.35,
    };
    let (mut w, lifted) = grip::holding_a_cube(&s, &m, setup);
    let r0 = grip::cube_in_gripper(&w);
    println!(
        "after lift: rel ({:+.4},{:+.4},{:+.4}) held {}",
        r0[0],
        r0[1],
        r0[2],
        grip::cube_held(&w)
    );
    let n = (secs * 50.0) as usize;
    grip::turn_in_place(&mut w, lifted, force, omega, n, |k, w| {
        if k % 250 == 0 || k == n {
            let r = grip::cube_in_gripper(w);
            println!(
                "t {:5.1} rel ({:+.4},{:+.4},{:+.4}) held {}",
                k as f64 / 50.0,
                r[0],
                r[1],
                r[2],
                grip::cube_held(w)
            );
        }
    });
}
