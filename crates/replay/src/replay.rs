//! [`Replay`]: everything the viewer shows of one episode, built from a dataset episode or from
//! a plan execution's simulator record, independent of rerun.
//!
//! Why one file this long (about 770 lines of code, 30 of tests): both sources fill the same
//! tracks, poses and checks, through helpers private to building a [`Replay`].

use crate::error::{invalid, ReplayError, Result};
use crate::scene::{robot_boxes, scene_boxes, Box3, RobotPose};
use planguard_data::{Dataset, EpisodeKind, Span, UNLABELLED};
use planguard_plan::FailureAwarePlan;
use planguard_plan::{end_window, ExecutionTrace};
use planguard_sim::{
    run_draw, ActionKind, EpisodeConfig, EpisodeDraw, EpisodeRecord, FeatureLayout, RobotModel,
    Task, ARM_NAMES,
};
use std::path::Path;

/// Where the 3-D poses of the robot base and the cubes come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseSource {
    /// The simulator's ground truth (a plan execution's record).
    Truth,
    /// The robot's own localisation estimate (`loc_x`, `loc_y`, `loc_yaw`): a dataset keeps no
    /// true pose, so the base is drawn where the robot believed it was.
    Estimated,
}

/// A contiguous run of one action on one track (`truth`, `visible`, `supervisor`, `plan`): the
/// dataset's [`Span`] of steps, named and placed on its track for drawing.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackSpan {
    /// The track (`truth` = hidden true labels of a demo, `visible` = the labels models see
    /// (supervisor labels of D_M, segmentation of demos), `supervisor` = the per-action
    /// outcomes).
    pub track: String,
    /// The action's name (`move`, `pick_2`, ...).
    pub action: String,
    /// The steps.
    pub span: Span,
    /// The supervisor's verdict, where the track has one.
    pub success: Option<bool>,
    /// The supervisor's failure reason.
    pub reason: Option<String>,
}

/// One detector probability on the timeline while an action runs: what the detector of the
/// action's kind says about the action so far (the verdicts themselves are [`Check`]s).
#[derive(Debug, Clone, PartialEq)]
pub struct ProbabilityPoint {
    /// The detector (`move`, `pick`, ...: the action kind it checks).
    pub detector: String,
    /// Simulated time (s).
    pub time: f64,
    /// The success probability.
    pub probability: f64,
}

/// One verdict of a detector, beside the truth when known.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    /// The action judged (`pick`, `place_2`, ...).
    pub action: String,
    /// The detector that judged it.
    pub detector: String,
    /// Simulated time of the verdict (s).
    pub time: f64,
    /// The detector's verdict (true = success).
    pub verdict: bool,
    /// Its success probability.
    pub probability: f64,
    /// The detector's threshold.
    pub threshold: f64,
    /// The supervisor's truth, if known.
    pub truth_success: Option<bool>,
    /// An online alarm during the action (else the end-of-action check).
    pub online: bool,
}

/// What a user sees of one episode: the scene, the robot's boxes and the cubes per step, the
/// state features, the action segments and the detector probabilities.
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    /// A title (`data/random episode 3`).
    pub title: String,
    /// Names the recording in the viewer; the same input gives the same id.
    pub recording_id: String,
    /// Simulated time of each step (s), strictly increasing.
    pub times: Vec<f64>,
    /// The state feature names.
    pub state_names: Vec<String>,
    /// The state group of each feature (`odometry`, `arm_position`, ...; `state` if unknown).
    pub state_groups: Vec<String>,
    /// The state vector of each step.
    pub states: Vec<Vec<f64>>,
    /// Where the base and cube poses come from.
    pub poses: PoseSource,
    /// The robot's boxes at each step (empty if the features lack joint positions or a pose).
    pub robot: Vec<Vec<Box3>>,
    /// The cubes: name, edge length, centre at each step (a dataset has only the start pose,
    /// repeated), and orientation at the start.
    pub cubes: Vec<CubeTrack>,
    /// The index of the cube held at each step (records only).
    pub held: Option<Vec<Option<usize>>>,
    /// Tables and walls (static).
    pub scene: Vec<Box3>,
    /// Action segments on every track.
    pub segments: Vec<TrackSpan>,
    /// Detector probabilities while the actions run.
    pub probabilities: Vec<ProbabilityPoint>,
    /// The executor's own online checks (`--monitor online`), by the kind of the action then
    /// running (the plan's online monitors where it has them).
    pub online: Vec<ProbabilityPoint>,
    /// Detector verdicts.
    pub checks: Vec<Check>,
    /// Remarks the viewer shows with the recording (what is estimated, what is missing).
    pub notes: Vec<String>,
}

/// One cube's path.
#[derive(Debug, Clone, PartialEq)]
pub struct CubeTrack {
    /// Its name (`cube`, `cube_2`).
    pub name: String,
    /// Edge length (m).
    pub size: f64,
    /// Its yaw at the start (rad): records keep positions only.
    pub yaw: f64,
    /// Centre at each step (m, map frame).
    pub positions: Vec<[f64; 3]>,
}

/// The state feature groups of the simulator's layout, by name; `state` for other names.
fn groups_of(names: &[String]) -> Vec<String> {
    let layout = FeatureLayout::new(true);
    names
        .iter()
        .map(|n| {
            layout
                .index(n)
                .map_or("state".to_string(), |i| layout.features[i].group.clone())
        })
        .collect()
}

/// Indices of the features the robot's boxes need; `None` (with the first missing name) if the
/// layout lacks one.
struct PoseColumns {
    base: Option<[usize; 3]>,
    torso: usize,
    q: [usize; 7],
    fingers: [usize; 2],
}

impl PoseColumns {
    fn find(names: &[String]) -> std::result::Result<Self, String> {
        let idx = |n: &str| {
            names
                .iter()
                .position(|x| x == n)
                .ok_or_else(|| n.to_string())
        };
        let base = match (idx("loc_x"), idx("loc_y"), idx("loc_yaw")) {
            (Ok(x), Ok(y), Ok(yaw)) => Some([x, y, yaw]),
            _ => None,
        };
        let mut q = [0; 7];
        for (k, j) in ARM_NAMES.iter().enumerate() {
            q[k] = idx(&format!("{j}_pos"))?;
        }
        Ok(PoseColumns {
            base,
            torso: idx("torso_lift")?,
            q,
            fingers: [idx("finger_r_pos")?, idx("finger_l_pos")?],
        })
    }

    fn pose(&self, s: &[f64], base: Option<[f64; 3]>) -> Option<RobotPose> {
        let base = base.or_else(|| self.base.map(|b| [s[b[0]], s[b[1]], s[b[2]]]))?;
        Some(RobotPose {
            base,
            torso: s[self.torso],
            q: self.q.map(|i| s[i]),
            fingers: self.fingers.map(|i| s[i]),
        })
    }
}

/// The abbreviated list of available indices for an error message.
fn abbreviate(indices: &[u64]) -> String {
    match indices {
        [] => "none".into(),
        [a] => a.to_string(),
        _ if indices.len() <= 8 => indices
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        _ => format!(
            "{} episodes, {}..{}",
            indices.len(),
            indices[0],
            indices[indices.len() - 1]
        ),
    }
}

/// The simulator's record of a random execution run again from its seed and collector
/// settings, if it reproduces the recorded `states` bit for bit (the reason it does not goes to
/// `notes`); `None` without `resimulate`, a draw, or for a demo.
fn resimulated_truth(
    ep: &planguard_data::Episode,
    states: &[Vec<f64>],
    draw: Option<&EpisodeDraw>,
    robot: &RobotModel,
    resimulate: bool,
    notes: &mut Vec<String>,
) -> Option<EpisodeRecord> {
    match (draw, resimulate) {
        (Some(d), true) if ep.meta.kind == EpisodeKind::Random => {
            match resimulate_random(&ep.meta, states, d, robot) {
                Ok(rec) => {
                    notes.push(
                        "re-simulated from the episode's seed and collector settings (every \
                         recorded state reproduced bit for bit): base and cubes are the \
                         simulator's truth; the arm is drawn from the measured joint \
                         positions"
                            .into(),
                    );
                    Some(rec)
                }
                Err(why) => {
                    notes.push(format!("not re-simulated: {why}"));
                    None
                }
            }
        }
        _ => None,
    }
}

/// The robot's boxes at every step, posed from its localisation features (or the re-simulated
/// truth); empty, with a note saying why, when the features are missing.
fn episode_robot(
    names: &[String],
    states: &[Vec<f64>],
    truth: Option<&EpisodeRecord>,
    robot: &RobotModel,
    notes: &mut Vec<String>,
) -> Vec<Vec<Box3>> {
    let boxes: Vec<Vec<Box3>> = match PoseColumns::find(names) {
        Ok(cols) if cols.base.is_some() || truth.is_some() => states
            .iter()
            .enumerate()
            .map(|(t, s)| {
                let base = truth.map(|r| r.truth_base[t]);
                cols.pose(s, base)
                    .map_or_else(Vec::new, |p| robot_boxes(robot, &p))
            })
            .collect(),
        Ok(_) => {
            notes.push("no loc_x/loc_y/loc_yaw features: the robot is not drawn".into());
            Vec::new()
        }
        Err(missing) => {
            notes.push(format!("no `{missing}` feature: the robot is not drawn"));
            Vec::new()
        }
    };
    if !boxes.is_empty() && truth.is_none() {
        notes.push(
            "the robot base is drawn at its localisation estimate (a dataset keeps no true \
             pose)"
                .into(),
        );
    }
    boxes
}

/// The episode's tracks: its visible labels, its true labels (if kept) and the supervisor's
/// outcomes, each span clipped to the episode's `n` steps.
fn episode_tracks(ep: &planguard_data::Episode, labels: &[String], n: usize) -> Vec<TrackSpan> {
    let visible_track = match ep.meta.kind {
        EpisodeKind::Random => "visible (supervisor labels)",
        EpisodeKind::Demo => "visible (segmented)",
    };
    let mut segments = label_segments(visible_track, &ep.labels, labels);
    if let Some(truth) = &ep.truth_labels {
        segments.extend(label_segments("truth", truth, labels));
    }
    for o in &ep.meta.outcomes {
        segments.push(TrackSpan {
            track: "supervisor".into(),
            action: o.action.clone(),
            span: Span::new(o.span.start.min(n), o.span.end.min(n)),
            success: Some(o.success),
            reason: o.reason.clone(),
        });
    }
    segments
}

/// Contiguous runs of labels (>= 0) as segments on `track`.
fn label_segments(track: &str, labels: &[i32], names: &[String]) -> Vec<TrackSpan> {
    planguard_data::label_runs(labels)
        .into_iter()
        .filter(|f| f.label != UNLABELLED)
        .map(|f| TrackSpan {
            track: track.into(),
            action: names
                .get(f.label as usize)
                .cloned()
                .unwrap_or_else(|| format!("label {}", f.label)),
            span: f.span,
            success: None,
            reason: None,
        })
        .collect()
}

/// Runs a random execution of D_M again from what its episode records (seed, scene draw,
/// perturbation, after-failure policy, task file) and returns the simulator's record if it
/// reproduces every recorded state bit for bit (as float32), else why not. Only the
/// `planguard collect` episodes (`extra.collector = "random"`) can be re-simulated.
pub fn resimulate_random(
    meta: &planguard_data::EpisodeMeta,
    states: &[Vec<f64>],
    draw: &EpisodeDraw,
    robot: &RobotModel,
) -> std::result::Result<EpisodeRecord, String> {
    use planguard_collect::{AfterFailure, Perturbation, RandomExecutionFactory};
    let extra = &meta.extra;
    if extra.get("collector").and_then(|v| v.as_str()) != Some("random") {
        return Err("not a random execution of `planguard collect`".into());
    }
    let get = |k: &str| {
        extra
            .get(k)
            .cloned()
            .ok_or_else(|| format!("no `{k}` in extra"))
    };
    let perturb: Perturbation =
        serde_json::from_value(get("perturbation")?).map_err(|e| format!("perturbation: {e}"))?;
    let after: AfterFailure =
        serde_json::from_value(get("after_failure")?).map_err(|e| format!("after_failure: {e}"))?;
    let task_file = get("task_file")?;
    let task_file = task_file.as_str().ok_or("task_file is not a string")?;
    let task = Task::load(task_file).map_err(|e| e.to_string())?;
    // As `planguard collect` runs its episodes.
    let mut cfg = EpisodeConfig {
        record_steps: true,
        perturb_scale: 0.0,
        stop_on_failure: after == AfterFailure::Stop,
        ..Default::default()
    };
    let dim = states.first().map_or(0, Vec::len);
    cfg.world.object_perception = dim == FeatureLayout::new(true).len();
    let mut factory = RandomExecutionFactory::new(
        robot.clone(),
        cfg.skills.clone(),
        perturb,
        meta.seed,
        cfg.world.control_dt(),
    );
    let rec = run_draw(robot, draw.clone(), &task, &cfg, &mut factory, None)
        .map_err(|e| e.to_string())?;
    if rec.states.len() != states.len() {
        return Err(format!(
            "the re-simulation has {} steps, the episode {}",
            rec.states.len(),
            states.len()
        ));
    }
    for (t, (a, b)) in rec.states.iter().zip(states).enumerate() {
        if a.len() != b.len() || a.iter().zip(b).any(|(x, y)| (*x as f32) != (*y as f32)) {
            return Err(format!(
                "the re-simulation departs from the recorded states at step {t}"
            ));
        }
    }
    Ok(rec)
}

impl Replay {
    /// Episode `episode` of a dataset (D_M or demonstrations): the state features, the visible
    /// and true labels, the supervisor's outcomes, the drawn scene, and the robot drawn from
    /// its joint positions at its localisation estimate.
    ///
    /// With `resimulate`, a random execution of `planguard collect` is run again from its seed
    /// and settings ([`resimulate_random`]); if that reproduces the recorded states bit for bit,
    /// the base and the cubes are drawn at the simulator's truth instead.
    pub fn from_dataset(
        dataset: &Dataset,
        episode: u64,
        robot: &RobotModel,
        resimulate: bool,
    ) -> Result<Replay> {
        let dir = dataset.dir();
        if dataset.episode_meta(episode).is_none() {
            let have: Vec<u64> = dataset.episodes().iter().map(|m| m.episode_index).collect();
            return Err(ReplayError::UnknownEpisode {
                path: dir.to_path_buf(),
                episode,
                available: abbreviate(&have),
            });
        }
        let ep = dataset.read_episode(episode)?;
        let path = dataset.episode_path(episode);
        if ep.is_empty() {
            return Err(invalid(path, "the episode has no steps"));
        }
        let info = dataset.info();
        let states: Vec<Vec<f64>> = (0..ep.len())
            .map(|t| ep.state(t).iter().map(|v| f64::from(*v)).collect())
            .collect();
        if let Some((t, _)) = states
            .iter()
            .enumerate()
            .find(|(_, s)| s.iter().any(|v| !v.is_finite()))
        {
            return Err(invalid(path, format!("frame {t}: non-finite state value")));
        }
        let mut notes = Vec::new();
        let draw: Option<EpisodeDraw> = if ep.meta.scenario_draw.is_null() {
            notes.push("the episode records no scenario draw: no tables, walls or cubes".into());
            None
        } else {
            let d: EpisodeDraw = serde_json::from_value(ep.meta.scenario_draw.clone())
                .map_err(|e| invalid(&path, format!("scenario_draw: {e}")))?;
            d.validate()
                .map_err(|e| invalid(&path, format!("scenario_draw: {e}")))?;
            Some(d)
        };
        let names = info.state_names.clone();
        let n = states.len();
        // The truth, if the episode can be re-simulated exactly.
        let truth = resimulated_truth(&ep, &states, draw.as_ref(), robot, resimulate, &mut notes);
        let robot_boxes_per_step =
            episode_robot(&names, &states, truth.as_ref(), robot, &mut notes);
        let cubes = draw.as_ref().map_or_else(Vec::new, |d| {
            d.cubes
                .iter()
                .enumerate()
                .map(|(k, c)| CubeTrack {
                    name: c.name.clone(),
                    size: c.size,
                    yaw: c.yaw,
                    positions: match &truth {
                        Some(r) => r.truth_cubes.iter().map(|row| row[k]).collect(),
                        None => vec![[c.x, c.y, c.z]; n],
                    },
                })
                .collect()
        });
        if !cubes.is_empty() && truth.is_none() {
            notes.push(
                "cubes are drawn at their start pose: a dataset keeps no cube path (replay a \
                 plan execution for true cube paths)"
                    .into(),
            );
        }
        let segments = episode_tracks(&ep, &info.action_labels, n);
        Ok(Replay {
            title: format!(
                "{} episode {} ({}, {})",
                dir.display(),
                episode,
                ep.meta.kind.name(),
                ep.meta.scenario
            ),
            recording_id: format!("planguard:{}:episode:{episode}", dir.display()),
            times: ep.timestamps.iter().map(|t| f64::from(*t)).collect(),
            state_groups: groups_of(&names),
            state_names: names,
            states,
            poses: if truth.is_some() {
                PoseSource::Truth
            } else {
                PoseSource::Estimated
            },
            robot: robot_boxes_per_step,
            cubes,
            held: truth.map(|r| r.truth_held),
            scene: draw.as_ref().map_or_else(Vec::new, scene_boxes),
            segments,
            probabilities: Vec::new(),
            online: Vec::new(),
            checks: Vec::new(),
            notes,
        })
    }

    /// A plan execution from its simulator record and the executor's trace: the true base and
    /// cube paths, the supervisor's outcomes, and the detector verdicts the executor made.
    pub fn from_execution(
        title: &str,
        record: &EpisodeRecord,
        trace: &ExecutionTrace,
        thresholds: &dyn Fn(ActionKind) -> f64,
        robot: &RobotModel,
    ) -> Result<Replay> {
        let src = Path::new(title);
        let n = record.states.len();
        if n == 0 {
            return Err(invalid(src, "the execution recorded no steps"));
        }
        if record.time.len() != n
            || record.truth_base.len() != n
            || record.truth_cubes.len() != n
            || record.truth_held.len() != n
        {
            return Err(invalid(
                src,
                format!(
                    "record columns of unequal length: {n} states, {} times, {} base poses, {} \
                     cube rows, {} held flags",
                    record.time.len(),
                    record.truth_base.len(),
                    record.truth_cubes.len(),
                    record.truth_held.len()
                ),
            ));
        }
        let ncubes = record.draw.cubes.len();
        if let Some(t) = record.truth_cubes.iter().position(|c| c.len() != ncubes) {
            return Err(invalid(
                src,
                format!("step {t}: cube count differs from the draw"),
            ));
        }
        if let Some(t) = record
            .states
            .iter()
            .position(|s| s.len() != record.feature_names.len() || s.iter().any(|v| !v.is_finite()))
        {
            return Err(invalid(
                src,
                format!("step {t}: wrong width or non-finite state"),
            ));
        }
        let names = record.feature_names.clone();
        let mut notes = Vec::new();
        let robot_per_step = match PoseColumns::find(&names) {
            Ok(cols) => record
                .states
                .iter()
                .zip(&record.truth_base)
                .map(|(s, b)| {
                    cols.pose(s, Some(*b))
                        .map_or_else(Vec::new, |p| robot_boxes(robot, &p))
                })
                .collect(),
            Err(missing) => {
                notes.push(format!("no `{missing}` feature: the robot is not drawn"));
                Vec::new()
            }
        };
        notes.push(
            "base and cube positions are the simulator's truth; the arm is drawn from the \
             measured joint positions"
                .into(),
        );
        let cubes = record
            .draw
            .cubes
            .iter()
            .enumerate()
            .map(|(k, c)| CubeTrack {
                name: c.name.clone(),
                size: c.size,
                yaw: c.yaw,
                positions: record.truth_cubes.iter().map(|row| row[k]).collect(),
            })
            .collect();
        let mut segments: Vec<TrackSpan> = record
            .actions
            .iter()
            .map(|a| TrackSpan {
                track: "supervisor".into(),
                action: a.name.clone(),
                span: Span::new(a.start_step.min(n), a.end_step.min(n)),
                success: Some(a.success),
                reason: a.reason.map(|r| r.label().to_string()),
            })
            .collect();
        let mut checks = Vec::new();
        for c in &trace.checks {
            let threshold = thresholds(c.kind);
            checks.push(Check {
                action: c.action.clone(),
                detector: c.kind.label().into(),
                time: c.time,
                verdict: c.verdict,
                probability: c.probability,
                threshold,
                truth_success: Some(c.truth_success),
                online: c.online,
            });
            segments.push(TrackSpan {
                track: "plan".into(),
                action: c.action.clone(),
                span: Span::new(c.steps.0.min(n), c.steps.1.min(n)),
                success: Some(c.verdict),
                reason: (!c.verdict)
                    .then(|| format!("judged failed (p = {:.3} < {threshold})", c.probability)),
            });
        }
        notes.push(format!(
            "execution {} (seed {}): {:?}, task completed: {}",
            trace.run, trace.seed, trace.stop, trace.task_completed
        ));
        if let Some(why) = &trace.invalid {
            notes.push(format!("the physics became invalid: {why}"));
        }
        Ok(Replay {
            title: title.to_string(),
            recording_id: format!("planguard:{title}:seed:{}", trace.seed),
            times: record.time.clone(),
            state_groups: groups_of(&names),
            state_names: names,
            states: record.states.clone(),
            poses: PoseSource::Truth,
            robot: robot_per_step,
            cubes,
            held: Some(record.truth_held.clone()),
            scene: scene_boxes(&record.draw),
            segments,
            probabilities: Vec::new(),
            online: Vec::new(),
            checks,
            notes,
        })
    }

    /// Adds the executor's online checks (`[time, probability]`, as
    /// [`ExecutionRecording::online_probability`](crate::ExecutionRecording)), each under the
    /// kind of the supervisor's action running at its time.
    pub fn add_online_probabilities(&mut self, points: &[[f64; 2]]) {
        for &[time, probability] in points {
            let step = self.times.partition_point(|t| *t < time - 1e-9);
            let kind = self
                .segments
                .iter()
                .find(|s| s.track == "supervisor" && s.span.start <= step && step < s.span.end)
                .and_then(|s| {
                    ActionKind::ALL
                        .into_iter()
                        .find(|k| s.action.starts_with(k.label()))
                });
            if let Some(k) = kind {
                self.online.push(ProbabilityPoint {
                    detector: k.label().into(),
                    time,
                    probability,
                });
            }
        }
    }

    /// Adds what `plan`'s detectors say about this episode's action fragments: at every
    /// `every`-th step of a fragment, the probability its kind's detector gives the fragment so
    /// far (the end-stage window of its states up to that step, as if the action ended there),
    /// and at the fragment's last step the end-of-action verdict the executor would make.
    ///
    /// Fragments come from the `truth` track if there is one (demos), else from the visible
    /// labels, else from the supervisor's actions (a plan execution); fragments of kinds the
    /// plan has no detector for are skipped. The truth of each verdict is the supervisor
    /// outcome spanning the same steps, if any. A replay that already has verdicts (a plan
    /// execution: the executor's own) gets the running probabilities only.
    pub fn add_detector_probabilities(
        &mut self,
        plan: &FailureAwarePlan,
        plan_dir: &Path,
        every: usize,
    ) -> Result<()> {
        let every = every.max(1);
        let set = plan.detectors();
        if set.input_dim() != self.state_names.len() {
            return Err(invalid(
                plan_dir,
                format!(
                    "the plan's detectors read {} state features, the episode has {}",
                    set.input_dim(),
                    self.state_names.len()
                ),
            ));
        }
        let track = if self.segments.iter().any(|s| s.track == "truth") {
            "truth".to_string()
        } else if let Some(s) = self
            .segments
            .iter()
            .find(|s| s.track.starts_with("visible"))
        {
            s.track.clone()
        } else if self.segments.iter().any(|s| s.track == "supervisor") {
            "supervisor".to_string()
        } else {
            self.notes
                .push("no labelled fragments: no detector probabilities".into());
            return Ok(());
        };
        let fragments: Vec<TrackSpan> = self
            .segments
            .iter()
            .filter(|s| s.track == track)
            .cloned()
            .collect();
        let window_len = planguard_plan::ActionChecker::window_len(set);
        let add_checks = self.checks.is_empty();
        for f in fragments {
            let Some(kind) = ActionKind::ALL
                .into_iter()
                .find(|k| f.action.starts_with(k.label()))
            else {
                continue;
            };
            let Some(det) = set.get(kind) else { continue };
            if f.span.end <= f.span.start {
                continue;
            }
            let mut steps: Vec<usize> = (f.span.start + every - 1..f.span.end - 1)
                .step_by(every)
                .collect();
            steps.push(f.span.end - 1);
            for t in steps {
                let w = end_window(&self.states[f.span.start..=t], window_len).map_err(|e| {
                    ReplayError::Plan {
                        context: format!("{}: window of `{}`", plan_dir.display(), f.action),
                        err: e,
                    }
                })?;
                let v = det.check(&w).map_err(|e| ReplayError::Plan {
                    context: format!("{}: detector `{kind}`", plan_dir.display()),
                    err: planguard_plan::PlanError::nn(format!("detector `{kind}`"), e),
                })?;
                self.probabilities.push(ProbabilityPoint {
                    detector: kind.label().into(),
                    time: self.times[t],
                    probability: v.probability,
                });
                if add_checks && t == f.span.end - 1 {
                    let truth = self
                        .segments
                        .iter()
                        .find(|s| {
                            s.track == "supervisor"
                                && s.span.start == f.span.start
                                && s.span.end == f.span.end
                        })
                        .and_then(|s| s.success);
                    self.checks.push(Check {
                        action: f.action.clone(),
                        detector: kind.label().into(),
                        time: self.times[t],
                        verdict: v.success,
                        probability: v.probability,
                        threshold: det.threshold,
                        truth_success: truth,
                        online: false,
                    });
                }
            }
        }
        self.notes.push(format!(
            "detector probabilities from {} on the `{track}` fragments, every {every} steps",
            plan_dir.display()
        ));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn abbreviate_lists_few_and_ranges_many() {
        assert_eq!(abbreviate(&[]), "none");
        assert_eq!(abbreviate(&[3, 4]), "3, 4");
        let many: Vec<u64> = (0..20).collect();
        assert_eq!(abbreviate(&many), "20 episodes, 0..19");
    }

    #[test]
    fn label_segments_are_the_labelled_runs() {
        let names = vec!["move".to_string(), "pick".to_string()];
        let s = label_segments("truth", &[-1, 0, 0, 1, 1, 1, -1], &names);
        assert_eq!(s.len(), 2);
        assert_eq!(
            (s[0].action.as_str(), s[0].span.start, s[0].span.end),
            ("move", 1, 3)
        );
        assert_eq!(
            (s[1].action.as_str(), s[1].span.start, s[1].span.end),
            ("pick", 3, 6)
        );
    }

    #[test]
    fn groups_follow_the_simulator_layout() {
        let g = groups_of(&["odom_x".into(), "shoulder_pan_pos".into(), "mine".into()]);
        assert_eq!(g, ["odometry", "arm_position", "state"]);
    }
}
