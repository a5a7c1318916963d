//! The base's re-approach: a short straight back-and-in manoeuvre that removes a sideways error
//! left at the goal when the learned motion has ended.
//!
//! Why: a differential-drive base at rest cannot move sideways. When the learned move ends
//! beside its work pose (its path cut the curve towards a goal off to the side, as the demos
//! never had to), the tracker can finish the heading but not the offset: in VeR the learned
//! move stood 2-3 cm beside TableA's work pose by its own localisation when the goal lay 0.3-0.5
//! m to the side of the start, and the action ended off target. Backing up along the goal's
//! heading and driving in again on the straight line to the goal turns the offset into a small
//! heading change on the way in, which the tracker removes while it moves.

/// Peak speed of the manoeuvre (m/s): a docking speed, well under the tracker's limit.
const SPEED: f64 = 0.2;

/// Shortest leg duration (s).
const MIN_LEG_S: f64 = 1.0;

/// The two legs (back, in), each a straight line followed with a minimum-jerk profile.
#[derive(Debug, Clone)]
pub(crate) struct Reapproach {
    /// (from, to, reference heading, duration) per leg.
    legs: [([f64; 2], [f64; 2], f64, f64); 2],
    leg: usize,
    t: f64,
}

impl Reapproach {
    /// From the base at `pose` back by `distance` along the goal's heading, then in on the
    /// straight line to `goal`'s position. The reference keeps the goal's heading while it
    /// backs up (the base faces where it will drive in) and heads along the line on the way
    /// in; the caller's at-rest tracking finishes the goal's heading afterwards.
    pub(crate) fn new(pose: [f64; 3], goal: [f64; 3], distance: f64) -> Self {
        let (s, c) = goal[2].sin_cos();
        let from = [pose[0], pose[1]];
        let back = [from[0] - distance * c, from[1] - distance * s];
        let to = [goal[0], goal[1]];
        let heading_in = (to[1] - back[1]).atan2(to[0] - back[0]);
        let leg = |a: [f64; 2], b: [f64; 2], h: f64| {
            let len = (b[0] - a[0]).hypot(b[1] - a[1]);
            // A minimum-jerk profile peaks at 1.875 times the mean speed.
            (a, b, h, (1.875 * len / SPEED).max(MIN_LEG_S))
        };
        Reapproach {
            legs: [leg(from, back, goal[2]), leg(back, to, heading_in)],
            leg: 0,
            t: 0.0,
        }
    }

    /// The manoeuvre's duration (s).
    pub(crate) fn duration(&self) -> f64 {
        self.legs[0].3 + self.legs[1].3
    }

    /// The reference (pose, velocity in the map) `dt` later, or `None` once both legs are done.
    pub(crate) fn step(&mut self, dt: f64) -> Option<([f64; 3], [f64; 3])> {
        self.t += dt;
        while self.leg < 2 && self.t > self.legs[self.leg].3 {
            self.t -= self.legs[self.leg].3;
            self.leg += 1;
        }
        let (a, b, heading, dur) = *self.legs.get(self.leg)?;
        let tau = (self.t / dur).clamp(0.0, 1.0);
        let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
        let ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / dur;
        let d = [b[0] - a[0], b[1] - a[1]];
        Some((
            [a[0] + s * d[0], a[1] + s * d[1], heading],
            [ds * d[0], ds * d[1], 0.0],
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backs_up_along_the_goal_heading_then_ends_on_the_goal() {
        // 3 cm to the left of a goal facing +x.
        let mut r = Reapproach::new([1.0, 0.03, 0.0], [1.0, 0.0, 0.0], 0.25);
        let mut refs = Vec::new();
        while let Some(x) = r.step(0.02) {
            refs.push(x);
        }
        let furthest = refs.iter().map(|(p, _)| p[0]).fold(f64::INFINITY, f64::min);
        assert!((furthest - 0.75).abs() < 1e-3, "backed up to x {furthest}");
        // Backing: the reference faces the goal's heading with a negative speed along it.
        let (p, v) = refs[refs.len() / 4];
        assert_eq!(p[2], 0.0);
        assert!(v[0] < -0.01, "{v:?}");
        // In: along the line to the goal, ending on it at rest.
        let (p, v) = refs[3 * refs.len() / 4];
        assert!(p[2] < 0.0 && v[0] > 0.01, "{p:?} {v:?}");
        let (p, v) = *refs.last().unwrap();
        assert!((p[0] - 1.0).abs() < 1e-3 && p[1].abs() < 1e-3, "{p:?}");
        assert!(v[0].abs() < 1e-3 && v[1].abs() < 1e-3, "{v:?}");
        // Peak speed within the docking speed.
        let peak = refs
            .iter()
            .map(|(_, v)| v[0].hypot(v[1]))
            .fold(0.0, f64::max);
        assert!(peak <= SPEED + 1e-9, "{peak}");
    }
}
