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
//! where no pose reaches it stops the execution with a reason instead of flailing. A cube the
//! camera did not see come to rest is searched for once first ([`Search`]): the base turns in
//! place towards where the camera last saw it (or drives back to a far sighting) and looks
//! again. The camera
//! follows the cube of the running action (`planguard_sim::World::track_cube`), so a second
//! cube lost in the eight-step task is looked for like the first.
//!
//! Why one file this long: about 650 lines of code, with 200 lines of unit tests beside it.

use planguard_sim::skills::{
    clear_standoff, table_under, top_down_reach_errors, work_pose, ActionController, ControlOutput,
};
use planguard_sim::{
    wrap_angle, ActionKind, ActionTargets, EpisodeDraw, Pose2, RobotModel, SkillParams, V3,
};
use planguard_sim::{ControllerFactory, GripperCommand, Observation, RobotCommand};

mod search;
pub(crate) use search::Search;

/// The name of the search for a lost cube ([`Search`]): a turn in place, then a look.
pub(crate) const SEARCH: &str = "recover_search";

/// Farthest the search turns towards a last sighting from where the robot stands (m): within
/// the head camera's 3 m range, with a margin for the cube having rolled on. Farther off, it
/// first moves to [`LOOK_FROM`] of the sighting.
const SEARCH_RANGE: f64 = 2.7;

/// Distance (m) from a far sighting the search moves to before it looks.
const LOOK_FROM: f64 = 1.2;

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
/// the executor when a lost cube is fetched) gripping that much firmer (a place too: closing
/// with the plan's weaker force while lowering the cube loses it again): by the plan's own
/// factory when it can ([`ControllerFactory::set_grip_factor`]: learned controllers that servo
/// their grip), else wrapped in [`GripBoost`]; otherwise every action gets the plan's
/// controller untouched.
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
        if targets.name == SEARCH {
            return Box::new(Search::new());
        }
        let k = self.grip.get();
        let scaled_inside = self.inner.set_grip_factor(k);
        let mut c = self.inner.make(index, targets, draw);
        if targets.kind == ActionKind::Pick && targets.name == FLOOR_PICK {
            c = Box::new(TorsoShift::new(c));
        }
        if k != 1.0 && !scaled_inside {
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
    /// The camera did not see the cube come to rest, but saw it somewhere: run these actions
    /// (a move closer if it was seen far off, then the look, [`Search`]), then decide again.
    Search(Vec<ActionTargets>, String),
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

    /// Whether the fingers of `row` are closed on something of about the cube's size (each
    /// finger reports its opening from closed, 0, to open, 0.05 m).
    fn holds(&self, row: &[f64], cube_size: f64) -> bool {
        let gap = row[self.fingers[0]] + row[self.fingers[1]];
        gap > 0.6 * cube_size && gap < 1.3 * cube_size
    }

    /// The head camera's cube estimate of `row` in the map frame (through the localisation
    /// estimate): (position, yaw, distance from the base); `None` when not visible or the
    /// layout has no object perception.
    fn cube_in_map(&self, row: &[f64]) -> Option<(V3, f64, f64)> {
        let o = self.obj?;
        if row[o[4]] <= 0.5 {
            return None;
        }
        let (x, y, yaw) = (row[self.loc[0]], row[self.loc[1]], row[self.loc[2]]);
        let (cs, sn) = (yaw.cos(), yaw.sin());
        let (rx, ry) = (row[o[0]], row[o[1]]);
        Some((
            [x + cs * rx - sn * ry, y + sn * rx + cs * ry, row[o[2]]],
            wrap_angle(row[o[3]] + yaw),
            rx.hypot(ry),
        ))
    }
}

/// Whether the fingers are closed on something of about the cube's size (see
/// `Columns::holds`); false when `names` lacks the finger features.
pub(crate) fn holds_cube(row: &[f64], names: &[String], cube_size: f64) -> bool {
    Columns::new(names).is_some_and(|c| c.holds(row, cube_size))
}

/// How far (m, horizontally) a cube seen at rest may lie from where an action aimed for the
/// sighting to replace that aim (a refreshed or re-aimed pick).
const REAIM_RADIUS: f64 = 0.15;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// How far apart (m) the camera's sightings of a cube at rest `distance` m away may lie: 4 cm,
/// or 2.5 times the camera's noise where that is more (1 cm per axis, growing by 1 cm per metre
/// of distance, the head camera's specification in the scenarios). Why: a cube 2 m away, seen
/// by the search, was never "at rest" under the fixed 4 cm.
fn rest_tolerance(distance: f64) -> f64 {
    0.04_f64.max(0.025 * (1.0 + distance))
}

/// The cube (edge `cube_size`) where the camera last saw it at rest during `rows` (one
/// action's sensor rows): the latest window of up to 25 visible samples whose map positions
/// agree within [`rest_tolerance`] (80 % of them), averaged. Samples while the fingers are closed on
/// something of the cube's size are left out: a cube in the hand of a base that stands still
/// is at rest in the map too, and was taken for the dropped cube (two SeR transports stopped
/// as "seen at rest 0.93 m up, on no table top"). `None` when the layout has no object
/// perception or no such window.
pub(crate) fn perceive_resting_cube(
    rows: &[Vec<f64>],
    names: &[String],
    cube_size: f64,
) -> Option<PerceivedCube> {
    let c = Columns::new(names)?;
    // (map position, map yaw, distance from the base) of each sighting out of the hand.
    let vis: Vec<(V3, f64, f64)> = rows
        .iter()
        .filter(|r| !c.holds(r, cube_size))
        .filter_map(|r| c.cube_in_map(r))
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
        let tol = rest_tolerance(median(w.iter().map(|p| p.2).collect()));
        let inliers: Vec<&(V3, f64, f64)> = w
            .iter()
            .filter(|(p, _, _)| {
                (p[0] - med[0]).hypot(p[1] - med[1]) < tol && (p[2] - med[2]).abs() < tol
            })
            .collect();
        if inliers.len() * 5 >= w.len() * 4 {
            let n = inliers.len() as f64;
            let mut pos = [0.0; 3];
            // Quarter-turn symmetric mean of the yaw: average 4 * yaw on the circle.
            let (mut sc, mut ss) = (0.0, 0.0);
            for (p, yaw, _) in &inliers {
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

pub(crate) fn fmt3(p: V3) -> String {
    format!("({:.3}, {:.3}, {:.3})", p[0], p[1], p[2])
}

/// Decides how to recover from a detected failure of `failed` (a transport or a place) from
/// its sensor rows `rows` (named `names`), the map `draw`, the robot and the skill settings
/// (`reach`: the base-to-object distance of a work pose). With `may_search`, a cube not seen
/// at rest but sighted is searched for ([`RecoveryPlan::Search`]); the rows of that search
/// are then decided on without it, so the robot looks once.
pub(crate) fn plan_recovery(
    failed: &ActionTargets,
    rows: &[Vec<f64>],
    names: &[String],
    draw: &EpisodeDraw,
    robot: &RobotModel,
    skills: &SkillParams,
    may_search: bool,
) -> RecoveryPlan {
    let Some(cols) = Columns::new(names) else {
        return RecoveryPlan::NotPerceived(
            "the state has no localisation or finger features".into(),
        );
    };
    let Some(last) = rows.last() else {
        return RecoveryPlan::NotPerceived("the action recorded no state".into());
    };
    if cols.holds(last, failed.cube_size) {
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
    let Some(seen) = perceive_resting_cube(rows, names, failed.cube_size) else {
        if let Some(look) = may_search
            .then(|| search_targets(failed, rows, names, draw, robot))
            .flatten()
        {
            return look;
        }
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

/// The search for `failed`'s cube: where the camera last saw it during `rows` (out of the hand
/// if it saw it so, else where it left the hand); the base, where it stands at the end of
/// `rows`, turns to face it, or (farther than [`SEARCH_RANGE`]) first moves to a clear pose
/// [`LOOK_FROM`] from it. `None` when the camera never saw it or no pose near it is clear.
fn search_targets(
    failed: &ActionTargets,
    rows: &[Vec<f64>],
    names: &[String],
    draw: &EpisodeDraw,
    robot: &RobotModel,
) -> Option<RecoveryPlan> {
    let c = Columns::new(names)?;
    let size = failed.cube_size;
    let seen = |r: &Vec<f64>| c.cube_in_map(r).map(|(p, _, _)| p);
    let sighting = rows
        .iter()
        .rev()
        .filter(|r| !c.holds(r, size))
        .find_map(seen)
        .or_else(|| rows.iter().rev().find_map(seen))?;
    let last = rows.last()?;
    let here = [last[c.loc[0]], last[c.loc[1]]];
    let distance = (sighting[0] - here[0]).hypot(sighting[1] - here[1]);
    let targets = |name: &str, goal: Pose2| ActionTargets {
        kind: ActionKind::Move,
        name: name.into(),
        target: failed.table.clone(),
        table: failed.table.clone(),
        base_goal: goal,
        cube: failed.cube.clone(),
        cube_pos: None,
        cube_yaw: 0.0,
        cube_size: size,
        place_point: None,
    };
    let facing = |at: [f64; 2]| Pose2 {
        x: at[0],
        y: at[1],
        yaw: (sighting[1] - at[1]).atan2(sighting[0] - at[0]),
    };
    let mut actions = Vec::new();
    let mut look_at = here;
    if distance > SEARCH_RANGE {
        let stand = clear_standoff(draw, sighting, here, LOOK_FROM, robot.base_radius, 0.08)?;
        actions.push(targets("recover_move", stand));
        look_at = [stand.x, stand.y];
    }
    actions.push(targets(SEARCH, facing(look_at)));
    let note = format!(
        "`{}` not seen at rest during `{}`; last seen at {} (map), {distance:.1} m away: {}look",
        failed.cube.as_deref().unwrap_or("the cube"),
        failed.name,
        fmt3(sighting),
        if actions.len() > 1 {
            format!("move to ({:.2}, {:.2}) facing it, ", look_at[0], look_at[1])
        } else {
            "turn towards it and ".to_string()
        }
    );
    Some(RecoveryPlan::Search(actions, note))
}

/// The pick of `actions` with its cube pose refreshed from `rows` (the sensor rows of the
/// recovery move that just ended: the camera sees the cube better from close by). Unchanged
/// when the camera did not see it at rest, or saw it more than 15 cm from the first estimate
/// (then the first estimate is kept, and the pick's detector will judge).
pub(crate) fn refresh_pick(actions: &mut [ActionTargets], rows: &[Vec<f64>], names: &[String]) {
    let Some(size) = actions
        .iter()
        .find(|a| a.kind == ActionKind::Pick)
        .map(|a| a.cube_size)
    else {
        return;
    };
    let Some(seen) = perceive_resting_cube(rows, names, size) else {
        return;
    };
    for a in actions.iter_mut().filter(|a| a.kind == ActionKind::Pick) {
        if let Some(p) = a.cube_pos {
            if (p[0] - seen.pos[0]).hypot(p[1] - seen.pos[1]) < REAIM_RADIUS {
                a.cube_pos = Some(seen.pos);
                a.cube_yaw = seen.yaw;
            }
        }
    }
}

/// The targets of a pick re-attempted after it failed (slipped, missed): its cube where the
/// camera last saw it at rest during the failed pick (`rows`), a re-centred re-grasp. Why: a
/// cube nudged by the failed grasp, or a base that stands off its work pose, leaves the
/// planned cube pose wrong in the base frame, while the camera sees the cube from the base as
/// it now stands. `None` (the pick runs again as planned) when the cube is in the hand, was not
/// seen at rest, or was seen more than 15 cm from where the pick aimed or off its table-top
/// height by more than 3 cm (fallen over or off the table: the detector of the next try judges).
pub(crate) fn regrasp_targets(
    failed: &ActionTargets,
    rows: &[Vec<f64>],
    names: &[String],
) -> Option<(ActionTargets, PerceivedCube)> {
    let aimed = failed.cube_pos?;
    if holds_cube(rows.last()?, names, failed.cube_size) {
        return None;
    }
    let seen = perceive_resting_cube(rows, names, failed.cube_size)?;
    let near = (aimed[0] - seen.pos[0]).hypot(aimed[1] - seen.pos[1]) < REAIM_RADIUS;
    if !near || (aimed[2] - seen.pos[2]).abs() > 0.03 {
        return None;
    }
    let mut t = failed.clone();
    t.cube_pos = Some(seen.pos);
    t.cube_yaw = seen.yaw;
    Some((t, seen))
}

#[cfg(test)]
mod tests {
    use super::*;
    use planguard_sim::FeatureLayout;

    /// An SeR map and the robot.
    fn test_world() -> (EpisodeDraw, RobotModel) {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let ser = planguard_sim::Scenario::load(root.join("assets/scenarios/ser.toml")).unwrap();
        let robot = RobotModel::load(root.join(planguard_sim::DEFAULT_ROBOT)).unwrap();
        (ser.draw(0), robot)
    }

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

    /// A factory of controllers that close at 20 N (times the factor it was asked for, when it
    /// scales itself).
    struct Closing20 {
        scales_itself: bool,
        factor: f64,
    }

    struct Close(f64);
    impl ActionController for Close {
        fn start(&mut self, _: &Observation, _: &ActionTargets) {}
        fn step(&mut self, obs: &Observation) -> ControlOutput {
            let mut command = RobotCommand::hold(obs.torso, obs.q);
            command.gripper = GripperCommand::Close { force: self.0 };
            ControlOutput {
                command,
                done: false,
            }
        }
    }

    impl ControllerFactory for Closing20 {
        fn make(
            &mut self,
            _: usize,
            _: &ActionTargets,
            _: &EpisodeDraw,
        ) -> Box<dyn ActionController> {
            Box::new(Close(20.0 * self.factor))
        }
        fn set_grip_factor(&mut self, factor: f64) -> bool {
            if self.scales_itself {
                self.factor = factor;
            }
            self.scales_itself
        }
    }

    /// The firmer re-grasp is applied once: by the plan's factory when it says it scales its
    /// controllers itself (learned ones that servo their grip), else by the commands' boost.
    #[test]
    fn a_firmer_re_grasp_is_scaled_once_by_whoever_can() {
        let (draw, _) = test_world();
        let targets = ActionTargets {
            kind: ActionKind::Pick,
            name: "pick".into(),
            target: "cube1".into(),
            table: "TableA".into(),
            base_goal: Pose2 {
                x: 1.0,
                y: 0.0,
                yaw: 0.0,
            },
            cube: Some("cube1".into()),
            cube_pos: None,
            cube_yaw: 0.0,
            cube_size: 0.05,
            place_point: None,
        };
        let obs = Observation {
            time: 0.0,
            odom: [0.0; 3],
            odom_twist: [0.0; 2],
            loc: [1.0, 0.0, 0.0],
            torso: 0.1,
            q: [0.0; 7],
            dq: [0.0; 7],
            effort: [0.0; 7],
            finger_pos: [0.025; 2],
            finger_effort: [0.0; 2],
            wrist_ft: [0.0; 6],
            perception: None,
        };
        for scales_itself in [false, true] {
            let grip = std::rc::Rc::new(std::cell::Cell::new(2.0));
            let inner = Box::new(Closing20 {
                scales_itself,
                factor: 1.0,
            });
            let mut f = RecoveryFactory { inner, grip };
            let mut c = f.make(1, &targets, &draw);
            match c.step(&obs).command.gripper {
                GripperCommand::Close { force } => assert_eq!(force, 40.0, "{scales_itself}"),
                GripperCommand::Open => panic!("open"),
            }
        }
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
        let c = perceive_resting_cube(&rows, &names, 0.05).unwrap();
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
        assert!(perceive_resting_cube(&moving, &names, 0.05).is_none());
        // A cube in the hand of a base standing still is at rest in the map, but not dropped.
        let carried: Vec<Vec<f64>> = (0..30)
            .map(|_| row(&names, loc, Some([0.3, 0.0, 0.9, 0.0]), 0.025))
            .collect();
        assert!(perceive_resting_cube(&carried, &names, 0.05).is_none());
        // Without object perception there is nothing to see.
        let plain = FeatureLayout::new(false).names();
        let r = vec![vec![0.0; plain.len()]; 20];
        assert!(perceive_resting_cube(&r, &plain, 0.05).is_none());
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

    #[test]
    fn a_regrasp_aims_at_the_cube_where_the_camera_saw_it_settle() {
        let names = FeatureLayout::new(true).names();
        let mut failed = ActionTargets {
            kind: ActionKind::Pick,
            name: "pick".into(),
            target: "cube1".into(),
            table: "TableA".into(),
            base_goal: Pose2::default(),
            cube: Some("cube1".into()),
            cube_pos: Some([0.6, 0.0, 0.745]),
            cube_yaw: 0.0,
            cube_size: 0.05,
            place_point: None,
        };
        // The failed grasp left the cube 4 cm to the left of where the pick aimed, gripper open.
        let rows: Vec<Vec<f64>> = (0..30)
            .map(|_| row(&names, [0.0; 3], Some([0.6, 0.04, 0.745, 0.2]), 0.05))
            .collect();
        let (aimed, seen) = regrasp_targets(&failed, &rows, &names).unwrap();
        let p = aimed.cube_pos.unwrap();
        assert!((p[1] - 0.04).abs() < 1e-9 && (aimed.cube_yaw - 0.2).abs() < 1e-6);
        assert_eq!(seen.samples, 25);
        assert_eq!(
            (aimed.base_goal, aimed.name.as_str()),
            (failed.base_goal, "pick")
        );
        // Fallen off the table top (10 cm lower), or far off: the pick runs again as planned.
        let low: Vec<Vec<f64>> = (0..30)
            .map(|_| row(&names, [0.0; 3], Some([0.6, 0.04, 0.645, 0.0]), 0.05))
            .collect();
        assert!(regrasp_targets(&failed, &low, &names).is_none());
        failed.cube_pos = Some([0.9, 0.0, 0.745]);
        assert!(regrasp_targets(&failed, &rows, &names).is_none());
        // Still in the hand: nothing to re-aim.
        failed.cube_pos = Some([0.6, 0.0, 0.745]);
        let held: Vec<Vec<f64>> = (0..30)
            .map(|_| row(&names, [0.0; 3], Some([0.6, 0.04, 0.745, 0.0]), 0.025))
            .collect();
        assert!(regrasp_targets(&failed, &held, &names).is_none());
    }

    #[test]
    fn a_cube_seen_falling_but_not_at_rest_is_searched_for_where_it_was_last_seen() {
        let names = FeatureLayout::new(true).names();
        let failed = ActionTargets {
            kind: ActionKind::Transport,
            name: "transport".into(),
            target: "TableB".into(),
            table: "TableB".into(),
            base_goal: Pose2::default(),
            cube: Some("cube1".into()),
            cube_pos: None,
            cube_yaw: 0.0,
            cube_size: 0.05,
            place_point: None,
        };
        // Carried 0.3 m ahead while driving along +x, then lost: seen three more times on the
        // floor (too few for a resting estimate) as the base drove on, then out of view.
        let mut rows: Vec<Vec<f64>> = (0..20)
            .map(|k| {
                row(
                    &names,
                    [0.1 * k as f64, 0.0, 0.0],
                    Some([0.3, 0.0, 0.9, 0.0]),
                    0.025,
                )
            })
            .collect();
        rows.extend((0..3).map(|k| {
            let x = 2.0 + 0.1 * k as f64;
            row(&names, [x, 0.0, 0.0], Some([2.3 - x, 0.0, 0.025, 0.0]), 0.0)
        }));
        rows.extend((0..10).map(|k| row(&names, [2.5 + 0.1 * k as f64, 0.0, 0.0], None, 0.0)));
        assert!(perceive_resting_cube(&rows, &names, 0.05).is_none());
        let (draw, robot) = test_world();
        let Some(RecoveryPlan::Search(looks, note)) =
            search_targets(&failed, &rows, &names, &draw, &robot)
        else {
            panic!("no search");
        };
        let look = &looks[0];
        assert_eq!(looks.len(), 1);
        // It stands at (3.4, 0) and turns to face (2.3, 0): behind it.
        assert_eq!(look.name, SEARCH);
        assert!((look.base_goal.x - 3.4).abs() < 1e-9 && look.base_goal.y.abs() < 1e-9);
        assert!((look.base_goal.yaw.abs() - std::f64::consts::PI).abs() < 1e-9);
        assert!(note.contains("1.1 m away"), "{note}");
        // Out of the camera's range: a move back to 1.2 m of the sighting first, then the look.
        let far: Vec<Vec<f64>> = rows
            .iter()
            .cloned()
            .chain((0..30).map(|k| row(&names, [3.5 + 0.1 * k as f64, 0.0, 0.0], None, 0.0)))
            .collect();
        let Some(RecoveryPlan::Search(looks, _)) =
            search_targets(&failed, &far, &names, &draw, &robot)
        else {
            panic!("no search from far off");
        };
        assert_eq!(looks.len(), 2);
        assert_eq!(looks[0].name, "recover_move");
        let stand = looks[0].base_goal;
        assert!(
            ((stand.x - 2.3).hypot(stand.y) - 1.2).abs() < 1e-6,
            "{stand:?}"
        );
        assert_eq!(
            (looks[1].base_goal.x, looks[1].base_goal.y),
            (stand.x, stand.y)
        );
    }
}
