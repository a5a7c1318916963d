//! Recovery of a dropped or misplaced cube (beyond the paper): where the cube is, from the
//! robot's *sensors* only, and which short sequence of the plan's own actions fetches it.
//!
//! After a detected failure of `transport` or `place` the executor asks [`plan_recovery`]
//! what to do. It reads the failed action's recorded sensor rows (never the simulator's
//! truth):
//! - the fingers' opening: closed on something of the cube's size means the cube is still in
//!   the hand, so the action itself is simply run again (a transport that ended off target);
//! - otherwise the head camera's cube estimate (`obj_rel_*`, in the base frame) turned into
//!   the map frame with the localisation estimate (`loc_*`), over the latest stretch of
//!   samples where it stood still, and matched against the map's table tops or the floor.
//!
//! From there: stand where the cube can be reached (the table's work pose, a standoff facing
//! a cube on the floor, or where the robot already is if the arm reaches it from there),
//! `pick` it at the perceived pose with the plan's pick controller (from the floor with the
//! torso lowered, [`TorsoShift`]: at the plan's torso height the arm cannot reach that low,
//! see [`planguard_sim::skills::top_down_reach_errors`]), and (for a place) come back to the
//! place's work pose; then the failed action runs again. A cube that is not perceived, lies
//! where no pose reaches it stops the execution with a reason instead of flailing. The camera
//! follows the cube of the running action (`planguard_sim::World::track_cube`), so a second
//! cube lost in the eight-step task is looked for like the first.

use planguard_sim::skills::{
    clear_standoff, table_under, top_down_reach_errors, work_pose, ActionController, ControlOutput,
};
use planguard_sim::{
    wrap_angle, ActionKind, ActionTargets, EpisodeDraw, Pose2, RobotModel, SkillParams, V3,
};
use planguard_sim::{ControllerFactory, GripperCommand, Observation, RobotCommand};

/// The name of a recovery pick from the floor: the plan's pick controller, run with the
/// torso lowered (see [`TorsoShift`]).
pub(crate) const FLOOR_PICK: &str = "recover_floor_pick";

/// Torso height of a floor pick (m): the torso's lowest.
const FLOOR_TORSO: f64 = 0.0;

/// Base-to-cube distance of the standoff for a floor pick (m): inside the 0.35-0.65 m the arm
/// reaches top-down at the floor with the torso down.
const FLOOR_REACH: f64 = 0.5;

/// Runs the plan's own pick controller on a cube on the floor by lowering the torso: the torso
/// is a vertical prismatic joint under the whole arm, so a grasp at height `z` with the torso
/// at `t - d` is, joint for joint, the grasp at `z + d` with the torso at `t`. The wrapped
/// controller is given the cube `d` higher and observations with the torso `d` higher, and
/// its torso commands are sent `d` lower; before it starts the torso is lowered (arm held),
/// after it ends the torso is raised back (cube held), so the next action starts from the
/// usual posture.
pub(crate) struct TorsoShift {
    inner: Box<dyn ActionController>,
    shift: f64,
    stage: u8,
    settle: u32,
    hold: [f64; 7],
    up: f64,
    gripper: GripperCommand,
    targets: Option<ActionTargets>,
}

impl TorsoShift {
    /// Wraps `inner` (a pick controller).
    pub(crate) fn new(inner: Box<dyn ActionController>) -> Self {
        Self {
            inner,
            shift: 0.0,
            stage: 0,
            settle: 0,
            hold: [0.0; 7],
            up: 0.0,
            gripper: GripperCommand::Open,
            targets: None,
        }
    }

    fn shifted(&self, obs: &Observation) -> Observation {
        let mut o = obs.clone();
        o.torso += self.shift;
        o
    }

    fn hold(&self, torso: f64) -> ControlOutput {
        let mut cmd = RobotCommand::hold(torso, self.hold);
        cmd.gripper = self.gripper;
        ControlOutput {
            command: cmd,
            done: false,
        }
    }
}

impl ActionController for TorsoShift {
    fn start(&mut self, obs: &Observation, targets: &ActionTargets) {
        self.up = obs.torso;
        self.shift = (obs.torso - FLOOR_TORSO).max(0.0);
        self.hold = obs.q;
        self.stage = 0;
        self.settle = 0;
        let mut t = targets.clone();
        if let Some(p) = t.cube_pos.as_mut() {
            p[2] += self.shift;
        }
        self.targets = Some(t);
    }

    fn step(&mut self, obs: &Observation) -> ControlOutput {
        match self.stage {
            0 => {
                // Lower the torso, arm held, gripper open; then start the plan's pick.
                let goal = self.up - self.shift;
                if (obs.torso - goal).abs() < 0.004 {
                    self.settle += 1;
                }
                if self.settle < 10 {
                    return self.hold(goal);
                }
                self.stage = 1;
                let t = self.targets.clone().expect("started");
                let o = self.shifted(obs);
                self.inner.start(&o, &t);
                self.step(obs)
            }
            1 => {
                let o = self.shifted(obs);
                let mut out = self.inner.step(&o);
                out.command.torso -= self.shift;
                if out.done {
                    self.stage = 2;
                    self.settle = 0;
                    self.hold = out.command.arm;
                    self.gripper = out.command.gripper;
                    return self.hold(self.up);
                }
                out
            }
            _ => {
                // Raise the torso back with the cube in the hand.
                if (obs.torso - self.up).abs() < 0.004 {
                    self.settle += 1;
                }
                let mut out = self.hold(self.up);
                out.done = self.settle >= 10;
                out
            }
        }
    }
}

/// Scales the grip force of a controller's close commands (at most the finger's 60 N).
struct GripBoost(Box<dyn ActionController>, f64);

impl ActionController for GripBoost {
    fn start(&mut self, obs: &Observation, targets: &ActionTargets) {
        self.0.start(obs, targets);
    }
    fn step(&mut self, obs: &Observation) -> ControlOutput {
        let mut out = self.0.step(obs);
        if let GripperCommand::Close { force } = out.command.gripper {
            out.command.gripper = GripperCommand::Close {
                force: (force * self.1).min(60.0),
            };
        }
        out
    }
}

/// The plan's controller factory, with floor picks ([`FLOOR_PICK`]) wrapped in
/// [`TorsoShift`], and every controller made once `grip` holds a factor other than 1 (set by
/// the executor when a lost cube is fetched) wrapped in [`GripBoost`] (a place too: closing
/// with the plan's weaker force while lowering the cube loses it again); otherwise every
/// action gets the plan's controller untouched.
pub(crate) struct RecoveryFactory {
    /// The plan's factory.
    pub inner: Box<dyn ControllerFactory>,
    /// The grip-force factor from now on.
    pub grip: std::rc::Rc<std::cell::Cell<f64>>,
}

impl ControllerFactory for RecoveryFactory {
    fn make(
        &mut self,
        index: usize,
        targets: &ActionTargets,
        draw: &EpisodeDraw,
    ) -> Box<dyn ActionController> {
        let mut c = self.inner.make(index, targets, draw);
        if targets.kind == ActionKind::Pick && targets.name == FLOOR_PICK {
            c = Box::new(TorsoShift::new(c));
        }
        let k = self.grip.get();
        if k != 1.0 {
            c = Box::new(GripBoost(c, k));
        }
        c
    }
}

/// Where the camera saw the cube come to rest (map frame, from the sensors).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PerceivedCube {
    /// Centre (map; z above the floor).
    pub pos: V3,
    /// Yaw (map), reduced to (-pi/4, pi/4] (a cube looks the same every quarter turn).
    pub yaw: f64,
    /// Camera samples averaged.
    pub samples: usize,
}

/// What to do after a detected failure of a transport or place.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum RecoveryPlan {
    /// The cube is still in the hand: run the action again.
    Again,
    /// Run these actions (move, pick, ...), then the action again; with a note for the trace.
    Fetch(Vec<ActionTargets>, String),
    /// The cube was not found by the sensors.
    NotPerceived(String),
    /// The robot has no sensor that could find it (no object perception in the plan's world,
    /// or the camera does not track this cube).
    Impossible(String),
    /// The cube was found where the arm cannot reach it.
    OutOfReach(String),
}

/// Column indices of the features recovery reads.
struct Columns {
    loc: [usize; 3],
    torso: usize,
    fingers: [usize; 2],
    obj: Option<[usize; 5]>,
}

impl Columns {
    fn new(names: &[String]) -> Option<Self> {
        let i = |n: &str| names.iter().position(|x| x == n);
        let obj = match (
            i("obj_rel_x"),
            i("obj_rel_y"),
            i("obj_rel_z"),
            i("obj_rel_yaw"),
            i("obj_visible"),
        ) {
            (Some(a), Some(b), Some(c), Some(d), Some(e)) => Some([a, b, c, d, e]),
            _ => None,
        };
        Some(Self {
            loc: [i("loc_x")?, i("loc_y")?, i("loc_yaw")?],
            torso: i("torso_lift")?,
            fingers: [i("finger_r_pos")?, i("finger_l_pos")?],
            obj,
        })
    }
}

/// Whether the fingers are closed on something of about the cube's size (each finger
/// reports its opening from closed, 0, to open, 0.05 m).
pub(crate) fn holds_cube(row: &[f64], names: &[String], cube_size: f64) -> bool {
    let Some(c) = Columns::new(names) else {
        return false;
    };
    let gap = row[c.fingers[0]] + row[c.fingers[1]];
    gap > 0.6 * cube_size && gap < 1.3 * cube_size
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The cube where the camera last saw it at rest during `rows` (one action's sensor rows):
/// the latest window of up to 25 visible samples whose map positions agree within 4 cm (80 %
/// of them), averaged. `None` when the layout has no object perception or no such window.
pub(crate) fn perceive_resting_cube(rows: &[Vec<f64>], names: &[String]) -> Option<PerceivedCube> {
    let c = Columns::new(names)?;
    let o = c.obj?;
    let vis: Vec<(V3, f64)> = rows
        .iter()
        .filter(|r| r[o[4]] > 0.5)
        .map(|r| {
            let (x, y, yaw) = (r[c.loc[0]], r[c.loc[1]], r[c.loc[2]]);
            let (cs, sn) = (yaw.cos(), yaw.sin());
            let (rx, ry) = (r[o[0]], r[o[1]]);
            (
                [x + cs * rx - sn * ry, y + sn * rx + cs * ry, r[o[2]]],
                wrap_angle(r[o[3]] + yaw),
            )
        })
        .collect();
    const WIDTH: usize = 25;
    const MIN: usize = 8;
    let mut end = vis.len();
    while end >= MIN {
        let w = &vis[end.saturating_sub(WIDTH)..end];
        let med = [
            median(w.iter().map(|p| p.0[0]).collect()),
            median(w.iter().map(|p| p.0[1]).collect()),
            median(w.iter().map(|p| p.0[2]).collect()),
        ];
        let inliers: Vec<&(V3, f64)> = w
            .iter()
            .filter(|(p, _)| {
                (p[0] - med[0]).hypot(p[1] - med[1]) < 0.04 && (p[2] - med[2]).abs() < 0.04
            })
            .collect();
        if inliers.len() * 5 >= w.len() * 4 {
            let n = inliers.len() as f64;
            let mut pos = [0.0; 3];
            // Quarter-turn symmetric mean of the yaw: average 4 * yaw on the circle.
            let (mut sc, mut ss) = (0.0, 0.0);
            for (p, yaw) in &inliers {
                for k in 0..3 {
                    pos[k] += p[k] / n;
                }
                sc += (4.0 * yaw).cos();
                ss += (4.0 * yaw).sin();
            }
            return Some(PerceivedCube {
                pos,
                yaw: ss.atan2(sc) / 4.0,
                samples: inliers.len(),
            });
        }
        end -= 5;
    }
    None
}

fn fmt3(p: V3) -> String {
    format!("({:.3}, {:.3}, {:.3})", p[0], p[1], p[2])
}

/// Decides how to recover from a detected failure of `failed` (a transport or a place) from
/// its sensor rows `rows` (named `names`), the map `draw`, the robot and the skill settings
/// (`reach`: the base-to-object distance of a work pose).
pub(crate) fn plan_recovery(
    failed: &ActionTargets,
    rows: &[Vec<f64>],
    names: &[String],
    draw: &EpisodeDraw,
    robot: &RobotModel,
    skills: &SkillParams,
) -> RecoveryPlan {
    let Some(cols) = Columns::new(names) else {
        return RecoveryPlan::NotPerceived(
            "the state has no localisation or finger features".into(),
        );
    };
    let Some(last) = rows.last() else {
        return RecoveryPlan::NotPerceived("the action recorded no state".into());
    };
    if holds_cube(last, names, failed.cube_size) {
        return RecoveryPlan::Again;
    }
    let Some(cube) = failed.cube.clone() else {
        return RecoveryPlan::NotPerceived(format!("`{}` carries no cube", failed.name));
    };
    if cols.obj.is_none() {
        return RecoveryPlan::Impossible(
            "the cube is not in the hand and the plan's world has no object perception (learn the plan with object perception to recover it)".into(),
        );
    }
    let Some(seen) = perceive_resting_cube(rows, names) else {
        return RecoveryPlan::NotPerceived(format!(
            "`{cube}` is not in the hand and the camera did not see it at rest during `{}`",
            failed.name
        ));
    };
    let size = failed.cube_size;
    let table = table_under(draw, seen.pos, size, 0.03);
    let on_floor = table.is_none() && (seen.pos[2] - size / 2.0).abs() < 0.03;
    if table.is_none() && !on_floor {
        return RecoveryPlan::NotPerceived(format!(
            "`{cube}` seen at rest at {} (map), on no table top and not on the floor",
            fmt3(seen.pos)
        ));
    }
    let torso = if on_floor {
        FLOOR_TORSO
    } else {
        last[cols.torso]
    };
    let here = Pose2 {
        x: last[cols.loc[0]],
        y: last[cols.loc[1]],
        yaw: last[cols.loc[2]],
    };
    let reaches = |base: Pose2| {
        let e = top_down_reach_errors(robot, base, seen.pos, size, torso, skills);
        (e[0].max(e[1]), e[0] < 0.01 && e[1] < 0.01)
    };
    let (stand, moved) = if reaches(here).1 {
        (here, false)
    } else {
        let pose = match table {
            Some(t) => work_pose(t, seen.pos, skills.reach, robot.base_radius),
            None => match clear_standoff(
                draw,
                seen.pos,
                [here.x, here.y],
                FLOOR_REACH,
                robot.base_radius,
                0.08,
            ) {
                Some(p) => p,
                None => {
                    return RecoveryPlan::OutOfReach(format!(
                        "`{cube}` seen at {} on the floor: no clear place to stand {FLOOR_REACH} m from it",
                        fmt3(seen.pos)
                    ))
                }
            },
        };
        (pose, true)
    };
    let (err, ok) = reaches(stand);
    let surface = table.map_or("the floor".to_string(), |t| t.name.clone());
    if !ok {
        return RecoveryPlan::OutOfReach(format!(
            "`{cube}` seen at {} on {surface}: out of the arm's reach from the work pose ({:.2}, {:.2}) at torso {torso:.2} m (IK error {err:.3})",
            fmt3(seen.pos),
            stand.x,
            stand.y
        ));
    }
    let table_name = table.map_or("floor".to_string(), |t| t.name.clone());
    let base = |kind: ActionKind, name: &str, goal: Pose2| ActionTargets {
        kind,
        name: name.into(),
        target: table_name.clone(),
        table: table_name.clone(),
        base_goal: goal,
        cube: Some(cube.clone()),
        cube_pos: Some(seen.pos),
        cube_yaw: seen.yaw,
        cube_size: size,
        place_point: None,
    };
    let mut actions = Vec::new();
    if moved {
        actions.push(base(ActionKind::Move, "recover_move", stand));
    }
    let pick = if on_floor { FLOOR_PICK } else { "recover_pick" };
    actions.push(base(ActionKind::Pick, pick, stand));
    if failed.kind == ActionKind::Place && moved {
        // Back to the place's own work pose, so the place runs again as planned.
        let mut back = base(ActionKind::Move, "recover_return", failed.base_goal);
        back.target = failed.table.clone();
        back.table = failed.table.clone();
        actions.push(back);
    }
    let note = format!(
        "`{cube}` seen at rest at {} on {surface} ({} samples): {}pick it up, then `{}` again",
        fmt3(seen.pos),
        seen.samples,
        if moved {
            format!("move to ({:.2}, {:.2}), ", stand.x, stand.y)
        } else {
            String::new()
        },
        failed.name
    );
    RecoveryPlan::Fetch(actions, note)
}

/// The pick of `actions` with its cube pose refreshed from `rows` (the sensor rows of the
/// recovery move that just ended: the camera sees the cube better from close by). Unchanged
/// when the camera did not see it at rest, or saw it more than 15 cm from the first estimate
/// (then the first estimate is kept, and the pick's detector will judge).
pub(crate) fn refresh_pick(actions: &mut [ActionTargets], rows: &[Vec<f64>], names: &[String]) {
    let Some(seen) = perceive_resting_cube(rows, names) else {
        return;
    };
    for a in actions.iter_mut().filter(|a| a.kind == ActionKind::Pick) {
        if let Some(p) = a.cube_pos {
            if (p[0] - seen.pos[0]).hypot(p[1] - seen.pos[1]) < 0.15 {
                a.cube_pos = Some(seen.pos);
                a.cube_yaw = seen.yaw;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use planguard_sim::FeatureLayout;

    fn row(names: &[String], loc: [f64; 3], obj: Option<[f64; 4]>, fingers: f64) -> Vec<f64> {
        let mut r = vec![0.0; names.len()];
        let i = |n: &str| names.iter().position(|x| x == n).unwrap();
        r[i("loc_x")] = loc[0];
        r[i("loc_y")] = loc[1];
        r[i("loc_yaw")] = loc[2];
        r[i("finger_r_pos")] = fingers;
        r[i("finger_l_pos")] = fingers;
        if let Some(o) = obj {
            r[i("obj_rel_x")] = o[0];
            r[i("obj_rel_y")] = o[1];
            r[i("obj_rel_z")] = o[2];
            r[i("obj_rel_yaw")] = o[3];
            r[i("obj_visible")] = 1.0;
        }
        r
    }

    #[test]
    fn a_resting_cube_is_located_in_the_map_frame() {
        let names = FeatureLayout::new(true).names();
        // Base at (1, 2) facing +y; the cube 0.6 m ahead: map (1, 2.6).
        let loc = [1.0, 2.0, std::f64::consts::FRAC_PI_2];
        let mut rows: Vec<Vec<f64>> = (0..30)
            .map(|k| {
                row(
                    &names,
                    loc,
                    Some([0.6 + 0.001 * (k % 3) as f64, 0.0, 0.775, 0.1]),
                    0.05,
                )
            })
            .collect();
        // Then it leaves the view.
        rows.extend((0..10).map(|_| row(&names, loc, None, 0.05)));
        let c = perceive_resting_cube(&rows, &names).unwrap();
        assert!(
            (c.pos[0] - 1.0).abs() < 0.01 && (c.pos[1] - 2.6).abs() < 0.01,
            "{c:?}"
        );
        assert!((c.pos[2] - 0.775).abs() < 1e-9);
        let expect = wrap_angle(0.1 + std::f64::consts::FRAC_PI_2);
        let d = wrap_angle(4.0 * (c.yaw - expect)) / 4.0;
        assert!(d.abs() < 1e-6, "{} vs {expect}", c.yaw);
        // A moving cube (carried along) is no resting estimate.
        let moving: Vec<Vec<f64>> = (0..30)
            .map(|k| {
                row(
                    &names,
                    [k as f64 * 0.05, 0.0, 0.0],
                    Some([0.3, 0.0, 0.9, 0.0]),
                    0.0,
                )
            })
            .collect();
        assert!(perceive_resting_cube(&moving, &names).is_none());
        // Without object perception there is nothing to see.
        let plain = FeatureLayout::new(false).names();
        let r = vec![vec![0.0; plain.len()]; 20];
        assert!(perceive_resting_cube(&r, &plain).is_none());
    }

    #[test]
    fn finger_gap_tells_whether_the_cube_is_in_the_hand() {
        let names = FeatureLayout::new(false).names();
        assert!(holds_cube(
            &row(&names, [0.0; 3], None, 0.025),
            &names,
            0.05
        ));
        assert!(!holds_cube(&row(&names, [0.0; 3], None, 0.0), &names, 0.05));
        assert!(!holds_cube(
            &row(&names, [0.0; 3], None, 0.05),
            &names,
            0.05
        ));
    }
}
