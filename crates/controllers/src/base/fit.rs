//! Fitting a base action: the demos' routes cut into segments (at the doorway waypoints and the
//! start of the final approach), the structure most demos share, one DMP per segment.

use super::*;

/// Whether `p` is inside the room of `draw`.
pub(super) fn in_room(draw: &EpisodeDraw, p: [f64; 2]) -> bool {
    let r = &draw.room;
    p[0] > r.x_min && p[0] < r.x_max && p[1] > r.y_min && p[1] < r.y_max
}

/// The fragment played backwards: rows in reverse order, times mirrored so they increase.
pub(super) fn reversed(f: &ActionFragment) -> ActionFragment {
    let end = f.times.last().copied().unwrap_or(0.0);
    let mut r = f.clone();
    r.rows.reverse();
    r.times = f.times.iter().rev().map(|t| end - t).collect();
    r.source = format!("{} (reversed)", f.source);
    r
}

/// The frame of a waypoint: at the point, looking at `next`.
pub(super) fn waypoint_frame(wp: [f64; 2], next: [f64; 2]) -> [f64; 3] {
    [wp[0], wp[1], (next[1] - wp[1]).atan2(next[0] - wp[0])]
}

/// Frames of a route from `from` to `goal` in `draw`: one per doorway waypoint, then the
/// approach pose (`approach`, in the goal frame) if any, then the goal.
pub(super) fn route_frames(
    draw: &EpisodeDraw,
    from: [f64; 2],
    goal: [f64; 3],
    approach: Option<[f64; 3]>,
) -> Vec<[f64; 3]> {
    let wps = door_route(draw, from, [goal[0], goal[1]]);
    let ap = approach.map(|rel| pose_from_frame(rel, goal));
    let target = ap.map_or([goal[0], goal[1]], |a| [a[0], a[1]]);
    let mut frames = Vec::with_capacity(wps.len() + 2);
    for (k, wp) in wps.iter().enumerate() {
        // Every doorway frame looks along the crossing (the line through the waypoints), so
        // the frames stay fixed in the room. Why: the last waypoint's frame used to look at the
        // approach pose, which moves with the target table in VeR; the doorway segment (fitted
        // in that frame) then swung about the waypoint and the base hit the door jamb (12 of
        // 50 VeR transports).
        let frame = match (wps.get(k + 1), k.checked_sub(1).map(|j| wps[j])) {
            (Some(next), _) => waypoint_frame(*wp, *next),
            (None, Some(prev)) => {
                let f = waypoint_frame(prev, *wp);
                [wp[0], wp[1], f[2]]
            }
            (None, None) => waypoint_frame(*wp, target),
        };
        frames.push(frame);
    }
    frames.extend(ap);
    frames.push(goal);
    frames
}

/// The last sample at least `distance` (straight line; path length would add up the
/// localisation noise while standing) before the end, if it leaves at least 3 samples on each
/// side after `after`.
pub(super) fn approach_split(poses: &[[f64; 3]], after: usize, distance: f64) -> Option<usize> {
    if distance <= 0.0 {
        return None;
    }
    let n = poses.len();
    let end = poses[n - 1];
    let i = (after + 1..n - 1)
        .rev()
        .find(|&i| (poses[i][0] - end[0]).hypot(poses[i][1] - end[1]) >= distance)?;
    (i >= after + 2 && i + 2 < n).then_some(i)
}

/// The shape of a demo's route: which way it crosses the doorway (if at all), how many doorway
/// waypoints it passes and whether it ends with a separate straight approach. Each shape has
/// its own segments, so only fragments of one shape can be fitted together.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct RouteStructure {
    /// `Some(true)` entering the room, `Some(false)` leaving it, `None` not crossing.
    enters_room: Option<bool>,
    /// Doorway waypoints passed.
    waypoints: usize,
    /// Whether an approach segment precedes the goal segment.
    approach: bool,
}

impl RouteStructure {
    /// Route segments of this structure.
    fn segments(&self) -> usize {
        self.waypoints + usize::from(self.approach) + 1
    }

    /// The segment frames' kinds, in order (the approach pose still to be averaged).
    fn frames(&self) -> Vec<SegmentFrame> {
        let n = self.segments();
        (0..n)
            .map(|k| {
                if k + 1 == n {
                    SegmentFrame::Goal
                } else if k < self.waypoints {
                    SegmentFrame::Waypoint { index: k }
                } else {
                    SegmentFrame::Approach { pose: [0.0; 3] }
                }
            })
            .collect()
    }
}

impl std::fmt::Display for RouteStructure {
    /// E.g. `waypoint,waypoint,approach,goal (entering the room)`.
    fn fmt(&self, out: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<&str> = self
            .frames()
            .iter()
            .map(|k| match k {
                SegmentFrame::Waypoint { .. } => "waypoint",
                SegmentFrame::Approach { .. } => "approach",
                SegmentFrame::Goal => "goal",
            })
            .collect();
        let way = match self.enters_room {
            Some(true) => "entering the room",
            Some(false) => "leaving the room",
            None => "not crossing the doorway",
        };
        write!(out, "{} ({way})", names.join(","))
    }
}

/// One fragment cut into route segments.
pub(super) struct RouteCut {
    /// Base poses, yaw unwrapped.
    poses: Vec<[f64; 3]>,
    /// Rows where the segments start and end (one more than there are segments).
    splits: Vec<usize>,
    /// The segments' frames (map poses).
    frames: Vec<[f64; 3]>,
    /// The approach pose in the goal frame, if the route has an approach segment.
    approach: Option<[f64; 3]>,
    /// The route's structure.
    structure: RouteStructure,
}

/// Cuts a fragment's route at its closest approach to each doorway waypoint (in order), then
/// at the approach split (only after a doorway) and its end.
pub(super) fn cut_route(
    action: &str,
    f: &ActionFragment,
    cfg: &ControllersConfig,
) -> Result<RouteCut> {
    let (bcols, _, _) = checked_columns(f, cfg, 3)?;
    let poses = base_poses(f, &bcols);
    let n = poses.len();
    let end = poses[n - 1];
    let wps = door_route(&f.draw, [poses[0][0], poses[0][1]], [end[0], end[1]]);
    // Split at the closest approach to each waypoint, in order.
    let mut splits = vec![0usize];
    for wp in &wps {
        let from = splits[splits.len() - 1] + 1;
        let (best, d) = (from..n.saturating_sub(1))
            .map(|i| (i, (poses[i][0] - wp[0]).hypot(poses[i][1] - wp[1])))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .ok_or_else(|| ControllersError::MissingEvent {
                action: action.to_string(),
                source_name: f.source.clone(),
                problem: "too few steps to pass the doorway waypoints".into(),
            })?;
        if d > cfg.waypoint_max_distance {
            return Err(ControllersError::MissingEvent {
                action: action.to_string(),
                source_name: f.source.clone(),
                problem: format!(
                    "never comes within {} m of doorway waypoint ({:.2}, {:.2}) (closest {d:.2} m)",
                    cfg.waypoint_max_distance, wp[0], wp[1]
                ),
            });
        }
        splits.push(best);
    }
    let last = splits[splits.len() - 1];
    // Only after a doorway: measured in VeR (20 episodes), the split removes most of the
    // final sideways error of transport but makes move (one goal-frame segment from the
    // start) worse.
    let split = if wps.is_empty() {
        None
    } else {
        approach_split(&poses, last, cfg.approach_distance)
    };
    let approach = split.map(|a| pose_to_frame(poses[a], end));
    let frames = route_frames(&f.draw, [poses[0][0], poses[0][1]], end, approach);
    splits.extend(split);
    splits.push(n - 1);
    let structure = RouteStructure {
        enters_room: (!wps.is_empty()).then(|| in_room(&f.draw, [end[0], end[1]])),
        waypoints: wps.len(),
        approach: approach.is_some(),
    };
    Ok(RouteCut {
        poses,
        splits,
        frames,
        approach,
        structure,
    })
}

/// The route structure shared by more fragments than any other, or, when the commonest ones
/// are tied, an error listing every structure with its fragments.
pub(super) fn majority_structure(
    action: &str,
    frags: &[ActionFragment],
    cuts: &[RouteCut],
) -> Result<RouteStructure> {
    // Structures in order of first appearance, with the fragments that have them.
    let mut groups: Vec<(RouteStructure, Vec<usize>)> = Vec::new();
    for (i, c) in cuts.iter().enumerate() {
        match groups.iter_mut().find(|(s, _)| *s == c.structure) {
            Some((_, members)) => members.push(i),
            None => groups.push((c.structure, vec![i])),
        }
    }
    let top = groups.iter().map(|(_, m)| m.len()).max().unwrap_or(0);
    let mut tops = groups.iter().filter(|(_, m)| m.len() == top);
    match (tops.next(), tops.next()) {
        (Some((s, _)), None) => Ok(*s),
        _ => Err(ControllersError::NoMajorityStructure {
            action: action.to_string(),
            what: "route",
            groups: groups
                .iter()
                .map(|(s, m)| {
                    let names: Vec<&str> = m.iter().map(|&i| frags[i].source.as_str()).collect();
                    format!("{s} in {}", names.join(", "))
                })
                .collect::<Vec<_>>()
                .join("; "),
        }),
    }
}

impl BaseModel {
    /// Fits a base action from its fragments and, if their route crosses the doorway, the
    /// reversed route ([`BaseModel::reverse_segments`]). The route structure most fragments
    /// share is fitted; fragments with another one are left out and listed in
    /// [`BaseModel::skipped`]. Errors if no structure is shared by more fragments than any
    /// other ([`ControllersError::NoMajorityStructure`], naming every fragment).
    pub fn fit(action: &str, frags: &[ActionFragment], cfg: &ControllersConfig) -> Result<Self> {
        let (mut m, kept) = Self::fit_route(action, frags, cfg)?;
        if m.enters_room.is_some() {
            let back: Vec<ActionFragment> = kept.iter().map(|&i| reversed(&frags[i])).collect();
            let (r, _) = Self::fit_route(action, &back, cfg)?;
            m.reverse_segments = r.segments;
            m.reverse_skipped = r.skipped;
        }
        Ok(m)
    }

    /// Fits the route segments, the arm DMP and the gripper state (no reversed route) on the
    /// fragments of the majority's route structure; returns the model and their indices.
    fn fit_route(
        action: &str,
        frags: &[ActionFragment],
        cfg: &ControllersConfig,
    ) -> Result<(Self, Vec<usize>)> {
        if frags.is_empty() {
            return Err(ControllersError::NoFragments {
                action: action.to_string(),
            });
        }
        let cuts = frags
            .iter()
            .map(|f| cut_route(action, f, cfg))
            .collect::<Result<Vec<RouteCut>>>()?;
        let majority = majority_structure(action, frags, &cuts)?;
        let mut skipped = Vec::new();
        let mut kept = Vec::with_capacity(frags.len());
        for (i, (f, c)) in frags.iter().zip(&cuts).enumerate() {
            if c.structure == majority {
                kept.push(i);
            } else {
                skipped.push(format!("{}: route {}", f.source, c.structure));
            }
        }
        let nseg = majority.segments();
        let mut per_segment: Vec<Vec<Trajectory>> = vec![Vec::new(); nseg];
        let mut kinds = majority.frames();
        let mut approach_sum = [0.0f64; 3];
        let mut arm_demos = Vec::new();
        let mut closed_votes = 0usize;
        for &i in &kept {
            let (f, cut) = (&frags[i], &cuts[i]);
            let acols = f.columns(&cfg.arm_features)?;
            let fcols = f.columns(&cfg.finger_features)?;
            if let Some(r) = cut.approach {
                for k in 0..3 {
                    approach_sum[k] += r[k];
                }
            }
            for (k, demos) in per_segment.iter_mut().enumerate() {
                let (a, b) = (cut.splits[k], cut.splits[k + 1]);
                if b < a + 2 {
                    return Err(ControllersError::BadFragment {
                        source_name: f.source.clone(),
                        problem: format!("route segment {k} has fewer than 3 steps"),
                    });
                }
                let rows: Vec<Vec<f64>> = cut.poses[a..=b]
                    .iter()
                    .map(|p| pose_to_frame(*p, cut.frames[k]).to_vec())
                    .collect();
                let traj = Trajectory::with_source(
                    vec!["x".into(), "y".into(), "yaw".into()],
                    f.times[a..=b].to_vec(),
                    rows,
                    format!("{} segment {k}", f.source),
                )
                .map_err(|e| dmp_err(action, format!("segment {k} of {}", f.source), e))?;
                demos.push(traj);
            }
            let arm_rows: Vec<Vec<f64>> = f
                .rows
                .iter()
                .map(|r| acols.iter().map(|&c| r[c]).collect())
                .collect();
            arm_demos.push(
                Trajectory::with_source(
                    cfg.arm_features.clone(),
                    f.times.clone(),
                    arm_rows,
                    f.source.clone(),
                )
                .map_err(|e| dmp_err(action, format!("arm of {}", f.source), e))?,
            );
            let r0 = &f.rows[0];
            if 0.5 * (r0[fcols[0]] + r0[fcols[1]]) < cfg.open_finger {
                closed_votes += 1;
            }
        }
        let base_cfg = DmpConfig::base_pose()
            .with_basis(cfg.n_basis)
            .with_regression(cfg.regression)
            .with_smoothing_window(cfg.base_smoothing);
        let m = kept.len() as f64;
        for k in kinds.iter_mut() {
            if let SegmentFrame::Approach { pose } = k {
                *pose = [
                    approach_sum[0] / m,
                    approach_sum[1] / m,
                    approach_sum[2] / m,
                ];
            }
        }
        let mut segments = Vec::with_capacity(per_segment.len());
        for (k, demos) in per_segment.iter().enumerate() {
            segments.push(BaseSegment {
                frame: kinds[k],
                dmp: fit_dmp(action, &format!("route segment {k}"), &base_cfg, demos)?,
            });
        }
        let arm = fit_dmp(
            action,
            "arm",
            &DmpConfig::arm_torso()
                .with_basis(cfg.n_basis)
                .with_regression(cfg.regression)
                .with_smoothing_window(cfg.arm_smoothing),
            &arm_demos,
        )?;
        let grip_force =
            cfg.grip_force_from(|| learned_grip_force(kept.iter().map(|&i| &frags[i]), cfg));
        let model = BaseModel {
            segments,
            arm,
            gripper_closed: 2 * closed_votes > kept.len(),
            grip_force,
            enters_room: majority.enters_room,
            reverse_segments: Vec::new(),
            skipped,
            reverse_skipped: Vec::new(),
        };
        Ok((model, kept))
    }
}
