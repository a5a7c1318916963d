//! The stage of a step inside its action fragment.

use serde::{Deserialize, Serialize};

/// Where a step lies inside its action fragment, in thirds: the paper's Detect Model learns
/// "the state features of various actions at different stages" (section 3.4), and a Detector
/// judges the end stage.
///
/// Step `k` of a fragment of `len` steps is in stage `floor(3k / len)`; the dataset's `stage`
/// column, the pre-training categories and the fine-tuning windows all follow this one rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// The first third: the action is starting.
    Start,
    /// The middle third: the motion itself.
    Middle,
    /// The last third: the state the action should have produced (what a Detector checks).
    End,
}

impl Stage {
    /// All stages in index order.
    pub const ALL: [Stage; 3] = [Stage::Start, Stage::Middle, Stage::End];

    /// The stage names in index order (a dataset's `meta/info.json` `stages`).
    pub const NAMES: [&'static str; 3] = ["start", "middle", "end"];

    /// 0, 1 or 2.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The stage of an index; `None` past 2.
    pub fn from_index(i: usize) -> Option<Stage> {
        Stage::ALL.get(i).copied()
    }

    /// The stage's name (`start`, `middle`, `end`).
    pub fn name(self) -> &'static str {
        Stage::NAMES[self.index()]
    }

    /// The stage of a name.
    pub fn from_name(name: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|s| s.name() == name)
    }

    /// The stage of step `k` (0-based) of a fragment of `len` steps: `floor(3k / len)`.
    pub fn of_step(k: usize, len: usize) -> Stage {
        let third = (3 * k) / len.max(1);
        Stage::ALL[third.min(2)]
    }

    /// Steps `start..end` of this stage in a fragment of `len` steps: exactly the steps `k`
    /// with [`Stage::of_step`]`(k, len) == self`, except that each range holds at least one
    /// step, so the stages of a fragment shorter than three steps overlap.
    pub fn range(self, len: usize) -> (usize, usize) {
        let len = len.max(1);
        let a = len.div_ceil(3);
        let b = (2 * len).div_ceil(3);
        let (s, e) = match self {
            Stage::Start => (0, a),
            Stage::Middle => (a, b),
            Stage::End => (b, len),
        };
        if e > s {
            (s, e)
        } else {
            let s = s.min(len - 1);
            (s, s + 1)
        }
    }
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_holds_exactly_the_steps_of_the_stage() {
        for len in 3..40 {
            for st in Stage::ALL {
                let (s, e) = st.range(len);
                assert!(s < e, "len {len} {st}");
                for k in 0..len {
                    assert_eq!(
                        (s..e).contains(&k),
                        Stage::of_step(k, len) == st,
                        "len {len} k {k}"
                    );
                }
            }
        }
        assert_eq!(Stage::End.range(1), (0, 1));
        assert_eq!(Stage::Middle.range(2), (1, 2));
    }

    #[test]
    fn names_and_indices_round_trip() {
        for st in Stage::ALL {
            assert_eq!(Stage::from_index(st.index()), Some(st));
            assert_eq!(Stage::from_name(st.name()), Some(st));
        }
        assert_eq!(Stage::from_index(3), None);
        assert_eq!(Stage::from_name("END"), None);
        assert_eq!(Stage::of_step(0, 0), Stage::Start);
    }
}
