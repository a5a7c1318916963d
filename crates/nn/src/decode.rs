//! Decoding the windows' votes into per-step labels without over-segmenting.
//!
//! The paper's vote ([`crate::vote`]) gives every step the label most windows covering it
//! predicted, step by step; where the votes are split, it can flip for a step or two and cut an
//! action into short spurious segments, which costs edit score and F1 far more than frame
//! accuracy. Two optional steps read the same votes with a notion of duration:
//!
//! * [`viterbi`]: the label path maximising the summed log vote shares minus a switching penalty
//!   per label change (a hidden Markov model whose emissions are the smoothed vote shares);
//! * [`merge_short_segments`]: segments shorter than a minimum duration are merged into a
//!   neighbour (the one whose label got more votes over the short segment's steps).
//!
//! Everything here is integer counting or plain f64 arithmetic in a fixed order: the same votes
//! give the same labels, bit for bit. The default [`Decoding`] is the paper's vote, unchanged.

use crate::error::{NnError, Result};
use planguard_vocab::{label_runs, LabeledSpan};
use serde::{Deserialize, Serialize};

/// How per-step labels are read off the votes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DecodeMethod {
    /// Each step on its own: the label with most votes (the paper; ties to the smallest label).
    #[default]
    Vote,
    /// The best label path under a switching penalty ([`viterbi`]).
    Viterbi,
}

/// A decoding of the votes. `Default` is the paper's vote with no minimum duration, which gives
/// exactly the labels of [`crate::vote`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Decoding {
    /// Per-step vote or Viterbi.
    pub method: DecodeMethod,
    /// Cost of one label change, in nats of summed log vote share (Viterbi only; 0 = the vote).
    pub switch_penalty: f64,
    /// Segments shorter than this many steps are merged into a neighbour (0 or 1 = off).
    pub min_segment: usize,
}

impl Default for Decoding {
    fn default() -> Self {
        Self {
            method: DecodeMethod::Vote,
            switch_penalty: 0.0,
            min_segment: 0,
        }
    }
}

impl Decoding {
    /// True if this decoding is the paper's vote (labels identical to [`crate::vote`]).
    pub fn is_vote(&self) -> bool {
        self.method == DecodeMethod::Vote && self.min_segment <= 1
    }

    /// Checks the settings: the penalty must be finite and >= 0, and set only for Viterbi (a
    /// penalty the vote would silently ignore is a mistake worth saying).
    pub fn validate(&self) -> Result<()> {
        if !self.switch_penalty.is_finite() || self.switch_penalty < 0.0 {
            return Err(NnError::Config {
                field: "switch_penalty",
                reason: format!("{} is not a finite value >= 0", self.switch_penalty),
            });
        }
        if self.method == DecodeMethod::Vote && self.switch_penalty != 0.0 {
            return Err(NnError::Config {
                field: "switch_penalty",
                reason: "only Viterbi decoding uses a switching penalty".into(),
            });
        }
        Ok(())
    }

    /// A short description for logs and reports, e.g. `viterbi(penalty 4, min 10)`.
    pub fn describe(&self) -> String {
        let mut s = match self.method {
            DecodeMethod::Vote => "vote".to_string(),
            DecodeMethod::Viterbi => format!("viterbi(penalty {})", self.switch_penalty),
        };
        if self.min_segment > 1 {
            s.push_str(&format!(" + min segment {}", self.min_segment));
        }
        s
    }
}

/// Vote counts `[len, num_classes]` (row-major): for each step, how many of the windows
/// `[start, start + width)` covering it predicted each label.
pub fn vote_counts(
    starts: &[usize],
    labels: &[usize],
    width: usize,
    len: usize,
    num_classes: usize,
) -> Vec<u32> {
    let mut counts = vec![0u32; len * num_classes];
    for (&s, &lab) in starts.iter().zip(labels) {
        for t in s..(s + width).min(len) {
            counts[t * num_classes + lab] += 1;
        }
    }
    counts
}

/// The label with most votes at each step (ties to the smallest label): the paper's vote.
pub fn argmax_steps(counts: &[u32], num_classes: usize) -> Vec<usize> {
    counts
        .chunks_exact(num_classes)
        .map(|row| {
            let best = *row.iter().max().unwrap_or(&0);
            row.iter().position(|&c| c == best).unwrap_or(0)
        })
        .collect()
}

/// Log vote shares with add-one smoothing, `ln((count + 1) / (covering windows + C))`, so a
/// label no window chose at a step is unlikely there but not impossible (Viterbi may bridge a
/// step where every window was wrong). Monotone in the count, so its per-step argmax is the
/// vote's.
pub fn vote_log_shares(counts: &[u32], num_classes: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(counts.len());
    for row in counts.chunks_exact(num_classes) {
        let total: u64 = row.iter().map(|&c| u64::from(c)).sum();
        let denom = (total + num_classes as u64) as f64;
        out.extend(row.iter().map(|&c| ((f64::from(c) + 1.0) / denom).ln()));
    }
    out
}

/// The label path maximising `sum_t scores[t][l_t] - penalty * (number of label changes)`.
///
/// `scores` is `[len, num_classes]` row-major (e.g. [`vote_log_shares`]). Ties go to the
/// smallest label, both for the last step and for every predecessor, so with `penalty = 0` the
/// path is exactly the per-step argmax with ties to the smallest label (the vote). The running
/// scores are shifted so their maximum is 0 at every step, which keeps long sequences exact.
/// O(len C^2) time, O(len C) memory.
pub fn viterbi(scores: &[f64], num_classes: usize, penalty: f64) -> Vec<usize> {
    let c = num_classes;
    let len = scores.len().checked_div(c).unwrap_or(0);
    if len == 0 {
        return Vec::new();
    }
    let mut back = vec![0usize; len * c];
    let mut delta = normalised(&scores[..c]);
    let mut next = vec![0f64; c];
    for t in 1..len {
        for (to, slot) in next.iter_mut().enumerate() {
            let mut best = (f64::NEG_INFINITY, 0usize);
            for (from, &d) in delta.iter().enumerate() {
                let v = if from == to { d } else { d - penalty };
                if v > best.0 {
                    best = (v, from);
                }
            }
            back[t * c + to] = best.1;
            *slot = best.0 + scores[t * c + to];
        }
        delta = normalised(&next);
    }
    let mut path = vec![0usize; len];
    path[len - 1] = first_max(&delta);
    for t in (1..len).rev() {
        path[t - 1] = back[t * c + path[t]];
    }
    path
}

/// `v` shifted so that its maximum is exactly 0.
fn normalised(v: &[f64]) -> Vec<f64> {
    let m = v[first_max(v)];
    v.iter().map(|x| x - m).collect()
}

/// Index of the first maximum.
fn first_max(v: &[f64]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

/// Merges every segment shorter than `min_len` steps into a neighbour, shortest first (ties to
/// the earliest), until none is left or one segment remains.
///
/// A short segment goes to the neighbour whose label got more votes over its steps (`counts` as
/// from [`vote_counts`]): that is the label the windows saw there, so the boundary moves to
/// where the evidence puts it; on a tie, to the longer neighbour (the better established
/// action), then to the left one. A segment at either end has one neighbour. Merging into a
/// neighbour of the same label as the other side joins all three.
pub fn merge_short_segments(
    labels: &[usize],
    counts: &[u32],
    num_classes: usize,
    min_len: usize,
) -> Vec<usize> {
    let mut out = labels.to_vec();
    loop {
        let segs = label_runs(&out);
        if segs.len() <= 1 {
            return out;
        }
        let Some(k) = (0..segs.len())
            .filter(|&k| segs[k].end() - segs[k].start() < min_len)
            .min_by_key(|&k| (segs[k].end() - segs[k].start(), k))
        else {
            return out;
        };
        let s = segs[k];
        let votes = |label: usize| -> u64 {
            (s.start()..s.end())
                .map(|t| u64::from(counts[t * num_classes + label]))
                .sum()
        };
        let left = k.checked_sub(1).map(|j| segs[j]);
        let right = segs.get(k + 1).copied();
        let into = match (left, right) {
            (Some(l), Some(r)) => {
                let key = |n: LabeledSpan| (votes(n.label), n.end() - n.start());
                if key(r) > key(l) {
                    r.label
                } else {
                    l.label
                }
            }
            (Some(n), None) | (None, Some(n)) => n.label,
            (None, None) => return out,
        };
        out[s.start()..s.end()].fill(into);
    }
}

/// Per-step labels from vote counts `[len, num_classes]` under `decoding` (validated first).
pub fn decode_votes(counts: &[u32], num_classes: usize, decoding: &Decoding) -> Result<Vec<usize>> {
    decoding.validate()?;
    if num_classes == 0 || !counts.len().is_multiple_of(num_classes) {
        return Err(NnError::Shape {
            what: "vote counts".into(),
            expected: format!("a multiple of {num_classes} classes"),
            found: format!("{} counts", counts.len()),
        });
    }
    let labels = match decoding.method {
        DecodeMethod::Vote => argmax_steps(counts, num_classes),
        DecodeMethod::Viterbi => viterbi(
            &vote_log_shares(counts, num_classes),
            num_classes,
            decoding.switch_penalty,
        ),
    };
    Ok(if decoding.min_segment > 1 {
        merge_short_segments(&labels, counts, num_classes, decoding.min_segment)
    } else {
        labels
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// Vote counts of `n` windows per step from per-step shares of label 1 (two labels).
    fn two_label_counts(ones: &[u32], n: u32) -> Vec<u32> {
        ones.iter().flat_map(|&k| [n - k, k]).collect()
    }

    #[test]
    fn viterbi_removes_a_one_step_blip_but_keeps_a_real_switch() {
        // 0 x5, a one-step blip of 1 (votes 6 of 10), 0 x4, then a real switch to 1 x10.
        let mut ones = vec![2u32; 20];
        ones[5] = 6;
        for v in &mut ones[10..] {
            *v = 9;
        }
        let counts = two_label_counts(&ones, 10);
        let vote = argmax_steps(&counts, 2);
        assert_eq!(vote[5], 1, "the vote keeps the blip");
        assert_eq!(label_runs(&vote).len(), 4);
        let smooth = viterbi(&vote_log_shares(&counts, 2), 2, 2.0);
        let want: Vec<usize> = (0..20).map(|t| usize::from(t >= 10)).collect();
        assert_eq!(smooth, want);
    }

    #[test]
    fn a_penalty_beyond_the_evidence_removes_the_real_switch_too() {
        // The switch is worth about 10 x ln(10/2) = 16 nats; a penalty of 100 is more.
        let mut ones = vec![2u32; 20];
        for v in &mut ones[10..] {
            *v = 9;
        }
        let counts = two_label_counts(&ones, 10);
        let path = viterbi(&vote_log_shares(&counts, 2), 2, 100.0);
        assert_eq!(label_runs(&path).len(), 1);
    }

    #[test]
    fn penalty_zero_is_the_vote_even_with_ties() {
        let mut rng = Rng::new(7);
        for c in [2usize, 3, 5] {
            for _ in 0..50 {
                let len = 1 + rng.below(60);
                // few windows per step, so ties are common
                let counts: Vec<u32> = (0..len * c).map(|_| rng.below(4) as u32).collect();
                let path = viterbi(&vote_log_shares(&counts, c), c, 0.0);
                assert_eq!(path, argmax_steps(&counts, c));
            }
        }
    }

    #[test]
    fn viterbi_finds_the_best_path_by_brute_force() {
        let mut rng = Rng::new(3);
        let (c, len, penalty) = (3usize, 6usize, 0.7);
        for _ in 0..20 {
            let scores: Vec<f64> = (0..len * c).map(|_| -rng.uniform() * 3.0).collect();
            let value = |p: &[usize]| {
                let e: f64 = p.iter().enumerate().map(|(t, &l)| scores[t * c + l]).sum();
                e - penalty * p.windows(2).filter(|w| w[0] != w[1]).count() as f64
            };
            let mut best = f64::NEG_INFINITY;
            for code in 0..c.pow(len as u32) {
                let p: Vec<usize> = (0..len).map(|t| code / c.pow(t as u32) % c).collect();
                best = best.max(value(&p));
            }
            let got = value(&viterbi(&scores, c, penalty));
            assert!((got - best).abs() < 1e-9, "{got} vs {best}");
        }
    }

    #[test]
    fn vote_counts_and_argmax_are_the_vote() {
        let starts = crate::data::window_starts(12, 4, 1);
        let labels: Vec<usize> = starts.iter().map(|&s| usize::from(s >= 5) * 2).collect();
        let counts = vote_counts(&starts, &labels, 4, 12, 3);
        assert_eq!(
            argmax_steps(&counts, 3),
            crate::action::vote(&starts, &labels, 4, 12, 3)
        );
    }

    #[test]
    fn short_segments_merge_into_the_neighbour_with_more_votes() {
        // 0 0 0 0 | 2 | 1 1 1 1: the blip's step has more votes for 1 than for 0.
        let labels = [0, 0, 0, 0, 2, 1, 1, 1, 1];
        let mut counts = vec![0u32; 9 * 3];
        for (t, &l) in labels.iter().enumerate() {
            counts[t * 3 + l] = 5;
        }
        counts[4 * 3 + 1] = 3;
        counts[4 * 3] = 1;
        let merged = merge_short_segments(&labels, &counts, 3, 2);
        assert_eq!(merged, [0, 0, 0, 0, 1, 1, 1, 1, 1]);
        // equal votes: the longer neighbour (left, 4 steps, against 3)
        let labels = [0, 0, 0, 0, 2, 1, 1, 1];
        let counts = vec![1u32; 8 * 3];
        let merged = merge_short_segments(&labels, &counts, 3, 2);
        assert_eq!(merged, [0, 0, 0, 0, 0, 1, 1, 1]);
    }

    #[test]
    fn merging_stops_at_one_segment_and_handles_the_ends() {
        let counts = vec![1u32; 5 * 2];
        assert_eq!(
            merge_short_segments(&[1, 0, 0, 0, 0], &counts, 2, 3),
            [0; 5]
        );
        // all three are short: the first goes right (its only neighbour), then the last joins
        assert_eq!(merge_short_segments(&[0, 1, 0], &counts, 2, 10), [1, 1, 1]);
        assert_eq!(
            merge_short_segments(&[0, 0, 1, 0], &counts, 2, 2),
            [0, 0, 0, 0]
        );
        assert_eq!(merge_short_segments(&[1, 1], &counts, 2, 10), [1, 1]);
        assert_eq!(
            merge_short_segments(&[], &counts, 2, 10),
            Vec::<usize>::new()
        );
    }

    #[test]
    fn the_default_decoding_is_the_vote_and_bad_settings_are_errors() {
        let counts = two_label_counts(&[1, 3, 2, 4, 0], 4);
        let d = Decoding::default();
        assert!(d.is_vote());
        assert_eq!(
            decode_votes(&counts, 2, &d).unwrap(),
            argmax_steps(&counts, 2)
        );
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let d = Decoding {
                method: DecodeMethod::Viterbi,
                switch_penalty: bad,
                min_segment: 0,
            };
            assert!(decode_votes(&counts, 2, &d).is_err());
        }
        let d = Decoding {
            switch_penalty: 1.0,
            ..Decoding::default()
        };
        let e = decode_votes(&counts, 2, &d).unwrap_err().to_string();
        assert!(e.contains("switch_penalty") && e.contains("Viterbi"), "{e}");
        assert!(decode_votes(&counts[..3], 2, &Decoding::default()).is_err());
    }
}
