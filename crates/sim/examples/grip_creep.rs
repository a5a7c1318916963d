//! Measures how far a held cube creeps in the fingers while the base turns in place (debugging
//! aid for the grip physics): grasps the SeR cube with a top-down grasp, lifts it, turns the
//! base at `W` rad/s for `T` seconds and prints the cube's position in the gripper frame.
//! `cargo run --release -p planguard-sim --example grip_creep -- [W] [T] [FRICTION] [FORCE]`
use planguard_sim::*;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let arg = |i: usize, d: f64| a.get(i).map_or(d, |s| s.parse().unwrap());
    let (omega, secs, friction, force) = (arg(1, 0.8), arg(2, 20.0), arg(3, 0.3), arg(4, 15.0));
    let s = Scenario::load("assets/scenarios/ser.toml").unwrap();
    let m = RobotModel::load(DEFAULT_ROBOT).unwrap();
    let mut d = s.draw(5);
    d.physics.grip_friction = friction;
    d.physics.grip_force_gain = 1.0;
    d.physics.loc_bias = [0.0; 3];
    d.physics.loc_bias_room = [0.0; 3];
    d.physics.joint_bias = [0.0; 7];
    d.cubes[0].mass = 0.35;
    d.start = Pose2 {
        x: 1.26,
        y: 0.0,
        yaw: 0.0,
    };
    let mut w = World::new(m.clone(), d.clone(), WorldConfig::default()).unwrap();
    let c = d.cubes[0].clone();
    let grasp = |dz: f64| {
        let target = Iso3::new(
            robot::top_down(std::f64::consts::FRAC_PI_2),
            [c.x - 1.26, c.y, c.z + 0.005 + dz],
        );
        m.ik(WORK_TORSO, &target, &STOW_ARM, &STOW_ARM).0
    };
    let (above, at, lifted) = (grasp(0.15), grasp(0.0), grasp(0.15));
    let close = GripperCommand::Close { force };
    for (goal, gripper, n) in [
        (above, GripperCommand::Open, 200),
        (at, GripperCommand::Open, 150),
        (at, close, 60),
        (lifted, close, 150),
    ] {
        let mut cmd = RobotCommand::hold(WORK_TORSO, goal);
        cmd.gripper = gripper;
        for _ in 0..n {
            w.step(&cmd).unwrap();
        }
    }
    let rel = |w: &World| {
        let t = w.truth();
        let cube = t.cube("cube1").unwrap();
        (t.gripper.inverse().apply(cube.pos), cube.held())
    };
    let (r0, h0) = rel(&w);
    println!(
        "after lift: rel ({:+.4},{:+.4},{:+.4}) held {h0}",
        r0[0], r0[1], r0[2]
    );
    let mut cmd = RobotCommand::hold(WORK_TORSO, lifted);
    cmd.gripper = close;
    cmd.base_omega = omega;
    let n = (secs * 50.0) as usize;
    for k in 1..=n {
        // Alternate the turn direction every 4 s (accelerations as in a route).
        if k % 200 == 0 {
            cmd.base_omega = -cmd.base_omega;
        }
        w.step(&cmd).unwrap();
        if k % 250 == 0 || k == n {
            let (r, h) = rel(&w);
            println!(
                "t {:5.1} rel ({:+.4},{:+.4},{:+.4}) held {h}",
                k as f64 / 50.0,
                r[0],
                r[1],
                r[2]
            );
        }
    }
}
