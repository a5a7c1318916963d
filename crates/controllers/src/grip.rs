//! Grip-effort feedback: the learned controllers close the fingers hard enough that the finger
//! effort sensors read what they read in the demos.
//!
//! Why: a finger's push is its command times a gain that varies from robot to robot and
//! episode to episode (the world draws it per episode, `physics.grip_force_gain`, about
//! 0.95 +- 0.28). The demos command about 20 N, so on a weak-gain episode the learned grip
//! pushes 4-8 N and the cube slides out of the fingers as the arm lifts (the slips traced in
//! docs/controllers.md). The finger effort sensors read about a quarter of the actual push,
//! linearly (41 SeR picks: 2.0 N at 8.2 N, 5.0 N at 20 N, 7.6 N at 30 N), so the ratio of the
//! effort read to the force commanded measures the gain. [`GripServo`] measures it while the
//! fingers rest on a cube and raises the command until the effort reads the demos' typical
//! holding effort ([`learned_grip_effort`]), never below the learned force and never above the
//! fingers' 60 N. The detectors then see the finger efforts the demos showed them, which a
//! fixed firmer grip (`grip_margin`) does not give.
//!
//! What it cannot do: a cube too heavy or too slippery for the demos' effort still slips (the
//! effort says how hard the fingers push, not whether that is enough).

use super::config::{ControllersConfig, MAX_GRIP_FORCE};
use super::fragments::ActionFragment;
use planguard_sim::{ActionController, ActionTargets, ControlOutput, GripperCommand, Observation};
use std::sync::{Arc, Mutex};

/// Fingers more than this far open each (m) while commanded closed rest on something (they
/// close to 0 on nothing; the smallest cubes hold them about 2 cm open).
pub const HOLDING_OPENING: f64 = 0.005;
/// The fingers count as resting when their mean opening moved less than this in one control
/// step (m).
pub const RESTING_MOTION: f64 = 0.0005;
/// Resting samples of effort per newton averaged before the command is raised.
pub const GAIN_SAMPLES: usize = 5;
/// After the fingers lost a cube they held (they closed past it while still commanded closed),
/// the rest of the execution servos to this times the holding effort: the cube needed more
/// than the demos' grip (a slippery or heavy one), so a re-grasp grips firmer.
pub const SLIP_BOOST: f64 = 2.0;
/// Fewest resting closed samples in the demos for a learned holding effort.
const MIN_DEMO_SAMPLES: usize = 20;

/// The fingers' mean opening (m).
pub(crate) fn mean_opening(fingers: [f64; 2]) -> f64 {
    0.5 * (fingers[0] + fingers[1])
}

/// Whether fingers at `opening`, after `last` one step before, rest on something (the test
/// both the run-time samples and the demos' holding effort use).
fn rests_on_something(opening: f64, last: Option<f64>) -> bool {
    opening > HOLDING_OPENING && last.is_some_and(|o| (opening - o).abs() < RESTING_MOTION)
}

/// Whether fingers at `opening` have closed past a cube they held (the test both the
/// re-grasp of [`crate::ArmController`] and the [`SLIP_BOOST`] use).
pub(crate) fn closed_past(opening: f64) -> bool {
    opening < 0.5 * HOLDING_OPENING
}

/// One execution's measurement of the gripper's effort per newton commanded, shared by the
/// controllers of its actions (a transport goes on from the gain the pick measured). Make one
/// per execution: the gain is the episode's.
#[derive(Debug, Clone, Default)]
pub struct GripEstimate(Arc<Mutex<GripState>>);

#[derive(Debug, Default)]
struct GripState {
    /// The close force commanded at the previous control step (the effort read now answers it).
    last_force: Option<f64>,
    /// The mean finger opening at the previous step.
    last_opening: Option<f64>,
    /// The latest resting samples of effort / force.
    samples: Vec<f64>,
    /// Whether the fingers have rested on something since the gripper was last commanded open.
    held: bool,
    /// Whether the fingers lost a cube they held: the target is [`SLIP_BOOST`] times higher.
    slipped: bool,
}

impl GripState {
    fn effort_per_newton(&self) -> Option<f64> {
        (self.samples.len() >= GAIN_SAMPLES)
            .then(|| self.samples.iter().sum::<f64>() / self.samples.len() as f64)
    }
}

impl GripEstimate {
    /// A fresh estimate (nothing measured).
    pub fn new() -> Self {
        Self::default()
    }

    /// The measured effort per newton commanded (mean of the latest [`GAIN_SAMPLES`] resting
    /// samples), once that many were taken.
    pub fn effort_per_newton(&self) -> Option<f64> {
        self.0
            .lock()
            .expect("grip estimate lock")
            .effort_per_newton()
    }

    /// Whether the fingers lost a cube they held during this execution (then the holding
    /// effort is [`SLIP_BOOST`] times higher from then on).
    pub fn slipped(&self) -> bool {
        self.0.lock().expect("grip estimate lock").slipped
    }

    /// The close force for a controller's `learned` one and the holding effort `target`:
    /// [`servo_force`] at the measured gain, the target [`SLIP_BOOST`] times higher after a
    /// slip.
    fn force(&self, learned: f64, target: f64) -> f64 {
        let s = self.0.lock().expect("grip estimate lock");
        let boost = if s.slipped { SLIP_BOOST } else { 1.0 };
        servo_force(learned, target * boost, s.effort_per_newton())
    }

    /// Reads one observation: a resting closed grip on something adds a sample; fingers that
    /// close past what they held mark a slip.
    fn observe(&self, obs: &Observation) {
        let mut s = self.0.lock().expect("grip estimate lock");
        let opening = mean_opening(obs.finger_pos);
        let resting = rests_on_something(opening, s.last_opening);
        if s.last_force.is_none() {
            s.held = false;
        } else if resting {
            s.held = true;
        } else if s.held && closed_past(opening) {
            s.held = false;
            s.slipped = true;
        }
        if let (Some(f), true) = (s.last_force, resting) {
            let effort = 0.5 * (obs.finger_effort[0] + obs.finger_effort[1]);
            if f > 0.0 && effort.is_finite() {
                s.samples.push(effort.max(0.0) / f);
                if s.samples.len() > GAIN_SAMPLES {
                    s.samples.remove(0);
                }
            }
        }
        s.last_opening = Some(opening);
    }

    /// Records the command sent this step.
    fn commanded(&self, gripper: &GripperCommand) {
        let mut s = self.0.lock().expect("grip estimate lock");
        s.last_force = match gripper {
            GripperCommand::Close { force } => Some(*force),
            GripperCommand::Open => None,
        };
    }
}

/// The force that makes the effort read `target` at `effort_per_newton`, at least `learned`
/// and at most [`MAX_GRIP_FORCE`] (`learned` when nothing is measured yet).
pub fn servo_force(learned: f64, target: f64, effort_per_newton: Option<f64>) -> f64 {
    match effort_per_newton {
        Some(k) if k > 0.0 => (target / k).clamp(learned, MAX_GRIP_FORCE.max(learned)),
        Some(_) => MAX_GRIP_FORCE.max(learned),
        None => learned,
    }
}

/// Wraps a learned controller: its close commands are raised so the finger effort reads
/// `target` (see the module docs); open commands pass unchanged.
pub struct GripServo {
    inner: Box<dyn ActionController>,
    target: f64,
    estimate: GripEstimate,
    factor: f64,
}

impl GripServo {
    /// `inner` with its grip servoed to the holding effort `target` (N, as the sensors read),
    /// measuring into the execution's `estimate`.
    pub fn new(inner: Box<dyn ActionController>, target: f64, estimate: GripEstimate) -> Self {
        Self {
            inner,
            target,
            estimate,
            factor: 1.0,
        }
    }

    /// This servo gripping `factor` times as firmly: the learned force and the holding effort
    /// it aims at both scaled, the command at most the fingers' [`MAX_GRIP_FORCE`]. Why here
    /// and not by scaling its commands afterwards: the servo divides the effort it reads by
    /// the force it commanded, so a force scaled after it read as a stronger finger and the
    /// servo lowered its own command to match (recovery's re-grasps squeezed no harder).
    pub fn scaled(mut self, factor: f64) -> Self {
        self.factor = factor;
        self
    }
}

impl ActionController for GripServo {
    fn start(&mut self, obs: &Observation, targets: &ActionTargets) {
        self.inner.start(obs, targets);
    }

    fn step(&mut self, obs: &Observation) -> ControlOutput {
        self.estimate.observe(obs);
        let mut out = self.inner.step(obs);
        if let GripperCommand::Close { force } = out.command.gripper {
            let k = self.factor;
            out.command.gripper = GripperCommand::Close {
                force: self
                    .estimate
                    .force(force * k, self.target * k)
                    .min(MAX_GRIP_FORCE.max(force)),
            };
        }
        self.estimate.commanded(&out.command.gripper);
        out
    }
}

/// The demos' holding effort: the `cfg.grip_feedback` quantile of the finger effort (mean of
/// the two fingers) over the fragments' steps where the gripper was commanded closed and the
/// fingers rested on something, as [`GripEstimate`] samples them. `None` when the fragments
/// carry no such steps (fewer than 20: no commands, or no effort sensors), grip feedback is
/// off, or the grip force is fixed (`cfg.grip_force`).
pub fn learned_grip_effort<'a>(
    frags: impl IntoIterator<Item = &'a ActionFragment>,
    cfg: &ControllersConfig,
) -> Option<f64> {
    let q = cfg.grip_feedback.filter(|_| cfg.grip_force.is_none())?;
    let mut v = Vec::new();
    for f in frags {
        let cols = (
            f.column(&cfg.gripper_close_command),
            f.column(&cfg.finger_features[0]),
            f.column(&cfg.finger_features[1]),
            f.column(&cfg.finger_effort_features[0]),
            f.column(&cfg.finger_effort_features[1]),
        );
        let (Ok(close), Ok(p0), Ok(p1), Ok(e0), Ok(e1)) = cols else {
            continue;
        };
        let mut last: Option<f64> = None;
        for r in &f.rows {
            let opening = mean_opening([r[p0], r[p1]]);
            let effort = 0.5 * (r[e0] + r[e1]);
            if r[close] > 0.5 && rests_on_something(opening, last) && effort.is_finite() {
                v.push(effort);
            }
            last = Some(opening);
        }
    }
    if v.len() < MIN_DEMO_SAMPLES {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let m = v[((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize];
    (m > 0.0).then_some(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use planguard_sim::RobotCommand;

    #[test]
    fn servo_force_raises_a_weak_grip_to_the_target_but_never_lowers_or_exceeds_the_limit() {
        // Effort 0.1 N per N commanded: 20 N reads 2 N; the demos read 5 N -> 50 N.
        assert_eq!(servo_force(20.0, 5.0, Some(0.1)), 50.0);
        // A strong gain reads more than the target already: keep the learned force.
        assert_eq!(servo_force(20.0, 5.0, Some(0.4)), 20.0);
        // A gain near zero: the fingers' limit.
        assert_eq!(servo_force(20.0, 5.0, Some(0.01)), MAX_GRIP_FORCE);
        assert_eq!(servo_force(20.0, 5.0, Some(0.0)), MAX_GRIP_FORCE);
        // Nothing measured yet: the learned force.
        assert_eq!(servo_force(20.0, 5.0, None), 20.0);
    }

    /// A controller that always commands a 20 N close.
    struct Closing;
    impl ActionController for Closing {
        fn start(&mut self, _: &Observation, _: &ActionTargets) {}
        fn step(&mut self, obs: &Observation) -> ControlOutput {
            let mut command = RobotCommand::hold(obs.torso, obs.q);
            command.gripper = GripperCommand::Close { force: 20.0 };
            ControlOutput {
                command,
                done: false,
            }
        }
    }

    fn obs(opening: f64, effort: f64) -> Observation {
        Observation {
            time: 0.0,
            odom: [0.0; 3],
            odom_twist: [0.0; 2],
            loc: [0.0; 3],
            torso: 0.2,
            q: [0.0; 7],
            dq: [0.0; 7],
            effort: [0.0; 7],
            finger_pos: [opening; 2],
            finger_effort: [effort; 2],
            wrist_ft: [0.0; 6],
            perception: None,
        }
    }

    fn force(out: &ControlOutput) -> f64 {
        match out.command.gripper {
            GripperCommand::Close { force } => force,
            GripperCommand::Open => panic!("open"),
        }
    }

    #[test]
    fn the_servo_measures_a_resting_grip_then_raises_the_command_and_the_next_action_keeps_it() {
        let est = GripEstimate::new();
        let mut pick = GripServo::new(Box::new(Closing), 5.0, est.clone());
        // Closing on nothing yet (fingers moving): no samples, the learned force.
        for k in 0..10 {
            let out = pick.step(&obs(0.05 - 0.003 * k as f64, 0.0));
            assert_eq!(force(&out), 20.0);
        }
        // Resting on a cube (from the second step: the first still moved), the sensors
        // reading 0.1 N per N commanded (2 N at 20 N): after GAIN_SAMPLES samples, 50 N,
        // which reads the target 5 N.
        let mut effort = 0.0;
        let mut forces = Vec::new();
        for _ in 0..GAIN_SAMPLES + 5 {
            let f = force(&pick.step(&obs(0.025, effort)));
            effort = 0.1 * f;
            forces.push(f);
        }
        assert_eq!(forces[..GAIN_SAMPLES], [20.0; GAIN_SAMPLES]);
        for f in &forces[GAIN_SAMPLES..] {
            assert!((f - 50.0).abs() < 1e-9, "{forces:?}");
        }
        // The next action's controller starts from the pick's measurement.
        let mut transport = GripServo::new(Box::new(Closing), 5.0, est);
        for _ in 0..20 {
            let f = force(&transport.step(&obs(0.025, effort)));
            effort = 0.1 * f;
            assert!((f - 50.0).abs() < 1e-9, "{f}");
        }
    }

    #[test]
    fn fingers_that_close_past_a_held_cube_double_the_target() {
        let est = GripEstimate::new();
        let mut s = GripServo::new(Box::new(Closing), 2.5, est.clone());
        let mut effort = 0.0;
        for _ in 0..GAIN_SAMPLES + 2 {
            effort = 0.1 * force(&s.step(&obs(0.025, effort)));
        }
        assert!(!est.slipped());
        // The cube slides out: the fingers close to nothing.
        for k in 0..5 {
            s.step(&obs(0.02 - 0.005 * k as f64, 0.0));
        }
        assert!(est.slipped());
        // A re-grasp rests on the cube again: the servo now aims at twice the effort.
        let mut f = 0.0;
        for _ in 0..GAIN_SAMPLES + 2 {
            f = force(&s.step(&obs(0.025, effort)));
            effort = 0.1 * f;
        }
        assert!((f - 25.0 * SLIP_BOOST).abs() < 1e-9, "{f}");
    }

    /// Regression (session 19): recovery's firmer re-grasp scaled the servo's commands after
    /// it, the servo read the scaled force as a stronger finger and lowered its own command,
    /// so a re-fetched cube was held no firmer than the first time (in seed 1's SeR recovery
    /// row, 3 of the 8 executions recovery did not complete dropped the re-fetched cube
    /// again). Scaled inside, the grip is twice the servo's.
    #[test]
    fn regression_a_re_grasp_scaled_after_the_servo_squeezed_no_harder() {
        // The sensors read 0.1 N per N at the fingers; the learned force is 20 N.
        let settle = |target: f64, inside: f64, after: f64| {
            let est = GripEstimate::new();
            let mut s = GripServo::new(Box::new(Closing), target, est).scaled(inside);
            let (mut effort, mut f) = (0.0, 0.0);
            for _ in 0..3 * GAIN_SAMPLES {
                f = (force(&s.step(&obs(0.025, effort))) * after).min(MAX_GRIP_FORCE);
                effort = 0.1 * f;
            }
            f
        };
        // A weak finger: the servo raises 20 N to 40 N to read 4 N.
        assert!((settle(4.0, 1.0, 1.0) - 40.0).abs() < 1e-9);
        // Doubled after the servo (the old way): the servo reads 0.2 N per N, halves its own
        // command, and the fingers push the same 40 N.
        assert!((settle(4.0, 1.0, 2.0) - 40.0).abs() < 1e-9);
        // Doubled inside: 80 N wanted, the fingers' 60 N limit given.
        assert_eq!(settle(4.0, 2.0, 1.0), MAX_GRIP_FORCE);
        // Below the limit, exactly twice the servo's grip.
        assert!((settle(2.5, 1.0, 1.0) - 25.0).abs() < 1e-9);
        assert!((settle(2.5, 2.0, 1.0) - 50.0).abs() < 1e-9);
    }

    #[test]
    fn fully_closed_fingers_give_no_samples() {
        let est = GripEstimate::new();
        let mut s = GripServo::new(Box::new(Closing), 5.0, est.clone());
        for _ in 0..20 {
            assert_eq!(force(&s.step(&obs(0.0, 0.1))), 20.0);
        }
        assert_eq!(est.effort_per_newton(), None);
    }
}
