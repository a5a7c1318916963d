//! A cube held in the gripper while the base turns in place: the setup shared by the grip
//! regression tests in `tests/world.rs` and the `sim_grip_creep` tool of `planguard-tools`
//! (included by both with `#[path]`, so the tool measures exactly what the tests check).

use planguard_sim::{
    robot, EpisodeDraw, GripperCommand, Iso3, Pose2, RobotCommand, RobotModel, Scenario, World,
    WorldConfig, STOW_ARM, WORK_TORSO,
};

/// The grip of a setup: pad friction, closing force (N) and the cube's mass (kg).
#[derive(Clone, Copy, Debug)]
pub struct Grip {
    /// Grip friction coefficient of the draw.
    pub friction: f64,
    /// Closing force of the gripper command, N.
    pub force: f64,
    /// Mass of cube1, kg.
    pub cube_mass: f64,
}

/// SeR's draw 5 with perfect localisation and joints, the given grip friction and cube mass
/// (the physics under test, without the scenario's noise).
pub fn clean_draw(s: &Scenario, friction: f64, cube_mass: f64) -> EpisodeDraw {
    let mut d = s.draw(5);
    d.physics.grip_friction = friction;
    d.physics.grip_force_gain = 1.0;
    d.physics.loc_bias = [0.0; 3];
    d.physics.loc_bias_room = [0.0; 3];
    d.physics.joint_bias = [0.0; 7];
    d.cubes[0].mass = cube_mass;
    d
}

/// A world with SeR's cube grasped top-down and lifted 15 cm, the robot at its work pose in
/// front of TableA; returns the world and the lifted arm posture. Panics if the grasp posture is
/// out of the arm's reach (IK error over 1 mm): the setup itself would be wrong. Whether the
/// cube was actually lifted is for the caller to check.
pub fn holding_a_cube(s: &Scenario, m: &RobotModel, grip: Grip) -> (World, [f64; 7]) {
    let mut d = clean_draw(s, grip.friction, grip.cube_mass);
    d.start = Pose2 {
        x: 1.26,
        y: 0.0,
        yaw: 0.0,
    };
    let mut w = World::new(m.clone(), d.clone(), WorldConfig::default()).unwrap();
    let c = &d.cubes[0];
    let grasp = |dz: f64| {
        let target = Iso3::new(
            robot::top_down(std::f64::consts::FRAC_PI_2),
            [c.x - 1.26, c.y, c.z + 0.005 + dz],
        );
        let (q, err) = m.ik(WORK_TORSO, &target, &STOW_ARM, &STOW_ARM);
        assert!(err < 1e-3, "ik error {err}");
        q
    };
    let (above, at) = (grasp(0.15), grasp(0.0));
    let close = GripperCommand::Close { force: grip.force };
    for (goal, gripper, n) in [
        (above, GripperCommand::Open, 200),
        (at, GripperCommand::Open, 150),
        (at, close, 60),
        (above, close, 150),
    ] {
        let mut cmd = RobotCommand::hold(WORK_TORSO, goal);
        cmd.gripper = gripper;
        for _ in 0..n {
            w.step(&cmd).unwrap();
        }
    }
    (w, above)
}

/// Turns the base in place at `omega` rad/s for `steps` control steps, holding the arm at
/// `lifted` with the gripper closed at `force`, the direction reversed every 200 steps (4 s, so
/// the accelerations are those of a route); `each(k, world)` runs after step k (1-based).
pub fn turn_in_place(
    w: &mut World,
    lifted: [f64; 7],
    force: f64,
    omega: f64,
    steps: usize,
    mut each: impl FnMut(usize, &World),
) {
    let mut cmd = RobotCommand::hold(WORK_TORSO, lifted);
    cmd.gripper = GripperCommand::Close { force };
    cmd.base_omega = omega;
    for k in 1..=steps {
        if k % 200 == 0 {
            cmd.base_omega = -cmd.base_omega;
        }
        w.step(&cmd).unwrap();
        each(k, w);
    }
}

/// The held cube's centre in the gripper frame.
pub fn cube_in_gripper(w: &World) -> [f64; 3] {
    let t = w.truth();
    t.gripper.inverse().apply(t.cube("cube1").unwrap().pos)
}

/// Whether cube1 is held.
pub fn cube_held(w: &World) -> bool {
    w.truth().cube("cube1").unwrap().held()
}
