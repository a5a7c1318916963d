//! Tracking a base-pose DMP with a differential-drive (unicycle) robot.
//!
//! A DMP over `(x, y, yaw)` gives a desired pose and velocity each tick; a differential-drive
//! base can only drive forward/backward and turn. [`UnicycleTracker`] turns the reference and
//! the measured pose into a `(linear, angular)` velocity command (Kanayama et al. 1990).

use crate::error::{DmpError, Result};
use crate::runner::DmpState;
use crate::trajectory::{unwrap_angles, wrap_angle, Trajectory};

/// Expresses the planar pose `pose = [x, y, yaw]` (map frame) in the frame of `frame` (also a
/// map-frame pose): the result is where `pose` is as seen from `frame`. Yaw is not wrapped.
pub fn pose_to_frame(pose: [f64; 3], frame: [f64; 3]) -> [f64; 3] {
    let (s, c) = frame[2].sin_cos();
    let (dx, dy) = (pose[0] - frame[0], pose[1] - frame[1]);
    [c * dx + s * dy, -s * dx + c * dy, pose[2] - frame[2]]
}

/// The inverse of [`pose_to_frame`]: a pose given in the frame of `frame` back in the map frame.
pub fn pose_from_frame(local: [f64; 3], frame: [f64; 3]) -> [f64; 3] {
    let (s, c) = frame[2].sin_cos();
    [
        frame[0] + c * local[0] - s * local[1],
        frame[1] + s * local[0] + c * local[1],
        local[2] + frame[2],
    ]
}

/// A velocity `[x', y', yaw']` given in the frame of `frame` back in the map frame (the linear
/// part is rotated, the turn rate is unchanged).
pub fn velocity_from_frame(local: [f64; 3], frame: [f64; 3]) -> [f64; 3] {
    let (s, c) = frame[2].sin_cos();
    [
        c * local[0] - s * local[1],
        s * local[0] + c * local[1],
        local[2],
    ]
}

/// Re-expresses a base-pose demo (DoFs `[x, y, yaw]` at indices `dofs`) in the frame of its own
/// last pose, so that it ends at `(0, 0, 0)`; yaw is unwrapped first.
///
/// Why: a DMP fitted in map coordinates moves `x`, `y` and `yaw` independently when the goal
/// moves, so the added displacement can be sideways to the robot's heading, which a
/// differential-drive base cannot follow (the test `tests/unicycle.rs` measures 9 cm of final
/// error for a goal moved by 0.36 m and turned by 0.2 rad, against 5 mm in the goal frame).
/// Fitted in the goal frame and rolled out from the
/// robot's start expressed in the new goal's frame (goal `(0, 0, 0)`), the DMP keeps the demo's
/// final approach to the goal; map back with [`pose_from_frame`] and [`velocity_from_frame`].
pub fn to_goal_frame(demo: &Trajectory, dofs: [usize; 3]) -> Result<Trajectory> {
    let n = demo.dof();
    if let Some(&bad) = dofs.iter().find(|&&d| d >= n) {
        return Err(DmpError::InvalidArgument {
            what: "base pose DoF index",
            message: format!("{bad} is out of range for `{}` ({n} DoFs)", demo.source()),
        });
    }
    let mut yaw = demo.column(dofs[2]);
    unwrap_angles(&mut yaw);
    let last = demo.samples()[demo.len() - 1].clone();
    let frame = [last[dofs[0]], last[dofs[1]], yaw[yaw.len() - 1]];
    let rows = demo
        .samples()
        .iter()
        .zip(&yaw)
        .map(|(row, &th)| {
            let local = pose_to_frame([row[dofs[0]], row[dofs[1]], th], frame);
            let mut out = row.clone();
            for (k, &d) in dofs.iter().enumerate() {
                out[d] = local[k];
            }
            out
        })
        .collect();
    Trajectory::with_source(
        demo.names().to_vec(),
        demo.times().to_vec(),
        rows,
        format!("{} (goal frame)", demo.source()),
    )
}

/// A velocity command for a differential-drive base.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnicycleCommand {
    /// Forward speed in m/s (negative: backwards).
    pub linear: f64,
    /// Turn rate in rad/s (positive: counter-clockwise).
    pub angular: f64,
}

/// The Kanayama tracking law with speed limits:
/// errors in the robot frame `e_x` (ahead), `e_y` (left), `e_yaw`; reference speed
/// `v_r = x_r' cos yaw_r + y_r' sin yaw_r` and turn rate `w_r = yaw_r'`;
/// `linear = v_r cos e_yaw + k_x e_x`, `angular = w_r + v_r k_y e_y + k_yaw sin e_yaw`,
/// each clamped to its limit. Stable for references a unicycle can follow (paths from
/// demonstrations driven by a unicycle, and their DMP generalisations, are such references up
/// to small sideways components, which `k_y` corrects while moving).
///
/// ```
/// use planguard_dmp::UnicycleTracker;
/// let tracker = UnicycleTracker::default();
/// // Reference 0.1 m ahead, driving forward at 0.5 m/s: speed up a little, no turn.
/// let cmd = tracker.command([0.1, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0]);
/// assert!(cmd.linear > 0.5 && cmd.angular.abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnicycleTracker {
    /// Gain on the along-track error, 1/s. Default 3.
    pub k_x: f64,
    /// Gain on the cross-track error, 1/m^2 (multiplied by the reference speed). Default 30
    /// (10 leaves about 5 cm of sideways error at the end of a moved-goal approach; 30 about 5 mm).
    pub k_y: f64,
    /// Gain on the heading error, 1/s. Default 6.
    pub k_yaw: f64,
    /// Largest forward/backward speed, m/s. Default 1.0 (the Fetch base's top speed).
    pub max_linear: f64,
    /// Largest turn rate, rad/s. Default 1.5.
    pub max_angular: f64,
}

impl Default for UnicycleTracker {
    fn default() -> Self {
        Self {
            k_x: 3.0,
            k_y: 30.0,
            k_yaw: 6.0,
            max_linear: 1.0,
            max_angular: 1.5,
        }
    }
}

impl UnicycleTracker {
    /// Checks that gains are finite and >= 0 and limits finite and > 0.
    pub fn validate(&self) -> Result<()> {
        for (what, v) in [("k_x", self.k_x), ("k_y", self.k_y), ("k_yaw", self.k_yaw)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(DmpError::InvalidArgument {
                    what,
                    message: format!("must be finite and >= 0, got {v}"),
                });
            }
        }
        for (what, v) in [
            ("max_linear", self.max_linear),
            ("max_angular", self.max_angular),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(DmpError::InvalidArgument {
                    what,
                    message: format!("must be finite and > 0, got {v}"),
                });
            }
        }
        Ok(())
    }

    /// The command that makes the robot at `pose` = `[x, y, yaw]` track the reference pose
    /// `reference` with velocity `reference_velocity` (`[x', y', yaw']`, map frame). Yaw values
    /// may be wrapped or unwrapped.
    pub fn command(
        &self,
        reference: [f64; 3],
        reference_velocity: [f64; 3],
        pose: [f64; 3],
    ) -> UnicycleCommand {
        let (dx, dy) = (reference[0] - pose[0], reference[1] - pose[1]);
        let (s, c) = pose[2].sin_cos();
        let e_x = c * dx + s * dy;
        let e_y = -s * dx + c * dy;
        let e_yaw = wrap_angle(reference[2] - pose[2]);
        let (sr, cr) = reference[2].sin_cos();
        let v_r = reference_velocity[0] * cr + reference_velocity[1] * sr;
        let w_r = reference_velocity[2];
        let linear = v_r * e_yaw.cos() + self.k_x * e_x;
        let angular = w_r + v_r * self.k_y * e_y + self.k_yaw * e_yaw.sin();
        UnicycleCommand {
            linear: linear.clamp(-self.max_linear, self.max_linear),
            angular: angular.clamp(-self.max_angular, self.max_angular),
        }
    }

    /// [`UnicycleTracker::command`] with the reference taken from a base-pose DMP's state, whose
    /// DoFs `x_dof`, `y_dof`, `yaw_dof` index `x`, `y`, `yaw` (0, 1, 2 for
    /// [`crate::BASE_POSE_DOFS`]).
    pub fn command_from_state(
        &self,
        state: &DmpState,
        [x_dof, y_dof, yaw_dof]: [usize; 3],
        pose: [f64; 3],
    ) -> Result<UnicycleCommand> {
        let n = state.position.len();
        if let Some(&bad) = [x_dof, y_dof, yaw_dof].iter().find(|&&d| d >= n) {
            return Err(DmpError::InvalidArgument {
                what: "base pose DoF index",
                message: format!("{bad} is out of range for a {n}-DoF state"),
            });
        }
        let p = &state.position;
        let v = &state.velocity;
        Ok(self.command(
            [p[x_dof], p[y_dof], p[yaw_dof]],
            [v[x_dof], v[y_dof], v[yaw_dof]],
            pose,
        ))
    }
}
