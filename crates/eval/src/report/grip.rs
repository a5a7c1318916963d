//! The report's grip section: the main plan beside one learned from demos that grip firmly.

use super::completion::first_failures_of;
use super::doc::{Block, Row};
use super::shared::{count_with_ci, opt_pct, quick};
use crate::results::{GripRow, Results};

/// "Demos that grip firmly": per plan and request type, the controllers' completion alone, the
/// plan's detectors on its own executions, and the completion with recovery. Not run (no rows):
/// a line saying so.
pub(super) fn section(r: &Results, b: &mut Vec<Block>) {
    b.push(Block::Heading(3, "Demos that grip firmly".into()));
    if r.grip.is_empty() {
        b.push(Block::Para("Not run.".into()));
        return;
    }
    quick(r, b);
    b.push(Block::Para(
        "The learned controllers grip as their demos did, and the detectors learn what that grip looks like, so a firmer grip has to be taught by the demos (docs/controllers.md, \"A firmer grip\"). Each plan below is learned the main plan's way from its own demos (same seeds, same operators, only the grip force of the close key drawn from another range) and runs its own controllers, on the Table 1 seeds: completion with no detector stopping anything, its detectors judging its executions (the paper's stop-at-the-first-failure protocol, counted as Table 1), and completion with recovery. The first row of each request is the main plan (its Table 1 and completion rows). Fewer physical failures also leave the detectors fewer to find: compare the failed actions caught (checks of truly failed actions judged failed, of all checks of truly failed actions, as Table 1 counts them) with the accuracy."
            .into(),
    ));
    let rows = r.grip.iter().map(grip_row).collect();
    b.push(Block::Table {
        head: [
            "Plan",
            "demos' grip",
            "Request",
            "seed",
            "completed alone [95% CI]",
            "first failures (alone)",
            "accuracy",
            "false alarms",
            "failed actions caught",
            "#ES",
            "#EF",
            "completed with recovery",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        rows,
        left: 6,
    });
}

fn grip_row(g: &GripRow) -> Row {
    let c = &g.row.counts;
    let recovery = match (&g.policy, g.completed_with_recovery) {
        (Some(p), Some(k)) => format!("{} ({p})", count_with_ci(k, g.executions)),
        _ => "not run".into(),
    };
    Row {
        cells: vec![
            g.approach.clone(),
            format!("{:.0}-{:.0} N", g.grip_range[0], g.grip_range[1]),
            g.request.label().into(),
            g.seed.to_string(),
            count_with_ci(g.completed_alone, g.executions),
            first_failures_of(&g.first_failures),
            opt_pct(c.accuracy()),
            c.fp.to_string(),
            format!("{} of {}", c.tn, c.tn + c.fn_),
            g.row.es.to_string(),
            g.row.ef.to_string(),
            recovery,
        ],
        paper: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::{FirstFailure, Provenance, RequestType};
    use planguard_metrics::{ConfusionCounts, TableRow};

    #[test]
    fn a_grip_row_shows_the_failures_caught_against_the_failures_there_were() {
        let mut r = Results::new("t", Provenance::default());
        r.grip = vec![GripRow {
            approach: "Ours (5), firm-grip demos".into(),
            grip_range: [32.0, 44.0],
            request: RequestType::VeR,
            seed: 200,
            executions: 50,
            completed_alone: 40,
            first_failures: vec![FirstFailure {
                action: "pick".into(),
                reason: "slipped".into(),
                executions: 10,
            }],
            row: TableRow {
                counts: ConfusionCounts {
                    tp: 170,
                    tn: 3,
                    fp: 4,
                    fn_: 9,
                },
                executions: 50,
                es: 36,
                ef: 3,
            },
            policy: None,
            completed_with_recovery: None,
        }];
        let mut b = Vec::new();
        section(&r, &mut b);
        let Some(Block::Table { rows, .. }) = b.last() else {
            panic!("no table: {b:?}");
        };
        let cells = &rows[0].cells;
        assert_eq!(cells[1], "32-44 N");
        assert_eq!(cells[5], "pick slipped 10");
        assert_eq!(cells[7], "4");
        assert_eq!(cells[8], "3 of 12");
        assert_eq!(cells[11], "not run");
        assert!(cells[4].starts_with("40 (80.0% ["), "{}", cells[4]);
    }

    #[test]
    fn no_grip_rows_say_not_run() {
        let r = Results::new("t", Provenance::default());
        let mut b = Vec::new();
        section(&r, &mut b);
        assert!(matches!(b.last(), Some(Block::Para(p)) if p == "Not run."));
    }
}
