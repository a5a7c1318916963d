//! Stage 5b, `monitors` (beyond the paper): one online monitor per action kind, fine-tuned to
//! tell a healthy window of the action from one that ends in a physical failure.

use super::detect_model::MetaModel;
use super::detectors::Detectors;
use super::segment::Segmentation;
use super::Run;
use crate::*;

/// The online monitors (none unless asked for) and their conformal thresholds by kind.
pub(crate) type Monitors = (
    BTreeMap<ActionKind, nn::Detector>,
    serde_json::Map<String, serde_json::Value>,
);
/// Fine-tunes the online monitors, if `cfg.monitors.enabled`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run(
    run: &mut Run,
    meta: &MetaModel,
    det: &Detectors,
    seg: &Segmentation,
    demos: &[Episode],
    random: &[Episode],
    rds: &Dataset,
    names: &[String],
) -> Result<Monitors> {
    let cfg = run.cfg;
    let mut monitors = BTreeMap::new();
    let mut monitor_conformal = serde_json::Map::new();
    if !cfg.monitors.enabled {
        return Ok((monitors, monitor_conformal));
    }
    let on = &mut *run.on;
    let (notes, timings) = (&mut run.notes, &mut run.timings);
    let (kinds, ft) = (&det.kinds, &det.ft);
    let t0 = Instant::now();
    on(&LearnEvent::Stage {
        name: "monitors",
        cached: false,
    });
    let fps = rds.info().fps;
    let width = ((cfg.monitors.window_s * fps).round() as usize).max(2);
    let wl = meta.meta.model.config.window_len;
    let pools = WindowPools {
        cfg,
        names,
        kinds,
        wl,
        width,
    }
    .collect(&seg.seg_labels, demos, random)?;
    // Every kind's windows in kind order (one rng), then the fine-tunings in parallel, then
    // the calibrations in kind order: the same monitors and notes for any pool size.
    // `Err(note)`: no monitor for the kind.
    let sets = monitor_sets(cfg, meta, pools)?;
    let tuned = fine_tune_monitors(&meta.meta, &meta.view, &sets, ft);
    let mut msum = Vec::new();
    for ((kind, w), t) in sets.into_iter().zip(tuned) {
        let w = match w {
            Ok(w) => w,
            Err(note) => {
                notes.push(note);
                continue;
            }
        };
        let (mut m, curve) = t.expect("every kind with windows was fine-tuned")?;
        let held = w.held;
        msum.push(format!("{kind} {:.3}", curve.chosen_balanced_accuracy()));
        if let Some(alpha) = cfg.fine_tune.alpha {
            // The held-out healthy windows (already seen through the view, which is
            // idempotent: relative features end at 0, dropped ones are 0) set the
            // threshold so that at most alpha of single checks on a healthy action alarm.
            let healthy: Vec<nn::Window> = held
                .iter()
                .filter(|w| w.success)
                .map(|w| w.window.clone())
                .collect();
            let c = conformal_calibration(&m, &healthy, "held-out healthy windows", alpha, true)
                .map_err(|e| LearnError::nn(format!("calibrating monitor_{kind}"), e))?;
            if let Some(t) = c.threshold {
                m.threshold = t;
            } else {
                notes.push(format!(
                    "warning: monitor_{kind} keeps threshold {:.3}: {}",
                    m.threshold, c.why
                ));
            }
            monitor_conformal.insert(kind.label().to_string(), json(&c));
        }
        monitors.insert(kind, m);
    }
    let dt = t0.elapsed().as_secs_f64();
    timings.insert("monitors".to_string(), dt);
    on(&LearnEvent::Done {
        stage: "monitors",
        seconds: dt,
        summary: format!("held-out balanced accuracy: {}", msum.join(", ")),
    });
    Ok((monitors, monitor_conformal))
}

/// Healthy and physically failed windows of `width` steps, by action kind, cut from the
/// segmented demos and D_M.
struct WindowPools<'a> {
    cfg: &'a LearnConfig,
    names: &'a [String],
    kinds: &'a [ActionKind],
    wl: usize,
    width: usize,
}

/// Per action kind: its healthy windows and its physically failed ones.
type Pools = BTreeMap<ActionKind, (Vec<nn::Window>, Vec<nn::Window>)>;

impl WindowPools<'_> {
    /// Sliding windows over the successful fragments (half-overlapping), and the last windows
    /// of the fragments that failed for a physical reason ([`PHYSICAL_REASONS`]).
    fn collect(
        &self,
        seg_labels: &[Vec<usize>],
        demos: &[Episode],
        random: &[Episode],
    ) -> Result<Pools> {
        let (cfg, names, kinds, wl, width) =
            (self.cfg, self.names, self.kinds, self.wl, self.width);
        let detector_sequence =
            |ep: &Episode, labels: &[usize]| super::detector_sequence(cfg, names, ep, labels);
        let mut pools: Pools = BTreeMap::new();
        let mut add = |ep: &Episode, labels: &[usize]| -> Result<()> {
            let seq = detector_sequence(ep, labels)?;
            for sgm in nn::label_runs(labels) {
                let Some(kind) = kinds
                    .iter()
                    .copied()
                    .find(|k| k.label() == names[sgm.label])
                else {
                    continue;
                };
                let (pos, neg) = pools.entry(kind).or_default();
                let len = sgm.end() - sgm.start();
                let win = |a: usize, b: usize| {
                    nn::resample(&seq, a, b, wl).map_err(|e| LearnError::nn("monitor window", e))
                };
                if ep.fragment_succeeded(kind.label(), sgm.span) {
                    if len <= width {
                        pos.push(win(sgm.start(), sgm.end())?);
                    } else {
                        let mut a = sgm.start();
                        while a + width <= sgm.end() {
                            pos.push(win(a, a + width)?);
                            a += (width / 2).max(1);
                        }
                    }
                } else if ep
                    .fragment_reason(kind.label(), sgm.span)
                    .is_some_and(|r| PHYSICAL_REASONS.contains(&r))
                {
                    let b = sgm.end();
                    for back in [0, width / 4, width / 2] {
                        let e = b.saturating_sub(back).max(sgm.start() + 1);
                        let s0 = e.saturating_sub(width).max(sgm.start());
                        neg.push(win(s0, e)?);
                    }
                }
            }
            Ok(())
        };
        for (ep, l) in demos.iter().zip(seg_labels) {
            add(ep, l)?;
        }
        for ep in random {
            add(ep, &episode_labels(ep, names.len())?)?;
        }
        Ok(pools)
    }
}

/// A kind's monitor windows, or why it has no monitor.
type MonitorSet = (ActionKind, std::result::Result<MonitorWindows, String>);

/// Each kind's training and held-out windows (at most `max_windows` per class, seeded), through
/// the detectors' view, in kind order from one rng.
fn monitor_sets(cfg: &LearnConfig, meta: &MetaModel, pools: Pools) -> Result<Vec<MonitorSet>> {
    let mut mrng = nn::Rng::new(cfg.seed ^ 0x3017);
    let mut sets: Vec<MonitorSet> = Vec::new();
    for (kind, (mut pos, mut neg)) in pools {
        if pos.is_empty() || neg.is_empty() {
            sets.push((
                kind,
                Err(format!(
                    "no online monitor for `{kind}`: {} healthy and {} physically failed windows",
                    pos.len(),
                    neg.len()
                )),
            ));
            continue;
        }
        mrng.shuffle(&mut pos);
        mrng.shuffle(&mut neg);
        pos.truncate(cfg.monitors.max_windows);
        neg.truncate(cfg.monitors.max_windows);
        let mut set: Vec<nn::LabeledWindow> = pos
            .into_iter()
            .map(|w| nn::LabeledWindow {
                window: w,
                success: true,
            })
            .chain(neg.into_iter().map(|w| nn::LabeledWindow {
                window: w,
                success: false,
            }))
            .collect();
        mrng.shuffle(&mut set);
        let n_held = (set.len() / 5).max(1).min(set.len() - 1);
        let mut held = set.split_off(set.len() - n_held);
        let norm = meta.prepare(&mut set, &mut held)?;
        sets.push((kind, Ok(MonitorWindows { set, held, norm })));
    }
    Ok(sets)
}

/// Fine-tunes the monitors of the kinds with windows, in parallel over the current pool.
fn fine_tune_monitors(
    meta: &nn::MetaDetectModel,
    view: &nn::InputView,
    sets: &[MonitorSet],
    ft: &nn::FineTuneConfig,
) -> Vec<Option<Result<(nn::Detector, nn::FineTuneCurve)>>> {
    sets.par_iter()
        .with_max_len(1)
        .map(|(kind, w)| {
            let Ok(w) = w else { return None };
            Some(
                nn::fine_tune(
                    &meta.model,
                    &meta.params,
                    &w.norm,
                    &w.set,
                    &w.held,
                    ft,
                    &format!("monitor_{kind}"),
                )
                .and_then(|(d, c)| Ok((d.with_view(view.clone())?, c)))
                .map_err(|e| {
                    LearnError::nn(format!("fine-tuning the online monitor of `{kind}`"), e)
                }),
            )
        })
        .collect()
}
