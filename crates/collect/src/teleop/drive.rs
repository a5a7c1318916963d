//! Base driving with the remote's discrete speeds and turn rates: along a planned path, with
//! stop-and-look pauses, backing up and retrying when the base ends off its goal.

use super::*;

impl TeleopController {
    pub(super) fn new_driver(&mut self, obs: &Observation, t: &ActionTargets) -> Driver {
        let g = t.base_goal;
        let pre = [g.x - 0.45 * g.yaw.cos(), g.y - 0.45 * g.yaw.sin()];
        let here = [obs.loc[0], obs.loc[1]];
        let points = plan_path(&self.draw, here, pre, self.model.base_radius, 0.15);
        Driver {
            points,
            idx: 0,
            goal: g,
            hold: (0.0, 0.0),
            hold_left: 0.0,
            look_left: 0.0,
            filt: None,
            settled: 0.0,
            retries: 0,
            backup_from: None,
            final_phase: false,
        }
    }

    /// One control step of the base driver; returns (v, w, arrived).
    pub(super) fn drive(&mut self, obs: &Observation) -> (f64, f64, bool) {
        let dt = self.dt;
        let st = self.style.clone();
        let Some(mut d) = self.driver.take() else {
            return (0.0, 0.0, true);
        };
        let out = (|| {
            // A person watching the robot averages the jitter of what they see.
            let f = match d.filt {
                None => obs.loc,
                Some(f) => {
                    let a = 0.25;
                    [
                        f[0] + a * (obs.loc[0] - f[0]),
                        f[1] + a * (obs.loc[1] - f[1]),
                        wrap_angle(f[2] + a * wrap_angle(obs.loc[2] - f[2])),
                    ]
                }
            };
            d.filt = Some(f);
            let [x, y, yaw] = f;
            if let Some(from) = d.backup_from {
                // Backing away to retry the final approach.
                if ((x - from[0]).powi(2) + (y - from[1]).powi(2)).sqrt() < 0.4 {
                    return (-st.speed_levels[0], 0.0, false);
                }
                d.backup_from = None;
                d.final_phase = false;
                d.hold_left = 0.0;
                let g = d.goal;
                d.points = vec![[g.x - 0.45 * g.yaw.cos(), g.y - 0.45 * g.yaw.sin()]];
                d.idx = 0;
                return (0.0, 0.0, false);
            }
            if d.hold_left > 0.0 {
                d.hold_left -= dt;
                return (d.hold.0, d.hold.1, false);
            }
            if d.look_left > 0.0 {
                d.look_left -= dt;
                return (0.0, 0.0, false);
            }
            let react = st.reaction * self.rng.range(0.7, 1.3);
            let set = |d: &mut Driver, v: f64, w: f64, hold: f64, look: f64| {
                d.hold = (v, w);
                d.hold_left = hold;
                d.look_left = look;
                (v, w, false)
            };
            if !d.final_phase {
                if d.idx >= d.points.len() {
                    d.final_phase = true;
                    let look = self.rng.range(st.pause_time[0], st.pause_time[1]);
                    return set(&mut d, 0.0, 0.0, 0.0, look);
                }
                let [tx, ty] = d.points[d.idx];
                let (dx, dy) = (tx - x, ty - y);
                let dist = (dx * dx + dy * dy).sqrt();
                let last = d.idx + 1 == d.points.len();
                if dist < if last { 0.08 } else { 0.18 } {
                    d.idx += 1;
                    let look = if self.rng.uniform() < 0.3 {
                        self.rng.range(st.pause_time[0], st.pause_time[1])
                    } else {
                        0.0
                    };
                    return set(&mut d, 0.0, 0.0, 0.0, look);
                }
                if self.rng.uniform() < st.pause_prob {
                    let look = self.rng.range(st.pause_time[0], st.pause_time[1]);
                    return set(&mut d, 0.0, 0.0, 0.0, look);
                }
                let err = wrap_angle(dy.atan2(dx) - yaw);
                if err.abs() > 0.35 {
                    // Far off: turn in place; moderately off and with room ahead: turn while
                    // creeping forward, as people do.
                    let w = st.turn_levels[1];
                    let hold = (err.abs() / w * 0.6).clamp(0.1, react);
                    let v = if err.abs() < 0.9 && dist > 0.6 {
                        st.speed_levels[0]
                    } else {
                        0.0
                    };
                    return set(&mut d, v, w.copysign(err), hold, 0.0);
                }
                let v = if dist > 1.2 && err.abs() < 0.15 {
                    st.speed_levels[2]
                } else if dist > 0.5 {
                    st.speed_levels[1]
                } else {
                    st.speed_levels[0]
                };
                let w = if err.abs() < 0.06 {
                    0.0
                } else if err.abs() < 0.2 {
                    (0.5 * st.turn_levels[0]).copysign(err)
                } else {
                    st.turn_levels[0].copysign(err)
                };
                let hold = react.min((dist / v) * 0.5).max(0.1);
                return set(&mut d, v, w, hold, 0.0);
            }
            // The final approach: aim at the goal point, align, creep in with taps.
            let g = d.goal;
            let (c, s) = (g.yaw.cos(), g.yaw.sin());
            let (dx, dy) = (g.x - x, g.y - y);
            let along = dx * c + dy * s;
            let lateral = -dx * s + dy * c;
            let yaw_err = wrap_angle(g.yaw - yaw);
            let look = self.rng.range(0.2, 0.35);
            if along > 0.06 {
                let aim = wrap_angle(dy.atan2(dx) - yaw);
                if aim.abs() > 0.05 {
                    let w = 0.15;
                    let hold = (aim.abs() / w * 0.6).clamp(0.06, 0.4);
                    return set(&mut d, 0.0, w.copysign(aim), hold, look);
                }
                let v = if along > 0.2 { 0.12 } else { 0.05 };
                let hold = (along / v * 0.5).clamp(0.1, react);
                return set(&mut d, v, 0.0, hold, 0.0);
            }
            if lateral.abs() > 0.02 && d.retries < 2 {
                d.retries += 1;
                d.backup_from = Some([x, y]);
                return (0.0, 0.0, false);
            }
            if yaw_err.abs() > 0.012 {
                let w = 0.12;
                let hold = (yaw_err.abs() / w * 0.6).clamp(0.06, 0.3);
                d.settled = 0.0;
                return set(&mut d, 0.0, w.copysign(yaw_err), hold, look);
            }
            if along.abs() > 0.01 {
                let v = 0.04;
                let hold = (along.abs() / v * 0.6).clamp(0.06, 0.5);
                d.settled = 0.0;
                return set(&mut d, v.copysign(along), 0.0, hold, look);
            }
            d.settled += dt;
            (0.0, 0.0, d.settled > 0.4)
        })();
        self.driver = Some(d);
        out
    }
}
