//! Base actions (`move`, `transport`): a base-pose DMP per route segment, tracked by a unicycle
//! controller, plus an arm DMP and a fixed gripper state.
//!
//! Why one file this long (about 1300 lines of code, 430 of tests): the fitted base model (route
//! segments, via-points, the doorway) and its tracker share the private segment and route types
//! and their invariants. Fitting and tracking are the split to make when it grows further.

use super::config::{
    base_poses, checked_columns, dmp_err, fit_dmp, learned_grip_force, ControllersConfig,
    TURN_IN_PLACE_SPEED,
};
use super::error::{ControllersError, Result};
use super::fragments::ActionFragment;
use super::reapproach::Reapproach;
use planguard_dmp::{
    nearest_equivalent_angle, pose_from_frame, pose_to_frame, velocity_from_frame, wrap_angle, Dmp,
    DmpConfig, DmpRunner, RolloutSpec, Trajectory, UnicycleTracker,
};
use planguard_sim::{
    base_obstacles, door_route, via_points, ActionController, ActionTargets, ControlOutput,
    EpisodeDraw, GripperCommand, Observation, Pose2, RobotCommand,
};
use serde::{Deserialize, Serialize};

/// Re-approaches an action makes at most (see [`Reapproach`]).
const MAX_REAPPROACHES: usize = 2;

/// Seconds at rest on the goal, after the learned motion's end, before a sideways error left
/// there starts a re-approach (the at-rest tracking first finishes the heading).
const REAPPROACH_AFTER_S: f64 = 0.5;

/// Largest heading error (rad) a re-approach starts from: it backs up along the goal's
/// heading, so the at-rest tracking first turns the base to it.
const REAPPROACH_MAX_YAW: f64 = 0.03;

/// A base action that starts this close to its goal (m), facing within [`DOCK_MAX_YAW`] of the
/// goal's heading, docks instead of running its learned route: the at-rest tracking on the goal
/// plus the re-approach. Why: the learned route replays the demos' way in from far off (their
/// forcing is not scaled down with the distance), so a move re-attempted where it already
/// stands (after a false alarm) drove 0.2 m forward into the table: 50 of 50 collided in VeR
/// (`regression_a_move_started_at_its_goal_drove_into_the_table`).
const DOCK_DISTANCE: f64 = 0.3;

/// Largest heading error (rad) a base action docks from (see [`DOCK_DISTANCE`]).
const DOCK_MAX_YAW: f64 = 0.35;

/// The frame a route segment's DMP is expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SegmentFrame {
    /// At the `index`-th doorway waypoint of the route, x axis along the crossing (from the
    /// outside waypoint to the inside one, or the reverse), fixed in the room: the segment ends
    /// where the demos passed that waypoint.
    Waypoint {
        /// Index of the waypoint in [`planguard_sim::door_route`]'s list.
        index: usize,
    },
    /// At the start of the final approach: the demos' last pose `approach_distance` (straight
    /// line) from their end, as a mean pose `pose` in the goal frame. Ending the previous segment
    /// there gives the robot a straight final approach in which the tracker removes any
    /// sideways error, as in the demos.
    Approach {
        /// The approach pose in the goal frame (x, y, yaw).
        pose: [f64; 3],
    },
    /// At the action's final pose (the approach pose at the table): the segment ends at
    /// `(0, 0, 0)` and keeps the demos' final approach.
    Goal,
}

/// One route segment: its frame and its DMP over `(x, y, yaw)` in that frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaseSegment {
    /// Where the segment's frame is.
    pub frame: SegmentFrame,
    /// The segment's motion in that frame.
    pub dmp: Dmp,
}

/// A learned base action: route segments (through the doorway when the demos crossed it),
/// the arm motion during the action and the gripper state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaseModel {
    /// Route segments in order; the last one is in the [`SegmentFrame::Goal`] frame.
    pub segments: Vec<BaseSegment>,
    /// Torso and arm joints over the whole action (e.g. stowing the arm while carrying).
    pub arm: Dmp,
    /// Whether the gripper is closed during the action (carrying a cube).
    pub gripper_closed: bool,
    /// The grip force (N) when closed, learned from the demos' commands.
    pub grip_force: f64,
    /// Whether the demos' route enters the room through the doorway (`Some(true)`), leaves it
    /// (`Some(false)`), or does not cross it (`None`).
    #[serde(default)]
    pub enters_room: Option<bool>,
    /// Route segments fitted on the fragments played backwards (from the action's end back to
    /// its start; they cross the doorway the other way), empty when the demos do not cross it.
    /// Why: a base action whose route crosses the doorway in a way its own demos never did
    /// (the eight-step task's `move_2`, from TableB back to TableA) runs another action's
    /// reversed route (the transport's) instead of cutting through the wall.
    #[serde(default)]
    pub reverse_segments: Vec<BaseSegment>,
    /// Fragments left out of the fit because their route has another structure than the
    /// majority's (it crosses the doorway another way, or not at all), as "source: route
    /// STRUCTURE"; empty when every fragment fitted. Why: one odd demo used to fail the whole
    /// plan; now the route most demos share is learned and the odd ones are named here.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub skipped: Vec<String>,
    /// Fragments left out of the reversed route only (their reversed route has another
    /// structure than most reversed routes, e.g. no approach split); they still serve the
    /// demos' route, the arm motion and the gripper state.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub reverse_skipped: Vec<String>,
}

impl BaseModel {
    /// This model's learned routes as `(enters_room, segments)`: the demos' route, then the
    /// reversed one if the demos crossed the doorway.
    pub fn routes(&self) -> Vec<(Option<bool>, Vec<BaseSegment>)> {
        let mut out = vec![(self.enters_room, self.segments.clone())];
        if !self.reverse_segments.is_empty() {
            out.push((self.enters_room.map(|e| !e), self.reverse_segments.clone()));
        }
        out
    }
}

/// Whether `p` is inside the room of `draw`.
fn in_room(draw: &EpisodeDraw, p: [f64; 2]) -> bool {
    let r = &draw.room;
    p[0] > r.x_min && p[0] < r.x_max && p[1] > r.y_min && p[1] < r.y_max
}

/// The fragment played backwards: rows in reverse order, times mirrored so they increase.
fn reversed(f: &ActionFragment) -> ActionFragment {
    let end = f.times.last().copied().unwrap_or(0.0);
    let mut r = f.clone();
    r.rows.reverse();
    r.times = f.times.iter().rev().map(|t| end - t).collect();
    r.source = format!("{} (reversed)", f.source);
    r
}

/// The frame of a waypoint: at the point, looking at `next`.
fn waypoint_frame(wp: [f64; 2], next: [f64; 2]) -> [f64; 3] {
    [wp[0], wp[1], (next[1] - wp[1]).atan2(next[0] - wp[0])]
}

/// Frames of a route from `from` to `goal` in `draw`: one per doorway waypoint, then the
/// approach pose (`approach`, in the goal frame) if any, then the goal.
fn route_frames(
    draw: &EpisodeDraw,
    from: [f64; 2],
    goal: [f64; 3],
    approach: Option<[f64; 3]>,
) -> Vec<[f64; 3]> {
    let wps = door_route(draw, from, [goal[0], goal[1]]);
    let ap = approach.map(|rel| pose_from_frame(rel, goal));
    let target = ap.map_or([goal[0], goal[1]], |a| [a[0], a[1]]);
    let mut frames = Vec::with_capacity(wps.len() + 2);
    for (k, wp) in wps.iter().enumerate() {
        // Every doorway frame looks along the crossing (the line through the waypoints), so
        // the frames stay fixed in the room. Why: the last waypoint's frame used to look at the
        // approach pose, which moves with the target table in VeR; the doorway segment (fitted
        // in that frame) then swung about the waypoint and the base hit the door jamb (12 of
        // 50 VeR transports).
        let frame = match (wps.get(k + 1), k.checked_sub(1).map(|j| wps[j])) {
            (Some(next), _) => waypoint_frame(*wp, *next),
            (None, Some(prev)) => {
                let f = waypoint_frame(prev, *wp);
                [wp[0], wp[1], f[2]]
            }
            (None, None) => waypoint_frame(*wp, target),
        };
        frames.push(frame);
    }
    frames.extend(ap);
    frames.push(goal);
    frames
}

/// The last sample at least `distance` (straight line; path length would add up the
/// localisation noise while standing) before the end, if it leaves at least 3 samples on each
/// side after `after`.
fn approach_split(poses: &[[f64; 3]], after: usize, distance: f64) -> Option<usize> {
    if distance <= 0.0 {
        return None;
    }
    let n = poses.len();
    let end = poses[n - 1];
    let i = (after + 1..n - 1)
        .rev()
        .find(|&i| (poses[i][0] - end[0]).hypot(poses[i][1] - end[1]) >= distance)?;
    (i >= after + 2 && i + 2 < n).then_some(i)
}

/// The shape of a demo's route: which way it crosses the doorway (if at all), how many doorway
/// waypoints it passes and whether it ends with a separate straight approach. Each shape has
/// its own segments, so only fragments of one shape can be fitted together.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct RouteStructure {
    /// `Some(true)` entering the room, `Some(false)` leaving it, `None` not crossing.
    enters_room: Option<bool>,
    /// Doorway waypoints passed.
    waypoints: usize,
    /// Whether an approach segment precedes the goal segment.
    approach: bool,
}

impl RouteStructure {
    /// Route segments of this structure.
    fn segments(&self) -> usize {
        self.waypoints + usize::from(self.approach) + 1
    }

    /// The segment frames' kinds, in order (the approach pose still to be averaged).
    fn frames(&self) -> Vec<SegmentFrame> {
        let n = self.segments();
        (0..n)
            .map(|k| {
                if k + 1 == n {
                    SegmentFrame::Goal
                } else if k < self.waypoints {
                    SegmentFrame::Waypoint { index: k }
                } else {
                    SegmentFrame::Approach { pose: [0.0; 3] }
                }
            })
            .collect()
    }
}

impl std::fmt::Display for RouteStructure {
    /// E.g. `waypoint,waypoint,approach,goal (entering the room)`.
    fn fmt(&self, out: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<&str> = self
            .frames()
            .iter()
            .map(|k| match k {
                SegmentFrame::Waypoint { .. } => "waypoint",
                SegmentFrame::Approach { .. } => "approach",
                SegmentFrame::Goal => "goal",
            })
            .collect();
        let way = match self.enters_room {
            Some(true) => "entering the room",
            Some(false) => "leaving the room",
            None => "not crossing the doorway",
        };
        write!(out, "{} ({way})", names.join(","))
    }
}

/// One fragment cut into route segments.
struct RouteCut {
    /// Base poses, yaw unwrapped.
    poses: Vec<[f64; 3]>,
    /// Rows where the segments start and end (one more than there are segments).
    splits: Vec<usize>,
    /// The segments' frames (map poses).
    frames: Vec<[f64; 3]>,
    /// The approach pose in the goal frame, if the route has an approach segment.
    approach: Option<[f64; 3]>,
    /// The route's structure.
    structure: RouteStructure,
}

/// Cuts a fragment's route at its closest approach to each doorway waypoint (in order), then
/// at the approach split (only after a doorway) and its end.
fn cut_route(action: &str, f: &ActionFragment, cfg: &ControllersConfig) -> Result<RouteCut> {
    let (bcols, _, _) = checked_columns(f, cfg, 3)?;
    let poses = base_poses(f, &bcols);
    let n = poses.len();
    let end = poses[n - 1];
    let wps = door_route(&f.draw, [poses[0][0], poses[0][1]], [end[0], end[1]]);
    // Split at the closest approach to each waypoint, in order.
    let mut splits = vec![0usize];
    for wp in &wps {
        let from = splits[splits.len() - 1] + 1;
        let (best, d) = (from..n.saturating_sub(1))
            .map(|i| (i, (poses[i][0] - wp[0]).hypot(poses[i][1] - wp[1])))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .ok_or_else(|| ControllersError::MissingEvent {
                action: action.to_string(),
                source_name: f.source.clone(),
                problem: "too few steps to pass the doorway waypoints".into(),
            })?;
        if d > cfg.waypoint_max_distance {
            return Err(ControllersError::MissingEvent {
                action: action.to_string(),
                source_name: f.source.clone(),
                problem: format!(
                    "never comes within {} m of doorway waypoint ({:.2}, {:.2}) (closest {d:.2} m)",
                    cfg.waypoint_max_distance, wp[0], wp[1]
                ),
            });
        }
        splits.push(best);
    }
    let last = splits[splits.len() - 1];
    // Only after a doorway: measured in VeR (20 episodes), the split removes most of the
    // final sideways error of transport but makes move (one goal-frame segment from the
    // start) worse.
    let split = if wps.is_empty() {
        None
    } else {
        approach_split(&poses, last, cfg.approach_distance)
    };
    let approach = split.map(|a| pose_to_frame(poses[a], end));
    let frames = route_frames(&f.draw, [poses[0][0], poses[0][1]], end, approach);
    splits.extend(split);
    splits.push(n - 1);
    let structure = RouteStructure {
        enters_room: (!wps.is_empty()).then(|| in_room(&f.draw, [end[0], end[1]])),
        waypoints: wps.len(),
        approach: approach.is_some(),
    };
    Ok(RouteCut {
        poses,
        splits,
        frames,
        approach,
        structure,
    })
}

/// The route structure shared by more fragments than any other, or, when the commonest ones
/// are tied, an error listing every structure with its fragments.
fn majority_structure(
    action: &str,
    frags: &[ActionFragment],
    cuts: &[RouteCut],
) -> Result<RouteStructure> {
    // Structures in order of first appearance, with the fragments that have them.
    let mut groups: Vec<(RouteStructure, Vec<usize>)> = Vec::new();
    for (i, c) in cuts.iter().enumerate() {
        match groups.iter_mut().find(|(s, _)| *s == c.structure) {
            Some((_, members)) => members.push(i),
            None => groups.push((c.structure, vec![i])),
        }
    }
    let top = groups.iter().map(|(_, m)| m.len()).max().unwrap_or(0);
    let mut tops = groups.iter().filter(|(_, m)| m.len() == top);
    match (tops.next(), tops.next()) {
        (Some((s, _)), None) => Ok(*s),
        _ => Err(ControllersError::NoMajorityStructure {
            action: action.to_string(),
            what: "route",
            groups: groups
                .iter()
                .map(|(s, m)| {
                    let names: Vec<&str> = m.iter().map(|&i| frags[i].source.as_str()).collect();
                    format!("{s} in {}", names.join(", "))
                })
                .collect::<Vec<_>>()
                .join("; "),
        }),
    }
}

impl BaseModel {
    /// Fits a base action from its fragments and, if their route crosses the doorway, the
    /// reversed route ([`BaseModel::reverse_segments`]). The route structure most fragments
    /// share is fitted; fragments with another one are left out and listed in
    /// [`BaseModel::skipped`]. Errors if no structure is shared by more fragments than any
    /// other ([`ControllersError::NoMajorityStructure`], naming every fragment).
    pub fn fit(action: &str, frags: &[ActionFragment], cfg: &ControllersConfig) -> Result<Self> {
        let (mut m, kept) = Self::fit_route(action, frags, cfg)?;
        if m.enters_room.is_some() {
            let back: Vec<ActionFragment> = kept.iter().map(|&i| reversed(&frags[i])).collect();
            let (r, _) = Self::fit_route(action, &back, cfg)?;
            m.reverse_segments = r.segments;
            m.reverse_skipped = r.skipped;
        }
        Ok(m)
    }

    /// Fits the route segments, the arm DMP and the gripper state (no reversed route) on the
    /// fragments of the majority's route structure; returns the model and their indices.
    fn fit_route(
        action: &str,
        frags: &[ActionFragment],
        cfg: &ControllersConfig,
    ) -> Result<(Self, Vec<usize>)> {
        if frags.is_empty() {
            return Err(ControllersError::NoFragments {
                action: action.to_string(),
            });
        }
        let cuts = frags
            .iter()
            .map(|f| cut_route(action, f, cfg))
            .collect::<Result<Vec<RouteCut>>>()?;
        let majority = majority_structure(action, frags, &cuts)?;
        let mut skipped = Vec::new();
        let mut kept = Vec::with_capacity(frags.len());
        for (i, (f, c)) in frags.iter().zip(&cuts).enumerate() {
            if c.structure == majority {
                kept.push(i);
            } else {
                skipped.push(format!("{}: route {}", f.source, c.structure));
            }
        }
        let nseg = majority.segments();
        let mut per_segment: Vec<Vec<Trajectory>> = vec![Vec::new(); nseg];
        let mut kinds = majority.frames();
        let mut approach_sum = [0.0f64; 3];
        let mut arm_demos = Vec::new();
        let mut closed_votes = 0usize;
        for &i in &kept {
            let (f, cut) = (&frags[i], &cuts[i]);
            let acols = f.columns(&cfg.arm_features)?;
            let fcols = f.columns(&cfg.finger_features)?;
            if let Some(r) = cut.approach {
                for k in 0..3 {
                    approach_sum[k] += r[k];
                }
            }
            for (k, demos) in per_segment.iter_mut().enumerate() {
                let (a, b) = (cut.splits[k], cut.splits[k + 1]);
                if b < a + 2 {
                    return Err(ControllersError::BadFragment {
                        source_name: f.source.clone(),
                        problem: format!("route segment {k} has fewer than 3 steps"),
                    });
                }
                let rows: Vec<Vec<f64>> = cut.poses[a..=b]
                    .iter()
                    .map(|p| pose_to_frame(*p, cut.frames[k]).to_vec())
                    .collect();
                let traj = Trajectory::with_source(
                    vec!["x".into(), "y".into(), "yaw".into()],
                    f.times[a..=b].to_vec(),
                    rows,
                    format!("{} segment {k}", f.source),
                )
                .map_err(|e| dmp_err(action, format!("segment {k} of {}", f.source), e))?;
                demos.push(traj);
            }
            let arm_rows: Vec<Vec<f64>> = f
                .rows
                .iter()
                .map(|r| acols.iter().map(|&c| r[c]).collect())
                .collect();
            arm_demos.push(
                Trajectory::with_source(
                    cfg.arm_features.clone(),
                    f.times.clone(),
                    arm_rows,
                    f.source.clone(),
                )
                .map_err(|e| dmp_err(action, format!("arm of {}", f.source), e))?,
            );
            let r0 = &f.rows[0];
            if 0.5 * (r0[fcols[0]] + r0[fcols[1]]) < cfg.open_finger {
                closed_votes += 1;
            }
        }
        let base_cfg = DmpConfig::base_pose()
            .with_basis(cfg.n_basis)
            .with_regression(cfg.regression)
            .with_smoothing_window(cfg.base_smoothing);
        let m = kept.len() as f64;
        for k in kinds.iter_mut() {
            if let SegmentFrame::Approach { pose } = k {
                *pose = [
                    approach_sum[0] / m,
                    approach_sum[1] / m,
                    approach_sum[2] / m,
                ];
            }
        }
        let mut segments = Vec::with_capacity(per_segment.len());
        for (k, demos) in per_segment.iter().enumerate() {
            segments.push(BaseSegment {
                frame: kinds[k],
                dmp: fit_dmp(action, &format!("route segment {k}"), &base_cfg, demos)?,
            });
        }
        let arm = fit_dmp(
            action,
            "arm",
            &DmpConfig::arm_torso()
                .with_basis(cfg.n_basis)
                .with_regression(cfg.regression)
                .with_smoothing_window(cfg.arm_smoothing),
            &arm_demos,
        )?;
        let grip_force =
            cfg.grip_force_from(|| learned_grip_force(kept.iter().map(|&i| &frags[i]), cfg));
        let model = BaseModel {
            segments,
            arm,
            gripper_closed: 2 * closed_votes > kept.len(),
            grip_force,
            enters_room: majority.enters_room,
            reverse_segments: Vec::new(),
            skipped,
            reverse_skipped: Vec::new(),
        };
        Ok((model, kept))
    }
}

/// Makes a base-pose reference drivable by a differential drive: where the reference moves
/// (faster than about 0.1 m/s), its heading is blended towards the direction of motion (forwards
/// or backwards, whichever is closer to the DMP's heading), and its turn rate towards the
/// path's. In the demos heading and direction of motion agree; a DMP generalised to a new
/// start adds a sideways displacement with the heading unchanged, which a unicycle tracker
/// would only correct through its cross-track gain, arriving offset.
pub(crate) fn tangent_reference(p: [f64; 3], v: [f64; 3], a: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let speed2 = v[0] * v[0] + v[1] * v[1];
    let speed = speed2.sqrt();
    let w = ((speed - 0.08) / 0.12).clamp(0.0, 1.0);
    if w <= 0.0 {
        return (p, v);
    }
    let mut th = v[1].atan2(v[0]);
    if wrap_angle(th - p[2]).abs() > std::f64::consts::FRAC_PI_2 {
        th += std::f64::consts::PI;
    }
    let th_rate = ((v[0] * a[1] - v[1] * a[0]) / speed2.max(1e-9)).clamp(-1.5, 1.5);
    let yaw = p[2] + w * wrap_angle(th - p[2]);
    let rate = (1.0 - w) * v[2] + w * th_rate;
    ([p[0], p[1], yaw], [v[0], v[1], rate])
}

/// Keeps a base-pose DMP's reference clear of the tables of the map: within `clearance` of a
/// table's footprint the reference is pushed away (`gain` per metre of intrusion, m/s^2) and
/// its velocity towards the table is damped (`damping`, 1/s). The DMP runs in a segment frame,
/// so positions are mapped to the map and the acceleration back. Why: the demos' route around
/// the table the robot leaves is reproduced relative to the route's frames; when the tables
/// move (VeR) that route can cut a table corner.
pub(crate) struct TableAvoidance {
    /// The segment frame (map pose).
    pub frame: [f64; 3],
    /// Table footprints `[x_min, y_min, x_max, y_max]` (map).
    pub rects: Vec<[f64; 4]>,
    /// Distance from a footprint within which the reference is pushed (m).
    pub clearance: f64,
    /// Push per metre of intrusion (1/s^2).
    pub gain: f64,
    /// Damping of the velocity towards the table (1/s).
    pub damping: f64,
    /// Push along the footprint's edge per metre of intrusion (1/s^2), to the side the
    /// reference is already sliding to (else the side of the segment's goal).
    pub steer: f64,
}

impl planguard_dmp::CouplingTerm for TableAvoidance {
    fn add_acceleration(&self, ctx: &planguard_dmp::CouplingContext<'_>, out: &mut [f64]) {
        let p = pose_from_frame([ctx.position[0], ctx.position[1], 0.0], self.frame);
        let v = velocity_from_frame([ctx.velocity[0], ctx.velocity[1], 0.0], self.frame);
        let mut acc = [0.0f64; 2];
        for r in &self.rects {
            let cx = p[0].clamp(r[0], r[2]);
            let cy = p[1].clamp(r[1], r[3]);
            let (dx, dy) = (p[0] - cx, p[1] - cy);
            let d = dx.hypot(dy);
            if d >= self.clearance || d < 1e-9 {
                continue;
            }
            let n = [dx / d, dy / d];
            let towards = -(v[0] * n[0] + v[1] * n[1]);
            let push = self.gain * (self.clearance - d) + self.damping * towards.max(0.0);
            acc[0] += push * n[0];
            acc[1] += push * n[1];
            if self.steer > 0.0 {
                // Why: a push straight out of the table can stand against the DMP's pull
                // towards its goal behind the table (a deadlock: the base stops beside it);
                // a push along the edge slides the reference round the corner instead.
                let mut tan = [-n[1], n[0]];
                let along = v[0] * tan[0] + v[1] * tan[1];
                let to_goal = [self.frame[0] - p[0], self.frame[1] - p[1]];
                let side = if along.abs() > 0.02 {
                    along
                } else {
                    to_goal[0] * tan[0] + to_goal[1] * tan[1]
                };
                if side < 0.0 {
                    tan = [-tan[0], -tan[1]];
                }
                let k = self.steer * (self.clearance - d);
                acc[0] += k * tan[0];
                acc[1] += k * tan[1];
            }
        }
        let (s, c) = self.frame[2].sin_cos();
        out[0] += c * acc[0] + s * acc[1];
        out[1] += -s * acc[0] + c * acc[1];
    }
}

/// Tracks the point `lookahead` ahead of the base centre (feedback linearisation of the
/// unicycle): that point can move in any direction at any speed, so a sideways error is
/// corrected while creeping (the Kanayama law corrects it only in proportion to the reference
/// speed, which left slow teleoperated approaches 16 cm to the side of the goal). A negative
/// `lookahead` tracks a point behind the centre (for reversing, see [`reversing`]). Returns
/// `(linear, angular)`.
pub(crate) fn point_tracking(
    reference: [f64; 3],
    velocity: [f64; 3],
    pose: [f64; 3],
    lookahead: f64,
    gain: f64,
) -> (f64, f64) {
    let (sr, cr) = reference[2].sin_cos();
    let (s, c) = pose[2].sin_cos();
    let pr = [reference[0] + lookahead * cr, reference[1] + lookahead * sr];
    let vr = [
        velocity[0] - lookahead * velocity[2] * sr,
        velocity[1] + lookahead * velocity[2] * cr,
    ];
    let p = [pose[0] + lookahead * c, pose[1] + lookahead * s];
    let u = [vr[0] + gain * (pr[0] - p[0]), vr[1] + gain * (pr[1] - p[1])];
    let v = c * u[0] + s * u[1];
    let w = (-s * u[0] + c * u[1]) / lookahead;
    (v, w)
}

/// Whether the tracked point should sit behind the base centre: while the reference backs up
/// (longitudinal speed below `-threshold`), until it drives forwards again (above
/// `+threshold`); in between the previous choice is kept (hysteresis, so creeping does not
/// toggle it). Why: a point ahead of the axle has stable internal (heading) dynamics only when
/// driving forwards; reversing after it, the heading diverges like a jackknifing trailer
/// (measured: backing away from TableA, the learned transport turned the base half round and
/// drove the rest of the route the wrong way round). Tracking a point behind the axle while
/// reversing is the mirror image and stable.
pub(crate) fn reversing(reference: [f64; 3], velocity: [f64; 3], previous: bool) -> bool {
    const THRESHOLD: f64 = 0.01;
    let long = velocity[0] * reference[2].cos() + velocity[1] * reference[2].sin();
    if long < -THRESHOLD {
        true
    } else if long > THRESHOLD {
        false
    } else {
        previous
    }
}

/// Whether the base should turn towards the reference's heading rather than track the point
/// ahead of it: the reference stands almost still ([`TURN_IN_PLACE_SPEED`]) and the heading
/// error exceeds `cfg.turn_in_place_yaw`; once turning, until the error is below half of that
/// or the reference moves off (hysteresis, so the switch does not chatter). See
/// [`ControllersConfig::turn_in_place_yaw`].
fn turning(
    reference: [f64; 3],
    velocity: [f64; 3],
    pose: [f64; 3],
    cfg: &ControllersConfig,
    previous: bool,
) -> bool {
    if cfg.turn_in_place_yaw <= 0.0 || velocity[0].hypot(velocity[1]) >= TURN_IN_PLACE_SPEED {
        return false;
    }
    let e = wrap_angle(reference[2] - pose[2]).abs();
    let limit = if previous { 0.5 } else { 1.0 } * cfg.turn_in_place_yaw;
    e > limit
}

/// The fastest the time budget may play the demos' motion: twice their speed.
const MIN_BUDGET_FACTOR: f64 = 0.5;

/// The fastest a route that would not end within the action's time even at twice the demos'
/// speed may play them: about three times their speed. Why: a doorway far round the room (the
/// corner-door layout) planned 122 s of the demos' motion, and at twice their speed the
/// transport still ran past the 60 s every action has: 39 of 50 stalled. Routes that fit at
/// twice the speed keep that floor.
const MIN_LONG_ROUTE_FACTOR: f64 = 0.35;

/// The factor (<= 1) on every segment's duration of a route whose segments add up to `planned`
/// seconds: 1 within `cfg.time_budget` (or without a budget), else what fits the budget, but at
/// most twice the demos' speed ([`MIN_BUDGET_FACTOR`]), or about three times
/// ([`MIN_LONG_ROUTE_FACTOR`]) for a route that would not end within the action's own time plan
/// (`time_budget + settle_timeout`) even at twice their speed.
fn budget_factor(planned: f64, cfg: &ControllersConfig) -> f64 {
    if cfg.time_budget <= 0.0 || planned <= cfg.time_budget {
        return 1.0;
    }
    let fit = cfg.time_budget / planned;
    let f = fit.max(MIN_BUDGET_FACTOR);
    if planned * f > cfg.time_budget + cfg.settle_timeout {
        fit.max(MIN_LONG_ROUTE_FACTOR)
    } else {
        f
    }
}

/// Temporal scaling of a segment DMP started at `local` (its frame): a longer way than the
/// demos' takes proportionally longer (at most 3x), so the speeds (and the swing of a carried
/// cube) stay those of the demos.
/// A segment's start state in its frame: `pose` in `frame`, the heading taken as the 2 pi
/// representative nearest the demos' start heading.
fn local_start(dmp: &Dmp, pose: [f64; 3], frame: [f64; 3]) -> [f64; 3] {
    let mut local = pose_to_frame(pose, frame);
    local[2] = nearest_equivalent_angle(wrap_angle(local[2]), dmp.default_start()[2]);
    local
}

fn length_scale(dmp: &Dmp, local: [f64; 3]) -> f64 {
    let (d0, g) = (dmp.default_start(), dmp.default_goal());
    let demo_len = (d0[0] - g[0]).hypot(d0[1] - g[1]);
    let new_len = (local[0] - g[0]).hypot(local[1] - g[1]);
    if demo_len > 0.05 {
        (new_len / demo_len).clamp(1.0, 3.0)
    } else {
        1.0
    }
}

/// A snapshot of a [`BaseController`] (see [`BaseController::progress`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseProgress {
    /// Index of the running route segment.
    pub segment: usize,
    /// Number of route segments of this run.
    pub segments: usize,
    /// Time into the segment's DMP (s).
    pub t: f64,
    /// The segment DMP's (scaled) duration (s).
    pub duration: f64,
    /// The last reference pose (map).
    pub reference: [f64; 3],
    /// The last reference velocity (map).
    pub velocity: [f64; 3],
    /// Whether a point behind the base is tracked.
    pub reversing: bool,
    /// Whether the base part has finished.
    pub done: bool,
}

/// Runs a [`BaseModel`] in the world (see the module docs of `controllers`).
pub struct BaseController {
    model: BaseModel,
    cfg: ControllersConfig,
    tracker: UnicycleTracker,
    draw: EpisodeDraw,
    dt: f64,
    frames: Vec<[f64; 3]>,
    /// Index into `model.segments` of each entry of `frames`.
    seg_of_frame: Vec<usize>,
    /// Whether each entry of `frames` is a via-point (see `split_at_via_points`).
    via_frame: Vec<bool>,
    seg: usize,
    runner: Option<DmpRunner>,
    arm: Option<DmpRunner>,
    filt: Option<[f64; 3]>,
    goal: Pose2,
    target_table: String,
    settle: usize,
    after_end: f64,
    /// The re-approach under way, and how many this action has made (see [`Reapproach`]).
    reapproach: Option<Reapproach>,
    reapproaches: usize,
    /// Seconds since the action started.
    elapsed: f64,
    base_done: bool,
    hold: (f64, [f64; 7]),
    failed: bool,
    /// Tracking a point behind the base (the reference backs up); see [`reversing`].
    reverse: bool,
    /// Turning towards the reference's heading instead of tracking the point (see
    /// [`ControllersConfig::turn_in_place_yaw`]).
    turning: bool,
    /// The last reference (pose, velocity), for [`BaseController::progress`].
    last_ref: ([f64; 3], [f64; 3]),
    /// Factor (<= 1) on every segment's duration so the route fits the time budget.
    budget_factor: f64,
    /// Whether the action started near its goal and docks (see [`DOCK_DISTANCE`]).
    docking: bool,
    /// Other learned routes (whether each enters the room, its segments), see
    /// [`BaseController::with_routes`].
    routes: Vec<(Option<bool>, Vec<BaseSegment>)>,
}

impl BaseController {
    /// A controller for `model` in the map `draw`, at control period `dt`.
    pub fn new(model: BaseModel, cfg: ControllersConfig, draw: EpisodeDraw, dt: f64) -> Self {
        let tracker = UnicycleTracker {
            max_linear: cfg.max_linear,
            max_angular: cfg.max_angular,
            ..UnicycleTracker::default()
        };
        Self {
            model,
            cfg,
            tracker,
            draw,
            dt,
            frames: Vec::new(),
            seg_of_frame: Vec::new(),
            via_frame: Vec::new(),
            seg: 0,
            runner: None,
            arm: None,
            filt: None,
            goal: Pose2::default(),
            target_table: String::new(),
            settle: 0,
            after_end: 0.0,
            reapproach: None,
            reapproaches: 0,
            elapsed: 0.0,
            base_done: false,
            hold: (0.0, [0.0; 7]),
            failed: false,
            reverse: false,
            turning: false,
            last_ref: ([0.0; 3], [0.0; 3]),
            budget_factor: 1.0,
            docking: false,
            routes: Vec::new(),
        }
    }

    /// Other learned routes this controller may run when its own demos crossed the doorway
    /// otherwise than the route at run time needs: `(enters_room, segments)` pairs, tried in
    /// order (e.g. every base action's route and reversed route, see
    /// [`BaseModel::routes`]).
    pub fn with_routes(mut self, routes: Vec<(Option<bool>, Vec<BaseSegment>)>) -> Self {
        self.routes = routes;
        self
    }

    /// Whether the controller could not start (a DMP refused its start state); it then holds
    /// still and reports done.
    pub fn failed(&self) -> bool {
        self.failed
    }

    /// Where the controller is (diagnostics: the segment, its DMP time and duration, the last
    /// reference and the tracked point's side), to compare the reference with the robot.
    pub fn progress(&self) -> BaseProgress {
        let (t, duration) = self
            .runner
            .as_ref()
            .map_or((0.0, 0.0), |r| (r.state().t, r.duration()));
        BaseProgress {
            segment: self.seg,
            segments: self.frames.len(),
            t,
            duration,
            reference: self.last_ref.0,
            velocity: self.last_ref.1,
            reversing: self.reverse,
            done: self.base_done,
        }
    }

    fn start_segment(&mut self, k: usize, pose: [f64; 3], vel: [f64; 3]) -> Result<()> {
        let frame = self.frames[k];
        let learned = &self.model.segments[self.seg_of_frame[k]].dmp;
        // A via leg was never demonstrated: it runs straight (see `split_at_via_points`).
        let straight;
        let dmp = if self.via_frame.get(k).copied().unwrap_or(false) {
            straight = learned.without_forcing();
            &straight
        } else {
            learned
        };
        let local = local_start(dmp, pose, frame);
        let (s, c) = frame[2].sin_cos();
        let lv = [c * vel[0] + s * vel[1], -s * vel[0] + c * vel[1], vel[2]];
        let scale = length_scale(dmp, local) * self.budget_factor;
        let spec = RolloutSpec::new()
            .with_start(local.to_vec())
            .with_duration(dmp.default_duration() * scale)
            .with_start_velocity(lv.to_vec())
            .with_dt(self.dt);
        let mut r = dmp
            .runner(&spec)
            .map_err(|e| dmp_err("base", format!("segment {k}"), e))?;
        if self.cfg.table_clearance > 0.0 {
            // Every table, but in the last segment not the one the action ends at (its work
            // pose is close to it). Earlier segments avoid it too: a route back to the table
            // (the reversed transport of `move_2`) passes beside it before the approach.
            let last = k + 1 == self.frames.len();
            let rects = self
                .draw
                .tables
                .iter()
                .filter(|t| !(last && t.name == self.target_table))
                .map(|t| t.footprint())
                .collect();
            r.add_coupling(TableAvoidance {
                frame,
                rects,
                clearance: self.cfg.table_clearance,
                gain: self.cfg.table_gain,
                damping: self.cfg.table_damping,
                steer: self.cfg.table_steer,
            });
        }
        self.runner = Some(r);
        self.seg = k;
        Ok(())
    }

    fn filter(&mut self, obs: &Observation) -> [f64; 3] {
        let f = match self.filt {
            None => obs.loc,
            Some(f) => {
                // Predict with odometry's twist, then blend in the localisation estimate.
                let (v, w) = (obs.odom_twist[0], obs.odom_twist[1]);
                let p = [
                    f[0] + v * f[2].cos() * self.dt,
                    f[1] + v * f[2].sin() * self.dt,
                    f[2] + w * self.dt,
                ];
                let a = self.cfg.loc_filter;
                [
                    p[0] + a * (obs.loc[0] - p[0]),
                    p[1] + a * (obs.loc[1] - p[1]),
                    wrap_angle(p[2] + a * wrap_angle(obs.loc[2] - p[2])),
                ]
            }
        };
        self.filt = Some(f);
        f
    }

    /// Sets up a re-approach from `pose`, `sideways` beside the goal, if it ends within the
    /// action's own time plan: the route's `time_budget` plus the `settle_timeout` after it
    /// (when a budget is set), with half a second to spare. It backs up 8 times the sideways
    /// error (a 7 degree way in), at least 0.15 m and at most `reapproach_distance`. Why the
    /// deadline: a transport that took most of the action's time ran out of it instead of
    /// ending a little off target (42 of 50 SeR transports stalled without it); why the short
    /// way back: the eight-step task's `move_2`, which ends near its budget, can still afford
    /// one.
    fn reapproach_fits(&mut self, pose: [f64; 3], sideways: f64) -> bool {
        let goal = [self.goal.x, self.goal.y, self.goal.yaw];
        let back = (8.0 * sideways).clamp(0.15, self.cfg.reapproach_distance.max(0.15));
        let r = Reapproach::new(pose, goal, back);
        let deadline = self.cfg.time_budget + self.cfg.settle_timeout;
        if self.cfg.time_budget > 0.0 && self.elapsed + r.duration() + REAPPROACH_AFTER_S > deadline
        {
            return false;
        }
        self.reapproach = Some(r);
        true
    }

    /// The base command (clamped to the speed limits) that follows `reference` (pose and
    /// velocity in the map) from `pose`: point tracking, ahead of the axle or behind it while
    /// the reference backs up, or the Kanayama law at rest on the goal (or throughout, with
    /// `lookahead` 0). Records the reference for [`BaseController::progress`].
    fn track(
        &mut self,
        reference: [f64; 3],
        velocity: [f64; 3],
        pose: [f64; 3],
        at_rest: bool,
    ) -> (f64, f64) {
        self.reverse = reversing(reference, velocity, self.reverse);
        // Only on the way to a doorway waypoint (or a via-point): the approach and goal
        // segments creep in slowly, where the point's sideways correction is what ends the
        // action on target. Measured with turning there too: seed 0's `move_2` of the
        // eight-step task ended off target in 33 of 50 (SeR, seed 1000), against 13 without.
        let to_waypoint = !self.docking
            && self
                .seg_of_frame
                .get(self.seg)
                .is_some_and(|&k| self.leads_to_waypoint(k));
        self.turning = to_waypoint && turning(reference, velocity, pose, &self.cfg, self.turning);
        self.last_ref = (reference, velocity);
        let (v, w) = if self.cfg.lookahead > 0.0 && !at_rest && !self.turning {
            let l = if self.reverse {
                -self.cfg.lookahead
            } else {
                self.cfg.lookahead
            };
            point_tracking(reference, velocity, pose, l, self.cfg.point_gain)
        } else {
            let c = self.tracker.command(reference, velocity, pose);
            (c.linear, c.angular)
        };
        (
            v.clamp(-self.cfg.max_linear, self.cfg.max_linear),
            w.clamp(-self.cfg.max_angular, self.cfg.max_angular),
        )
    }

    /// Splits the legs of the route whose learned motion, rolled out from where the leg starts,
    /// comes closer than `via_clearance` to a table or a wall (closer than the robot stands at
    /// either end of the leg, for one it stands beside), at [`via_points`] that keep
    /// `table_clearance` from both: for a table, when the straight line crosses a table; for a
    /// wall, when the straight line comes within that clearance, and otherwise the leg is
    /// driven straight without via-points. The split leg runs straight, via-point by
    /// via-point (the DMP of the leg's segment with its forcing off, [`Dmp::without_forcing`]).
    /// Only legs that end at a doorway waypoint are split.
    ///
    /// Why: the learned transport replays its demos' shape. In the held-out layout the doorway
    /// lies on the other side of TableA than in the demos, so the shape cut TableA's corner
    /// (43 collisions in 50), the avoidance field pushing against the DMP's pull. Legs round
    /// the table that replayed the shape (the paper's DMP form adds it in absolute units) first
    /// backed away 2 m as the demos did, and drove into the table on the way back. With the
    /// doorway in another wall (the south-door layout) the shape ran into the room's walls (38
    /// of 50 transports).
    fn split_at_via_points(&mut self, start: [f64; 3]) {
        let n = self.frames.len();
        let mut frames = Vec::with_capacity(n + 4);
        let mut segs = Vec::with_capacity(n + 4);
        let mut via = Vec::with_capacity(n + 4);
        let mut here = start;
        for k in 0..n {
            let (frame, seg) = (self.frames[k], self.seg_of_frame[k]);
            let mut split = false;
            let last = k + 1 == n;
            let from = [here[0], here[1]];
            let to = [frame[0], frame[1]];
            // Only legs to a doorway waypoint: the legs into the approach pose and the goal keep
            // the demos' arrival (a straight leg into the approach pose left move_2 of the
            // eight-step task 8 cm off TableA's work pose).
            let to_waypoint = self.leads_to_waypoint(seg);
            let rollout = to_waypoint
                .then(|| self.leg_rollout(here, frame, seg))
                .flatten();
            let passed = rollout.and_then(|path| self.passed_obstacle(&path, from, to, last));
            if let Some(wall) = passed {
                // A table the shape passes is gone round when the straight line crosses it
                // (splitting every leg that passes one close cost SeR completions); a wall it
                // runs into, whenever the straight line comes within the clearance, and
                // otherwise the leg is driven straight.
                let clearance = self.cfg.table_clearance.max(self.cfg.via_clearance);
                let trigger = if wall { clearance } else { 0.0 };
                let points = via_points(&self.draw, from, to, clearance, trigger);
                for (j, p) in points.iter().enumerate() {
                    let next = points.get(j + 1).copied().unwrap_or(to);
                    frames.push(waypoint_frame(*p, next));
                    segs.push(seg);
                    via.push(true);
                }
                split = wall || !points.is_empty();
            }
            frames.push(frame);
            segs.push(seg);
            // The leg from the last via-point runs straight too: the learned segment would
            // replay the demos' departure (backing away from the table) from the via-point,
            // which drove the base back into the table it had gone round.
            via.push(split);
            here = frame;
        }
        self.frames = frames;
        self.seg_of_frame = segs;
        self.via_frame = via;
    }

    /// Whether learned segment `seg` ends at a doorway waypoint (its frame is one), as the
    /// legs split at via-points do; the approach and goal segments do not.
    fn leads_to_waypoint(&self, seg: usize) -> bool {
        matches!(
            self.model.segments[seg].frame,
            SegmentFrame::Waypoint { .. }
        )
    }

    /// Segment `seg`'s DMP rolled out from `from` to `frame` without couplings, as map points
    /// every 0.1 s (`None` if the DMP refuses the start).
    fn leg_rollout(&self, from: [f64; 3], frame: [f64; 3], seg: usize) -> Option<Vec<[f64; 2]>> {
        let dmp = &self.model.segments[seg].dmp;
        let local = local_start(dmp, from, frame);
        let spec = RolloutSpec::new()
            .with_start(local.to_vec())
            .with_duration(dmp.default_duration() * length_scale(dmp, local))
            .with_dt(0.1);
        let path = dmp.rollout(&spec).ok()?;
        Some(
            path.samples()
                .iter()
                .map(|r| {
                    let p = pose_from_frame([r[0], r[1], r[2]], frame);
                    [p[0], p[1]]
                })
                .collect(),
        )
    }

    /// Whether `path` (a leg from `from` to `to`) passes a table or a piece of wall closer than
    /// `via_clearance`, or closer than either end of the leg stands to it: `Some(true)` if it
    /// passes a wall, `Some(false)` if tables only, `None` if neither. The target table is left
    /// out of the last leg (its work pose is beside it).
    fn passed_obstacle(
        &self,
        path: &[[f64; 2]],
        from: [f64; 2],
        to: [f64; 2],
        last: bool,
    ) -> Option<bool> {
        let passed: Vec<bool> = base_obstacles(&self.draw)
            .iter()
            .filter(|o| !(last && o.name == self.target_table))
            .filter(|o| {
                let limit = self
                    .cfg
                    .via_clearance
                    .min(o.distance_to(from) - 0.01)
                    .min(o.distance_to(to) - 0.01);
                path.iter().any(|p| o.distance_to(*p) < limit)
            })
            .map(|o| o.wall)
            .collect();
        (!passed.is_empty()).then(|| passed.contains(&true))
    }

    fn try_start(&mut self, obs: &Observation, t: &ActionTargets) -> Result<()> {
        self.goal = t.base_goal;
        self.target_table = t.table.clone();
        let goal = [t.base_goal.x, t.base_goal.y, t.base_goal.yaw];
        // A route that crosses the doorway otherwise than this action's demos did runs another
        // learned route that crosses it that way (see `BaseModel::reverse_segments`).
        let from = [obs.loc[0], obs.loc[1]];
        let needed = (!door_route(&self.draw, from, [goal[0], goal[1]]).is_empty())
            .then(|| in_room(&self.draw, [goal[0], goal[1]]));
        if needed != self.model.enters_room {
            if let Some((e, segs)) = self.routes.iter().find(|(e, _)| *e == needed) {
                self.model.segments = segs.clone();
                self.model.enters_room = *e;
            }
        }
        let approach = self.model.segments.iter().find_map(|s| match s.frame {
            SegmentFrame::Approach { pose } => Some(pose),
            _ => None,
        });
        let frames = route_frames(&self.draw, [obs.loc[0], obs.loc[1]], goal, approach);
        let nseg = self.model.segments.len();
        if frames.len() == nseg {
            self.seg_of_frame = (0..nseg).collect();
            self.frames = frames;
        } else {
            // The route needs another number of doorway passes than the demos made: only the
            // approach and goal segments can be reused (documented limitation).
            let tail = usize::from(approach.is_some()) + 1;
            self.seg_of_frame = (nseg - tail..nseg).collect();
            self.frames = frames[frames.len() - tail..].to_vec();
        }
        self.via_frame = vec![false; self.frames.len()];
        if self.cfg.via_clearance > 0.0 {
            self.split_at_via_points([obs.loc[0], obs.loc[1], obs.loc[2]]);
        }
        self.filt = None;
        let pose = self.filter(obs);
        // `needed` is `None` when no doorway lies between here and the goal.
        self.docking = (pose[0] - goal[0]).hypot(pose[1] - goal[1]) < DOCK_DISTANCE
            && wrap_angle(pose[2] - goal[2]).abs() < DOCK_MAX_YAW
            && needed.is_none();
        // The time budget: the planned segment durations (each segment starts where the
        // previous one ends, at its frame's origin) are compressed together when they add up
        // to more than the budget.
        let planned: f64 = (0..self.frames.len())
            .map(|k| {
                let dmp = &self.model.segments[self.seg_of_frame[k]].dmp;
                let from = if k == 0 { pose } else { self.frames[k - 1] };
                dmp.default_duration() * length_scale(dmp, pose_to_frame(from, self.frames[k]))
            })
            .sum();
        self.budget_factor = budget_factor(planned, &self.cfg);
        self.start_segment(0, pose, [0.0; 3])?;
        let mut a0 = vec![obs.torso];
        a0.extend_from_slice(&obs.q);
        let arm = self
            .model
            .arm
            .runner(&RolloutSpec::new().with_start(a0).with_dt(self.dt))
            .map_err(|e| dmp_err("base", "arm".into(), e))?;
        self.arm = Some(arm);
        Ok(())
    }
}

impl ActionController for BaseController {
    fn start(&mut self, obs: &Observation, targets: &ActionTargets) {
        self.hold = (obs.torso, obs.q);
        self.settle = 0;
        self.after_end = 0.0;
        self.reapproach = None;
        self.reapproaches = 0;
        self.elapsed = 0.0;
        self.base_done = false;
        self.reverse = false;
        self.turning = false;
        self.failed = self.try_start(obs, targets).is_err();
    }

    fn step(&mut self, obs: &Observation) -> ControlOutput {
        let mut cmd = RobotCommand::hold(self.hold.0, self.hold.1);
        cmd.gripper = if self.model.gripper_closed {
            GripperCommand::Close {
                force: self.model.grip_force,
            }
        } else {
            GripperCommand::Open
        };
        if self.failed {
            return ControlOutput {
                command: cmd,
                done: true,
            };
        }
        let pose = self.filter(obs);
        self.elapsed += self.dt;
        let mut arm_done = true;
        if let Some(arm) = self.arm.as_mut() {
            if let Ok(s) = arm.step(self.dt) {
                cmd.torso = s.position[0];
                cmd.arm.copy_from_slice(&s.position[1..8]);
                self.hold = (cmd.torso, cmd.arm);
            }
            arm_done = arm.state().t >= arm.duration();
        }
        if let Some(r) = self.reapproach.as_mut() {
            match r.step(self.dt) {
                Some((reference, velocity)) => {
                    let (v, w) = self.track(reference, velocity, pose, false);
                    cmd.base_v = v;
                    cmd.base_omega = w;
                    return ControlOutput {
                        command: cmd,
                        done: false,
                    };
                }
                None => {
                    self.reapproach = None;
                    self.after_end = 0.0;
                    self.settle = 0;
                }
            }
        }
        if !self.base_done {
            let frame = self.frames[self.seg];
            let last = self.seg + 1 == self.frames.len();
            let (reference, velocity, t, tau) = if self.docking {
                // Started near the goal: on the goal at rest from the first step.
                let goal = [self.goal.x, self.goal.y, self.goal.yaw];
                (goal, [0.0; 3], self.elapsed, 0.0)
            } else {
                let r = self.runner.as_mut().expect("started");
                if last && r.state().t >= r.duration() {
                    // Past the last DMP's duration the reference is the goal itself, at rest:
                    // a DMP stepped past its duration can wander off by centimetres when the
                    // demos end with small noisy motions (measured on teleoperated demos).
                    let (t, tau) = (r.state().t + self.dt, r.duration());
                    (frame, [0.0; 3], t, tau)
                } else {
                    match r.step(self.dt) {
                        Ok(s) => {
                            let p = [s.position[0], s.position[1], s.position[2]];
                            let v = [s.velocity[0], s.velocity[1], s.velocity[2]];
                            let a = [s.acceleration[0], s.acceleration[1], 0.0];
                            let (pm, vm) =
                                (pose_from_frame(p, frame), velocity_from_frame(v, frame));
                            let am = velocity_from_frame(a, frame);
                            let (pm, vm) = tangent_reference(pm, vm, am);
                            (pm, vm, s.t, r.duration())
                        }
                        Err(_) => {
                            self.failed = true;
                            return ControlOutput {
                                command: cmd,
                                done: true,
                            };
                        }
                    }
                }
            };
            let at_rest = (last || self.docking) && t >= tau;
            let (v, w) = self.track(reference, velocity, pose, at_rest);
            cmd.base_v = v;
            cmd.base_omega = w;
            if t >= tau {
                if !self.docking && self.seg + 1 < self.frames.len() {
                    if self
                        .start_segment(self.seg + 1, reference, velocity)
                        .is_err()
                    {
                        self.failed = true;
                        return ControlOutput {
                            command: cmd,
                            done: true,
                        };
                    }
                } else {
                    self.after_end += self.dt;
                    let d = (pose[0] - self.goal.x).hypot(pose[1] - self.goal.y);
                    let e = wrap_angle(pose[2] - self.goal.yaw).abs();
                    if d < self.cfg.arrive_pos && e < self.cfg.arrive_yaw {
                        self.settle += 1;
                    } else {
                        self.settle = 0;
                    }
                    let (s, c) = self.goal.yaw.sin_cos();
                    let sideways =
                        (-s * (pose[0] - self.goal.x) + c * (pose[1] - self.goal.y)).abs();
                    if self.settle >= self.cfg.settle_steps {
                        self.base_done = true;
                    } else if self.cfg.reapproach_distance > 0.0
                        && self.reapproaches < MAX_REAPPROACHES
                        && self.after_end >= REAPPROACH_AFTER_S
                        && sideways > self.cfg.arrive_pos
                        && e < REAPPROACH_MAX_YAW
                        && self.reapproach_fits(pose, sideways)
                    {
                        self.reapproaches += 1;
                    } else if self.after_end > self.cfg.settle_timeout {
                        self.base_done = true;
                    }
                }
            }
        }
        if self.base_done {
            cmd.base_v = 0.0;
            cmd.base_omega = 0.0;
        }
        ControlOutput {
            command: cmd,
            done: self.base_done && arm_done,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regression_the_learned_transport_stalled_on_the_long_way_round_the_corner_door() {
        // The corner-door layout's transport planned 122 s of the demos' motion; at twice
        // their speed (61 s) it ran past the 60 s every action has, and 39 of 50 stalled.
        let cfg = ControllersConfig::default();
        assert_eq!((cfg.time_budget, cfg.settle_timeout), (50.0, 5.0));
        assert_eq!(budget_factor(40.0, &cfg), 1.0);
        // Fits at twice the speed: that floor holds (SeR and VeR routes are unchanged).
        assert_eq!(budget_factor(80.0, &cfg), 50.0 / 80.0);
        assert_eq!(budget_factor(108.0, &cfg), MIN_BUDGET_FACTOR);
        // Would end after 55 s even at twice the speed: fast enough to fit the budget.
        let f = budget_factor(121.7, &cfg);
        assert!((121.7 * f - 50.0).abs() < 1e-9, "{f}");
        assert_eq!(budget_factor(300.0, &cfg), MIN_LONG_ROUTE_FACTOR);
        let mut none = cfg.clone();
        none.time_budget = 0.0;
        assert_eq!(budget_factor(300.0, &none), 1.0);
    }

    #[test]
    fn tangent_reference_heads_along_sideways_motion() {
        // Moving along +y at 0.3 m/s with the DMP heading 0: the reference turns to +y.
        let (p, _) = tangent_reference([0.0, 0.0, 0.0], [0.0, 0.3, 0.0], [0.0; 3]);
        assert!((p[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // Backing up keeps the heading (the tangent is flipped to the closer direction).
        let (p, _) = tangent_reference([0.0, 0.0, 0.1], [-0.3, 0.0, 0.0], [0.0; 3]);
        assert!(p[2].abs() < 1e-12);
        // Standing (turning in place): the DMP's heading and turn rate are kept.
        let (p, v) = tangent_reference([1.0, 2.0, 0.4], [0.01, 0.0, 0.7], [0.0; 3]);
        assert_eq!((p[2], v[2]), (0.4, 0.7));
    }

    /// Backs a unicycle along -x at 0.12 m/s for 6 s after a reference with heading 0, from a
    /// 0.05 rad heading error; returns the final heading and position error.
    fn back_up(choose: impl Fn([f64; 3], [f64; 3], bool) -> bool) -> (f64, f64) {
        let dt = 0.02;
        let mut pose = [0.0, 0.0, 0.05];
        let mut rev = false;
        for k in 1..=300 {
            let t = k as f64 * dt;
            let (r, v) = ([-0.12 * t, 0.0, 0.0], [-0.12, 0.0, 0.0]);
            rev = choose(r, v, rev);
            let l = if rev { -0.15 } else { 0.15 };
            let (lin, ang) = point_tracking(r, v, pose, l, 2.0);
            pose = [
                pose[0] + lin * pose[2].cos() * dt,
                pose[1] + lin * pose[2].sin() * dt,
                pose[2] + ang * dt,
            ];
        }
        let err = (pose[0] + 0.12 * 6.0).hypot(pose[1]);
        (wrap_angle(pose[2]), err)
    }

    #[test]
    fn regression_reversing_after_a_point_ahead_jackknifed() {
        // The bug: the point ahead, tracked while reversing, lets the heading run away.
        let (yaw, _) = back_up(|_, _, _| false);
        assert!(
            yaw.abs() > 0.5,
            "expected the heading to diverge, got {yaw}"
        );
        // The fix: a point behind while the reference backs up.
        let (yaw, err) = back_up(reversing);
        assert!(yaw.abs() < 0.01 && err < 0.01, "yaw {yaw} err {err}");
        // Hysteresis: creeping keeps the previous choice.
        assert!(reversing([0.0; 3], [-0.005, 0.0, 0.0], true));
        assert!(!reversing([0.0; 3], [-0.005, 0.0, 0.0], false));
        assert!(!reversing([0.0, 0.0, 3.0], [-0.3, 0.0, 0.0], true));
    }

    #[test]
    fn regression_doorway_frames_swung_with_the_target_table() {
        // The inside waypoint's frame looked at the approach pose, which moves with the target
        // table in VeR: the doorway segment swung about the waypoint into the door jamb.
        let sc = planguard_sim::Scenario::load(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../assets/scenarios/ser.toml"),
        )
        .expect("scenario");
        let draw = sc.draw(0);
        let from = [1.26, 0.0];
        let a = route_frames(&draw, from, [5.5, 0.2, 0.0], Some([-0.4, 0.0, 0.0]));
        let b = route_frames(&draw, from, [5.6, -0.6, 0.0], Some([-0.4, 0.0, 0.0]));
        assert_eq!(a.len(), 4, "two doorway waypoints, approach, goal: {a:?}");
        assert_eq!(a[..2], b[..2], "doorway frames must not depend on the goal");
        // Both look along the crossing (the door is in the x_min wall: +x).
        for f in &a[..2] {
            assert!(f[2].abs() < 1e-12, "{f:?}");
        }
        assert_ne!(a[2], b[2]);
    }

    /// A unicycle following a reference that drives along +x at 0.3 m/s for 2 s, then turns in
    /// place to -pi/2 in 1.5 s while creeping on along +x (sideways to its new heading) at
    /// 0.04 m/s for 4 s, then stands: a doorway waypoint reached from the side, as seed 1's
    /// learned transport met it in the north-door layout. Tracked as `BaseController::track`
    /// does with `cfg`; returns the final heading error and distance to the reference.
    fn turn_at_a_waypoint(cfg: &ControllersConfig) -> (f64, f64) {
        let dt = 0.02;
        let kanayama = UnicycleTracker::default();
        let (mut pose, mut turn) = ([-0.05, 0.0, 0.0], false);
        let mut reference = [0.0; 3];
        let w_ref = -std::f64::consts::FRAC_PI_2 / 1.5;
        for k in 1..=500 {
            let t = k as f64 * dt;
            let velocity = match t {
                t if t < 2.0 => [0.3, 0.0, 0.0],
                t if t < 3.5 => [0.04, 0.0, w_ref],
                t if t < 6.0 => [0.04, 0.0, 0.0],
                _ => [0.0; 3],
            };
            for (r, v) in reference.iter_mut().zip(velocity) {
                *r += v * dt;
            }
            turn = turning(reference, velocity, pose, cfg, turn);
            let (v, w) = if turn {
                let c = kanayama.command(reference, velocity, pose);
                (c.linear, c.angular)
            } else {
                point_tracking(reference, velocity, pose, cfg.lookahead, cfg.point_gain)
            };
            let (v, w) = (
                v.clamp(-cfg.max_linear, cfg.max_linear),
                w.clamp(-cfg.max_angular, cfg.max_angular),
            );
            pose = [
                pose[0] + v * pose[2].cos() * dt,
                pose[1] + v * pose[2].sin() * dt,
                pose[2] + w * dt,
            ];
        }
        (
            wrap_angle(reference[2] - pose[2]).abs(),
            (reference[0] - pose[0]).hypot(reference[1] - pose[1]),
        )
    }

    #[test]
    fn regression_the_base_reached_a_turning_reference_still_facing_the_old_way() {
        // The bug: the tracked point ahead of the base can be brought onto the reference's
        // point with the base still facing the old way, beside the reference (seed 1's learned
        // transport at the north-door layout's doorway: 11 of 20 ended off target).
        let off = ControllersConfig {
            turn_in_place_yaw: 0.0,
            ..ControllersConfig::default()
        };
        let (yaw, dist) = turn_at_a_waypoint(&off);
        assert!(
            yaw > 0.5 && dist > 0.05,
            "expected the heading left behind: yaw {yaw} dist {dist}"
        );
        // The fix: turn towards the heading while the reference stands. The sideways offset
        // the creep left is the next segment's to remove (its point tracking, driving).
        let (yaw, _) = turn_at_a_waypoint(&ControllersConfig::default());
        assert!(yaw < 0.16, "yaw {yaw}");
    }

    #[test]
    fn turning_needs_a_standing_reference_and_has_hysteresis() {
        let cfg = ControllersConfig::default();
        let pose = [0.0; 3];
        assert!(turning([0.0, 0.0, 0.4], [0.0; 3], pose, &cfg, false));
        assert!(!turning([0.0, 0.0, 0.2], [0.0; 3], pose, &cfg, false));
        // Once turning, until half the threshold.
        assert!(turning([0.0, 0.0, 0.2], [0.0; 3], pose, &cfg, true));
        assert!(!turning([0.0, 0.0, 0.1], [0.0; 3], pose, &cfg, true));
        // A moving reference is tracked by its point, whatever the heading error.
        assert!(!turning([0.0, 0.0, 1.0], [0.1, 0.0, 0.0], pose, &cfg, true));
        // Off.
        let off = ControllersConfig {
            turn_in_place_yaw: 0.0,
            ..cfg
        };
        assert!(!turning([0.0, 0.0, 1.0], [0.0; 3], pose, &off, false));
    }

    #[test]
    fn point_tracking_corrects_a_sideways_error_at_rest() {
        // Reference 5 cm to the left of a robot at rest, same heading: the robot turns left
        // (a Kanayama law with zero reference speed would not react to the sideways error).
        let (v, w) = point_tracking([0.0, 0.05, 0.0], [0.0; 3], [0.0; 3], 0.15, 2.0);
        assert!(v.abs() < 1e-12 && w > 0.5, "v {v} w {w}");
        // On the reference and moving with it: feed-forward only.
        let (v, w) = point_tracking(
            [1.0, 2.0, 0.3],
            [0.3 * 0.3f64.cos(), 0.3 * 0.3f64.sin(), 0.0],
            [1.0, 2.0, 0.3],
            0.15,
            2.0,
        );
        assert!((v - 0.3).abs() < 1e-12 && w.abs() < 1e-12);
    }

    #[test]
    fn approach_split_ignores_standing_noise() {
        // 1 m straight at 1 cm per sample, then 100 samples of 5 mm jitter at the end.
        let mut poses: Vec<[f64; 3]> = (0..=100).map(|i| [i as f64 * 0.01, 0.0, 0.0]).collect();
        for k in 0..100 {
            let j = if k % 2 == 0 { 0.005 } else { -0.005 };
            poses.push([1.0, j, 0.0]);
        }
        let i = approach_split(&poses, 0, 0.4).expect("split");
        assert_eq!(i, 60, "the last sample 0.4 m before the end");
        assert_eq!(approach_split(&poses, 0, 0.0), None);
        assert_eq!(approach_split(&poses, 0, 5.0), None);
    }

    /// The acceleration `t` adds at frame-local position `p` and velocity `v`.
    fn avoidance_at(t: &TableAvoidance, p: [f64; 3], v: [f64; 3]) -> [f64; 3] {
        let mut out = [0.0; 3];
        let (pos, vel) = (p.to_vec(), v.to_vec());
        let c = planguard_dmp::CouplingContext {
            t: 0.0,
            phase: 1.0,
            tau: 1.0,
            position: &pos,
            velocity: &vel,
            start: &pos,
            goal: &pos,
        };
        planguard_dmp::CouplingTerm::add_acceleration(t, &c, &mut out);
        out
    }

    #[test]
    fn table_avoidance_pushes_away_only_near_a_table() {
        let t = TableAvoidance {
            frame: [0.0, 0.0, std::f64::consts::FRAC_PI_2],
            rects: vec![[1.0, -0.5, 2.0, 0.5]],
            clearance: 0.45,
            gain: 6.0,
            damping: 4.0,
            steer: 0.0,
        };
        // Frame turned by 90 degrees: local (0, -0.8) is map (0.8, 0), 0.2 m from the table.
        let a = avoidance_at(&t, [0.0, -0.8, 0.0], [0.0; 3]);
        // Pushed towards map -x, i.e. local +y.
        assert!(a[1] > 1.0 && a[0].abs() < 1e-9, "{a:?}");
        // Far away: nothing.
        assert_eq!(avoidance_at(&t, [0.0, 2.0, 0.0], [0.0; 3]), [0.0; 3]);
    }

    /// Regression (session 5): VeR's learned transports hit TableA (13 of 50 at tuning seed
    /// 2000) or stalled beside it, the push straight out of the table standing against the
    /// DMP's pull to its goal behind it. The steering part slides the reference along the edge.
    #[test]
    fn table_avoidance_steers_along_the_edge_towards_the_goal() {
        // Unrotated frame at the goal (3, 3), up and right of a table at x 1..2; local
        // coordinates are the map's minus (3, 3).
        let t = TableAvoidance {
            frame: [3.0, 3.0, 0.0],
            rects: vec![[1.0, -0.5, 2.0, 0.5]],
            clearance: 0.55,
            gain: 20.0,
            damping: 4.0,
            steer: 10.0,
        };
        let beside = [0.8 - 3.0, -3.0, 0.0];
        // 0.2 m left of the table, standing: out (-x) and along the edge towards the goal (+y).
        let a = avoidance_at(&t, beside, [0.0; 3]);
        assert!(a[0] < 0.0 && a[1] > 0.0, "{a:?}");
        // Already sliding down (-y): it keeps sliding that way rather than reversing.
        let b = avoidance_at(&t, beside, [0.0, -0.3, 0.0]);
        assert!(b[1] < 0.0, "{b:?}");
        // Without steering, no push along the edge.
        let plain = TableAvoidance { steer: 0.0, ..t };
        let out = avoidance_at(&plain, beside, [0.0; 3]);
        assert!(out[1].abs() < 1e-12, "{out:?}");
    }

    /// A synthetic base fragment in SeR's map: the base drives along a straight line from
    /// `from` to `to` (x, y) in 200 steps of 0.02 s, facing its way, arm swaying a little,
    /// gripper open. `k` varies the demos slightly.
    fn line_fragment(draw: &EpisodeDraw, k: usize, from: [f64; 2], to: [f64; 2]) -> ActionFragment {
        let cfg = ControllersConfig::default();
        let mut names = cfg.base_features.clone();
        names.extend(cfg.arm_features.iter().cloned());
        names.extend(cfg.finger_features.iter().cloned());
        let n = 200;
        let yaw = (to[1] - from[1]).atan2(to[0] - from[0]);
        let wobble = 0.01 * k as f64;
        let rows = (0..n)
            .map(|i| {
                let u = i as f64 / (n - 1) as f64;
                // Smooth start and stop, and a slight bow that differs per demo.
                let s = u * u * (3.0 - 2.0 * u);
                let bow = wobble * (std::f64::consts::PI * u).sin();
                let mut r = vec![
                    from[0] + s * (to[0] - from[0]),
                    from[1] + s * (to[1] - from[1]) + bow,
                    yaw,
                ];
                r.push(0.3);
                r.extend((0..7).map(|j| 0.1 * j as f64 + 0.05 * (u + wobble).sin()));
                r.extend([0.05, 0.05]);
                r
            })
            .collect();
        ActionFragment {
            label: "move".into(),
            source: format!("demo {k}"),
            names,
            times: (0..n).map(|i| i as f64 * 0.02).collect(),
            rows,
            targets: ActionTargets {
                kind: planguard_sim::ActionKind::Move,
                name: "move".into(),
                target: "TableB".into(),
                table: "TableB".into(),
                base_goal: Pose2 {
                    x: to[0],
                    y: to[1],
                    yaw,
                },
                cube: None,
                cube_pos: None,
                cube_yaw: 0.0,
                cube_size: 0.05,
                place_point: None,
            },
            draw: draw.clone(),
        }
    }

    fn ser_draw() -> EpisodeDraw {
        planguard_sim::Scenario::load(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../assets/scenarios/ser.toml"),
        )
        .expect("scenario")
        .draw(0)
    }

    // SeR's room spans x 4..8 with the door in the x_min wall at y = 0.8: a line along y = 0.8
    // from x = 2 to x = 6.5 enters the room through both doorway waypoints.
    const OUTSIDE: [f64; 2] = [2.0, 0.8];
    const INSIDE: [f64; 2] = [6.5, 0.8];

    #[test]
    fn regression_one_demo_with_another_route_failed_the_whole_base_fit() {
        // Fitting a base action failed with "has 1 route segments but the first demo has 4"
        // when one demo's route had another structure (here it starts inside the room, so it
        // never crosses the doorway). Now the majority's route is fitted and the odd demo is
        // left out, named in `skipped`, even when it is the first one.
        let draw = ser_draw();
        let cfg = ControllersConfig::default();
        let odd = line_fragment(&draw, 0, [5.0, -0.5], INSIDE);
        let crossing: Vec<ActionFragment> = (1..=3)
            .map(|k| line_fragment(&draw, k, OUTSIDE, INSIDE))
            .collect();
        let mut frags = vec![odd];
        frags.extend(crossing.iter().cloned());
        let m = BaseModel::fit("move", &frags, &cfg).expect("the majority's route fits");
        assert_eq!(
            m.skipped,
            vec!["demo 0: route goal (not crossing the doorway)".to_string()]
        );
        assert_eq!(m.enters_room, Some(true));
        let kinds: Vec<SegmentFrame> = m.segments.iter().map(|s| s.frame).collect();
        assert_eq!(kinds.len(), 4, "{kinds:?}");
        assert_eq!(kinds[0], SegmentFrame::Waypoint { index: 0 });
        assert_eq!(kinds[3], SegmentFrame::Goal);
        assert!(!m.reverse_segments.is_empty());
        // Exactly the model of the crossing demos alone: the odd one left no trace.
        let alone = BaseModel::fit("move", &crossing, &cfg).expect("crossing demos fit");
        assert_eq!(
            m,
            BaseModel {
                skipped: m.skipped.clone(),
                ..alone
            }
        );
    }

    #[test]
    fn a_demo_crossing_the_doorway_the_other_way_is_skipped() {
        // Same segment count, other direction: its waypoint frames are the other way round, so
        // it must not be averaged into the entering route.
        let draw = ser_draw();
        let mut frags: Vec<ActionFragment> = (0..2)
            .map(|k| line_fragment(&draw, k, OUTSIDE, INSIDE))
            .collect();
        frags.push(line_fragment(&draw, 2, INSIDE, OUTSIDE));
        let m = BaseModel::fit("move", &frags, &ControllersConfig::default()).expect("fits");
        assert_eq!(m.skipped.len(), 1, "{:?}", m.skipped);
        assert!(
            m.skipped[0].starts_with("demo 2: route waypoint,waypoint,")
                && m.skipped[0].ends_with("(leaving the room)"),
            "{:?}",
            m.skipped
        );
        assert_eq!(m.enters_room, Some(true));
    }

    #[test]
    fn a_tie_between_route_structures_is_an_error_naming_every_demo() {
        let draw = ser_draw();
        let frags = vec![
            line_fragment(&draw, 0, OUTSIDE, INSIDE),
            line_fragment(&draw, 1, [5.0, -0.5], INSIDE),
            line_fragment(&draw, 2, [5.0, -0.4], INSIDE),
            line_fragment(&draw, 3, OUTSIDE, INSIDE),
        ];
        let e = BaseModel::fit("move", &frags, &ControllersConfig::default()).unwrap_err();
        assert!(
            matches!(
                &e,
                ControllersError::NoMajorityStructure { what: "route", .. }
            ),
            "{e:?}"
        );
        let msg = e.to_string();
        for k in 0..4 {
            assert!(msg.contains(&format!("demo {k}")), "{msg}");
        }
        assert!(
            msg.contains("goal (not crossing the doorway) in demo 1, demo 2"),
            "{msg}"
        );
    }
}
