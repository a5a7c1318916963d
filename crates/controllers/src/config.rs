//! How controllers are learned and run ([`ControllersConfig`]), and the fitting helpers both the
//! base and the arm controllers use (columns, DMP fits, base poses, the demos' grip force). Its
//! own module so that `arm`, `base` and `model` depend on it and not on each other.

use super::error::{ControllersError, Result};
use super::fragments::ActionFragment;
use planguard_dmp::{unwrap_angles, Dmp, DmpConfig, Regression, Trajectory};
use planguard_sim::ARM_NAMES;
use serde::{Deserialize, Serialize};
/// How controllers are learned and run. Every threshold has a physical meaning; the defaults
/// suit the simulated Fetch at 50 Hz. Use struct update syntax from `Default`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ControllersConfig {
    /// Basis functions per DMP.
    pub n_basis: usize,
    /// How the DMP weights are fitted. Default locally weighted regression (as a file without
    /// this field): with 30 basis functions both fits reproduce the demos closely, and joint
    /// least squares changed no completion count by more than 2 of 50 (docs/controllers.md).
    #[serde(default = "legacy_regression")]
    pub regression: Regression,
    /// State features of the base pose `(x, y, yaw)` (the localisation estimate).
    pub base_features: Vec<String>,
    /// State features of the torso and the 7 arm joints, torso first.
    pub arm_features: Vec<String>,
    /// State features of the two finger positions (m; 0.05 = open).
    pub finger_features: Vec<String>,
    /// Mean finger position under which the gripper counts as closed (m).
    pub open_finger: f64,
    /// Finger motion that marks the gripper event of an arm action (m).
    pub gripper_event: f64,
    /// Horizontal radius of the vertical line the descent follows (m).
    pub descent_radius: f64,
    /// Smallest descent that makes a separate `descend` phase (m).
    pub min_descent: f64,
    /// Rise of the gripper that marks the start of the lift / retreat (m).
    pub lift_threshold: f64,
    /// Length of the final approach of base actions that pass the doorway (m): the route is
    /// split where the demos were last this far (straight line) from their end (0: none).
    pub approach_distance: f64,
    /// A base demo must pass this close to each doorway waypoint (m).
    pub waypoint_max_distance: f64,
    /// Grip force (N); `None` learns it from the demos' commands (`grip_force_command` while
    /// `gripper_close_command` is set), or else uses `default_grip_force`.
    pub grip_force: Option<f64>,
    /// Factor on the learned grip force (at most the finger's 60 N; ignored when `grip_force`
    /// is set). Default 1: grip as the demos did. Why an option: the teleoperated demos grip
    /// with 20 N of the 60 N the fingers give, and most slips and drops of the learned plan are
    /// ones a firmer grip avoids (factor 2, 50 executions: SeR 1000 34 -> 42 completed, slips
    /// 6 -> 1, drops 4 -> 0; VeR 2000 32 -> 40). Why not the default: the detectors learn the
    /// grip the demos show, and a firmer one looks like a failure to them (the same VeR
    /// executions with the plan's detectors: transports judged failed while truly successful
    /// 3 -> 30 of 50, docs/controllers.md). Demos that grip firmly teach both (`planguard demo --grip-force`).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub grip_margin: f64,
    /// Servo the grip to this quantile of the demos' holding efforts (0..1; `grip.rs`): the
    /// close command rises until the finger effort sensors read at least that, which makes up
    /// for a weak finger gain. `None`: off. Ignored when `grip_force` is set. Files written
    /// before it existed have no learned holding effort, so they run without it.
    #[serde(default = "default_grip_feedback")]
    pub grip_feedback: Option<f64>,
    /// Times a learned pick grasps again after the cube slid out of its fingers during the
    /// lift (the fingers closed past it): it reopens, runs its phases again from the reach and
    /// closes firmer (`grip.rs`, [`crate::SLIP_BOOST`] with the grip feedback). Files written
    /// before it existed leave it at 0, as they ran.
    #[serde(default)]
    pub regrasps: usize,
    /// State features of the two finger effort sensors (N), read by the grip feedback.
    #[serde(default = "default_finger_efforts")]
    pub finger_effort_features: Vec<String>,
    /// Command column holding the commanded grip force (N), if the fragments carry commands.
    pub grip_force_command: String,
    /// Command column that is 1 while the gripper is commanded closed.
    pub gripper_close_command: String,
    /// Smoothing window of the base-pose DMP fits (s): localisation noise would otherwise be
    /// amplified by the finite differences into the forcing term.
    pub base_smoothing: f64,
    /// Smoothing window of the joint DMP fits (s).
    pub arm_smoothing: f64,
    /// Grip force when it cannot be learned (no closed-gripper samples) (N).
    pub default_grip_force: f64,
    /// Base arrival tolerance on the localised position (m).
    pub arrive_pos: f64,
    /// Base arrival tolerance on the heading (rad).
    pub arrive_yaw: f64,
    /// Consecutive steps within tolerance that end a base action.
    pub settle_steps: usize,
    /// Time after the last DMP's duration after which a base action ends anyway (s). It also
    /// bounds a re-approach: one must end within `time_budget + settle_timeout`. Why 9 s and
    /// not 5: the eight-step task's `move_2` used its whole 50 s route and ended 3.5 cm beside
    /// the goal with no time left to re-approach (tuning seed 1000: 31 -> 40 of 50 completed);
    /// 50 + 9 s still ends 1 s before the world's 60 s per action.
    pub settle_timeout: f64,
    /// Longest a base action's route may take (s; 0 = no limit): when the segments, slowed
    /// for a longer way, add up to more, they are all sped up together (at most to twice the
    /// demos' speed). Why: the simulator gives an action 60 s (`SkillParams::timeout`); the
    /// teleoperated transports took 47-60 s, so in VeR, where the way to the moved table is
    /// longer, the learned transport ran out of time (12-17 of 50 stalled).
    pub time_budget: f64,
    /// Distance from a table's footprint within which the base reference is pushed away (m;
    /// robot radius plus a margin; 0 turns table avoidance off).
    pub table_clearance: f64,
    /// Push of the table avoidance per metre of intrusion (1/s^2).
    pub table_gain: f64,
    /// Damping of the reference's velocity towards a table (1/s).
    pub table_damping: f64,
    /// Push of the table avoidance along the table's edge per metre of intrusion (1/s^2; 0 =
    /// straight out only), towards the side the reference already slides to.
    #[serde(default)]
    pub table_steer: f64,
    /// Distance (m) from a table footprint below which a leg of the base route to a doorway
    /// waypoint, as its learned motion would run (rolled out without the table avoidance),
    /// counts as blocked; a blocked leg whose straight line crosses a table is split at via-points round it
    /// ([`planguard_sim::via_points`], keeping `table_clearance`) and driven straight, leg by
    /// leg, with the DMP's forcing off (0 = never split; files without this field run without,
    /// as before it existed). Why: in a layout whose doorway lies across the table the robot
    /// leaves, the learned transport cut that table's corner (43 collisions in 50 executions).
    #[serde(default)]
    pub via_clearance: f64,
    /// Distance (m) the base backs up along the goal's heading, when the learned motion has
    /// ended more than `arrive_pos` beside the goal, before driving in again on the straight
    /// line to it (at most twice per action; 0 = never; files without this field never do, as
    /// before it existed). Why: a base at rest cannot move sideways, and the learned move
    /// ended 2-3 cm beside TableA's work pose, off target, when the table stood 0.3-0.5 m to
    /// the side of where the demos' had (VeR).
    #[serde(default)]
    pub reapproach_distance: f64,
    /// Distance ahead of the base centre of the tracked point while a base DMP runs (m; 0 uses
    /// the Kanayama law throughout). At rest on the goal the Kanayama law finishes the heading.
    pub lookahead: f64,
    /// Heading error (rad) above which the base turns towards the reference's heading (the
    /// Kanayama law) instead of tracking the point ahead of it, while the reference stands
    /// almost still (below [`TURN_IN_PLACE_SPEED`]) on the way to a doorway waypoint or a
    /// via-point (not in the approach and goal segments); it goes back to the point once the
    /// error is below half of this (0 = never; files without this field never do, as before
    /// it existed). Why: the tracked point controls where the base goes, not its heading, so when
    /// a reference turns in place (at a doorway waypoint reached from the side, as in a
    /// layout whose doorway is in another wall than the demos') the point could be reached
    /// with the base still facing the old way, 15 cm beside the reference, and the next
    /// segment then started from there: seed 1's learned transport ended off target in 11 of
    /// 20 executions of the north-door layout (seed 9000).
    #[serde(default)]
    pub turn_in_place_yaw: f64,
    /// Gain of the point tracking (1/s).
    pub point_gain: f64,
    /// Speed limit of the base tracker (m/s).
    pub max_linear: f64,
    /// Turn-rate limit of the base tracker (rad/s).
    pub max_angular: f64,
    /// Weight of a new localisation sample in the base pose filter (0..1).
    pub loc_filter: f64,
    /// Steps over which an arm action averages the localisation before planning.
    pub loc_average_steps: usize,
}

/// The most a Fetch finger pushes (N, the robot's actuator limit; the world's
/// [`planguard_sim::MAX_GRIP_FORCE`]): a learned grip never asks for more.
pub use planguard_sim::MAX_GRIP_FORCE;

/// Reference speed (m/s) below which a reference counts as standing still for
/// [`ControllersConfig::turn_in_place_yaw`].
pub const TURN_IN_PLACE_SPEED: f64 = 0.05;

/// The grip margin of a controllers file written before the option existed.
fn one() -> f64 {
    1.0
}

/// Whether the grip margin is the default (then the file leaves it out, as before it existed).
fn is_one(v: &f64) -> bool {
    *v == 1.0
}

/// The default quantile of the demos' holding efforts the grip is servoed to (also that of a
/// file written before the option existed, which has no learned holding effort, so it does
/// nothing there).
pub const GRIP_FEEDBACK_QUANTILE: f64 = 0.5;

fn default_grip_feedback() -> Option<f64> {
    Some(GRIP_FEEDBACK_QUANTILE)
}

/// The finger effort features of the built-in state layout.
fn default_finger_efforts() -> Vec<String> {
    vec!["finger_r_effort".into(), "finger_l_effort".into()]
}

/// The regression of a controllers file written before the choice existed.
fn legacy_regression() -> Regression {
    Regression::LocallyWeighted
}

impl Default for ControllersConfig {
    fn default() -> Self {
        let mut arm = vec!["torso_lift".to_string()];
        arm.extend(ARM_NAMES.iter().map(|j| format!("{j}_pos")));
        Self {
            n_basis: 30,
            regression: Regression::LocallyWeighted,
            base_features: vec!["loc_x".into(), "loc_y".into(), "loc_yaw".into()],
            arm_features: arm,
            finger_features: vec!["finger_r_pos".into(), "finger_l_pos".into()],
            open_finger: 0.045,
            gripper_event: 0.004,
            descent_radius: 0.01,
            min_descent: 0.02,
            lift_threshold: 0.005,
            approach_distance: 0.4,
            waypoint_max_distance: 0.3,
            grip_force: None,
            grip_margin: 1.0,
            grip_feedback: default_grip_feedback(),
            regrasps: 1,
            finger_effort_features: default_finger_efforts(),
            grip_force_command: "cmd_grip_force".into(),
            gripper_close_command: "cmd_gripper_close".into(),
            base_smoothing: 0.3,
            arm_smoothing: 0.1,
            default_grip_force: 10.0,
            arrive_pos: 0.012,
            arrive_yaw: 0.012,
            settle_steps: 10,
            settle_timeout: 9.0,
            time_budget: 50.0,
            table_clearance: 0.55,
            table_gain: 20.0,
            table_damping: 4.0,
            via_clearance: 0.3,
            table_steer: 10.0,
            reapproach_distance: 0.25,
            lookahead: 0.15,
            turn_in_place_yaw: 0.3,
            point_gain: 2.0,
            max_linear: 0.6,
            max_angular: 0.8,
            loc_filter: 0.3,
            loc_average_steps: 10,
        }
    }
}

impl ControllersConfig {
    /// The grip force of a controller: `grip_force` if set, else the demos' (`learned`, or
    /// `default_grip_force` when they carry none) times `grip_margin`, at most
    /// [`MAX_GRIP_FORCE`].
    pub fn grip_force_from(&self, learned: impl FnOnce() -> Option<f64>) -> f64 {
        match self.grip_force {
            Some(f) => f,
            None => (learned().unwrap_or(self.default_grip_force) * self.grip_margin)
                .min(MAX_GRIP_FORCE),
        }
    }

    /// Checks the feature lists' lengths and that numbers are finite and positive.
    pub fn validate(&self) -> Result<()> {
        let bad = |problem: String| ControllersError::BadFragment {
            source_name: "controllers config".into(),
            problem,
        };
        for (what, v, n) in [
            ("base_features", &self.base_features, 3),
            ("arm_features", &self.arm_features, 8),
            ("finger_features", &self.finger_features, 2),
            ("finger_effort_features", &self.finger_effort_features, 2),
        ] {
            if v.len() != n {
                return Err(bad(format!("{what} needs {n} names, got {}", v.len())));
            }
        }
        if self.n_basis < 2 {
            return Err(bad(format!("n_basis must be >= 2, got {}", self.n_basis)));
        }
        for (what, v) in [
            ("open_finger", self.open_finger),
            ("gripper_event", self.gripper_event),
            ("descent_radius", self.descent_radius),
            ("min_descent", self.min_descent),
            ("lift_threshold", self.lift_threshold),
            ("waypoint_max_distance", self.waypoint_max_distance),
            ("default_grip_force", self.default_grip_force),
            ("arrive_pos", self.arrive_pos),
            ("arrive_yaw", self.arrive_yaw),
            ("settle_timeout", self.settle_timeout),
            ("loc_filter", self.loc_filter),
            ("max_linear", self.max_linear),
            ("point_gain", self.point_gain),
            ("max_angular", self.max_angular),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(format!("{what} must be finite and > 0, got {v}")));
            }
        }
        for (what, v) in [
            ("base_smoothing", self.base_smoothing),
            ("lookahead", self.lookahead),
            ("approach_distance", self.approach_distance),
            ("table_clearance", self.table_clearance),
            ("time_budget", self.time_budget),
            ("table_gain", self.table_gain),
            ("table_damping", self.table_damping),
            ("arm_smoothing", self.arm_smoothing),
            ("reapproach_distance", self.reapproach_distance),
            ("turn_in_place_yaw", self.turn_in_place_yaw),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(format!("{what} must be finite and >= 0, got {v}")));
            }
        }
        if let Some(f) = self.grip_force {
            if !(f.is_finite() && f > 0.0 && f <= MAX_GRIP_FORCE) {
                return Err(bad(format!("grip_force must be in (0, 60] N, got {f}")));
            }
        }
        if let Some(q) = self.grip_feedback {
            if !(0.0..=1.0).contains(&q) {
                return Err(bad(format!(
                    "grip_feedback must be a quantile in [0, 1], got {q}"
                )));
            }
        }
        if !(self.grip_margin.is_finite() && self.grip_margin > 0.0) {
            return Err(bad(format!(
                "grip_margin must be finite and > 0, got {}",
                self.grip_margin
            )));
        }
        Ok(())
    }
}

/// The fragment's base, arm and finger columns (`cfg`'s feature names), after checking the
/// fragment's shape and that those columns are finite with at least `min_rows` rows.
pub(crate) fn checked_columns(
    f: &ActionFragment,
    cfg: &ControllersConfig,
    min_rows: usize,
) -> Result<(Vec<usize>, Vec<usize>, Vec<usize>)> {
    let bcols = f.columns(&cfg.base_features)?;
    let acols = f.columns(&cfg.arm_features)?;
    let fcols = f.columns(&cfg.finger_features)?;
    let mut used = bcols.clone();
    used.extend(&acols);
    used.extend(&fcols);
    f.check(&used, min_rows)?;
    Ok((bcols, acols, fcols))
}

/// Fits one DMP, mapping errors to the action and part.
pub(crate) fn fit_dmp(
    action: &str,
    part: &str,
    cfg: &DmpConfig,
    demos: &[Trajectory],
) -> Result<Dmp> {
    Dmp::fit(cfg, demos).map_err(|e| dmp_err(action, part.to_string(), e))
}

/// Base pose rows `(x, y, yaw)` of a fragment, yaw unwrapped.
pub(crate) fn base_poses(f: &ActionFragment, cols: &[usize]) -> Vec<[f64; 3]> {
    let mut yaw: Vec<f64> = f.rows.iter().map(|r| r[cols[2]]).collect();
    unwrap_angles(&mut yaw);
    f.rows
        .iter()
        .zip(yaw)
        .map(|(r, th)| [r[cols[0]], r[cols[1]], th])
        .collect()
}

/// The grip force the demos commanded: the median of the grip-force command over the steps
/// where the gripper was commanded closed (`None` if the fragments carry no such commands).
pub(crate) fn learned_grip_force<'a>(
    frags: impl IntoIterator<Item = &'a ActionFragment>,
    cfg: &ControllersConfig,
) -> Option<f64> {
    let mut v = Vec::new();
    for f in frags {
        let (Ok(close), Ok(force)) = (
            f.column(&cfg.gripper_close_command),
            f.column(&cfg.grip_force_command),
        ) else {
            continue;
        };
        for r in &f.rows {
            if r[close] > 0.5 && r[force].is_finite() && r[force] > 0.0 {
                v.push(r[force]);
            }
        }
    }
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    Some(v[v.len() / 2])
}

/// A DMP error of one action and part, as this crate's error.
pub(crate) fn dmp_err(
    action: &str,
    context: String,
    e: planguard_dmp::DmpError,
) -> ControllersError {
    ControllersError::Dmp {
        action: action.to_string(),
        context,
        source: Box::new(e),
    }
}
