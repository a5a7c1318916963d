//! Stage 5, `detectors`: one Detector per action kind of the task, fine-tuned from the
//! meta-learned Detect Model on D_N (and, if asked, fragments of D_M), each with its threshold
//! (calibrated or conformal, if asked).

use super::detect_model::MetaModel;
use super::segment::Segmentation;
use super::Run;
use crate::*;

/// The fine-tuned Detectors and what the plan records about them.
pub(crate) struct Detectors {
    /// One per action kind of the task.
    pub detectors: BTreeMap<ActionKind, nn::Detector>,
    /// Their held-out curves, by kind.
    pub curves: BTreeMap<String, nn::FineTuneCurve>,
    /// The conformal thresholds, by kind (with `--alpha`).
    pub conformal: serde_json::Map<String, serde_json::Value>,
    /// The calibrated thresholds, by kind (with `--calibrate`).
    pub calibration: serde_json::Map<String, serde_json::Value>,
    /// The fine-tuning settings used (the monitors use them too).
    pub ft: nn::FineTuneConfig,
    /// What the curves were measured on.
    pub held_on: &'static str,
    /// The task's action kinds, sorted, once each.
    pub kinds: Vec<ActionKind>,
}

/// Fine-tunes one Detector per action kind of the task.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run(
    run: &mut Run,
    meta: &MetaModel,
    seg: &Segmentation,
    demos: &[Episode],
    heldout_demos: &[Episode],
    random: &[Episode],
    rds: &Dataset,
    names: &[String],
) -> Result<Detectors> {
    let cfg = run.cfg;
    let on = &mut *run.on;
    let (notes, timings) = (&mut run.notes, &mut run.timings);
    let (seg_labels, held_labels) = (&seg.seg_labels, &seg.held_labels);
    let t0 = Instant::now();
    on(&LearnEvent::Stage {
        name: "detectors",
        cached: false,
    });
    let wl = meta.meta.model.config.window_len;
    let to_frags = |eps: &[Episode], labels: &[Vec<usize>]| -> Result<Vec<nn::Fragment>> {
        let mut out = Vec::new();
        for (ep, l) in eps.iter().zip(labels) {
            let seq = super::detector_sequence(cfg, names, ep, l)?;
            out.extend(episode_fragments(ep, &seq, l, names));
        }
        Ok(out)
    };
    let train_frags = to_frags(demos, seg_labels)?;
    let (dm_frags, calib_frags) = dm_fragments(cfg, random, names, notes)?;
    let (held_frags, held_on) = if heldout_demos.is_empty() {
        (
            train_frags.clone(),
            "the training demos (no other demos in the dataset)",
        )
    } else {
        (
            to_frags(heldout_demos, held_labels)?,
            "the demos beyond --demos-used",
        )
    };
    let ft = nn::FineTuneConfig {
        steps: cfg.fine_tune.steps,
        lr: cfg.fine_tune.lr.unwrap_or(meta.meta.maml.inner_lr),
        threshold: cfg.fine_tune.threshold,
        keep_best: cfg.fine_tune.keep_best && !heldout_demos.is_empty(),
    };
    let mut kinds: Vec<ActionKind> = cfg.task.actions.iter().map(|a| a.kind).collect();
    kinds.sort();
    kinds.dedup();
    // Every kind's windows first, in kind order (they draw from one rng, so the draws are the
    // same as one kind at a time), then the fine-tunings in parallel over the current pool:
    // each is a pure function of its windows, so the detectors are the same for any pool size.
    let sets = WindowSets {
        train: &train_frags,
        dm: &dm_frags,
        held: &held_frags,
        demos: demos.len(),
    }
    .per_kind(cfg, meta, &kinds, names, rds)?;
    let tuned_all = fine_tune_all(cfg, &meta.meta, &sets, &ft);
    let mut out = Detectors {
        detectors: BTreeMap::new(),
        curves: BTreeMap::new(),
        conformal: serde_json::Map::new(),
        calibration: serde_json::Map::new(),
        ft,
        held_on,
        kinds,
    };
    let (mut summary, mut warnings) = (Vec::new(), Vec::new());
    for (i, (s, tuned)) in sets.iter().zip(tuned_all).enumerate() {
        let (kind, train) = (&s.kind, &s.windows.train);
        let (mut det, curve) = tuned
            .and_then(|(d, c)| Ok((d.with_view(meta.view.clone())?, c)))
            .map_err(|e| LearnError::nn(format!("fine-tuning Detector_{kind}"), e))?;
        let checks = ThresholdChecks {
            calib_frags: &calib_frags,
            held_frags: &held_frags,
            held_out_demos: !heldout_demos.is_empty(),
            wl,
        };
        for w in checks.set_threshold(cfg, &mut det, s, &mut out)? {
            warnings.push(w.clone());
            notes.push(w);
        }
        on(&LearnEvent::Progress {
            stage: "detectors",
            pos: i as u64 + 1,
            len: out.kinds.len() as u64,
            message: format!(
                "Detector_{kind}: {} windows ({} positive), held-out balanced accuracy {:.3} -> {:.3} (step {} of {} kept)",
                train.len(),
                train.iter().filter(|w| w.success).count(),
                curve.balanced_accuracy.first().copied().unwrap_or(f64::NAN),
                curve.chosen_balanced_accuracy(),
                curve.chosen_step,
                out.ft.steps
            ),
        });
        let chosen = curve.chosen_balanced_accuracy();
        summary.push(format!("{kind} {chosen:.3}"));
        if chosen <= CHANCE_WARNING {
            let w = format!(
                "warning: Detector_{kind}'s held-out balanced accuracy is {chosen:.3} at step {} (at most {CHANCE_WARNING}, near chance): it would false-alarm or miss on most executions; record more demos (with failures) or check the segmentation",
                curve.chosen_step
            );
            warnings.push(w.clone());
            notes.push(w);
        }
        out.detectors.insert(*kind, det);
        out.curves.insert(kind.label().to_string(), curve);
    }
    let dt = t0.elapsed().as_secs_f64();
    timings.insert("detectors".to_string(), dt);
    on(&LearnEvent::Done {
        stage: "detectors",
        seconds: dt,
        summary: format!(
            "held-out balanced accuracy ({held_on}): {}{}",
            summary.join(", "),
            warnings
                .iter()
                .map(|w| format!("\n  {w}"))
                .collect::<String>()
        ),
    });
    Ok(out)
}

/// Fragments of D_M, when asked for: up to `dm_fragments` per action and outcome to fine-tune
/// on, and the next `calibrate` per action and outcome (disjoint) to calibrate the thresholds
/// on, each with whether it failed for a physical reason ([`PHYSICAL_REASONS`]).
#[allow(clippy::type_complexity)]
fn dm_fragments(
    cfg: &LearnConfig,
    random: &[Episode],
    names: &[String],
    notes: &mut Vec<String>,
) -> Result<(Vec<nn::Fragment>, Vec<(nn::Fragment, bool)>)> {
    let mut dm_frags = Vec::new();
    let mut calib_frags: Vec<(nn::Fragment, bool)> = Vec::new();
    let mut dm_added = 0usize;
    if cfg.fine_tune.dm_fragments > 0 || cfg.fine_tune.calibrate > 0 {
        // Each fragment with whether it failed for a physical reason (PHYSICAL_REASONS).
        let mut pool: Vec<(nn::Fragment, bool)> = Vec::new();
        for ep in random {
            let l = episode_labels(ep, names.len())?;
            let seq = super::detector_sequence(cfg, names, ep, &l)?;
            for (f, sg) in episode_fragments(ep, &seq, &l, names)
                .into_iter()
                .zip(nn::label_runs(&l))
            {
                let physical = ep
                    .fragment_reason(&names[sg.label], sg.span)
                    .is_some_and(|r| PHYSICAL_REASONS.contains(&r));
                pool.push((f, physical));
            }
        }
        let mut prng = nn::Rng::new(cfg.seed ^ 0xD3);
        prng.shuffle(&mut pool);
        let mut taken: BTreeMap<(usize, bool), usize> = BTreeMap::new();
        for (f, physical) in pool {
            let n = taken.entry((f.action, f.success)).or_insert(0);
            if *n < cfg.fine_tune.dm_fragments {
                *n += 1;
                dm_added += 1;
                dm_frags.push(f);
            } else if *n < cfg.fine_tune.dm_fragments + cfg.fine_tune.calibrate {
                // Disjoint from the fine-tuning fragments: the calibration set.
                *n += 1;
                calib_frags.push((f, physical));
            }
        }
        if cfg.fine_tune.calibrate > 0 {
            notes.push(format!(
                "detector thresholds calibrated on {} other fragments of D_M (up to {} successful and {} failed per kind, failures with a physical reason only; end stages)",
                calib_frags.len(),
                cfg.fine_tune.calibrate,
                cfg.fine_tune.calibrate
            ));
        }
    }
    if cfg.fine_tune.dm_fragments > 0 {
        notes.push(format!(
            "detectors fine-tuned on the demos plus {dm_added} fragments of D_M (up to {} successful and {} failed per kind)",
            cfg.fine_tune.dm_fragments, cfg.fine_tune.dm_fragments
        ));
    }
    Ok((dm_frags, calib_frags))
}

/// The fragments one Detector's windows are cut from.
struct WindowSets<'a> {
    /// The segmented demos' fragments (D_N).
    train: &'a [nn::Fragment],
    /// D_M's fragments to fine-tune on (may be empty).
    dm: &'a [nn::Fragment],
    /// The held-out fragments (the curves and `keep_best`).
    held: &'a [nn::Fragment],
    /// How many demos were segmented (for the error message).
    demos: usize,
}

impl WindowSets<'_> {
    /// Every kind's training windows (with crops and augmentation), groups, held-out windows
    /// and normalisation, through the meta-model's view, drawn in kind order from one rng.
    fn per_kind(
        &self,
        cfg: &LearnConfig,
        meta: &MetaModel,
        kinds: &[ActionKind],
        names: &[String],
        rds: &Dataset,
    ) -> Result<Vec<KindWindows>> {
        let (train_frags, dm_frags, held_frags) = (self.train, self.dm, self.held);
        let wl = meta.meta.model.config.window_len;
        let mut rng = nn::Rng::new(cfg.seed ^ 0xF1);
        let aug_features = AugmentFeatures::of(&rds.info().state_names);
        let mut sets = Vec::with_capacity(kinds.len());
        for (i, kind) in kinds.iter().enumerate() {
            let act = names
                .iter()
                .position(|n| n == kind.label())
                .expect("checked against the labels above");
            let mut w = detector_windows(
                train_frags,
                dm_frags,
                held_frags,
                act,
                wl,
                cfg.fine_tune.crops,
                &mut rng,
                kind.label(),
            )?;
            if cfg.fine_tune.augment > 0 {
                let mut arng = nn::Rng::new(cfg.seed ^ 0xA6 ^ ((i as u64) << 8));
                let n0 = w.train.len();
                for _ in 0..cfg.fine_tune.augment {
                    for k in 0..n0 {
                        let aug = augment_window(&w.train[k].window, &aug_features, &mut arng);
                        w.train.push(nn::LabeledWindow {
                            window: aug,
                            success: w.train[k].success,
                        });
                        w.groups.push(w.groups[k]);
                    }
                }
            }
            let norm = meta.prepare(&mut w.train, &mut w.held)?;
            if w.train_positives() == 0 {
                return Err(LearnError::Stage {
                    stage: "detectors".into(),
                    message: format!(
                        "no successful `{kind}` fragment in the {} segmented demos: cannot fine-tune Detector_{kind}",
                        self.demos
                    ),
                });
            }
            sets.push(KindWindows {
                kind: *kind,
                act,
                windows: w,
                norm,
            });
        }
        Ok(sets)
    }
}

/// Fine-tunes every kind's Detector in parallel over the current pool (each is a pure function
/// of its windows, so the result is the same for any pool size).
fn fine_tune_all(
    cfg: &LearnConfig,
    meta: &nn::MetaDetectModel,
    sets: &[KindWindows],
    ft: &nn::FineTuneConfig,
) -> Vec<nn::Result<(nn::Detector, nn::FineTuneCurve)>> {
    sets.par_iter()
        .with_max_len(1)
        .map(|s| {
            fine_tune_detector(
                meta,
                &s.norm,
                &s.windows,
                cfg.fine_tune.failed_share,
                ft,
                s.kind.label(),
            )
        })
        .collect()
}

/// What a Detector's threshold is set from, beyond the fine-tuning's default.
struct ThresholdChecks<'a> {
    /// D_M's calibration fragments, with whether each failed physically.
    calib_frags: &'a [(nn::Fragment, bool)],
    /// The held-out fragments (conformal thresholds).
    held_frags: &'a [nn::Fragment],
    /// Whether the held-out fragments are other demos than the training ones.
    held_out_demos: bool,
    /// The window length.
    wl: usize,
}

impl ThresholdChecks<'_> {
    /// Sets `det`'s threshold by calibration on D_M (`--calibrate`) and then conformally
    /// (`--alpha`), recording both in `out`; returns the warnings.
    fn set_threshold(
        &self,
        cfg: &LearnConfig,
        det: &mut nn::Detector,
        s: &KindWindows,
        out: &mut Detectors,
    ) -> Result<Vec<String>> {
        let (kind, act, wl) = (&s.kind, s.act, self.wl);
        let mut warnings = Vec::new();
        if cfg.fine_tune.calibrate > 0 {
            let (pp, pn) = self.calibration_probabilities(det, s)?;
            if let Some(t) = calibrate_threshold(&pp, &pn) {
                out.calibration.insert(
                    kind.label().to_string(),
                    serde_json::json!({"threshold": t, "successful": pp.len(), "failed": pn.len()}),
                );
                det.threshold = t;
            }
        }
        if let Some(alpha) = cfg.fine_tune.alpha {
            let c = successful_end_windows(self.held_frags, act, wl)
                .and_then(|ws| {
                    conformal_calibration(
                        det,
                        &ws,
                        "held-out successful end windows",
                        alpha,
                        self.held_out_demos,
                    )
                })
                .map_err(|e| {
                    LearnError::nn(format!("conformal threshold of Detector_{kind}"), e)
                })?;
            if let Some(t) = c.threshold {
                det.threshold = t;
            } else {
                warnings.push(format!(
                    "warning: Detector_{kind} keeps threshold {:.3}: {}",
                    det.threshold, c.why
                ));
            }
            out.conformal.insert(kind.label().to_string(), json(&c));
        }
        Ok(warnings)
    }

    /// The Detector's success probabilities on the end windows of D_M's successful and
    /// physically failed calibration fragments of its action.
    fn calibration_probabilities(
        &self,
        det: &nn::Detector,
        s: &KindWindows,
    ) -> Result<(Vec<f64>, Vec<f64>)> {
        let (kind, act, wl, calib_frags) = (&s.kind, s.act, self.wl, self.calib_frags);
        let (mut pos, mut neg) = (Vec::new(), Vec::new());
        for (f, physical) in calib_frags.iter().filter(|(f, _)| f.action == act) {
            if !f.success && !physical {
                // An `off_target` end looks like a success to every detector of the state
                // (nothing in it says where the goal was): calibrating on it only moves
                // the threshold at random (measured: docs/plan.md).
                continue;
            }
            let w = nn::stage_window(&f.seq, nn::Stage::End, wl)
                .map_err(|e| LearnError::nn(format!("calibration window of `{kind}`"), e))?;
            if f.success {
                pos.push(w);
            } else {
                neg.push(w);
            }
        }
        let prob = |ws: &[nn::Window]| -> Result<Vec<f64>> {
            if ws.is_empty() {
                return Ok(Vec::new());
            }
            Ok(det
                .check_many(ws)
                .map_err(|e| LearnError::nn(format!("calibrating Detector_{kind}"), e))?
                .iter()
                .map(|v| v.probability)
                .collect())
        };
        Ok((prob(&pos)?, prob(&neg)?))
    }
}
