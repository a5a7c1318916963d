//! Base actions (`move`, `transport`): a base-pose DMP per route segment, tracked by a unicycle
//! controller, plus an arm DMP and a fixed gripper state.
//!
//! Fitting (`fit`: the demos' routes cut into segments at the doorway and the approach, one
//! DMP each) and tracking (`track`: the segments rolled out from the robot's pose, followed by
//! a unicycle controller, with docking and re-approaches) share the model types below.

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

mod fit;
mod reference;
mod track;

use fit::*;
use reference::*;
pub use track::{BaseController, BaseProgress};

#[cfg(test)]
mod tests;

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
