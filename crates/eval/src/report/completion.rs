//! The report's task-completion section: the learned controllers alone, per scene and task.

use super::doc::{Block, Row};
use super::shared::{count_with_ci, quick};
use crate::results::{CompletionRow, FirstFailure, RequestType, Results};

/// "Task completion of the learned controllers": one row per scene and task, with the first
/// failures of the executions that did not complete and, for a held-out scene, the difference
/// from the VeR row of the same task (the aim: within 10 points).
pub(super) fn section(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(
        3,
        "Task completion of the learned controllers".into(),
    ));
    if r.completion.is_empty() {
        b.push(Block::Para("Not run.".into()));
        return;
    }
    quick(r, b);
    b.push(Block::Para(
        "The main plan's learned controllers with no detector stopping anything (every check judged a success, `--checker always-success`): how many executions truly completed the task, and each failed execution's first true failure (action, the supervisor's reason, executions). Held-out scenes are scenario files never used to learn a model (assets/scenarios/heldout/); Δ compares their completion with the VeR row of the same task."
            .into(),
    ));
    let ver = |task: &str| {
        r.completion
            .iter()
            .find(|c| c.request == Some(RequestType::VeR) && c.task == task)
            .and_then(rate)
    };
    let rows = r
        .completion
        .iter()
        .map(|c| {
            let delta = match (c.request, rate(c), ver(&c.task)) {
                (None, Some(a), Some(v)) => format!("{:+.1} pp", 100.0 * (a - v)),
                _ => String::new(),
            };
            Row {
                cells: vec![
                    c.scene.clone(),
                    c.task.clone(),
                    c.request.map_or("held-out".into(), |q| q.label().into()),
                    first_failures_of(&c.first_failures),
                    c.seed.to_string(),
                    c.executions.to_string(),
                    completed(c),
                    delta,
                ],
                paper: false,
            }
        })
        .collect();
    b.push(Block::Table {
        head: [
            "Scene",
            "Task",
            "Request",
            "first failures",
            "seed",
            "executions",
            "completed [95% CI]",
            "Δ vs VeR",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        rows,
        left: 4,
    });
}

fn rate(c: &CompletionRow) -> Option<f64> {
    (c.executions > 0).then(|| c.completed as f64 / c.executions as f64)
}

fn completed(c: &CompletionRow) -> String {
    count_with_ci(c.completed, c.executions)
}

/// `pick slipped 7, transport dropped 3`, or `none` when every execution completed.
pub(super) fn first_failures_of(failures: &[FirstFailure]) -> String {
    if failures.is_empty() {
        return "none".into();
    }
    failures
        .iter()
        .map(|f| {
            format!(
                "{} {} {}",
                f.action,
                f.reason.replace('_', " "),
                f.executions
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::Provenance;

    fn row(scene: &str, request: Option<RequestType>, completed: u64) -> CompletionRow {
        CompletionRow {
            scene: scene.into(),
            file: format!("{scene}.toml"),
            task: "pick_place".into(),
            request,
            seed: 200,
            executions: 50,
            completed,
            first_failures: vec![FirstFailure {
                action: "pick".into(),
                reason: "slipped".into(),
                executions: 50 - completed,
            }],
        }
    }

    #[test]
    fn a_heldout_scene_is_compared_with_the_ver_row_of_its_task() {
        let mut r = Results::new("t", Provenance::default());
        r.completion = vec![
            row("ver", Some(RequestType::VeR), 40),
            row("heldout-layout", None, 35),
        ];
        let mut b = Vec::new();
        section(&r, &mut b);
        let Some(Block::Table { rows, .. }) = b.last() else {
            panic!("no table: {b:?}");
        };
        assert_eq!(rows[0].cells[7], "", "the VeR row has no Δ");
        assert_eq!(rows[1].cells[7], "-10.0 pp");
        assert_eq!(rows[1].cells[2], "held-out");
        assert_eq!(rows[1].cells[3], "pick slipped 15");
        assert!(
            rows[1].cells[6].starts_with("35 (70.0% ["),
            "{}",
            rows[1].cells[6]
        );
    }
}
