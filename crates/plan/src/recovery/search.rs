//! The search for a lost cube the camera did not see come to rest: turn in place towards
//! where it was last seen, then hold still so the camera can settle on it.
//!
//! Why a hand-written motion and not one of the plan's controllers: a turn on the spot is no
//! action of the task (no demonstration shows one), and the learned move replays the demos'
//! way in from far off. It changes nothing but the base heading: arm and torso are held, the
//! gripper stays open.

use planguard_sim::{
    wrap_angle, ActionController, ActionTargets, ControlOutput, Observation, RobotCommand,
};

/// Turn rate gain (1/s) and limit (rad/s): a slow turn, so the camera's estimate is not
/// blurred.
const TURN_GAIN: f64 = 1.5;
const MAX_TURN: f64 = 0.6;

/// Heading error (rad) at which the turn counts as done.
const FACING: f64 = 0.03;

/// Time (s) held still after the turn, for the camera (its resting estimate needs 8 of the
/// last 25 samples: half a second at 50 Hz).
const LOOK_S: f64 = 1.0;

/// Turns the base in place to the targets' base-goal heading, then holds still for
/// [`LOOK_S`].
pub(crate) struct Search {
    yaw: f64,
    hold: (f64, [f64; 7]),
    facing_since: Option<f64>,
}

impl Search {
    pub(crate) fn new() -> Self {
        Self {
            yaw: 0.0,
            hold: (0.0, [0.0; 7]),
            facing_since: None,
        }
    }
}

impl ActionController for Search {
    fn start(&mut self, obs: &Observation, targets: &ActionTargets) {
        self.yaw = targets.base_goal.yaw;
        self.hold = (obs.torso, obs.q);
        self.facing_since = None;
    }

    fn step(&mut self, obs: &Observation) -> ControlOutput {
        let mut cmd = RobotCommand::hold(self.hold.0, self.hold.1);
        let err = wrap_angle(self.yaw - obs.loc[2]);
        if err.abs() > FACING {
            self.facing_since = None;
            cmd.base_omega = (TURN_GAIN * err).clamp(-MAX_TURN, MAX_TURN);
        } else if self.facing_since.is_none() {
            self.facing_since = Some(obs.time);
        }
        let done = self.facing_since.is_some_and(|t| obs.time - t >= LOOK_S);
        ControlOutput { command: cmd, done }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use planguard_sim::{ActionKind, Pose2};

    fn obs(time: f64, yaw: f64) -> Observation {
        Observation {
            time,
            odom: [0.0; 3],
            odom_twist: [0.0; 2],
            loc: [1.0, 2.0, yaw],
            torso: 0.1,
            q: [0.0; 7],
            dq: [0.0; 7],
            effort: [0.0; 7],
            finger_pos: [0.05; 2],
            finger_effort: [0.0; 2],
            wrist_ft: [0.0; 6],
            perception: None,
        }
    }

    #[test]
    fn turns_towards_the_heading_then_looks_before_it_ends() {
        let mut s = Search::new();
        let t = ActionTargets {
            kind: ActionKind::Move,
            name: "recover_search".into(),
            target: String::new(),
            table: String::new(),
            base_goal: Pose2 {
                x: 1.0,
                y: 2.0,
                yaw: 3.0,
            },
            cube: None,
            cube_pos: None,
            cube_yaw: 0.0,
            cube_size: 0.05,
            place_point: None,
        };
        s.start(&obs(0.0, -3.0), &t);
        // From -3 to 3 rad the short way is through pi: a turn to the right, at the limit.
        let out = s.step(&obs(0.0, -3.0));
        assert!(out.command.base_omega < 0.0 && out.command.base_omega >= -MAX_TURN);
        assert_eq!(out.command.base_v, 0.0);
        assert!(!out.done);
        let out = s.step(&obs(5.0, 3.0));
        assert_eq!(out.command.base_omega, 0.0);
        assert!(!out.done);
        assert!(!s.step(&obs(5.5, 3.0)).done);
        assert!(s.step(&obs(6.0, 3.0)).done);
    }
}
