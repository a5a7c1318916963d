//! The physical world: a rapier3d scene (floor, tables, cubes, the gripper's palm and two
//! force-limited fingers) plus the robot's base and arm, stepped at the control rate.
//!
//! The base is a differential drive integrated here (acceleration limits, wheel slip) whose
//! round footprint collides with the walls and tables (it is stopped or deflected, and the
//! contact is recorded). The torso and arm joints track position or velocity commands within
//! their velocity limits with an acceleration limit (tracking lag); the arm links are placed
//! by forward kinematics, and the palm is a kinematic rapier body at gripper_link. The two
//! fingers are dynamic bodies on prismatic joints with force-limited motors; the second
//! finger is servoed to mirror the first. Objects are held by friction only.
//!
//! Why one file this long (about 1240 lines): it is one type, `World`, and its physics state.
//! Every method reads the same rapier handles and private fields. The sensors (`sensors.rs`), the
//! scene geometry (`scenario::walls`) and the map (`map.rs`) are in files of their own.

use crate::error::{Result, SimError};
use crate::math::{norm, scale, sub, wrap_angle, Iso3, Mat3, V3};
use crate::rng::{derive_seed, Rng};
use crate::robot::RobotModel;
pub use crate::scenario::walls;
use crate::scenario::{EpisodeDraw, PhysicsDraw, Pose2};
use crate::sensors::{FeatureLayout, Observation};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

/// Stepping and actuator settings of a world (not randomised).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldConfig {
    /// Control (and sensor sampling) rate (Hz).
    pub control_hz: f64,
    /// Physics substeps per control step.
    pub substeps: usize,
    /// Contact softness natural frequency (Hz).
    pub contact_hz: f64,
    /// Solver iterations per physics step (rapier's `num_solver_iterations`).
    pub solver_iterations: usize,
    /// Base linear acceleration limit (m/s^2).
    pub base_accel: f64,
    /// Base angular acceleration limit (rad/s^2).
    pub base_ang_accel: f64,
    /// Base top speed (m/s).
    pub base_max_v: f64,
    /// Base top rotation rate (rad/s).
    pub base_max_omega: f64,
    /// Arm joint acceleration limit (rad/s^2): the tracking lag.
    pub joint_accel: f64,
    /// Position-tracking gain of the joint servos (1/s).
    pub joint_gain: f64,
    /// Whether the observation includes the `object_perception` group.
    pub object_perception: bool,
    /// Whether the head camera is read even without the `object_perception` group: the
    /// observation then carries its cube estimate (`Observation::perception`), which stays out
    /// of the state vector. A failure-aware plan's executor turns it on to look for a lost cube
    /// during recovery. Its noise comes from a stream of its own, so the other sensors read
    /// exactly as with it off. Off by default (and then not serialised).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub head_camera: bool,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            control_hz: 50.0,
            substeps: 5,
            contact_hz: 240.0,
            solver_iterations: 4,
            base_accel: 0.6,
            base_ang_accel: 1.5,
            base_max_v: 1.0,
            base_max_omega: 1.5,
            joint_accel: 6.0,
            joint_gain: 12.0,
            object_perception: false,
            head_camera: false,
        }
    }
}

impl WorldConfig {
    /// Seconds per control step.
    pub fn control_dt(&self) -> f64 {
        1.0 / self.control_hz
    }
}

/// Gripper command.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum GripperCommand {
    /// Open fully.
    Open,
    /// Close with at most this force per finger (N, clamped to 60).
    Close {
        /// Grip force (N).
        force: f64,
    },
}

/// One low-level command: what a teleoperator's remote can do, at the control rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotCommand {
    /// Forward speed (m/s), acceleration-limited by the world.
    pub base_v: f64,
    /// Rotation rate (rad/s).
    pub base_omega: f64,
    /// Torso height target (m).
    pub torso: f64,
    /// Arm joint position targets (rad).
    pub arm: [f64; 7],
    /// If set, arm joint velocity commands (rad/s) replace the position targets.
    pub arm_velocity: Option<[f64; 7]>,
    /// Gripper command.
    pub gripper: GripperCommand,
}

impl RobotCommand {
    /// Names of the fixed command-vector layout (see [`RobotCommand::to_vec`]).
    pub const NAMES: [&'static str; 12] = [
        "cmd_base_v",
        "cmd_base_omega",
        "cmd_torso",
        "cmd_shoulder_pan",
        "cmd_shoulder_lift",
        "cmd_upperarm_roll",
        "cmd_elbow_flex",
        "cmd_forearm_roll",
        "cmd_wrist_flex",
        "cmd_wrist_roll",
        "cmd_gripper_close",
        "cmd_grip_force",
    ];

    /// A command that holds the arm at `arm`/`torso`, base still, gripper open.
    pub fn hold(torso: f64, arm: [f64; 7]) -> Self {
        Self {
            base_v: 0.0,
            base_omega: 0.0,
            torso,
            arm,
            arm_velocity: None,
            gripper: GripperCommand::Open,
        }
    }

    /// The fixed command vector (position targets; a velocity command is recorded as
    /// the targets it integrates to in the world, see `World::last_arm_targets`).
    pub fn to_vec(&self) -> Vec<f64> {
        let mut v = vec![self.base_v, self.base_omega, self.torso];
        v.extend_from_slice(&self.arm);
        match self.gripper {
            GripperCommand::Open => v.extend_from_slice(&[0.0, 0.0]),
            GripperCommand::Close { force } => v.extend_from_slice(&[1.0, force]),
        }
        v
    }
}

/// What a cube rests on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum Support {
    /// On the named table's top.
    Table(String),
    /// On the floor.
    Floor,
    /// Touching neither (held or falling).
    None,
}

/// Ground truth of one cube.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CubeTruth {
    /// Name.
    pub name: String,
    /// Edge length (m).
    pub size: f64,
    /// Centre position (map).
    pub pos: V3,
    /// Orientation.
    pub rot: Mat3,
    /// Linear velocity.
    pub linvel: V3,
    /// Angular velocity.
    pub angvel: V3,
    /// Touching the first finger's pad.
    pub touch_r: bool,
    /// Touching the second finger's pad.
    pub touch_l: bool,
    /// Touching the palm.
    pub touch_palm: bool,
    /// Distance from the cube centre to gripper_link (m).
    pub grip_dist: f64,
    /// What it rests on.
    pub support: Support,
}

impl CubeTruth {
    /// Held: resting on nothing, touching a finger pad, and between the fingers (centre within
    /// 5 cm of gripper_link). A cube carried by the gripper counts even when the contact
    /// solver keeps only one pad in exact contact.
    pub fn held(&self) -> bool {
        self.support == Support::None && (self.touch_r || self.touch_l) && self.grip_dist < 0.05
    }
    /// Pinched: touching both pads.
    pub fn pinched(&self) -> bool {
        self.touch_r && self.touch_l
    }
    /// Upright: one face within 15 degrees of horizontal (any face down counts for a cube).
    pub fn upright(&self) -> bool {
        let c = (0..3).map(|j| self.rot.col(j)[2].abs()).fold(0.0, f64::max);
        c > (15f64).to_radians().cos()
    }
    /// Speed (m/s).
    pub fn speed(&self) -> f64 {
        norm(self.linvel)
    }
}

/// A collision of the base footprint with an obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaseCollision {
    /// Control step of the first contact.
    pub step: usize,
    /// Simulated time (s).
    pub time: f64,
    /// The obstacle (`wall_x_min`, `TableA`, ...).
    pub obstacle: String,
}

/// Ground truth, for the supervisor and the evaluation only (never in the state vector).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Simulated time (s).
    pub time: f64,
    /// Control step count.
    pub step: usize,
    /// True base pose (map).
    pub base: Pose2,
    /// True base speed (m/s) and rotation rate (rad/s).
    pub base_twist: [f64; 2],
    /// The obstacle the base touches now, if any.
    pub base_contact: Option<String>,
    /// True gripper_link pose (map).
    pub gripper: Iso3,
    /// Finger positions (m).
    pub fingers: [f64; 2],
    /// All cubes.
    pub cubes: Vec<CubeTruth>,
}

impl Truth {
    /// The cube with this name.
    pub fn cube(&self, name: &str) -> Option<&CubeTruth> {
        self.cubes.iter().find(|c| c.name == name)
    }
    /// The name of the held cube, if any.
    pub fn held(&self) -> Option<&str> {
        self.cubes
            .iter()
            .find(|c| c.held())
            .map(|c| c.name.as_str())
    }
}

#[derive(Debug, Clone)]
struct Obstacle {
    name: String,
    min: [f64; 2],
    max: [f64; 2],
}

struct CubeBody {
    name: String,
    size: f64,
    body: RigidBodyHandle,
    collider: ColliderHandle,
}

/// The simulated world of one episode.
pub struct World {
    model: RobotModel,
    draw: EpisodeDraw,
    cfg: WorldConfig,
    layout: FeatureLayout,
    phys: PhysicsWorld,
    palm: RigidBodyHandle,
    palm_col: ColliderHandle,
    fingers: [RigidBodyHandle; 2],
    pads: [ColliderHandle; 2],
    finger_joints: [ImpulseJointHandle; 2],
    cubes: Vec<CubeBody>,
    /// Index into `cubes` of the cube the head camera follows (see [`World::track_cube`]).
    tracked: usize,
    tables: Vec<(String, ColliderHandle)>,
    floor: ColliderHandle,
    obstacles: Vec<Obstacle>,
    noise: Rng,
    /// The head camera's own noise when it is read outside the state (`head_camera`).
    camera_noise: Rng,
    // Base state.
    base: Pose2,
    wheel: [f64; 2],
    actual_twist: [f64; 2],
    odom: Pose2,
    odom_twist: [f64; 2],
    contact: Option<String>,
    collisions: Vec<BaseCollision>,
    // Arm state (encoder values; the links sit at q + joint_bias).
    torso: f64,
    torso_v: f64,
    q: [f64; 7],
    dq: [f64; 7],
    gripper_cmd: GripperCommand,
    wrist_force: V3,
    cube_vel: Vec<V3>,
    /// Fingers are kinematic (far from every cube: nothing to touch, no need to solve them).
    fingers_kinematic: bool,
    finger_q: [f64; 2],
    finger_force: [f64; 2],
    time: f64,
    step: usize,
    last_cmd: RobotCommand,
}

const G: f64 = 9.81;
const FINGER_MAX: f64 = 0.05;

/// The most a Fetch finger pushes (N, the robot's actuator limit): a gripper command's force
/// is clamped to it, and the mirror finger holds with it.
pub const MAX_GRIP_FORCE: f64 = 60.0;
const EXTRA_FINGER_ITERS: usize = 0;
/// Physics hooks of the gripper's colliders (pads and palm). Rapier never recycles the
/// contacts of a pair with active hooks, and the default hooks (`()`) keep every contact, so
/// the only effect is that grip contacts are recomputed every substep. Why: a recycled pair
/// keeps its solver arms and normal frozen in world space until a body has turned by about 11
/// degrees; a cube carried while the base turns then crept out of the fingers (measured with
/// the `sim_grip_creep` tool in `planguard-tools`: 3 cm in 20 s of turning at 0.8 rad/s, more
/// with more friction, for a grip that holds it with a wide margin).
const FRESH_CONTACTS: ActiveHooks = ActiveHooks::FILTER_CONTACT_PAIRS;
/// Contact distance under which two shapes count as touching (m).
const TOUCH_DIST: Real = 0.002;

fn to_pose(t: &Iso3) -> Pose {
    let c = |j: usize| {
        let v = t.rot.col(j);
        Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32)
    };
    let m = rapier3d::glamx::Mat3::from_cols(c(0), c(1), c(2));
    Pose::from_parts(
        Vec3::new(t.trans[0] as f32, t.trans[1] as f32, t.trans[2] as f32),
        Rotation::from_mat3(&m).normalize(),
    )
}

/// `next` with its rotation quaternion on the same side as `current`'s (q and -q are the same
/// rotation). Why: rapier derives a kinematic body's velocity from `next * current^-1` through
/// `to_scaled_axis`, which does not take the shortest way: when [`to_pose`]'s matrix-to-quaternion
/// conversion switches branch between two nearly equal rotations (it does at some headings of
/// a top-down gripper), the palm was given a spurious ~2 pi turn in one substep (~1500 rad/s),
/// which threw a held cube out of the fingers at 2-4 m/s (measured: most drops of the learned
/// transport in SeR happened at one heading of the turn away from TableA).
fn continuous_pose(current: &Pose, mut next: Pose) -> Pose {
    if current.rotation.dot(next.rotation) < 0.0 {
        next.rotation = -next.rotation;
    }
    next
}

/// Sets a kinematic body's next pose, keeping its rotation quaternion continuous
/// (see [`continuous_pose`]).
fn set_kinematic_target(body: &mut RigidBody, next: Pose) {
    let next = continuous_pose(body.position(), next);
    body.set_next_kinematic_position(next);
}

fn v3f(v: Vec3) -> V3 {
    [f64::from(v.x), f64::from(v.y), f64::from(v.z)]
}

fn from_pose(p: &Pose) -> Iso3 {
    let m = rapier3d::glamx::Mat3::from_quat(p.rotation);
    let col = |v: Vec3| v3f(v);
    Iso3::new(
        Mat3::from_cols(col(m.x_axis), col(m.y_axis), col(m.z_axis)),
        v3f(p.translation),
    )
}

/// The arm posture used while driving (gripper above the base front, pointing down).
pub const STOW_ARM: [f64; 7] = [0.0, -1.2, 0.0, 1.7, 0.0, 1.07, 0.0];
/// Torso height used for manipulation.
pub const WORK_TORSO: f64 = 0.3;

/// A command with a non-finite field is refused before it reaches the physics.
fn check_command(cmd: &RobotCommand) -> Result<()> {
    let bad = |what: &str| -> Result<()> {
        Err(SimError::Physics {
            step: 0,
            message: format!("non-finite command field `{what}`"),
        })
    };
    if !(cmd.base_v.is_finite() && cmd.base_omega.is_finite() && cmd.torso.is_finite()) {
        return bad("base/torso");
    }
    if cmd.arm.iter().any(|v| !v.is_finite())
        || cmd
            .arm_velocity
            .is_some_and(|v| v.iter().any(|x| !x.is_finite()))
    {
        return bad("arm");
    }
    if let GripperCommand::Close { force } = cmd.gripper {
        if !force.is_finite() {
            return bad("grip force");
        }
    }
    Ok(())
}

/// The floor and the tables (fixed colliders, in the draw's order), and the obstacles the base
/// must avoid (the tables' footprints, then the walls').
fn insert_scene(
    phys: &mut PhysicsWorld,
    draw: &EpisodeDraw,
) -> (ColliderHandle, Vec<(String, ColliderHandle)>, Vec<Obstacle>) {
    let ph = &draw.physics;
    // Floor.
    let fixed = phys.insert_body(RigidBodyBuilder::fixed());
    let floor = phys.insert_collider(
        ColliderBuilder::cuboid(20.0, 20.0, 0.05)
            .translation(Vec3::new(0.0, 0.0, -0.05))
            .friction(0.6)
            .friction_combine_rule(CoefficientCombineRule::Multiply),
        Some(fixed),
    );
    let mut obstacles = Vec::new();
    let mut tables = Vec::new();
    for t in &draw.tables {
        let h = t.height;
        let c = phys.insert_collider(
            ColliderBuilder::cuboid(
                (t.length / 2.0) as Real,
                (t.width / 2.0) as Real,
                (h / 2.0) as Real,
            )
            .translation(Vec3::new(t.x as Real, t.y as Real, (h / 2.0) as Real))
            .friction(ph.table_friction as Real)
            .friction_combine_rule(CoefficientCombineRule::Multiply),
            Some(fixed),
        );
        tables.push((t.name.clone(), c));
        obstacles.push(Obstacle {
            name: t.name.clone(),
            min: [t.x - t.length / 2.0, t.y - t.width / 2.0],
            max: [t.x + t.length / 2.0, t.y + t.width / 2.0],
        });
    }
    obstacles.extend(wall_obstacles(draw));
    (floor, tables, obstacles)
}

/// The cubes (dynamic bodies), in the draw's order.
fn insert_cubes(phys: &mut PhysicsWorld, draw: &EpisodeDraw) -> Vec<CubeBody> {
    let mut cubes = Vec::new();
    for c in &draw.cubes {
        let body = phys.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(to_pose(&Iso3::new(Mat3::rot_z(c.yaw), [c.x, c.y, c.z]))),
        );
        let h = (c.size / 2.0) as Real;
        let collider = phys.insert_collider(
            ColliderBuilder::cuboid(h, h, h)
                .mass(c.mass as Real)
                .friction(1.0)
                .friction_combine_rule(CoefficientCombineRule::Multiply),
            Some(body),
        );
        cubes.push(CubeBody {
            name: c.name.clone(),
            size: c.size,
            body,
            collider,
        });
    }
    cubes
}

/// The gripper's bodies: the kinematic palm and the two force-limited fingers on prismatic
/// joints (multibody arms on a kinematic base do not work in rapier 0.36).
struct GripperBodies {
    palm: RigidBodyHandle,
    palm_col: ColliderHandle,
    fingers: Vec<RigidBodyHandle>,
    pads: Vec<ColliderHandle>,
    joints: Vec<ImpulseJointHandle>,
}

/// Inserts the palm at `gpose` and the fingers, open, with pads of friction `grip_friction`.
fn insert_gripper(
    phys: &mut PhysicsWorld,
    model: &RobotModel,
    gpose: &Iso3,
    robot_group: InteractionGroups,
    grip_friction: f64,
) -> GripperBodies {
    let palm = phys.insert_body(RigidBodyBuilder::kinematic_position_based().pose(to_pose(gpose)));
    let pb = model.palm;
    let palm_col = phys.insert_collider(
        ColliderBuilder::cuboid(pb.half[0] as Real, pb.half[1] as Real, pb.half[2] as Real)
            .translation(Vec3::new(
                pb.center[0] as Real,
                pb.center[1] as Real,
                pb.center[2] as Real,
            ))
            .collision_groups(robot_group)
            .active_hooks(FRESH_CONTACTS)
            .friction(0.5),
        Some(palm),
    );
    let mut fingers = Vec::new();
    let mut pads = Vec::new();
    let mut joints = Vec::new();
    for spec in [&model.finger_r, &model.finger_l] {
        let q0 = FINGER_MAX;
        let local = Iso3::new(
            Mat3::IDENTITY,
            crate::math::add(spec.origin_xyz, scale(spec.axis, q0)),
        );
        let fpose = gpose.mul(&local);
        let fb = phys.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(to_pose(&fpose))
                .can_sleep(false)
                .additional_solver_iterations(EXTRA_FINGER_ITERS),
        );
        let pad = model.pad;
        let col = phys.insert_collider(
            ColliderBuilder::cuboid(
                pad.half[0] as Real,
                pad.half[1] as Real,
                pad.half[2] as Real,
            )
            .translation(Vec3::new(
                pad.center[0] as Real,
                pad.center[1] as Real,
                pad.center[2] as Real,
            ))
            .mass(spec.child_mass.max(0.05) as Real)
            .friction(grip_friction as Real)
            .friction_combine_rule(CoefficientCombineRule::Multiply)
            .collision_groups(robot_group)
            .active_hooks(FRESH_CONTACTS),
            Some(fb),
        );
        let a = spec.axis;
        let o = spec.origin_xyz;
        let mut joint =
            PrismaticJointBuilder::new(Vec3::new(a[0] as Real, a[1] as Real, a[2] as Real))
                .local_anchor1(Vec3::new(o[0] as Real, o[1] as Real, o[2] as Real))
                .local_anchor2(Vec3::ZERO)
                .limits([0.0, FINGER_MAX as Real])
                .motor_model(MotorModel::ForceBased)
                .build();
        joint.set_contacts_enabled(false);
        let jh = phys.insert_impulse_joint(palm, fb, joint);
        fingers.push(fb);
        pads.push(col);
        joints.push(jh);
    }
    GripperBodies {
        palm,
        palm_col,
        fingers,
        pads,
        joints,
    }
}

impl World {
    /// Builds the world of one episode from a robot and a draw. The robot starts at the draw's
    /// start pose with the arm stowed, torso at [`WORK_TORSO`], gripper open.
    pub fn new(model: RobotModel, draw: EpisodeDraw, cfg: WorldConfig) -> Result<World> {
        if !(cfg.control_hz > 0.0 && cfg.substeps > 0) {
            return Err(SimError::Invalid {
                path: "<world config>".into(),
                field: "control_hz/substeps".into(),
                message: "must be positive".into(),
            });
        }
        draw.validate()?;
        let mut phys = PhysicsWorld::new();
        phys.gravity = Vec3::new(0.0, 0.0, -G as f32);
        let dt = 1.0 / (cfg.control_hz * cfg.substeps as f64);
        phys.integration_parameters.dt = dt as Real;
        phys.integration_parameters
            .contact_softness
            .natural_frequency = cfg.contact_hz as Real;
        let robot_group =
            InteractionGroups::new(Group::GROUP_1, !Group::GROUP_1, InteractionTestMode::And);
        let ph = &draw.physics;

        let (floor, tables, obstacles) = insert_scene(&mut phys, &draw);
        let cubes = insert_cubes(&mut phys, &draw);
        // Palm (kinematic) and fingers (dynamic, prismatic joints).
        let base = draw.start;
        let torso = WORK_TORSO;
        let q = STOW_ARM;
        let gpose = Self::gripper_world(&model, &draw, &base, 0.0, torso, &q);
        let gripper = insert_gripper(&mut phys, &model, &gpose, robot_group, ph.grip_friction);
        let (palm, palm_col) = (gripper.palm, gripper.palm_col);
        let (fingers, pads, joints) = (gripper.fingers, gripper.pads, gripper.joints);
        let layout = FeatureLayout::new(cfg.object_perception);
        let n_cubes = cubes.len();
        let noise = Rng::new(derive_seed(draw.seed, "sensor-noise"));
        let camera_noise = Rng::new(derive_seed(draw.seed, "head-camera-noise"));
        let mut w = World {
            model,
            cfg,
            layout,
            phys,
            palm,
            palm_col,
            fingers: [fingers[0], fingers[1]],
            pads: [pads[0], pads[1]],
            finger_joints: [joints[0], joints[1]],
            cubes,
            tables,
            floor,
            obstacles,
            noise,
            camera_noise,
            tracked: 0,
            base,
            wheel: [0.0; 2],
            actual_twist: [0.0; 2],
            odom: Pose2::default(),
            odom_twist: [0.0; 2],
            contact: None,
            collisions: Vec::new(),
            torso,
            torso_v: 0.0,
            q,
            dq: [0.0; 7],
            gripper_cmd: GripperCommand::Open,
            wrist_force: [0.0; 3],
            cube_vel: vec![[0.0; 3]; n_cubes],
            fingers_kinematic: false,
            finger_q: [FINGER_MAX; 2],
            finger_force: [0.0; 2],
            time: 0.0,
            step: 0,
            last_cmd: RobotCommand::hold(torso, q),
            draw,
        };
        w.odom = Pose2::default();
        w.apply_gripper();
        Ok(w)
    }

    fn gripper_world(
        model: &RobotModel,
        draw: &EpisodeDraw,
        base: &Pose2,
        z: f64,
        torso: f64,
        q: &[f64; 7],
    ) -> Iso3 {
        let mut qt = *q;
        for (k, v) in qt.iter_mut().enumerate() {
            *v += draw.physics.joint_bias[k];
        }
        Iso3::planar(base.x, base.y, base.yaw, z).mul(&model.fk(torso, &qt))
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }
    /// The episode draw (the map the robot is told: planned table and cube poses).
    pub fn draw(&self) -> &EpisodeDraw {
        &self.draw
    }
    /// The configuration.
    pub fn config(&self) -> &WorldConfig {
        &self.cfg
    }
    /// The observation layout.
    pub fn layout(&self) -> &FeatureLayout {
        &self.layout
    }
    /// Control steps taken.
    pub fn step_count(&self) -> usize {
        self.step
    }
    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }
    /// All base collisions so far (onsets).
    pub fn collisions(&self) -> &[BaseCollision] {
        &self.collisions
    }
    /// The last command applied.
    pub fn last_command(&self) -> &RobotCommand {
        &self.last_cmd
    }

    fn apply_gripper(&mut self) {
        let gain = self.draw.physics.grip_force_gain.max(0.0);
        let q_r = self.finger_positions()[0];
        let (mode_r, force) = match self.gripper_cmd {
            GripperCommand::Open => (None, 40.0),
            GripperCommand::Close { force } => (
                Some(()),
                (force.clamp(0.0, MAX_GRIP_FORCE) * gain).min(MAX_GRIP_FORCE),
            ),
        };
        if let Some(j) = self
            .phys
            .impulse_joints
            .get_mut(self.finger_joints[0], true)
        {
            let d = &mut j.data;
            if mode_r.is_some() {
                d.set_motor(JointAxis::LinX, 0.0, -0.05, 0.0, 4000.0);
            } else {
                d.set_motor_position(JointAxis::LinX, FINGER_MAX as Real, 4000.0, 200.0);
            }
            d.set_motor_max_force(JointAxis::LinX, force as Real);
        }
        if let Some(j) = self
            .phys
            .impulse_joints
            .get_mut(self.finger_joints[1], true)
        {
            let d = &mut j.data;
            // The mirror servo is stiffer and stronger than the squeezing finger, so the pair
            // stays centred (like a coupled parallel gripper) and the grip force is the first
            // finger's force.
            d.set_motor_position(JointAxis::LinX, q_r as Real, 8000.0, 300.0);
            d.set_motor_max_force(JointAxis::LinX, MAX_GRIP_FORCE as Real);
        }
    }

    /// Switches the fingers between dynamic (near a cube) and kinematic (far from all cubes,
    /// moving freely at their speed limit); kinematic fingers cost no joint solving. Both modes
    /// give the same finger motion in free space; contacts only happen in dynamic mode.
    fn update_finger_mode(&mut self, g: &Iso3, dt: f64) {
        let near = self.cubes.iter().any(|c| {
            let p = v3f(self.phys.bodies[c.body].translation());
            norm(sub(p, g.trans)) < if self.fingers_kinematic { 0.25 } else { 0.3 }
        });
        if near && self.fingers_kinematic {
            let palm_v = self.phys.bodies[self.palm].linvel();
            for k in 0..2 {
                let b = &mut self.phys.bodies[self.fingers[k]];
                b.set_body_type(RigidBodyType::Dynamic, true);
                b.set_linvel(palm_v, true);
            }
            self.fingers_kinematic = false;
        } else if !near && !self.fingers_kinematic {
            self.finger_q = self.finger_positions();
            for k in 0..2 {
                self.phys.bodies[self.fingers[k]]
                    .set_body_type(RigidBodyType::KinematicPositionBased, true);
            }
            self.fingers_kinematic = true;
        }
        if self.fingers_kinematic {
            let target = match self.gripper_cmd {
                GripperCommand::Open => FINGER_MAX,
                GripperCommand::Close { .. } => 0.0,
            };
            for k in 0..2 {
                let q = &mut self.finger_q[k];
                *q += (target - *q).clamp(-0.05 * dt, 0.05 * dt);
                let spec = if k == 0 {
                    &self.model.finger_r
                } else {
                    &self.model.finger_l
                };
                let local = Iso3::new(
                    Mat3::IDENTITY,
                    crate::math::add(spec.origin_xyz, scale(spec.axis, *q)),
                );
                let pose = to_pose(&g.mul(&local));
                set_kinematic_target(&mut self.phys.bodies[self.fingers[k]], pose);
            }
        }
    }

    /// Poses of the two finger bodies in the palm (gripper_link) frame, for checking that the
    /// fingers stay parallel and on their axis.
    pub fn finger_frames(&self) -> [Iso3; 2] {
        let inv = from_pose(self.phys.bodies[self.palm].position()).inverse();
        [0, 1].map(|k| inv.mul(&from_pose(self.phys.bodies[self.fingers[k]].position())))
    }

    /// Finger joint positions (m), measured from the bodies.
    pub fn finger_positions(&self) -> [f64; 2] {
        let palm = from_pose(self.phys.bodies[self.palm].position());
        let inv = palm.inverse();
        let mut out = [0.0; 2];
        for (k, spec) in [&self.model.finger_r, &self.model.finger_l]
            .iter()
            .enumerate()
        {
            let p = inv.apply(v3f(self.phys.bodies[self.fingers[k]]
                .position()
                .translation));
            out[k] = crate::math::dot(sub(p, spec.origin_xyz), spec.axis);
        }
        out
    }

    /// Advances one control step with `cmd`. Errors if the physics becomes non-finite.
    pub fn step(&mut self, cmd: &RobotCommand) -> Result<()> {
        check_command(cmd)?;
        self.last_cmd = *cmd;
        if cmd.gripper != self.gripper_cmd {
            self.gripper_cmd = cmd.gripper;
        }
        let n = self.cfg.substeps;
        let dt = self.cfg.control_dt() / n as f64;
        let ph = self.draw.physics.clone();
        let mut ff = [0.0; 2];
        // Encoder noise of this control step (the wheel speeds the odometry integrates).
        let enc = [
            1.0 + self.draw.noise.odom_noise * self.noise.normal(),
            1.0 + self.draw.noise.odom_noise * self.noise.normal(),
        ];
        let mut touching = None;
        for _ in 0..n {
            if let Some(o) = self.substep_base(cmd, dt, &ph, enc) {
                touching = Some(o);
            }

            self.substep_joints(cmd, dt);

            // Palm pose, with the floor vibration of a moving base.
            self.time += dt;
            let speed = (self.actual_twist[0].abs() / 0.5).min(2.0);
            let z = ph.floor_roughness
                * speed
                * (2.0 * std::f64::consts::PI * ph.vibration_hz * self.time).sin();
            let g =
                Self::gripper_world(&self.model, &self.draw, &self.base, z, self.torso, &self.q);
            set_kinematic_target(&mut self.phys.bodies[self.palm], to_pose(&g));
            self.update_finger_mode(&g, dt);
            if !self.fingers_kinematic {
                self.apply_gripper();
            }
            self.phys.step();
            // Finger motor forces (the finger effort sensors).
            for k in 0..2 {
                if let Some(j) = self.phys.impulse_joints.get(self.finger_joints[k]) {
                    ff[k] += f64::from(j.data.motors[0].impulse).abs() / dt;
                }
            }
        }
        let wrist = self.wrist_load();
        self.step += 1;
        self.wrist_force = wrist;
        self.finger_force = [ff[0] / n as f64, ff[1] / n as f64];
        if touching.is_some() && touching != self.contact {
            self.collisions.push(BaseCollision {
                step: self.step,
                time: self.time,
                obstacle: touching.clone().unwrap_or_default(),
            });
        }
        self.contact = touching;
        self.check_cubes()?;
        Ok(())
    }

    /// One physics substep of the base: the acceleration-limited wheel twist with slip, pushed
    /// out of any obstacle it would enter, and the odometry integrating the wheel speeds with
    /// this control step's encoder noise `enc`. Returns the last obstacle touched, if any.
    fn substep_base(
        &mut self,
        cmd: &RobotCommand,
        dt: f64,
        ph: &PhysicsDraw,
        enc: [f64; 2],
    ) -> Option<String> {
        let mut touching = None;
        // Base: acceleration-limited wheel twist, slip, collisions.
        let tv = cmd.base_v.clamp(-self.cfg.base_max_v, self.cfg.base_max_v);
        let tw = cmd
            .base_omega
            .clamp(-self.cfg.base_max_omega, self.cfg.base_max_omega);
        self.wheel[0] +=
            (tv - self.wheel[0]).clamp(-self.cfg.base_accel * dt, self.cfg.base_accel * dt);
        self.wheel[1] +=
            (tw - self.wheel[1]).clamp(-self.cfg.base_ang_accel * dt, self.cfg.base_ang_accel * dt);
        let v = self.wheel[0] * (1.0 + ph.wheel_slip);
        let w = self.wheel[1] * (1.0 + ph.turn_slip);
        let yaw = self.base.yaw + 0.5 * w * dt;
        let mut nx = self.base.x + v * yaw.cos() * dt;
        let mut ny = self.base.y + v * yaw.sin() * dt;
        let r = self.model.base_radius;
        for o in &self.obstacles {
            let cx = nx.clamp(o.min[0], o.max[0]);
            let cy = ny.clamp(o.min[1], o.max[1]);
            let (dx, dy) = (nx - cx, ny - cy);
            let d = (dx * dx + dy * dy).sqrt();
            if d < r {
                let (ux, uy) = if d > 1e-9 {
                    (dx / d, dy / d)
                } else {
                    (-yaw.cos(), -yaw.sin())
                };
                nx += ux * (r - d);
                ny += uy * (r - d);
                touching = Some(o.name.clone());
            }
        }
        let moved = ((nx - self.base.x).powi(2) + (ny - self.base.y).powi(2)).sqrt() / dt;
        self.actual_twist = [moved * v.signum(), w];
        self.base = Pose2 {
            x: nx,
            y: ny,
            yaw: wrap_angle(self.base.yaw + w * dt),
        };
        // Odometry integrates the wheel speeds (which keep turning against a wall).
        let ov = self.wheel[0] * enc[0];
        let ow = self.wheel[1] * enc[1];
        let oyaw = self.odom.yaw + 0.5 * ow * dt;
        self.odom = Pose2 {
            x: self.odom.x + ov * oyaw.cos() * dt,
            y: self.odom.y + ov * oyaw.sin() * dt,
            yaw: wrap_angle(self.odom.yaw + ow * dt),
        };
        self.odom_twist = [ov, ow];
        touching
    }

    /// One physics substep of the torso and arm servos (velocity- and acceleration-limited).
    fn substep_joints(&mut self, cmd: &RobotCommand, dt: f64) {
        // Torso and arm servos.
        let tj = self.model.torso_joint();
        let t_target = tj.clamp(cmd.torso);
        let des = ((t_target - self.torso) * self.cfg.joint_gain).clamp(-tj.velocity, tj.velocity);
        self.torso_v += (des - self.torso_v).clamp(-0.5 * dt, 0.5 * dt);
        self.torso = tj.clamp(self.torso + self.torso_v * dt);
        for k in 0..7 {
            let j = &self.model.chain[self.model.arm_indices[k]];
            let vdes = match cmd.arm_velocity {
                Some(v) => v[k],
                None => (j.clamp(cmd.arm[k]) - self.q[k]) * self.cfg.joint_gain,
            }
            .clamp(-j.velocity, j.velocity);
            let a = self.cfg.joint_accel * dt;
            self.dq[k] += (vdes - self.dq[k]).clamp(-a, a);
            let nq = j.clamp(self.q[k] + self.dq[k] * dt);
            if nq != self.q[k] + self.dq[k] * dt {
                self.dq[k] = 0.0;
            }
            self.q[k] = nq;
        }
    }

    /// Wrist load: the force the gripper exerts to carry whatever hangs in it (cubes touching a
    /// pad and resting on nothing), from their momentum change over the control step.
    fn wrist_load(&mut self) -> [f64; 3] {
        let mut wrist = [0.0; 3];
        let cdt = self.cfg.control_dt();
        let mut cube_vel = std::mem::take(&mut self.cube_vel);
        for (c, prev) in self.cubes.iter().zip(cube_vel.iter_mut()) {
            let v = v3f(self.phys.bodies[c.body].linvel());
            let touching =
                self.touching(c.collider, self.pads[0]) || self.touching(c.collider, self.pads[1]);
            let supported = self
                .tables
                .iter()
                .any(|(_, t)| self.touching(c.collider, *t))
                || self.touching(c.collider, self.floor);
            if touching && !supported {
                let m = f64::from(self.phys.bodies[c.body].mass());
                for i in 0..3 {
                    let a = (v[i] - prev[i]) / cdt;
                    let g = if i == 2 { -G } else { 0.0 };
                    wrist[i] += m * (g - a);
                }
            }
            *prev = v;
        }
        self.cube_vel = cube_vel;
        wrist
    }

    /// A cube that left the world or moves absurdly fast means the physics blew up.
    fn check_cubes(&self) -> Result<()> {
        for c in &self.cubes {
            let b = &self.phys.bodies[c.body];
            let p = b.translation();
            let v = b.linvel();
            if !(p.is_finite() && v.is_finite()) || v.length() > 50.0 || p.length() > 100.0 {
                return Err(SimError::Physics {
                    step: self.step,
                    message: format!(
                        "cube `{}` exploded (position {:?}, velocity {:?})",
                        c.name, p, v
                    ),
                });
            }
        }
        Ok(())
    }

    /// Whether two colliders touch: their exact shape distance (parry) is under 2 mm. (Rapier's
    /// `has_any_active_contact` also counts speculative contact points centimetres apart, and
    /// recycled contact points keep stale distances.)
    fn touching(&self, a: ColliderHandle, b: ColliderHandle) -> bool {
        let (ca, cb) = (&self.phys.colliders[a], &self.phys.colliders[b]);
        // Cheap reject: bounding boxes further apart than the touch distance.
        let (ba, bb) = (ca.compute_aabb(), cb.compute_aabb());
        let gap = (ba.mins - bb.maxs).max(bb.mins - ba.maxs);
        if gap.max_element() > TOUCH_DIST {
            return false;
        }
        rapier3d::parry::query::distance(ca.position(), ca.shape(), cb.position(), cb.shape())
            .is_ok_and(|d| d.distance < TOUCH_DIST)
    }

    /// Ground truth now (supervisor and evaluation only).
    pub fn truth(&self) -> Truth {
        let cubes = self
            .cubes
            .iter()
            .map(|c| {
                let b = &self.phys.bodies[c.body];
                let pose = from_pose(b.position());
                let support = if let Some((name, _)) = self
                    .tables
                    .iter()
                    .find(|(_, t)| self.touching(c.collider, *t))
                {
                    Support::Table(name.clone())
                } else if self.touching(c.collider, self.floor) {
                    Support::Floor
                } else if let Some(o) = self
                    .cubes
                    .iter()
                    .find(|o| o.name != c.name && self.touching(c.collider, o.collider))
                {
                    // Resting on another cube counts as that cube's support.
                    let _ = o;
                    Support::None
                } else {
                    Support::None
                };
                CubeTruth {
                    name: c.name.clone(),
                    size: c.size,
                    pos: pose.trans,
                    rot: pose.rot,
                    linvel: v3f(b.linvel()),
                    angvel: v3f(b.angvel()),
                    touch_r: self.touching(c.collider, self.pads[0]),
                    touch_l: self.touching(c.collider, self.pads[1]),
                    touch_palm: self.touching(c.collider, self.palm_col),
                    grip_dist: norm(sub(
                        pose.trans,
                        from_pose(self.phys.bodies[self.palm].position()).trans,
                    )),
                    support,
                }
            })
            .collect();
        Truth {
            time: self.time,
            step: self.step,
            base: self.base,
            base_twist: self.actual_twist,
            base_contact: self.contact.clone(),
            gripper: from_pose(self.phys.bodies[self.palm].position()),
            fingers: self.finger_positions(),
            cubes,
        }
    }

    /// Samples the sensors: the state vector's source. Uses its own seeded noise stream, so
    /// observing does not change the physics; it does advance the noise stream, so observe
    /// exactly once per control step for reproducible records.
    pub fn observe(&mut self) -> Observation {
        let nz = self.draw.noise.clone();
        let b = self.loc_bias_here();
        let loc = [
            self.base.x + b[0] + nz.loc_noise_xy * self.noise.normal(),
            self.base.y + b[1] + nz.loc_noise_xy * self.noise.normal(),
            wrap_angle(self.base.yaw + b[2] + nz.loc_noise_yaw * self.noise.normal()),
        ];
        let mut q = self.q;
        let mut dq = self.dq;
        for k in 0..7 {
            q[k] += nz.joint_noise * self.noise.normal();
            dq[k] += 2.0 * nz.joint_noise * self.noise.normal();
        }
        // Tared wrist force (the fingers' own weight removed), in the gripper frame.
        let palm = from_pose(self.phys.bodies[self.palm].position());
        let load_w = self.wrist_force;
        let load_g = palm.rot.transpose().apply(load_w);
        let mut ft = [0.0; 6];
        for i in 0..3 {
            ft[i] = load_g[i] + nz.ft_noise * self.noise.normal();
        }
        // Torque about the wrist from the load acting at the finger centre (~0 lever): use the
        // lateral offset of the load between pads.
        let fingers = self.finger_positions();
        let tau = crate::math::cross([0.0, (fingers[0] - fingers[1]) / 2.0, 0.0], load_g);
        for i in 0..3 {
            ft[3 + i] = tau[i] + 0.1 * nz.ft_noise * self.noise.normal();
        }
        // Joint efforts from gravity and the wrist load (base frame).
        let base_rot = Mat3::rot_z(self.base.yaw);
        let load_base = base_rot.transpose().apply(load_w);
        let mut qt = self.q;
        for (k, v) in qt.iter_mut().enumerate() {
            *v += self.draw.physics.joint_bias[k];
        }
        let gpos = self.model.fk(self.torso, &qt).trans;
        let mut eff = self
            .model
            .gravity_efforts(self.torso, &qt, [0.0, 0.0, -G], load_base, gpos);
        for (k, e) in eff.iter_mut().enumerate() {
            let lim = self.model.chain[self.model.arm_indices[k]].effort;
            *e = (*e + nz.effort_noise * self.noise.normal()).clamp(-lim, lim);
        }
        let finger_pos = [
            fingers[0] + 0.0002 * self.noise.normal(),
            fingers[1] + 0.0002 * self.noise.normal(),
        ];
        let finger_eff = [
            self.finger_force[0] + 0.2 * self.noise.normal(),
            self.finger_force[1] + 0.2 * self.noise.normal(),
        ];
        let perception = if self.cfg.object_perception {
            Some(self.perceive())
        } else if self.cfg.head_camera {
            // The same camera model on its own noise stream: the main stream (every other
            // sensor) draws exactly what it draws with the camera off.
            std::mem::swap(&mut self.noise, &mut self.camera_noise);
            let p = self.perceive();
            std::mem::swap(&mut self.noise, &mut self.camera_noise);
            Some(p)
        } else {
            None
        };
        Observation {
            time: self.time,
            odom: [self.odom.x, self.odom.y, self.odom.yaw],
            odom_twist: self.odom_twist,
            loc,
            torso: self.torso + 0.0005 * self.noise.normal(),
            q,
            dq,
            effort: eff,
            finger_pos,
            finger_effort: finger_eff,
            wrist_ft: ft,
            perception,
        }
    }

    /// The localisation bias at the robot's true position: the outside bias, the room's bias
    /// inside, blended over 1 m across the room boundary.
    fn loc_bias_here(&self) -> [f64; 3] {
        let r = &self.draw.room;
        let (x, y) = (self.base.x, self.base.y);
        let d_in = (x - r.x_min)
            .min(r.x_max - x)
            .min(y - r.y_min)
            .min(r.y_max - y);
        let w = (0.5 + d_in).clamp(0.0, 1.0);
        let (a, b) = (self.draw.physics.loc_bias, self.draw.physics.loc_bias_room);
        [
            a[0] + w * (b[0] - a[0]),
            a[1] + w * (b[1] - a[1]),
            a[2] + w * (b[2] - a[2]),
        ]
    }

    /// Points the head camera at the cube named `cube` (the one the running action is about),
    /// from the next observation on; the first cube until then. Returns false (and keeps the
    /// camera as it was) for a name that is no cube of this world. Why: the camera's one
    /// estimate followed the first cube only, so recovery could not find a second cube lost in
    /// the eight-step task.
    pub fn track_cube(&mut self, cube: &str) -> bool {
        match self.cubes.iter().position(|c| c.name == cube) {
            Some(i) => {
                self.tracked = i;
                true
            }
            None => false,
        }
    }

    /// The name of the cube the head camera follows (`None` in a world without cubes).
    pub fn tracked_cube(&self) -> Option<&str> {
        self.cubes.get(self.tracked).map(|c| c.name.as_str())
    }

    /// Head-camera estimate of the tracked cube relative to the base: (x, y, z, yaw, visible).
    fn perceive(&mut self) -> [f64; 5] {
        let nz = self.draw.noise.clone();
        let Some(c) = self.cubes.get(self.tracked) else {
            return [0.0; 5];
        };
        let p = from_pose(self.phys.bodies[c.body].position());
        let rel = Iso3::planar(self.base.x, self.base.y, self.base.yaw, 0.0)
            .inverse()
            .apply(p.trans);
        let bearing = rel[1].atan2(rel[0]);
        let dist = norm([rel[0], rel[1], 0.0]);
        let drop = self.noise.uniform() < nz.perception_dropout;
        let noise: [f64; 4] = std::array::from_fn(|_| self.noise.normal());
        if bearing.abs() > 0.8 || !(0.2..=3.0).contains(&dist) || drop {
            return [0.0, 0.0, 0.0, 0.0, 0.0];
        }
        let s = nz.perception_noise * (1.0 + dist);
        [
            rel[0] + s * noise[0],
            rel[1] + s * noise[1],
            rel[2] + s * noise[2],
            wrap_angle(p.rot.yaw() - self.base.yaw + 0.05 * noise[3]),
            1.0,
        ]
    }

    /// The feature vector of an observation in this world's layout.
    pub fn state_vector(&self, obs: &Observation) -> Vec<f64> {
        obs.to_vec(&self.layout)
    }
}

/// The room's walls as the world's obstacles ([`walls`]).
fn wall_obstacles(draw: &EpisodeDraw) -> Vec<Obstacle> {
    walls(draw)
        .into_iter()
        .map(|(name, min, max)| Obstacle { name, min, max })
        .collect()
}
