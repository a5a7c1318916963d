//! Action-segmentation metrics (Lea et al. 2017; Farha & Gall 2019): frame accuracy, segmental
//! edit score and F1@k. Pure functions of two per-step label sequences; all return fractions in
//! [0, 1].

use crate::error::{NnError, Result};
use planguard_vocab::label_runs;
use serde::{Deserialize, Serialize};

fn check(pred: &[usize], truth: &[usize]) -> Result<()> {
    if pred.len() != truth.len() {
        return Err(NnError::Shape {
            what: "predicted labels".into(),
            expected: format!("{} steps (as the ground truth)", truth.len()),
            found: format!("{}", pred.len()),
        });
    }
    if truth.is_empty() {
        return Err(NnError::Empty {
            what: "label sequences".into(),
        });
    }
    Ok(())
}

/// Fraction of steps whose predicted label equals the true one.
pub fn frame_accuracy(pred: &[usize], truth: &[usize]) -> Result<f64> {
    check(pred, truth)?;
    let ok = pred.iter().zip(truth).filter(|(a, b)| a == b).count();
    Ok(ok as f64 / truth.len() as f64)
}

/// Segmental edit score: `1 - levenshtein(segment labels) / max(#segments)`; penalises
/// over-segmentation that frame accuracy hides.
pub fn edit_score(pred: &[usize], truth: &[usize]) -> Result<f64> {
    check(pred, truth)?;
    let p: Vec<usize> = label_runs(pred).iter().map(|s| s.label).collect();
    let t: Vec<usize> = label_runs(truth).iter().map(|s| s.label).collect();
    let mut prev: Vec<usize> = (0..=t.len()).collect();
    for i in 1..=p.len() {
        let mut cur = vec![i; t.len() + 1];
        for j in 1..=t.len() {
            let sub = prev[j - 1] + usize::from(p[i - 1] != t[j - 1]);
            cur[j] = sub.min(prev[j] + 1).min(cur[j - 1] + 1);
        }
        prev = cur;
    }
    Ok(1.0 - prev[t.len()] as f64 / p.len().max(t.len()) as f64)
}

/// F1 at IoU threshold `overlap` (0.1, 0.25, 0.5 for F1@{10,25,50}): a predicted segment is a
/// true positive if its best-IoU true segment of the same label reaches the threshold and was not
/// already matched.
pub fn f1_at_overlap(pred: &[usize], truth: &[usize], overlap: f64) -> Result<f64> {
    check(pred, truth)?;
    let ps = label_runs(pred);
    let ts = label_runs(truth);
    let mut used = vec![false; ts.len()];
    let mut tp = 0usize;
    for p in &ps {
        let mut best = (0.0f64, None);
        for (j, t) in ts.iter().enumerate() {
            if t.label != p.label {
                continue;
            }
            let inter = p
                .end()
                .min(t.end())
                .saturating_sub(p.start().max(t.start()));
            let union = p.end().max(t.end()) - p.start().min(t.start());
            let iou = inter as f64 / union as f64;
            if iou > best.0 {
                best = (iou, Some(j));
            }
        }
        if let (iou, Some(j)) = best {
            if iou >= overlap && !used[j] {
                used[j] = true;
                tp += 1;
            }
        }
    }
    let fp = ps.len() - tp;
    let fn_ = ts.len() - tp;
    let precision = tp as f64 / (tp + fp).max(1) as f64;
    let recall = tp as f64 / (tp + fn_).max(1) as f64;
    Ok(if precision + recall == 0.0 {
        0.0
    } else {
        2.0 * precision * recall / (precision + recall)
    })
}

/// All the metrics of one or more demonstrations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentationScores {
    /// Frame accuracy.
    pub frame_accuracy: f64,
    /// Segmental edit score.
    pub edit: f64,
    /// F1@10.
    pub f1_10: f64,
    /// F1@25.
    pub f1_25: f64,
    /// F1@50.
    pub f1_50: f64,
}

/// Scores one sequence.
pub fn segmentation_scores(pred: &[usize], truth: &[usize]) -> Result<SegmentationScores> {
    Ok(SegmentationScores {
        frame_accuracy: frame_accuracy(pred, truth)?,
        edit: edit_score(pred, truth)?,
        f1_10: f1_at_overlap(pred, truth, 0.10)?,
        f1_25: f1_at_overlap(pred, truth, 0.25)?,
        f1_50: f1_at_overlap(pred, truth, 0.50)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_prediction_scores_one() {
        let t = [0, 0, 1, 1, 1, 2];
        let s = segmentation_scores(&t, &t).unwrap();
        assert_eq!(s.frame_accuracy, 1.0);
        assert_eq!(s.edit, 1.0);
        assert_eq!(s.f1_50, 1.0);
    }

    #[test]
    fn over_segmentation_hurts_edit_and_f1_but_not_much_frame_accuracy() {
        let truth = [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1];
        let mut pred = truth;
        pred[4] = 1; // a one-step blip splits the first segment in three
        assert!((frame_accuracy(&pred, &truth).unwrap() - 0.95).abs() < 1e-12);
        // segments pred: 0,1,0,1 vs truth 0,1 -> distance 2, max 4
        assert!((edit_score(&pred, &truth).unwrap() - 0.5).abs() < 1e-12);
        // pred segs: [0..4) IoU .4 with truth0, [4..5) label1 IoU .1, [5..10) IoU .5 with truth0 (already used? no: first hit has .4)
        let f1_50 = f1_at_overlap(&pred, &truth, 0.5).unwrap();
        // TP: [0..4)? iou 0.4 < 0.5 no; [4..5) iou with truth1 = 0 -> no; [5..10) iou .5 -> yes; [10..20) -> yes
        // precision 2/4, recall 2/2 -> F1 = 2/3
        assert!((f1_50 - 2.0 / 3.0).abs() < 1e-12, "{f1_50}");
        let f1_10 = f1_at_overlap(&pred, &truth, 0.1).unwrap();
        // at 0.1: [0..4) matches truth0 (.4); [5..10) best is truth0 again but used -> FP
        assert!((f1_10 - 2.0 / 3.0).abs() < 1e-12, "{f1_10}");
    }

    #[test]
    fn length_mismatch_is_an_error() {
        assert!(frame_accuracy(&[0, 1], &[0]).is_err());
        assert!(edit_score(&[], &[]).is_err());
    }
}
