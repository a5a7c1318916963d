//! The supervisor: ground-truth success predicates per action, with a physical reason for each
//! failure. It reads [`Truth`] only; it is for labelling and evaluation, never for controllers.

use crate::scenario::{EpisodeDraw, Pose2};
use crate::skills::ActionTargets;
use crate::task::ActionKind;
use crate::world::{Support, Truth};
use serde::{Deserialize, Serialize};

/// Why an action failed.
#[non_exhaustive]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureReason {
    /// The cube was held and slid out of the fingers.
    Slipped,
    /// The fingers never closed on the cube.
    Missed,
    /// The cube ended on the floor after being held.
    Dropped,
    /// The cube was pushed or fell off a table without being held.
    FellOffTable,
    /// The base touched a wall or a table.
    Collision,
    /// The base (or the placed cube) ended too far from its target.
    OffTarget,
    /// The controller ran out of time (blocked or lost).
    Stalled,
    /// The cube ended tipped over.
    Toppled,
    /// The fingers still touch the cube after a place.
    NotReleased,
    /// The action started without the cube it needs in the gripper.
    NotHeld,
    /// The cube is not at rest when the action ends.
    Unsettled,
}

impl FailureReason {
    /// The snake_case label.
    pub fn label(self) -> &'static str {
        match self {
            FailureReason::Slipped => "slipped",
            FailureReason::Missed => "missed",
            FailureReason::Dropped => "dropped",
            FailureReason::FellOffTable => "fell_off_table",
            FailureReason::Collision => "collision",
            FailureReason::OffTarget => "off_target",
            FailureReason::Stalled => "stalled",
            FailureReason::Toppled => "toppled",
            FailureReason::NotReleased => "not_released",
            FailureReason::NotHeld => "not_held",
            FailureReason::Unsettled => "unsettled",
        }
    }
}

impl std::fmt::Display for FailureReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// The supervisor's verdict on one action (named by who gives it, beside the dataset's
/// `DemoVerdict` on a whole demo and a Detector's `DetectorVerdict`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SupervisorVerdict {
    /// The action achieved its effect.
    pub success: bool,
    /// Why not (None on success).
    pub reason: Option<FailureReason>,
}

impl SupervisorVerdict {
    fn ok() -> Self {
        SupervisorVerdict {
            success: true,
            reason: None,
        }
    }
    fn fail(r: FailureReason) -> Self {
        SupervisorVerdict {
            success: false,
            reason: Some(r),
        }
    }
}

/// Tolerances of the success predicates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tolerances {
    /// Base position tolerance at the work pose (m): what the next pick or place needs.
    pub base_pos: f64,
    /// Base heading tolerance (rad).
    pub base_yaw: f64,
    /// Minimum lift of the cube's bottom above the table top for a pick (m).
    pub lift_clear: f64,
    /// Placed cube within this distance of the place point (m).
    pub place_pos: f64,
    /// Speed under which a cube counts as at rest (m/s).
    pub rest_speed: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Self {
            base_pos: 0.03,
            base_yaw: 0.04,
            lift_clear: 0.03,
            place_pos: 0.03,
            rest_speed: 0.05,
        }
    }
}

/// Watches one action from start to end (call [`ActionMonitor::update`] every control step)
/// and judges it from ground truth. Mid-action events (first collision, cube lost) carry their
/// times, for measuring how fast an online detector reacts.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ActionMonitor {
    /// The action kind.
    pub kind: ActionKind,
    /// The cube this action is about (picked or carried).
    pub cube: Option<String>,
    /// The table involved.
    pub table: String,
    /// The base work pose.
    pub base_goal: Pose2,
    /// The place point (place only).
    pub place_point: Option<[f64; 3]>,
    /// Table top height of `table`.
    pub table_height: f64,
    /// The cube was held when the action started.
    pub held_at_start: bool,
    /// Time the cube was first held during the action.
    pub first_held: Option<f64>,
    /// Time the cube was first pinched between both fingers (held or still on the table).
    pub first_pinched: Option<f64>,
    /// Time the cube was lost after being held (left both fingers while not placing).
    pub lost_at: Option<f64>,
    /// Time of the first base collision during the action.
    pub collision_at: Option<f64>,
    /// The obstacle of that collision.
    pub collision_with: Option<String>,
    tol: Tolerances,
}

impl ActionMonitor {
    /// Starts watching an action with its targets, from the truth at its start.
    pub fn begin(
        targets: &ActionTargets,
        draw: &EpisodeDraw,
        truth: &Truth,
        tol: Tolerances,
    ) -> Self {
        let held_at_start = targets
            .cube
            .as_deref()
            .is_some_and(|c| truth.cube(c).is_some_and(|c| c.held()));
        let table_height = draw.table(&targets.table).map_or(0.0, |t| t.height);
        ActionMonitor {
            kind: targets.kind,
            cube: targets.cube.clone(),
            table: targets.table.clone(),
            base_goal: targets.base_goal,
            place_point: targets.place_point,
            table_height,
            held_at_start,
            first_held: if held_at_start {
                Some(truth.time)
            } else {
                None
            },
            first_pinched: if held_at_start {
                Some(truth.time)
            } else {
                None
            },
            lost_at: None,
            collision_at: None,
            collision_with: None,
            tol,
        }
    }

    /// Feeds one control step's truth.
    pub fn update(&mut self, truth: &Truth) {
        if self.collision_at.is_none() {
            if let Some(o) = &truth.base_contact {
                self.collision_at = Some(truth.time);
                self.collision_with = Some(o.clone());
            }
        }
        if let Some(c) = self.cube.as_deref().and_then(|c| truth.cube(c)) {
            let held = c.held();
            if held && self.first_held.is_none() {
                self.first_held = Some(truth.time);
            }
            if c.pinched() && self.first_pinched.is_none() {
                self.first_pinched = Some(truth.time);
            }
            let gripping = c.touch_r || c.touch_l;
            if self.first_held.is_some()
                && !held
                && !gripping
                && self.lost_at.is_none()
                && self.kind != ActionKind::Place
            {
                self.lost_at = Some(truth.time);
            }
        }
    }

    /// The verdict from the truth now (normally at the action's end; also usable mid-action).
    pub fn verdict(&self, truth: &Truth, timed_out: bool) -> SupervisorVerdict {
        let tol = &self.tol;
        let cube = self.cube.as_deref().and_then(|c| truth.cube(c));
        let base_ok = || {
            let dx = truth.base.x - self.base_goal.x;
            let dy = truth.base.y - self.base_goal.y;
            let dyaw = crate::math::wrap_angle(truth.base.yaw - self.base_goal.yaw);
            (dx * dx + dy * dy).sqrt() <= tol.base_pos && dyaw.abs() <= tol.base_yaw
        };
        match self.kind {
            ActionKind::Move => {
                if self.collision_at.is_some() {
                    SupervisorVerdict::fail(FailureReason::Collision)
                } else if timed_out {
                    SupervisorVerdict::fail(FailureReason::Stalled)
                } else if !base_ok() {
                    SupervisorVerdict::fail(FailureReason::OffTarget)
                } else {
                    SupervisorVerdict::ok()
                }
            }
            ActionKind::Pick => {
                let Some(c) = cube else {
                    return SupervisorVerdict::fail(FailureReason::Missed);
                };
                let bottom = c.pos[2] - c.size / 2.0;
                if c.held() && bottom > self.table_height + tol.lift_clear && c.upright_or_held() {
                    return SupervisorVerdict::ok();
                }
                if c.support == Support::Floor {
                    if self.first_held.is_some() {
                        SupervisorVerdict::fail(FailureReason::Dropped)
                    } else {
                        SupervisorVerdict::fail(FailureReason::FellOffTable)
                    }
                } else if self.first_held.is_some() || self.first_pinched.is_some() {
                    SupervisorVerdict::fail(FailureReason::Slipped)
                } else if !c.upright() {
                    SupervisorVerdict::fail(FailureReason::Toppled)
                } else if timed_out {
                    SupervisorVerdict::fail(FailureReason::Stalled)
                } else {
                    SupervisorVerdict::fail(FailureReason::Missed)
                }
            }
            ActionKind::Transport => {
                let Some(c) = cube else {
                    return SupervisorVerdict::fail(FailureReason::NotHeld);
                };
                if !self.held_at_start {
                    SupervisorVerdict::fail(FailureReason::NotHeld)
                } else if !c.held() {
                    if c.support == Support::Floor {
                        SupervisorVerdict::fail(FailureReason::Dropped)
                    } else {
                        SupervisorVerdict::fail(FailureReason::Slipped)
                    }
                } else if self.collision_at.is_some() {
                    SupervisorVerdict::fail(FailureReason::Collision)
                } else if timed_out {
                    SupervisorVerdict::fail(FailureReason::Stalled)
                } else if !base_ok() {
                    SupervisorVerdict::fail(FailureReason::OffTarget)
                } else {
                    SupervisorVerdict::ok()
                }
            }
            ActionKind::Place => {
                let Some(c) = cube else {
                    return SupervisorVerdict::fail(FailureReason::NotHeld);
                };
                if !self.held_at_start {
                    return SupervisorVerdict::fail(FailureReason::NotHeld);
                }
                let on_table = c.support == Support::Table(self.table.clone());
                if c.pinched() {
                    return SupervisorVerdict::fail(FailureReason::NotReleased);
                }
                if c.support == Support::Floor {
                    return SupervisorVerdict::fail(FailureReason::FellOffTable);
                }
                if !c.upright() {
                    return SupervisorVerdict::fail(FailureReason::Toppled);
                }
                if !on_table {
                    return if c.touch_r || c.touch_l {
                        SupervisorVerdict::fail(FailureReason::NotReleased)
                    } else {
                        SupervisorVerdict::fail(FailureReason::Unsettled)
                    };
                }
                if c.speed() > tol.rest_speed {
                    return SupervisorVerdict::fail(FailureReason::Unsettled);
                }
                if let Some(p) = self.place_point {
                    let d = ((c.pos[0] - p[0]).powi(2) + (c.pos[1] - p[1]).powi(2)).sqrt();
                    if d > tol.place_pos {
                        return SupervisorVerdict::fail(FailureReason::OffTarget);
                    }
                }
                if timed_out {
                    return SupervisorVerdict::fail(FailureReason::Stalled);
                }
                SupervisorVerdict::ok()
            }
        }
    }
}

impl crate::world::CubeTruth {
    /// Upright, or held (a held cube may be tilted in the grip; a pick still counts).
    pub fn upright_or_held(&self) -> bool {
        self.upright() || self.held()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{Iso3, Mat3};
    use crate::world::CubeTruth;

    fn cube(pos: [f64; 3], r: bool, l: bool, support: Support) -> CubeTruth {
        CubeTruth {
            name: "cube1".into(),
            size: 0.05,
            pos,
            rot: Mat3::IDENTITY,
            linvel: [0.0; 3],
            angvel: [0.0; 3],
            touch_r: r,
            touch_l: l,
            touch_palm: false,
            grip_dist: if r || l { 0.01 } else { 0.3 },
            support,
        }
    }

    fn truth(base: Pose2, c: CubeTruth, contact: Option<&str>) -> Truth {
        Truth {
            time: 1.0,
            step: 50,
            base,
            base_twist: [0.0; 2],
            base_contact: contact.map(str::to_string),
            gripper: Iso3::IDENTITY,
            fingers: [0.025; 2],
            cubes: vec![c],
        }
    }

    fn monitor(kind: ActionKind, held: bool) -> ActionMonitor {
        ActionMonitor {
            kind,
            cube: Some("cube1".into()),
            table: "TableA".into(),
            base_goal: Pose2 {
                x: 1.0,
                y: 0.0,
                yaw: 0.0,
            },
            place_point: Some([2.0, 0.0, 0.72]),
            table_height: 0.72,
            held_at_start: held,
            first_held: if held { Some(0.0) } else { None },
            first_pinched: if held { Some(0.0) } else { None },
            lost_at: None,
            collision_at: None,
            collision_with: None,
            tol: Tolerances::default(),
        }
    }

    const AT: Pose2 = Pose2 {
        x: 1.0,
        y: 0.0,
        yaw: 0.0,
    };

    #[test]
    fn move_predicate() {
        let c = cube(
            [2.0, 0.0, 0.745],
            false,
            false,
            Support::Table("TableA".into()),
        );
        let m = monitor(ActionKind::Move, false);
        assert!(m.verdict(&truth(AT, c.clone(), None), false).success);
        let off = Pose2 { x: 1.05, ..AT };
        assert_eq!(
            m.verdict(&truth(off, c.clone(), None), false).reason,
            Some(FailureReason::OffTarget)
        );
        let turned = Pose2 { yaw: 0.1, ..AT };
        assert_eq!(
            m.verdict(&truth(turned, c.clone(), None), false).reason,
            Some(FailureReason::OffTarget)
        );
        assert_eq!(
            m.verdict(&truth(AT, c.clone(), None), true).reason,
            Some(FailureReason::Stalled)
        );
        let mut m2 = m.clone();
        m2.update(&truth(AT, c.clone(), Some("wall_x_min_a")));
        assert_eq!(
            m2.verdict(&truth(AT, c, None), false).reason,
            Some(FailureReason::Collision)
        );
        assert_eq!(m2.collision_with.as_deref(), Some("wall_x_min_a"));
    }

    #[test]
    fn pick_predicate() {
        let m = monitor(ActionKind::Pick, false);
        let lifted = cube([2.0, 0.0, 0.9], true, true, Support::None);
        assert!(m.verdict(&truth(AT, lifted, None), false).success);
        let barely = cube([2.0, 0.0, 0.75], true, true, Support::None);
        assert!(
            !m.verdict(&truth(AT, barely, None), false).success,
            "not lifted clear"
        );
        let on_table = cube(
            [2.0, 0.0, 0.745],
            false,
            false,
            Support::Table("TableA".into()),
        );
        assert_eq!(
            m.verdict(&truth(AT, on_table.clone(), None), false).reason,
            Some(FailureReason::Missed)
        );
        let mut m2 = m.clone();
        m2.update(&truth(
            AT,
            cube([2.0, 0.0, 0.8], true, true, Support::None),
            None,
        ));
        assert_eq!(
            m2.verdict(&truth(AT, on_table, None), false).reason,
            Some(FailureReason::Slipped)
        );
        let floor = cube([2.0, 0.5, 0.025], false, false, Support::Floor);
        assert_eq!(
            m2.verdict(&truth(AT, floor.clone(), None), false).reason,
            Some(FailureReason::Dropped)
        );
        assert_eq!(
            m.verdict(&truth(AT, floor, None), false).reason,
            Some(FailureReason::FellOffTable)
        );
        let mut tipped = cube(
            [2.0, 0.0, 0.745],
            false,
            false,
            Support::Table("TableA".into()),
        );
        tipped.rot = Mat3::from_axis_angle([1.0, 0.0, 0.0], 0.6);
        assert_eq!(
            m.verdict(&truth(AT, tipped, None), false).reason,
            Some(FailureReason::Toppled)
        );
    }

    #[test]
    fn transport_predicate() {
        let m = monitor(ActionKind::Transport, true);
        let held = cube([1.5, 0.0, 0.9], true, true, Support::None);
        assert!(m.verdict(&truth(AT, held.clone(), None), false).success);
        let floor = cube([1.5, 0.0, 0.025], false, false, Support::Floor);
        assert_eq!(
            m.verdict(&truth(AT, floor, None), false).reason,
            Some(FailureReason::Dropped)
        );
        assert_eq!(
            m.verdict(&truth(Pose2 { x: 0.5, ..AT }, held.clone(), None), false)
                .reason,
            Some(FailureReason::OffTarget)
        );
        let not = monitor(ActionKind::Transport, false);
        assert_eq!(
            not.verdict(&truth(AT, held, None), false).reason,
            Some(FailureReason::NotHeld)
        );
        // Losing the cube mid-action is timed.
        let mut m2 = m.clone();
        m2.update(&truth(
            AT,
            cube([1.5, 0.0, 0.5], false, false, Support::None),
            None,
        ));
        assert_eq!(m2.lost_at, Some(1.0));
    }

    #[test]
    fn place_predicate() {
        let m = monitor(ActionKind::Place, true);
        let placed = cube(
            [2.0, 0.01, 0.745],
            false,
            false,
            Support::Table("TableA".into()),
        );
        assert!(m.verdict(&truth(AT, placed, None), false).success);
        let far = cube(
            [2.1, 0.0, 0.745],
            false,
            false,
            Support::Table("TableA".into()),
        );
        assert_eq!(
            m.verdict(&truth(AT, far, None), false).reason,
            Some(FailureReason::OffTarget)
        );
        let stuck = cube(
            [2.0, 0.0, 0.745],
            true,
            true,
            Support::Table("TableA".into()),
        );
        assert_eq!(
            m.verdict(&truth(AT, stuck, None), false).reason,
            Some(FailureReason::NotReleased)
        );
        let floor = cube([2.0, 0.5, 0.025], false, false, Support::Floor);
        assert_eq!(
            m.verdict(&truth(AT, floor, None), false).reason,
            Some(FailureReason::FellOffTable)
        );
        let mut tipped = cube(
            [2.0, 0.0, 0.745],
            false,
            false,
            Support::Table("TableA".into()),
        );
        tipped.rot = Mat3::from_axis_angle([0.0, 1.0, 0.0], 0.7);
        assert_eq!(
            m.verdict(&truth(AT, tipped, None), false).reason,
            Some(FailureReason::Toppled)
        );
        let mut moving = cube(
            [2.0, 0.0, 0.745],
            false,
            false,
            Support::Table("TableA".into()),
        );
        moving.linvel = [0.3, 0.0, 0.0];
        assert_eq!(
            m.verdict(&truth(AT, moving, None), false).reason,
            Some(FailureReason::Unsettled)
        );
    }
}
