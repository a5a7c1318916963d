//! The tracker's references: a DMP reference made drivable by a differential drive, the
//! table-avoiding coupling term, point tracking at rest, reversing and turning in place, and
//! the time budget of a route.

use super::*;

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
pub(super) fn turning(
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
pub(super) const MIN_BUDGET_FACTOR: f64 = 0.5;

/// The fastest a route that would not end within the action's time even at twice the demos'
/// speed may play them: about three times their speed. Why: a doorway far round the room (the
/// corner-door layout) planned 122 s of the demos' motion, and at twice their speed the
/// transport still ran past the 60 s every action has: 39 of 50 stalled. Routes that fit at
/// twice the speed keep that floor.
pub(super) const MIN_LONG_ROUTE_FACTOR: f64 = 0.35;

/// How far past `time_budget` a route played at twice the demos' speed may end before it is
/// sped up further (s). It is the settle timeout the rule was chosen with (session 8), kept
/// apart from `settle_timeout` since that became 9 s: a route must leave the base time to
/// settle on its goal within the world's 60 s per action, not use the settling time to drive.
pub(super) const MAX_ROUTE_OVERRUN: f64 = 5.0;

/// The factor (<= 1) on every segment's duration of a route whose segments add up to `planned`
/// seconds: 1 within `cfg.time_budget` (or without a budget), else what fits the budget, but at
/// most twice the demos' speed ([`MIN_BUDGET_FACTOR`]), or about three times
/// ([`MIN_LONG_ROUTE_FACTOR`]) for a route that would not end within `time_budget` plus
/// [`MAX_ROUTE_OVERRUN`] even at twice their speed.
pub(super) fn budget_factor(planned: f64, cfg: &ControllersConfig) -> f64 {
    if cfg.time_budget <= 0.0 || planned <= cfg.time_budget {
        return 1.0;
    }
    let fit = cfg.time_budget / planned;
    let f = fit.max(MIN_BUDGET_FACTOR);
    if planned * f > cfg.time_budget + MAX_ROUTE_OVERRUN {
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
pub(super) fn local_start(dmp: &Dmp, pose: [f64; 3], frame: [f64; 3]) -> [f64; 3] {
    let mut local = pose_to_frame(pose, frame);
    local[2] = nearest_equivalent_angle(wrap_angle(local[2]), dmp.default_start()[2]);
    local
}

pub(super) fn length_scale(dmp: &Dmp, local: [f64; 3]) -> f64 {
    let (d0, g) = (dmp.default_start(), dmp.default_goal());
    let demo_len = (d0[0] - g[0]).hypot(d0[1] - g[1]);
    let new_len = (local[0] - g[0]).hypot(local[1] - g[1]);
    if demo_len > 0.05 {
        (new_len / demo_len).clamp(1.0, 3.0)
    } else {
        1.0
    }
}
