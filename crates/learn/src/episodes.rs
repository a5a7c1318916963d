//! The dataset -> sequence glue the stages and the CLI's `train` / `segment` share: demos
//! chosen, episodes as sequences and labels, fragments, segmentation and its scores.

use crate::*;

/// Which demos a plan learns from: the first `n` successful demos (a demo without a verdict
/// counts as successful) and the failed ones recorded on the way to them, in episode order, as
/// `(used, held_out)`; `n = None` uses them all. With `successful_only` the failed demos among
/// the used ones are dropped (they stay out of the held-out part too, which is what follows the
/// `n`-th successful demo). An `n` of 0, or more than the dataset's successful demos, is an
/// error naming the dataset.
pub fn select_demos(
    mut demos: Vec<Episode>,
    n: Option<usize>,
    successful_only: bool,
    what: &Path,
) -> Result<(Vec<Episode>, Vec<Episode>)> {
    demos.sort_by_key(|e| e.meta.episode_index);
    let ok = |e: &Episode| e.meta.verdict != Some(DemoVerdict::Failure);
    let n_ok = demos.iter().filter(|e| ok(e)).count();
    let n = n.unwrap_or(n_ok);
    let bad = |message: String| LearnError::Dataset {
        path: what.to_path_buf(),
        message,
    };
    if n == 0 {
        return Err(bad("--demos-used must be at least 1".into()));
    }
    if n > n_ok {
        return Err(bad(format!(
            "--demos-used {n} asks for {n} successful demos; the dataset has {n_ok} (of {} episodes)",
            demos.len()
        )));
    }
    let mut seen = 0;
    let cut = demos
        .iter()
        .position(|e| {
            seen += usize::from(ok(e));
            seen == n
        })
        .expect("n <= the successful demos")
        + 1;
    let held = demos.split_off(cut);
    if successful_only {
        demos.retain(ok);
    }
    Ok((demos, held))
}

/// The demos of a demo dataset as groups of episode positions in `eps`: a demo recorded with
/// redos (`DemoConfig::redo_failed` of planguard-collect) is its failed attempts followed by the
/// attempt that ended it (the same `demo` in their `extra`); any other episode is a demo of its
/// own. Groups come in the order of their first episode.
pub fn demo_groups(eps: &[Episode]) -> Vec<Vec<usize>> {
    let mut groups: Vec<(Option<u64>, Vec<usize>)> = Vec::new();
    for (i, e) in eps.iter().enumerate() {
        let slot = e.meta.extra.get("demo").and_then(|v| v.as_u64());
        match groups.last_mut() {
            Some((Some(s), g)) if slot == Some(*s) => g.push(i),
            _ => groups.push((slot, vec![i])),
        }
    }
    groups.into_iter().map(|(_, g)| g).collect()
}

/// Opens a dataset and reads all episodes (an empty dataset is an error).
pub fn open_dataset(dir: &Path) -> Result<(Dataset, Vec<Episode>)> {
    let ds_err = |e: planguard_data::DataError| LearnError::Dataset {
        path: dir.to_path_buf(),
        message: e.to_string(),
    };
    let ds = Dataset::open(dir).map_err(ds_err)?;
    let eps = ds.read_all().map_err(ds_err)?;
    if eps.is_empty() {
        return Err(LearnError::Dataset {
            path: dir.to_path_buf(),
            message: "no episodes".into(),
        });
    }
    Ok((ds, eps))
}

/// The network input of an episode: its `observation.state` rows, optionally followed by the
/// `action` (command) columns.
pub fn episode_sequence(ep: &Episode, with_commands: bool) -> Result<nn::Sequence> {
    let dim = ep.state_dim + if with_commands { ep.command_dim } else { 0 };
    let mut data = Vec::with_capacity(ep.len() * dim);
    for t in 0..ep.len() {
        data.extend_from_slice(ep.state(t));
        if with_commands {
            data.extend_from_slice(ep.command(t));
        }
    }
    nn::Sequence::new(data, dim)
        .map_err(|e| LearnError::nn(format!("episode {} features", ep.meta.episode_index), e))
}

/// What [`goal_sequence`] needs to compute each step's goal: the task whose actions the
/// episodes' fragments are matched to, and the robot (its footprint sets the work poses).
#[derive(Debug, Clone, Copy)]
pub struct GoalContext<'a> {
    /// The task (the k-th fragment of a kind is the task's k-th action of that kind; fragments
    /// beyond the task's count reuse its last such action).
    pub task: &'a Task,
    /// The robot.
    pub robot: &'a RobotModel,
    /// The label names of the dataset (`action_labels`).
    pub names: &'a [String],
}

/// An episode's detector input with the goal features: [`episode_sequence`] (states only),
/// each step followed by its action's goal in the robot's frame
/// ([`planguard_sim::ActionTargets::goal_features`] from the episode's recorded map and the
/// step's `loc_x`, `loc_y`, `loc_yaw`). `labels` are the per-step labels (the supervisor's or a
/// segmentation) that say which action each step belongs to. An episode without a map, a
/// label that is no action kind of the task, or a state without localisation is an error
/// naming the episode.
pub fn goal_sequence(ep: &Episode, labels: &[usize], g: &GoalContext) -> Result<nn::Sequence> {
    let idx = ep.meta.episode_index;
    let bad = |message: String| LearnError::Stage {
        stage: "goal features".into(),
        message: format!("episode {idx}: {message}"),
    };
    let draw = recorded_draw(ep).map_err(|p| bad(format!("{p}, so the goals are unknown")))?;
    let loc = FeatureLayout::new(false)
        .localization()
        .filter(|l| l.iter().all(|&i| i < ep.state_dim))
        .ok_or_else(|| bad("the state has no loc_x, loc_y, loc_yaw".into()))?;
    if labels.len() != ep.len() {
        return Err(bad(format!(
            "{} labels for {} steps",
            labels.len(),
            ep.len()
        )));
    }
    let params = SkillParams::default();
    let mut seen: BTreeMap<usize, usize> = BTreeMap::new();
    let dim = ep.state_dim + GOAL_FEATURES.len();
    let mut data = Vec::with_capacity(ep.len() * dim);
    for sg in nn::label_runs(labels) {
        let name = g
            .names
            .get(sg.label)
            .ok_or_else(|| bad(format!("label {} is not in the label set", sg.label)))?;
        let of_kind: Vec<usize> = g
            .task
            .actions
            .iter()
            .enumerate()
            .filter(|(_, a)| a.kind.label() == name)
            .map(|(i, _)| i)
            .collect();
        let k = seen.entry(sg.label).or_insert(0);
        let index = *of_kind
            .get(*k)
            .or(of_kind.last())
            .ok_or_else(|| bad(format!("`{name}` is no action of task `{}`", g.task.name)))?;
        *k += 1;
        let targets = ActionTargets::compute(g.task, index, &draw, g.robot, &params);
        for t in sg.start()..sg.end() {
            let st = ep.state(t);
            data.extend_from_slice(st);
            let l = loc.map(|i| f64::from(st[i]));
            data.extend(targets.goal_features(l).iter().map(|v| *v as f32));
        }
    }
    nn::Sequence::new(data, dim)
        .map_err(|e| LearnError::nn(format!("episode {idx} goal features"), e))
}

/// The visible per-step labels of an episode as `0..n` (an unlabelled or out-of-range step is
/// an error).
pub fn episode_labels(ep: &Episode, n: usize) -> Result<Vec<usize>> {
    ep.labels
        .iter()
        .enumerate()
        .map(|(t, &l)| {
            if l == UNLABELLED || l < 0 || l as usize >= n {
                Err(LearnError::Stage {
                    stage: "labels".into(),
                    message: format!(
                        "episode {} step {t} has label {l}, expected 0..{n}",
                        ep.meta.episode_index
                    ),
                })
            } else {
                Ok(l as usize)
            }
        })
        .collect()
}

/// The action fragments of an episode cut by `labels` (runs of equal labels).
pub fn episode_fragments(
    ep: &Episode,
    seq: &nn::Sequence,
    labels: &[usize],
    names: &[String],
) -> Vec<nn::Fragment> {
    nn::label_runs(labels)
        .into_iter()
        .map(|s| nn::Fragment {
            action: s.label,
            seq: seq.slice(s.start(), s.end()),
            success: ep.fragment_succeeded(&names[s.label], s.span),
        })
        .collect()
}

/// Per-step labels of each episode by the Action Model's vote, and the scores over all
/// episodes that have `truth.action_label` (frame accuracy over all steps, the other scores
/// averaged per episode).
pub fn segment_episodes(
    model: &nn::TrainedActionModel,
    eps: &[Episode],
) -> Result<(Vec<Vec<usize>>, Option<nn::SegmentationScores>)> {
    segment_episodes_with(model, eps, &nn::Decoding::default())
}

/// [`segment_episodes`] with the votes read by `decoding` (Viterbi, a minimum segment
/// duration); the default decoding gives exactly [`segment_episodes`]'s labels.
pub fn segment_episodes_with(
    model: &nn::TrainedActionModel,
    eps: &[Episode],
    decoding: &nn::Decoding,
) -> Result<(Vec<Vec<usize>>, Option<nn::SegmentationScores>)> {
    // One episode per task over the current pool; each is labelled on its own, so the labels
    // do not depend on the pool's size.
    let labels = eps
        .par_iter()
        .with_max_len(1)
        .map(|ep| {
            let seq = episode_sequence(ep, false)?;
            model.label_steps_with(&seq, decoding).map_err(|e| {
                LearnError::nn(format!("segmenting episode {}", ep.meta.episode_index), e)
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let scores = score_segmentation(eps, &labels)?;
    Ok((labels, scores))
}

/// Scores per-step `labels` (one vector per episode) against the episodes'
/// `truth.action_label`: frame accuracy over all steps, edit and F1@{10,25,50} averaged per
/// episode; `None` if no episode has truth labels.
pub fn score_segmentation(
    eps: &[Episode],
    labels: &[Vec<usize>],
) -> Result<Option<nn::SegmentationScores>> {
    let (mut all_p, mut all_t) = (Vec::new(), Vec::new());
    let mut sums = [0.0f64; 4];
    let mut scored = 0usize;
    for (ep, pred) in eps.iter().zip(labels) {
        if let Some(truth) = &ep.truth_labels {
            let truth: Vec<usize> = truth
                .iter()
                .map(|&l| if l < 0 { usize::MAX } else { l as usize })
                .collect();
            let s = nn::segmentation_scores(pred, &truth)
                .map_err(|e| LearnError::nn("segmentation scores", e))?;
            sums[0] += s.edit;
            sums[1] += s.f1_10;
            sums[2] += s.f1_25;
            sums[3] += s.f1_50;
            scored += 1;
            all_p.extend_from_slice(pred);
            all_t.extend_from_slice(&truth);
        }
    }
    if scored == 0 {
        return Ok(None);
    }
    let n = scored as f64;
    Ok(Some(nn::SegmentationScores {
        frame_accuracy: nn::frame_accuracy(&all_p, &all_t)
            .map_err(|e| LearnError::nn("frame accuracy", e))?,
        edit: sums[0] / n,
        f1_10: sums[1] / n,
        f1_25: sums[2] / n,
        f1_50: sums[3] / n,
    }))
}

/// Aligns per-step labels to the task's action sequence: the labelling with the task's actions
/// as consecutive (possibly empty) segments, in order, that disagrees with `pred` on the fewest
/// steps (an exact O(K T) dynamic programme).
///
/// The Action Model's vote can leave short stray runs of another label inside an action; the
/// plan knows its own action order, so fragments are cut from the aligned labels (the raw and
/// the aligned segmentation are both scored). Ties prefer the earliest boundary.
pub fn align_to_task(pred: &[usize], task: &[usize]) -> Vec<usize> {
    let t_len = pred.len();
    let k_len = task.len();
    if t_len == 0 || k_len == 0 {
        return pred.to_vec();
    }
    // prefix[k][t]: steps of pred[..t] labelled task[k].
    let prefix: Vec<Vec<u32>> = task
        .iter()
        .map(|&lab| {
            let mut p = vec![0u32; t_len + 1];
            for t in 0..t_len {
                p[t + 1] = p[t] + u32::from(pred[t] == lab);
            }
            p
        })
        .collect();
    // dp[k][t]: least mismatches covering pred[..t] with the first k segments.
    let inf = u64::MAX / 4;
    let mut dp = vec![vec![inf; t_len + 1]; k_len + 1];
    let mut back = vec![vec![0usize; t_len + 1]; k_len + 1];
    dp[0][0] = 0;
    for k in 1..=k_len {
        let p = &prefix[k - 1];
        let mut best = inf;
        let mut arg = 0usize;
        for t in 0..=t_len {
            // Candidate start s = t: dp[k-1][s] - s + p[s].
            if dp[k - 1][t] < inf {
                let v = dp[k - 1][t] + u64::from(p[t]) + (t_len - t) as u64;
                if v < best {
                    best = v;
                    arg = t;
                }
            }
            if best < inf {
                // cost(s..t) = (t - s) - (p[t] - p[s]); stored with an offset of t_len.
                dp[k][t] = best + t as u64 - u64::from(p[t]) - t_len as u64;
                back[k][t] = arg;
            }
        }
    }
    let mut out = vec![0usize; t_len];
    let mut t = t_len;
    for k in (1..=k_len).rev() {
        let s = back[k][t];
        for x in &mut out[s..t] {
            *x = task[k - 1];
        }
        t = s;
    }
    out
}

/// The rule-based baseline of the paper's Table 1 (after Konidaris et al. 2018): per action
/// kind, an interval postcondition around the last states of the successful fragments of that
/// kind in `eps` cut by `labels` (one label vector per episode).
pub fn fit_interval_checker(
    eps: &[Episode],
    labels: &[Vec<usize>],
    names: &[String],
    opts: &planguard_plan::IntervalOptions,
    window_len: usize,
) -> Result<IntervalChecker> {
    let mut ends: BTreeMap<ActionKind, Vec<Vec<f32>>> = BTreeMap::new();
    for (ep, l) in eps.iter().zip(labels) {
        for s in nn::label_runs(l) {
            let Some(kind) = ActionKind::from_label(&names[s.label]) else {
                continue;
            };
            if ep.fragment_succeeded(&names[s.label], s.span) {
                ends.entry(kind)
                    .or_default()
                    .push(ep.state(s.end() - 1).to_vec());
            }
        }
    }
    let mut rules = BTreeMap::new();
    for (k, e) in ends {
        let r = planguard_plan::IntervalPostcondition::fit(&e, opts).map_err(|e| {
            LearnError::Stage {
                stage: "baseline".into(),
                message: format!("postcondition of `{k}`: {e}"),
            }
        })?;
        rules.insert(k, r);
    }
    Ok(IntervalChecker { rules, window_len })
}

/// `items` shuffled by `seed` and split into (training, validation), the validation part
/// `fraction` of them, rounded, but never all of them: at least one item is left to train on.
pub fn split_validation<T>(mut items: Vec<T>, fraction: f64, seed: u64) -> (Vec<T>, Vec<T>) {
    let mut rng = nn::Rng::new(seed);
    rng.shuffle(&mut items);
    let n_val =
        ((items.len() as f64 * fraction).round() as usize).min(items.len().saturating_sub(1));
    let val = items.split_off(items.len() - n_val);
    (items, val)
}

/// The world's object-perception setting whose layout is `names`.
pub(crate) fn perception_of(names: &[String], what: &Path) -> Result<bool> {
    for op in [true, false] {
        if FeatureLayout::new(op).names() == names {
            return Ok(op);
        }
    }
    Err(LearnError::FeatureLayout {
        context: what.display().to_string(),
        message: format!(
            "its {} state features are not the simulated world's layout (with or without object perception)",
            names.len()
        ),
    })
}
