//! Step-wise DMP execution for closed loop: state, runner, rollout spec and coupling terms.

use crate::dmp::{Dmp, MAX_ROLLOUT_SAMPLES};
use crate::error::{DmpError, Result};
use crate::trajectory::{nearest_equivalent_angle, Trajectory};

/// Internal integration substeps per `tau`: `step(dt)` splits `dt` into RK4 substeps no longer
/// than `tau / SUBSTEPS_PER_TAU`, so any caller `dt` (even one longer than the motion's fastest
/// time constant) integrates accurately and stably.
pub const SUBSTEPS_PER_TAU: f64 = 500.0;

/// What a rollout should do; every unset field defaults to the demos' mean.
///
/// ```
/// use planguard_dmp::RolloutSpec;
/// let spec = RolloutSpec::new().with_goal(vec![1.0, 2.0, 0.5]).with_duration(3.0).with_dt(0.02);
/// assert_eq!(spec.start, None);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutSpec {
    /// Start position `y0` (default: the demos' mean start).
    pub start: Option<Vec<f64>>,
    /// Goal `g` (default: the demos' mean goal). Angular DoFs: see [`Dmp::resolve_goal`].
    pub goal: Option<Vec<f64>>,
    /// Duration `tau` in seconds (default: the demos' mean duration). Temporal scaling: twice
    /// the duration gives the same path at half the speed.
    pub duration: Option<f64>,
    /// Initial velocity (default: at rest).
    pub start_velocity: Option<Vec<f64>>,
    /// Output sampling period of [`Dmp::rollout`] in seconds (default 0.01). Does not affect
    /// accuracy: integration substeps are bounded by [`SUBSTEPS_PER_TAU`].
    pub dt: f64,
}

impl Default for RolloutSpec {
    fn default() -> Self {
        Self {
            start: None,
            goal: None,
            duration: None,
            start_velocity: None,
            dt: 0.01,
        }
    }
}

impl RolloutSpec {
    /// All defaults (the demos' mean start, goal and duration, dt 0.01 s).
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets the start.
    pub fn with_start(mut self, start: Vec<f64>) -> Self {
        self.start = Some(start);
        self
    }

    /// Sets the goal.
    pub fn with_goal(mut self, goal: Vec<f64>) -> Self {
        self.goal = Some(goal);
        self
    }

    /// Sets the duration in seconds.
    pub fn with_duration(mut self, duration: f64) -> Self {
        self.duration = Some(duration);
        self
    }

    /// Sets the initial velocity.
    pub fn with_start_velocity(mut self, velocity: Vec<f64>) -> Self {
        self.start_velocity = Some(velocity);
        self
    }

    /// Sets the output sampling period.
    pub fn with_dt(mut self, dt: f64) -> Self {
        self.dt = dt;
        self
    }
}

/// The DMP's state at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct DmpState {
    /// Time since the start of the motion, in seconds.
    pub t: f64,
    /// Canonical-system phase `x` (1 at the start, decaying to `exp(-alpha_x)` at `t = tau`).
    pub phase: f64,
    /// Desired positions, one per DoF.
    pub position: Vec<f64>,
    /// Desired velocities (per second).
    pub velocity: Vec<f64>,
    /// Desired accelerations (per second squared), including coupling terms.
    pub acceleration: Vec<f64>,
}

/// What a [`CouplingTerm`] sees: the current instant of the DMP.
#[derive(Debug, Clone, Copy)]
pub struct CouplingContext<'a> {
    /// Time since the start, seconds.
    pub t: f64,
    /// Phase `x`.
    pub phase: f64,
    /// Current duration `tau` (seconds).
    pub tau: f64,
    /// Positions.
    pub position: &'a [f64],
    /// Velocities (per second).
    pub velocity: &'a [f64],
    /// Start `y0`.
    pub start: &'a [f64],
    /// Goal `g` (already resolved for angular DoFs).
    pub goal: &'a [f64],
}

/// A hook to add accelerations to the DMP (obstacle avoidance, via-points, joint-limit
/// repulsion, ...), evaluated at every integration stage.
///
/// `add_acceleration` adds its term, in physical units (`y''`, per second squared), to `out`
/// (one entry per DoF, already holding other terms). Any `Fn(&CouplingContext, &mut [f64]) +
/// Send` closure is a coupling term:
///
/// ```
/// use planguard_dmp::{CouplingContext, DmpRunner};
/// // A weak pull of DoF 0 towards 0.5 (a soft via-point), only in the first half of the motion.
/// let pull = |c: &CouplingContext, out: &mut [f64]| {
///     if c.t < 0.5 * c.tau { out[0] += 4.0 * (0.5 - c.position[0]); }
/// };
/// # fn take(_: impl planguard_dmp::CouplingTerm) {}
/// # take(pull);
/// ```
pub trait CouplingTerm: Send {
    /// Adds this term's acceleration to `out`.
    fn add_acceleration(&self, ctx: &CouplingContext<'_>, out: &mut [f64]);
}

impl<F> CouplingTerm for F
where
    F: Fn(&CouplingContext<'_>, &mut [f64]) + Send,
{
    fn add_acceleration(&self, ctx: &CouplingContext<'_>, out: &mut [f64]) {
        self(ctx, out)
    }
}

/// Obstacle avoidance for 2 or 3 position DoFs by steering (Hoffmann et al. 2009, eq. 9):
/// `phi = gamma R v theta exp(-beta theta)` added to `tau^2 y''`, where `v = tau y'`, `theta` is
/// the angle between the velocity and the direction to the obstacle, and `R` turns the velocity
/// by 90 degrees away from the obstacle. It bends the path around a point obstacle without
/// changing the goal; it acts only while the obstacle is ahead (theta < 90 degrees matter most).
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleAvoidance {
    /// Indices of the position DoFs (2 for a plane, e.g. base x and y; or 3).
    pub dofs: Vec<usize>,
    /// Obstacle position in those DoFs' coordinates.
    pub obstacle: Vec<f64>,
    /// Steering gain `gamma` (default 1000, as in the paper by Hoffmann et al.).
    pub gamma: f64,
    /// Angular decay `beta` (default 20 / pi).
    pub beta: f64,
}

impl ObstacleAvoidance {
    /// An obstacle at `obstacle` for the position DoFs `dofs`, with the default gains.
    pub fn new(dofs: Vec<usize>, obstacle: Vec<f64>) -> Self {
        Self {
            dofs,
            obstacle,
            gamma: 1000.0,
            beta: 20.0 / std::f64::consts::PI,
        }
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

impl CouplingTerm for ObstacleAvoidance {
    fn add_acceleration(&self, ctx: &CouplingContext<'_>, out: &mut [f64]) {
        let n = self.dofs.len().min(self.obstacle.len()).min(3);
        if n < 2 || self.dofs[..n].iter().any(|&d| d >= ctx.position.len()) {
            return;
        }
        let mut p = [0.0; 3];
        let mut v = [0.0; 3];
        for k in 0..n {
            p[k] = self.obstacle[k] - ctx.position[self.dofs[k]];
            v[k] = ctx.tau * ctx.velocity[self.dofs[k]];
        }
        let np = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        let nv = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if np < 1e-12 || nv < 1e-12 {
            return;
        }
        let cos = ((p[0] * v[0] + p[1] * v[1] + p[2] * v[2]) / (np * nv)).clamp(-1.0, 1.0);
        let theta = cos.acos();
        let mut r = cross(p, v);
        let nr = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
        if nr < 1e-12 * np * nv {
            // Heading straight at the obstacle: pick a fixed side (left in the plane) so the
            // result is deterministic.
            r = if n == 2 {
                [0.0, 0.0, 1.0]
            } else {
                let any = if v[0].abs() < 0.9 * nv {
                    [1.0, 0.0, 0.0]
                } else {
                    [0.0, 1.0, 0.0]
                };
                cross(v, any)
            };
        }
        let nr = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
        let axis = [r[0] / nr, r[1] / nr, r[2] / nr];
        let rv = cross(axis, v);
        let scale = self.gamma * theta * (-self.beta * theta).exp() / (ctx.tau * ctx.tau);
        for k in 0..n {
            out[self.dofs[k]] += scale * rv[k];
        }
    }
}

/// Step-wise execution of a [`Dmp`] for closed loop.
///
/// Create it with [`Dmp::runner`] (or [`DmpRunner::new`]); call [`DmpRunner::step`] with the
/// control period each tick and send [`DmpState::position`] / `velocity` to the robot's
/// controller. The runner owns a copy of the DMP, so it can be stored in a skill.
///
/// Closed loop, three ways (combine as needed):
/// - **Open loop** (the default): the DMP integrates its own state; the robot tracks it.
/// - **Measured-state feedback**: call [`DmpRunner::set_measured_state`] with the robot's
///   measured position (and optionally velocity) before `step`; the DMP then continues from
///   where the robot really is, so a pushed or lagging robot still converges to the goal along
///   a DMP-shaped path. Pass `None` for the velocity to keep the DMP's own (smoother) velocity
///   instead of a differenced measurement. With a phase-stop gain
///   ([`DmpRunner::set_phase_stop_gain`]) the phase also slows while the robot lags, so the
///   forcing term waits for it.
/// - **Re-targeting**: [`DmpRunner::set_goal`] moves the goal mid-motion (e.g. the table was
///   moved); the motion bends smoothly towards it (no position jump).
///
/// ```
/// use planguard_dmp::{Dmp, DmpConfig, RolloutSpec, Trajectory};
/// let times: Vec<f64> = (0..=100).map(|k| k as f64 * 0.01).collect();
/// let rows = times.iter().map(|t| vec![t * t * (3.0 - 2.0 * t)]).collect();
/// let dmp = Dmp::fit(&DmpConfig::default(), &[Trajectory::new(vec!["x".into()], times, rows)?])?;
/// let mut run = dmp.runner(&RolloutSpec::new())?;
/// while run.state().t < 0.5 { run.step(0.01)?; }
/// run.set_goal(&[2.0])?;                       // re-target half-way
/// run.set_measured_state(&[0.6], None)?;       // the robot is a bit ahead of the plan
/// while run.state().t < 3.0 { run.step(0.01)?; }
/// assert!((run.state().position[0] - 2.0).abs() < 1e-3);
/// # Ok::<(), planguard_dmp::DmpError>(())
/// ```
pub struct DmpRunner {
    dmp: Dmp,
    start: Vec<f64>,
    goal: Vec<f64>,
    goal_target: Vec<f64>,
    goal_filter: Option<f64>,
    tau: f64,
    state: DmpState,
    couplings: Vec<Box<dyn CouplingTerm>>,
    phase_stop_gain: f64,
    tracking_error: f64,
    psi: Vec<f64>,
}

impl std::fmt::Debug for DmpRunner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DmpRunner")
            .field("names", &self.dmp.names())
            .field("start", &self.start)
            .field("goal", &self.goal)
            .field("goal_target", &self.goal_target)
            .field("goal_filter", &self.goal_filter)
            .field("tau", &self.tau)
            .field("state", &self.state)
            .field("couplings", &self.couplings.len())
            .finish()
    }
}

fn check_vec(what: &'static str, v: &[f64], dof: usize) -> Result<()> {
    if v.len() != dof {
        return Err(DmpError::DimensionMismatch {
            what,
            expected: dof,
            found: v.len(),
        });
    }
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(DmpError::InvalidArgument {
            what,
            message: format!("contains a non-finite value ({x})"),
        });
    }
    Ok(())
}

fn check_positive(what: &'static str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(DmpError::InvalidArgument {
            what,
            message: format!("must be finite and > 0, got {v}"),
        })
    }
}

impl DmpRunner {
    /// Starts a motion at `t = 0`, phase 1, at `spec.start` (at rest unless
    /// `spec.start_velocity`), towards `spec.goal` over `spec.duration`.
    pub fn new(dmp: &Dmp, spec: &RolloutSpec) -> Result<Self> {
        let dof = dmp.dof();
        let start = spec
            .start
            .clone()
            .unwrap_or_else(|| dmp.default_start().to_vec());
        check_vec("start", &start, dof)?;
        let goal = spec
            .goal
            .clone()
            .unwrap_or_else(|| dmp.default_goal().to_vec());
        check_vec("goal", &goal, dof)?;
        let tau = spec.duration.unwrap_or(dmp.default_duration());
        check_positive("duration", tau)?;
        check_positive("dt", spec.dt)?;
        let velocity = spec.start_velocity.clone().unwrap_or(vec![0.0; dof]);
        check_vec("start_velocity", &velocity, dof)?;
        let goal = dmp.resolve_goal(&start, &goal);
        let mut runner = Self {
            dmp: dmp.clone(),
            start: start.clone(),
            goal_target: goal.clone(),
            goal,
            goal_filter: None,
            tau,
            state: DmpState {
                t: 0.0,
                phase: 1.0,
                position: start,
                velocity,
                acceleration: vec![0.0; dof],
            },
            couplings: Vec::new(),
            phase_stop_gain: 0.0,
            tracking_error: 0.0,
            psi: vec![0.0; dmp.basis().len()],
        };
        runner.refresh_acceleration();
        Ok(runner)
    }

    /// The current state.
    pub fn state(&self) -> &DmpState {
        &self.state
    }

    /// The DMP being run.
    pub fn dmp(&self) -> &Dmp {
        &self.dmp
    }

    /// The start `y0` of this motion.
    pub fn start(&self) -> &[f64] {
        &self.start
    }

    /// The goal the transformation system currently pulls to (angular DoFs resolved, see
    /// [`Dmp::resolve_goal`]). Equal to [`DmpRunner::goal_target`] unless a goal filter is
    /// moving it there.
    pub fn goal(&self) -> &[f64] {
        &self.goal
    }

    /// The goal last asked for (by the spec or [`DmpRunner::set_goal`]).
    pub fn goal_target(&self) -> &[f64] {
        &self.goal_target
    }

    /// The duration `tau` in seconds.
    pub fn duration(&self) -> f64 {
        self.tau
    }

    /// True once `t >= tau` (the nominal end; the state may still be settling onto the goal).
    pub fn is_finished(&self) -> bool {
        self.state.t >= self.tau
    }

    /// Largest absolute difference between the goal target and the current position over the
    /// DoFs.
    pub fn distance_to_goal(&self) -> f64 {
        self.goal_target
            .iter()
            .zip(&self.state.position)
            .map(|(g, y)| (g - y).abs())
            .fold(0.0, f64::max)
    }

    /// Adds a coupling term (obstacle avoidance, via-point, ...) evaluated from now on.
    pub fn add_coupling(&mut self, term: impl CouplingTerm + 'static) {
        self.couplings.push(Box::new(term));
        self.refresh_acceleration();
    }

    /// Removes all coupling terms.
    pub fn clear_couplings(&mut self) {
        self.couplings.clear();
        self.refresh_acceleration();
    }

    /// Moves the goal mid-motion. For angular DoFs the given goal is replaced by its 2 pi
    /// representative nearest the current goal, so a wrapped yaw target never causes a spin.
    /// Without a goal filter the new goal applies at once (the acceleration jumps, the position
    /// and velocity stay continuous); with one ([`DmpRunner::set_goal_filter`]) the goal glides
    /// to it.
    pub fn set_goal(&mut self, goal: &[f64]) -> Result<()> {
        check_vec("goal", goal, self.dmp.dof())?;
        for (d, g) in goal.iter().enumerate() {
            self.goal_target[d] = if self.dmp.is_angular(d) {
                nearest_equivalent_angle(*g, self.goal_target[d])
            } else {
                *g
            };
        }
        if self.goal_filter.is_none() {
            self.goal.clone_from(&self.goal_target);
        }
        self.refresh_acceleration();
        Ok(())
    }

    /// Goal filtering (Ijspeert et al. 2013): with `Some(alpha_g)` the goal follows the target
    /// as `tau g' = alpha_g (g_target - g)` instead of jumping, so a re-target mid-motion gives
    /// no acceleration step (try `alpha_g = alpha_y / 2`). `None` (the default) turns it off
    /// and snaps the goal to the target.
    pub fn set_goal_filter(&mut self, alpha_g: Option<f64>) -> Result<()> {
        if let Some(a) = alpha_g {
            check_positive("goal filter alpha_g", a)?;
        } else {
            self.goal.clone_from(&self.goal_target);
            self.refresh_acceleration();
        }
        self.goal_filter = alpha_g;
        Ok(())
    }

    /// Changes the remaining motion's duration `tau` (the phase is kept: a larger value slows
    /// the rest of the motion down).
    pub fn set_duration(&mut self, duration: f64) -> Result<()> {
        check_positive("duration", duration)?;
        self.tau = duration;
        self.refresh_acceleration();
        Ok(())
    }

    /// Replaces the DMP's position (and, if given, velocity) by the robot's measured state.
    /// Angular DoFs may be given wrapped: they are mapped to the representative nearest the
    /// DMP's own value. The difference between the DMP's state and the measurement (largest
    /// absolute position difference) is the tracking error used by phase stopping.
    pub fn set_measured_state(&mut self, position: &[f64], velocity: Option<&[f64]>) -> Result<()> {
        let dof = self.dmp.dof();
        check_vec("measured position", position, dof)?;
        if let Some(v) = velocity {
            check_vec("measured velocity", v, dof)?;
        }
        let mut err: f64 = 0.0;
        for (d, p) in position.iter().enumerate() {
            let p = if self.dmp.is_angular(d) {
                nearest_equivalent_angle(*p, self.state.position[d])
            } else {
                *p
            };
            err = err.max((p - self.state.position[d]).abs());
            self.state.position[d] = p;
        }
        if let Some(v) = velocity {
            self.state.velocity.copy_from_slice(v);
        }
        self.tracking_error = err;
        self.refresh_acceleration();
        Ok(())
    }

    /// Phase stopping (Ijspeert et al. 2013): while the last measured tracking error is `e`,
    /// the phase runs `1 + gain * e` times slower. Default 0 (off).
    pub fn set_phase_stop_gain(&mut self, gain: f64) -> Result<()> {
        if !(gain.is_finite() && gain >= 0.0) {
            return Err(DmpError::InvalidArgument {
                what: "phase_stop_gain",
                message: format!("must be finite and >= 0, got {gain}"),
            });
        }
        self.phase_stop_gain = gain;
        Ok(())
    }

    fn accel(&mut self, t: f64, x: f64, y: &[f64], v: &[f64], out: &mut [f64]) {
        self.dmp.acceleration(
            x,
            y,
            v,
            &self.start,
            &self.goal,
            self.tau,
            &mut self.psi,
            out,
        );
        if !self.couplings.is_empty() {
            let ctx = CouplingContext {
                t,
                phase: x,
                tau: self.tau,
                position: y,
                velocity: v,
                start: &self.start,
                goal: &self.goal,
            };
            for c in &self.couplings {
                c.add_acceleration(&ctx, out);
            }
        }
    }

    fn refresh_acceleration(&mut self) {
        let (t, x) = (self.state.t, self.state.phase);
        let y = self.state.position.clone();
        let v = self.state.velocity.clone();
        let mut a = vec![0.0; y.len()];
        self.accel(t, x, &y, &v, &mut a);
        self.state.acceleration = a;
    }

    /// Advances the motion by `dt` seconds (any positive `dt`; it is split into RK4 substeps of
    /// at most `tau / SUBSTEPS_PER_TAU`) and returns the new state. The phase is integrated
    /// exactly. The motion can be stepped past `tau`: it then settles on the goal.
    pub fn step(&mut self, dt: f64) -> Result<&DmpState> {
        check_positive("dt", dt)?;
        let n_sub = (dt * SUBSTEPS_PER_TAU / self.tau).ceil().max(1.0) as usize;
        let h = dt / n_sub as f64;
        let slow = 1.0 + self.phase_stop_gain * self.tracking_error;
        let decay = |s: f64, tau: f64, ax: f64| (-ax * s / (tau * slow)).exp();
        let ax = self.dmp.config().alpha_x;
        let dof = self.dmp.dof();
        let mut k1a = vec![0.0; dof];
        let mut k2a = vec![0.0; dof];
        let mut k3a = vec![0.0; dof];
        let mut k4a = vec![0.0; dof];
        let mut ys = vec![0.0; dof];
        let mut vs = vec![0.0; dof];
        for _ in 0..n_sub {
            let t = self.state.t;
            let x = self.state.phase;
            let xm = x * decay(0.5 * h, self.tau, ax);
            let xe = x * decay(h, self.tau, ax);
            let y = self.state.position.clone();
            let v = self.state.velocity.clone();
            // Stage 1.
            self.accel(t, x, &y, &v, &mut k1a);
            let k1v = v.clone();
            // Stage 2.
            for d in 0..dof {
                ys[d] = y[d] + 0.5 * h * k1v[d];
                vs[d] = v[d] + 0.5 * h * k1a[d];
            }
            let k2v = vs.clone();
            self.accel(t + 0.5 * h, xm, &ys, &vs, &mut k2a);
            // Stage 3.
            for d in 0..dof {
                ys[d] = y[d] + 0.5 * h * k2v[d];
                vs[d] = v[d] + 0.5 * h * k2a[d];
            }
            let k3v = vs.clone();
            self.accel(t + 0.5 * h, xm, &ys, &vs, &mut k3a);
            // Stage 4.
            for d in 0..dof {
                ys[d] = y[d] + h * k3v[d];
                vs[d] = v[d] + h * k3a[d];
            }
            let k4v = vs.clone();
            self.accel(t + h, xe, &ys, &vs, &mut k4a);
            for d in 0..dof {
                self.state.position[d] =
                    y[d] + h / 6.0 * (k1v[d] + 2.0 * k2v[d] + 2.0 * k3v[d] + k4v[d]);
                self.state.velocity[d] =
                    v[d] + h / 6.0 * (k1a[d] + 2.0 * k2a[d] + 2.0 * k3a[d] + k4a[d]);
            }
            self.state.t = t + h;
            self.state.phase = xe;
            if let Some(ag) = self.goal_filter {
                let keep = (-ag * h / self.tau).exp();
                for (g, target) in self.goal.iter_mut().zip(&self.goal_target) {
                    *g = target + (*g - target) * keep;
                }
            }
        }
        self.refresh_acceleration();
        Ok(&self.state)
    }
}

/// Rolling a [`Dmp`] out, written here beside the runner that does it (so the model's file
/// never needs the runner's).
impl Dmp {
    /// A step-wise runner for closed-loop execution (see [`DmpRunner`]).
    pub fn runner(&self, spec: &RolloutSpec) -> Result<DmpRunner> {
        DmpRunner::new(self, spec)
    }

    /// Rolls the DMP out from `spec.start` to `spec.goal` over `spec.duration`, sampled every
    /// `spec.dt` seconds (the last sample is exactly at the duration), starting at `t = 0`.
    /// Unset fields default to the demos' mean start, goal and duration. Angular DoFs come out
    /// unwrapped (continuous); wrap them with [`crate::wrap_angle`] if you need (-pi, pi].
    pub fn rollout(&self, spec: &RolloutSpec) -> Result<Trajectory> {
        let mut runner = self.runner(spec)?;
        let tau = runner.duration();
        let dt = spec.dt;
        let samples = ((tau / dt) - 1e-9).ceil().max(1.0);
        if samples > MAX_ROLLOUT_SAMPLES as f64 {
            return Err(DmpError::InvalidArgument {
                what: "dt",
                message: format!(
                    "a {tau} s rollout every {dt} s is {samples:.3e} samples, more than the \
                     {MAX_ROLLOUT_SAMPLES} a rollout may hold (use a larger dt or a shorter \
                     duration, or step a DmpRunner)"
                ),
            });
        }
        let steps = samples as usize;
        let mut times = Vec::with_capacity(steps + 1);
        let mut rows = Vec::with_capacity(steps + 1);
        times.push(0.0);
        rows.push(runner.state().position.clone());
        let mut prev = 0.0;
        for k in 1..=steps {
            let t = if k == steps { tau } else { k as f64 * dt };
            runner.step(t - prev)?;
            prev = t;
            times.push(t);
            rows.push(runner.state().position.clone());
        }
        Trajectory::with_source(self.names().to_vec(), times, rows, "rollout")
    }
}
