//! The report's "Beyond the paper" section: every row the paper does not have.

use super::cells::{count_cells, count_tables, head, ours_row, table_without_delta};
use super::doc::{Block, Row};
use super::shared::{count_with_ci, opt_pct, quick};
use crate::results::{RequestType, Results};

/// The "Beyond the paper" section: recovery, online monitoring, held-out scenes, completion,
/// the firm grip, conformal thresholds and the feature ablation.
pub(super) fn section(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(2, "Beyond the paper".into()));
    recovery(r, b);
    monitoring(r, b);
    heldout_scenes(r, b);
    super::completion::section(r, b);
    super::grip::section(r, b);
    alpha_rows(r, b);
    feature_ablation(r, b);
}

/// Recovery rows: completion without and with the retry policy.
fn recovery(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(3, "Recovery (--recover)".into()));
    if r.recovery.is_empty() {
        b.push(Block::Para("Not run.".into()));
    } else {
        quick(r, b);
        let rows = r
            .recovery
            .iter()
            .map(|x| {
                let rate = |k: u64| count_with_ci(k, x.executions);
                Row {
                    cells: vec![
                        if x.approach.is_empty() {
                            "Ours".into()
                        } else {
                            x.approach.clone()
                        },
                        x.request.label().into(),
                        if x.task.is_empty() {
                            "(main task)".into()
                        } else {
                            x.task.clone()
                        },
                        x.policy.clone(),
                        x.executions.to_string(),
                        rate(x.completed_without_recovery),
                        rate(x.completed_with_recovery),
                        x.recovery_attempts.to_string(),
                        x.successful_recoveries.to_string(),
                    ],
                    paper: false,
                }
            })
            .collect();
        b.push(Block::Table {
            head: [
                "Approach",
                "Request",
                "Task",
                "Policy",
                "executions",
                "completed, no recovery [95% CI]",
                "completed, with recovery [95% CI]",
                "recovery attempts",
                "successful recoveries",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect(),
            rows,
            left: 4,
        });
    }
}

/// Online monitoring: detection delays and false alarms, then the same executions counted the
/// paper's way.
fn monitoring(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(
        3,
        "Online monitoring (--monitor online)".into(),
    ));
    if r.monitoring.is_empty() {
        b.push(Block::Para("Not run.".into()));
    } else {
        quick(r, b);
        let rows = r
            .monitoring
            .iter()
            .map(|m| {
                let d = m.delay_stats();
                let f = |g: fn(&crate::results::DelayStats) -> f64| {
                    d.as_ref()
                        .map(|s| format!("{:.2}", g(s)))
                        .unwrap_or("n/a".into())
                };
                Row {
                    cells: vec![
                        if m.approach.is_empty() {
                            "Ours".into()
                        } else {
                            m.approach.clone()
                        },
                        m.request.label().into(),
                        format!("{:.2}", m.period_s),
                        m.executions.to_string(),
                        m.physical_failures.to_string(),
                        format!(
                            "{} ({})",
                            m.detected_failures,
                            opt_pct((m.physical_failures > 0).then(|| {
                                m.detected_failures as f64 / m.physical_failures as f64
                            }))
                        ),
                        f(|s| s.mean),
                        f(|s| s.median),
                        f(|s| s.p90),
                        f(|s| s.max),
                        m.false_alarms.to_string(),
                        format!("{:.1}", m.action_seconds),
                        m.false_alarms_per_action_second()
                            .map(|x| format!("{x:.4}"))
                            .unwrap_or("n/a".into()),
                    ],
                    paper: false,
                }
            })
            .collect();
        b.push(Block::Table {
            head: [
                "Approach",
                "Request",
                "period (s)",
                "executions",
                "physical failures",
                "alarmed online",
                "delay mean (s)",
                "median (s)",
                "p90 (s)",
                "max (s)",
                "false alarms",
                "action-seconds",
                "false alarms / action-s",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect(),
            rows,
            left: 2,
        });
        let end_rows: Vec<Row> = r
            .monitoring
            .iter()
            .filter_map(|m| {
                m.row.as_ref().map(|row| {
                    let who = if m.approach.is_empty() {
                        "Ours".to_string()
                    } else {
                        m.approach.clone()
                    };
                    ours_row(
                        vec![who, m.request.label().into(), "online".into()],
                        row,
                        None,
                    )
                })
            })
            .collect();
        if !end_rows.is_empty() {
            b.push(Block::Para(
                "The same executions counted the paper's way (verdicts at the end of each \
                 action and online alarms):"
                    .into(),
            ));
            b.extend(table_without_delta(
                &["Approach", "Request", "Monitor"],
                end_rows,
            ));
        }
    }
}

/// The feature-group ablation's rows.
fn feature_ablation(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(3, "Feature-group ablation".into()));
    if r.ablation.is_empty() {
        b.push(Block::Para("Not run.".into()));
    } else {
        quick(r, b);
        let rows = r
            .ablation
            .iter()
            .map(|a| {
                ours_row(
                    vec![
                        a.features.clone(),
                        a.request.label().into(),
                        a.demos.to_string(),
                    ],
                    &a.row,
                    None,
                )
            })
            .collect();
        b.extend(table_without_delta(
            &["Features", "Request", "#demos"],
            rows,
        ));
    }
}

/// Held-out scenes: each approach's row per scene, beside its VeR row of Table 1.
fn heldout_scenes(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(3, "Held-out scenes".into()));
    if r.heldout_scenes.is_empty() {
        b.push(Block::Para("Not run.".into()));
        return;
    }
    quick(r, b);
    b.push(Block::Para(
        "Scenario files never used to learn a model or to choose an option (assets/scenarios/heldout/), with the main plan's controllers and each approach's detectors; Δ compares the accuracy with the same approach's VeR row of Table 1."
            .into(),
    ));
    let mut h = head(&["Scene", "Approach"]);
    h.pop();
    h.push("Δ acc. vs its VeR row".into());
    let rows = r
        .heldout_scenes
        .iter()
        .map(|s| {
            let mut cells = vec![s.scene.clone(), s.approach.clone()];
            cells.extend(count_cells(&s.row));
            let ver = r
                .table1
                .iter()
                .find(|t| t.approach == s.approach && t.request == RequestType::VeR)
                .and_then(|t| t.row.counts.accuracy());
            cells.push(match (s.row.counts.accuracy(), ver) {
                (Some(a), Some(v)) => format!("{:+.1} pp", 100.0 * (a - v)),
                _ => "n/a".into(),
            });
            Row {
                cells,
                paper: false,
            }
        })
        .collect();
    b.extend(count_tables(h, rows, 2));
}

/// Conformal thresholds: the false-alarm rate asked (alpha), what the calibration achieved on
/// the held-out demos, and what the executions saw (successful actions judged failed).
fn alpha_rows(r: &Results, b: &mut Vec<Block>) {
    if r.alpha.is_empty() {
        return;
    }
    b.push(Block::Heading(3, "False alarms against alpha".into()));
    quick(r, b);
    b.push(Block::Para(
        "Plans whose thresholds were set conformally (`--alpha`): each threshold is the quantile of its detector's success probabilities on the held-out demos' successful end windows, so that at most alpha of those alarm (split conformal: a bound in expectation for windows exchangeable with them). Same weights as the approach it varies. First per detector on the held-out demos, then per request on the executions of Table 1: the share of truly successful actions judged failed, beside the same approach without alpha. The executions are not exchangeable with the SeR demos (VeR moves the tables), so the bound need not hold there."
            .into(),
    ));
    let pct = |x: f64| format!("{:.1}%", 100.0 * x);
    let mut rows = Vec::new();
    for a in &r.alpha {
        for (kind, c) in &a.detectors {
            rows.push(Row {
                cells: vec![
                    a.approach.clone(),
                    format!("{}", a.alpha),
                    kind.clone(),
                    c.windows.to_string(),
                    c.threshold
                        .map_or_else(|| "kept".into(), |t| format!("{t:.3}")),
                    pct(c.heldout_false_alarm_rate),
                    c.why.clone(),
                ],
                paper: false,
            });
        }
    }
    b.push(Block::Table {
        head: [
            "Approach",
            "alpha",
            "Detector",
            "held-out windows",
            "threshold",
            "held-out false alarms",
            "note",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        rows,
        left: 3,
    });
    let rate = |approach: &str, req: RequestType| {
        r.table1
            .iter()
            .find(|t| t.approach == approach && t.request == req)
            .map(|t| {
                let c = &t.row.counts;
                let ok = c.tp + c.fp;
                (
                    c.fp,
                    ok,
                    (ok > 0).then(|| c.fp as f64 / ok as f64),
                    c.accuracy(),
                )
            })
    };
    let mut rows = Vec::new();
    for a in &r.alpha {
        for req in [RequestType::SeR, RequestType::VeR] {
            let Some((fp, ok, fa, acc)) = rate(&a.approach, req) else {
                continue;
            };
            let base = rate(&a.base, req);
            let opt = |x: Option<f64>| x.map_or_else(|| "n/a".into(), pct);
            rows.push(Row {
                cells: vec![
                    a.approach.clone(),
                    req.label().into(),
                    format!("{}", a.alpha),
                    format!("{fp} of {ok}"),
                    opt(fa),
                    opt(acc),
                    base.map_or_else(
                        || "n/a".into(),
                        |(bfp, bok, bfa, bacc)| {
                            format!("{bfp} of {bok} ({}), accuracy {}", opt(bfa), opt(bacc))
                        },
                    ),
                ],
                paper: false,
            });
        }
    }
    b.push(Block::Table {
        head: [
            "Approach",
            "Request",
            "alpha",
            "false alarms of successful actions",
            "rate",
            "accuracy",
            "the same without alpha",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        rows,
        left: 3,
    });
}
