//! Stage categories (paper section 3.4): each action fragment is split into start, middle and end
//! stages, giving C x 3 categories from which MAML draws its binary tasks.

use crate::data::{resample, Normalizer, Sequence, Window};
use crate::error::{CandleContext, NnError, Result};
use crate::maml::Task;
use crate::rng::Rng;
use candle_core::{DType, Device, Tensor};
pub use planguard_vocab::Stage;
use serde::{Deserialize, Serialize};

/// One action fragment: the steps of one execution of one action, and whether it succeeded.
#[derive(Debug, Clone)]
pub struct Fragment {
    /// Action label in `0..C`.
    pub action: usize,
    /// The fragment's observations.
    pub seq: Sequence,
    /// Whether the action succeeded (true for all of a successful demonstration).
    pub success: bool,
}

/// The window of one stage of a fragment: the stage's steps resampled to `window_len`.
pub fn stage_window(seq: &Sequence, stage: Stage, window_len: usize) -> Result<Window> {
    if seq.is_empty() {
        return Err(NnError::Empty {
            what: "fragment".into(),
        });
    }
    let (s, e) = stage.range(seq.len());
    resample(seq, s, e, window_len)
}

/// Windows of one stage: the exact stage window, plus `crops - 1` seeded random crops (a
/// sub-interval of at least 60% of the stage, shifted by up to 20% of it), to give small
/// demonstration sets some variety.
pub fn stage_windows(
    seq: &Sequence,
    stage: Stage,
    window_len: usize,
    crops: usize,
    rng: &mut Rng,
) -> Result<Vec<Window>> {
    let mut out = vec![stage_window(seq, stage, window_len)?];
    let (s, e) = stage.range(seq.len());
    let n = e - s;
    for _ in 1..crops {
        let width = ((n as f64) * rng.range(0.6, 1.0)).round().max(1.0) as usize;
        let shift = (n as f64 * 0.2) as isize;
        let off = if shift > 0 {
            rng.below(2 * shift as usize + 1) as isize - shift
        } else {
            0
        };
        let lo = (s as isize + off).clamp(0, (seq.len() - width.min(seq.len())) as isize) as usize;
        let hi = (lo + width).min(seq.len());
        out.push(resample(seq, lo, hi, window_len)?);
    }
    Ok(out)
}

/// The C x 3 stage categories: `windows[action * 3 + stage]`.
#[derive(Debug, Clone)]
pub struct StageCategories {
    /// Number of actions C.
    pub num_actions: usize,
    /// Windows per category, index `action * 3 + stage.index()`.
    pub windows: Vec<Vec<Window>>,
}

/// Where the end stages of *failed* fragments go in the pre-training categories
/// ([`StageCategories::from_fragments_with`]). The paper's end stage is "the final state of
/// successfully grasping the object"; random executions fail often (most of D_M's picks slip
/// or miss), so an end category that mixes both teaches the Detect Model that an empty,
/// closed gripper is what a finished pick looks like.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailedEnds {
    /// In the action's end category, with the successful ends (the stage, not the outcome, is
    /// the category; before failed ends were told apart).
    #[default]
    Mixed,
    /// Left out: the end category holds successful ends only (the paper's wording).
    Excluded,
    /// A category of their own per action (`C x 3 + C` categories), so that pre-training
    /// tasks also contrast a successful end with a failed one.
    OwnCategory,
}

impl StageCategories {
    /// Splits every fragment (successful or not: the stage, not the outcome, is the category)
    /// into stage windows: [`StageCategories::from_fragments_with`] and [`FailedEnds::Mixed`].
    pub fn from_fragments(
        fragments: &[Fragment],
        num_actions: usize,
        window_len: usize,
        crops: usize,
        rng: &mut Rng,
    ) -> Result<Self> {
        Self::from_fragments_with(
            fragments,
            num_actions,
            window_len,
            crops,
            rng,
            FailedEnds::Mixed,
        )
    }

    /// Splits every fragment into stage windows, the end stages of failed fragments placed as
    /// `failed_ends` says (with [`FailedEnds::OwnCategory`], category `3 C + action`).
    pub fn from_fragments_with(
        fragments: &[Fragment],
        num_actions: usize,
        window_len: usize,
        crops: usize,
        rng: &mut Rng,
        failed_ends: FailedEnds,
    ) -> Result<Self> {
        let extra = if failed_ends == FailedEnds::OwnCategory {
            num_actions
        } else {
            0
        };
        let mut windows = vec![Vec::new(); num_actions * 3 + extra];
        for (k, f) in fragments.iter().enumerate() {
            if f.action >= num_actions {
                return Err(NnError::Label {
                    what: format!("fragment {k}"),
                    label: f.action,
                    num_classes: num_actions,
                });
            }
            for st in Stage::ALL {
                let slot = match (st, f.success, failed_ends) {
                    (Stage::End, false, FailedEnds::Excluded) => None,
                    (Stage::End, false, FailedEnds::OwnCategory) => {
                        Some(num_actions * 3 + f.action)
                    }
                    _ => Some(f.action * 3 + st.index()),
                };
                let ws = stage_windows(&f.seq, st, window_len, crops.max(1), rng)?;
                if let Some(slot) = slot {
                    windows[slot].extend(ws);
                }
            }
        }
        Ok(Self {
            num_actions,
            windows,
        })
    }

    /// The windows of one (action, stage) category.
    pub fn get(&self, action: usize, stage: Stage) -> &[Window] {
        &self.windows[action * 3 + stage.index()]
    }

    /// Indices of categories with at least one window.
    pub fn non_empty(&self) -> Vec<usize> {
        (0..self.windows.len())
            .filter(|&i| !self.windows[i].is_empty())
            .collect()
    }

    /// A normaliser over every step of every window.
    pub fn normalizer(&self) -> Result<Normalizer> {
        let dim = self
            .windows
            .iter()
            .flatten()
            .next()
            .map(|w| w.dim)
            .ok_or_else(|| NnError::Empty {
                what: "stage categories (no windows)".into(),
            })?;
        Normalizer::fit(self.windows.iter().flatten().map(|w| &w.data[..]), dim)
    }
}

/// Stacks normalised windows into a `[N, len, dim]` tensor of `dtype`.
pub fn windows_tensor(windows: &[&Window], norm: &Normalizer, dtype: DType) -> Result<Tensor> {
    let first = windows.first().ok_or_else(|| NnError::Empty {
        what: "window batch".into(),
    })?;
    let (len, dim) = (first.len, first.dim);
    if dim != norm.dim() {
        return Err(NnError::Shape {
            what: "window features".into(),
            expected: format!("{} (the normaliser's)", norm.dim()),
            found: format!("{dim}"),
        });
    }
    let mut buf = Vec::with_capacity(windows.len() * len * dim);
    for (k, w) in windows.iter().enumerate() {
        if w.len != len || w.dim != dim {
            return Err(NnError::Shape {
                what: format!("window {k} of a batch"),
                expected: format!("{len} x {dim}"),
                found: format!("{} x {}", w.len, w.dim),
            });
        }
        buf.extend(norm.apply(&w.data));
    }
    Tensor::from_vec(buf, (windows.len(), len, dim), &Device::Cpu)
        .and_then(|t| t.to_dtype(dtype))
        .ctx("stacking windows")
}

/// Draws MAML's binary tasks from stage categories (paper: two random categories, labelled 0/1).
#[derive(Debug, Clone)]
pub struct TaskSampler<'a> {
    /// The categories.
    pub categories: &'a StageCategories,
    /// Input normalisation.
    pub norm: &'a Normalizer,
    /// Support windows per class.
    pub shots: usize,
    /// Query windows per class.
    pub queries: usize,
    /// Tensor dtype.
    pub dtype: DType,
}

impl TaskSampler<'_> {
    /// One task; support and query are disjoint when the category has enough windows.
    pub fn sample(&self, rng: &mut Rng) -> Result<Task> {
        let cats = self.categories.non_empty();
        if cats.len() < 2 {
            return Err(NnError::Empty {
                what: format!(
                    "stage categories: need 2 non-empty categories, have {}",
                    cats.len()
                ),
            });
        }
        let a = cats[rng.below(cats.len())];
        let mut b = cats[rng.below(cats.len() - 1)];
        if b == a {
            b = cats[cats.len() - 1];
        }
        let mut sx = Vec::new();
        let mut sy = Vec::new();
        let mut qx = Vec::new();
        let mut qy = Vec::new();
        for (label, cat) in [(0u32, a), (1u32, b)] {
            let pool = &self.categories.windows[cat];
            let mut idx: Vec<usize> = (0..pool.len()).collect();
            rng.shuffle(&mut idx);
            let need = self.shots + self.queries;
            let picks: Vec<usize> = (0..need)
                .map(|i| {
                    if i < idx.len() {
                        idx[i]
                    } else {
                        idx[rng.below(idx.len())]
                    }
                })
                .collect();
            for (i, &p) in picks.iter().enumerate() {
                if i < self.shots {
                    sx.push(&pool[p]);
                    sy.push(label);
                } else {
                    qx.push(&pool[p]);
                    qy.push(label);
                }
            }
        }
        let y = |v: Vec<u32>| {
            let n = v.len();
            Tensor::from_vec(v, n, &Device::Cpu).ctx("task labels")
        };
        Ok(Task {
            support_x: windows_tensor(&sx, self.norm, self.dtype)?,
            support_y: y(sy)?,
            query_x: windows_tensor(&qx, self.norm, self.dtype)?,
            query_y: y(qy)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regression_stage_split_matches_the_dataset_floor_rule() {
        assert_eq!(Stage::Start.range(9), (0, 3));
        assert_eq!(Stage::Middle.range(9), (3, 6));
        assert_eq!(Stage::End.range(9), (6, 9));
        assert_eq!(Stage::Start.range(10), (0, 4));
        assert_eq!(Stage::Middle.range(10), (4, 7));
        assert_eq!(Stage::End.range(10), (7, 10));
        for len in 3..40 {
            for st in Stage::ALL {
                let (s, e) = st.range(len);
                assert!(
                    (s..e).all(|k| (3 * k) / len == st.index()),
                    "len {len} {st:?}"
                );
            }
        }
        assert_eq!(Stage::Start.range(1), (0, 1));
        assert_eq!(Stage::End.range(2), (1, 2));
    }

    #[test]
    fn sampler_needs_two_categories_and_gives_balanced_tasks() {
        let seq = Sequence::new((0..18).map(|v| v as f32).collect(), 2).unwrap();
        let frags = vec![Fragment {
            action: 0,
            seq,
            success: true,
        }];
        let mut rng = Rng::new(3);
        let cats = StageCategories::from_fragments(&frags, 2, 4, 2, &mut rng).unwrap();
        assert_eq!(cats.non_empty(), vec![0, 1, 2]);
        let norm = cats.normalizer().unwrap();
        let s = TaskSampler {
            categories: &cats,
            norm: &norm,
            shots: 3,
            queries: 2,
            dtype: DType::F32,
        };
        let t = s.sample(&mut rng).unwrap();
        assert_eq!(t.support_x.dims(), &[6, 4, 2]);
        assert_eq!(
            t.support_y.to_vec1::<u32>().unwrap(),
            vec![0, 0, 0, 1, 1, 1]
        );
        let one = StageCategories {
            num_actions: 1,
            windows: vec![cats.windows[0].clone(), vec![], vec![]],
        };
        let s1 = TaskSampler {
            categories: &one,
            ..s
        };
        assert!(matches!(s1.sample(&mut rng), Err(NnError::Empty { .. })));
    }
}
