//! The rule-based baseline of the paper's Table 1, after Konidaris et al. (2018).
//!
//! Konidaris et al. learn symbolic pre- and postconditions of each skill from many executions.
//! The paper compares against a rule-based learner of postconditions; we use the classic and
//! transparent form: each action's postcondition is a box (a per-feature interval) around the
//! end states of that action in the demonstrations, widened by a margin. A state satisfies the
//! postcondition when every feature lies inside its interval. Features that barely vary in the
//! demos would make the box degenerate, so each interval is at least `min_width` wide.

use serde::{Deserialize, Serialize};

/// Options of [`IntervalPostcondition::fit`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IntervalOptions {
    /// Relative widening of each interval, as a fraction of its width (0.1 = 10% each side).
    pub margin: f32,
    /// Minimum half-width of each interval, in the feature's units.
    pub min_half_width: f32,
    /// Indices of the features the rule looks at; `None` means all.
    pub features: Option<Vec<usize>>,
}

impl Default for IntervalOptions {
    fn default() -> Self {
        IntervalOptions {
            margin: 0.1,
            min_half_width: 1e-3,
            features: None,
        }
    }
}

/// A learned postcondition: per-feature closed intervals `[lo, hi]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IntervalPostcondition {
    /// Feature index each interval applies to.
    pub features: Vec<usize>,
    /// Lower bounds, one per entry of `features`.
    pub lo: Vec<f32>,
    /// Upper bounds, one per entry of `features`.
    pub hi: Vec<f32>,
}

/// Why a postcondition could not be learned.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum BaselineError {
    /// No end states were given.
    #[error("cannot learn a postcondition from zero end states")]
    Empty,
    /// End states of different lengths.
    #[error("end state {index} has {got} features, expected {expected}")]
    Ragged {
        /// Which end state.
        index: usize,
        /// Its length.
        got: usize,
        /// The first state's length.
        expected: usize,
    },
    /// A NaN or infinite value in the input.
    #[error("end state {index}, feature {feature} is not finite")]
    NotFinite {
        /// Which end state.
        index: usize,
        /// Which feature.
        feature: usize,
    },
    /// A selected feature index beyond the state's length.
    #[error("feature index {feature} is out of range for states of {dim} features")]
    FeatureOutOfRange {
        /// The offending index.
        feature: usize,
        /// The state length.
        dim: usize,
    },
}

impl IntervalPostcondition {
    /// Learns the box around `end_states` (one state vector per successful demonstration of the
    /// action).
    pub fn fit(end_states: &[Vec<f32>], opts: &IntervalOptions) -> Result<Self, BaselineError> {
        let first = end_states.first().ok_or(BaselineError::Empty)?;
        let dim = first.len();
        for (index, s) in end_states.iter().enumerate() {
            if s.len() != dim {
                return Err(BaselineError::Ragged {
                    index,
                    got: s.len(),
                    expected: dim,
                });
            }
            if let Some(feature) = s.iter().position(|v| !v.is_finite()) {
                return Err(BaselineError::NotFinite { index, feature });
            }
        }
        let features: Vec<usize> = match &opts.features {
            Some(f) => {
                if let Some(&feature) = f.iter().find(|&&i| i >= dim) {
                    return Err(BaselineError::FeatureOutOfRange { feature, dim });
                }
                f.clone()
            }
            None => (0..dim).collect(),
        };
        let mut lo = Vec::with_capacity(features.len());
        let mut hi = Vec::with_capacity(features.len());
        for &f in &features {
            let (mut a, mut b) = (f32::INFINITY, f32::NEG_INFINITY);
            for s in end_states {
                a = a.min(s[f]);
                b = b.max(s[f]);
            }
            let centre = 0.5 * (a + b);
            let half = (0.5 * (b - a) * (1.0 + 2.0 * opts.margin)).max(opts.min_half_width);
            lo.push(centre - half);
            hi.push(centre + half);
        }
        Ok(IntervalPostcondition { features, lo, hi })
    }

    /// True when every selected feature of `state` lies in its interval. A state too short for
    /// the selected features, or with a NaN in them, does not satisfy the postcondition.
    pub fn holds(&self, state: &[f32]) -> bool {
        self.features
            .iter()
            .zip(self.lo.iter().zip(&self.hi))
            .all(|(&f, (&lo, &hi))| state.get(f).is_some_and(|&v| v >= lo && v <= hi))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_contains_training_states_and_rejects_far_ones() {
        let states = vec![vec![0.0, 1.0], vec![1.0, 1.0], vec![0.5, 1.0]];
        let p = IntervalPostcondition::fit(&states, &IntervalOptions::default()).unwrap();
        for s in &states {
            assert!(p.holds(s));
        }
        assert!(p.holds(&[1.05, 1.0]), "inside the 10% margin");
        assert!(!p.holds(&[1.2, 1.0]), "outside the margin");
        assert!(
            !p.holds(&[0.5, 1.01]),
            "a constant feature keeps a narrow interval"
        );
        assert!(!p.holds(&[0.5, f32::NAN]));
        assert!(!p.holds(&[0.5]));
    }

    #[test]
    fn selected_features_only() {
        let states = vec![vec![0.0, 5.0], vec![1.0, 6.0]];
        let opts = IntervalOptions {
            features: Some(vec![0]),
            ..Default::default()
        };
        let p = IntervalPostcondition::fit(&states, &opts).unwrap();
        assert!(p.holds(&[0.5, 100.0]));
    }

    #[test]
    fn bad_input_is_an_error() {
        let o = IntervalOptions::default();
        assert_eq!(
            IntervalPostcondition::fit(&[], &o),
            Err(BaselineError::Empty)
        );
        assert!(matches!(
            IntervalPostcondition::fit(&[vec![0.0], vec![0.0, 1.0]], &o),
            Err(BaselineError::Ragged { index: 1, .. })
        ));
        assert!(matches!(
            IntervalPostcondition::fit(&[vec![f32::NAN]], &o),
            Err(BaselineError::NotFinite {
                index: 0,
                feature: 0
            })
        ));
        let o = IntervalOptions {
            features: Some(vec![3]),
            ..Default::default()
        };
        assert!(matches!(
            IntervalPostcondition::fit(&[vec![0.0]], &o),
            Err(BaselineError::FeatureOutOfRange { feature: 3, dim: 1 })
        ));
    }
}
