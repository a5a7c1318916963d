//! Spans of steps and runs of one label.

use serde::{Deserialize, Serialize};

/// Steps `start..end` of an episode (`end` exclusive), as every label, outcome and fragment
/// addresses them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Span {
    /// First step.
    pub start: usize,
    /// One past the last step.
    pub end: usize,
}

impl Span {
    /// Steps `start..end`.
    pub const fn new(start: usize, end: usize) -> Span {
        Span { start, end }
    }

    /// Number of steps (0 if `end <= start`).
    pub const fn len(&self) -> usize {
        self.end.saturating_sub(self.start)
    }

    /// Whether the span holds no step.
    pub const fn is_empty(&self) -> bool {
        self.end <= self.start
    }

    /// The steps as a range, for slicing per-step arrays.
    pub const fn range(&self) -> std::ops::Range<usize> {
        self.start..self.end
    }

    /// Number of steps both spans hold.
    pub fn overlap(&self, other: &Span) -> usize {
        self.end
            .min(other.end)
            .saturating_sub(self.start.max(other.start))
    }
}

impl From<std::ops::Range<usize>> for Span {
    fn from(r: std::ops::Range<usize>) -> Span {
        Span::new(r.start, r.end)
    }
}

impl std::fmt::Display for Span {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}..{}", self.start, self.end)
    }
}

/// One maximal run of equal labels: `label` on every step of `span`. With action labels this is
/// an action fragment (the paper's D_N is the demos cut into them).
///
/// `L` is the label's type: the dataset stores labels as `i32` (with -1 for "unlabelled"), the
/// networks as class indices (`usize`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct LabeledSpan<L = usize> {
    /// The label of every step of the run.
    pub label: L,
    /// The steps.
    pub span: Span,
}

impl<L> LabeledSpan<L> {
    /// First step.
    pub const fn start(&self) -> usize {
        self.span.start
    }

    /// One past the last step.
    pub const fn end(&self) -> usize {
        self.span.end
    }

    /// Number of steps.
    pub const fn len(&self) -> usize {
        self.span.len()
    }

    /// Whether the run holds no step (never true for runs from [`label_runs`]).
    pub const fn is_empty(&self) -> bool {
        self.span.is_empty()
    }
}

/// Cuts a per-step label sequence into its maximal runs of equal labels, in order; they cover
/// every step exactly once. An empty sequence has no runs.
pub fn label_runs<L: Copy + PartialEq>(labels: &[L]) -> Vec<LabeledSpan<L>> {
    let mut out: Vec<LabeledSpan<L>> = Vec::new();
    for (t, &label) in labels.iter().enumerate() {
        match out.last_mut() {
            Some(run) if run.label == label => run.span.end = t + 1,
            _ => out.push(LabeledSpan {
                label,
                span: Span::new(t, t + 1),
            }),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_runs_cover_every_step_once_in_order() {
        let runs = label_runs(&[3, 3, 1, 1, 1, 3]);
        let got: Vec<(i32, usize, usize)> =
            runs.iter().map(|r| (r.label, r.start(), r.end())).collect();
        assert_eq!(got, vec![(3, 0, 2), (1, 2, 5), (3, 5, 6)]);
        assert!(label_runs::<usize>(&[]).is_empty());
        assert_eq!(label_runs(&[7usize]).len(), 1);
    }

    #[test]
    fn overlap_counts_shared_steps() {
        let a = Span::new(2, 8);
        assert_eq!(a.overlap(&Span::new(5, 20)), 3);
        assert_eq!(a.overlap(&Span::new(8, 9)), 0);
        assert_eq!(a.overlap(&Span::new(0, 1)), 0);
        assert_eq!(a.overlap(&a), 6);
        assert_eq!(Span::new(5, 3).len(), 0);
        assert!(Span::new(5, 3).is_empty());
    }
}
