//! Tracking a base action: its segments rolled out from the robot's pose, the reference made
//! drivable, followed by a unicycle controller, with table avoidance, docking and re-approaches.

use super::*;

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
        let r = Reapproach::new(pose, goal, reapproach_back(sideways, &self.cfg));
        if !reapproach_in_time(self.elapsed, r.duration(), &self.cfg) {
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

/// Whether a re-approach of `duration` seconds, decided `elapsed` seconds into the action, ends
/// with [`REAPPROACH_AFTER_S`] to spare within the action's own time plan, `time_budget +
/// settle_timeout` (always, without a budget).
pub(super) fn reapproach_in_time(elapsed: f64, duration: f64, cfg: &ControllersConfig) -> bool {
    cfg.time_budget <= 0.0
        || elapsed + duration + REAPPROACH_AFTER_S <= cfg.time_budget + cfg.settle_timeout
}

/// How far a re-approach from `sideways` beside the goal backs up: 8 times the error (a 7
/// degree way in), at least 0.15 m and at most `reapproach_distance`.
pub(super) fn reapproach_back(sideways: f64, cfg: &ControllersConfig) -> f64 {
    (8.0 * sideways).clamp(0.15, cfg.reapproach_distance.max(0.15))
}
