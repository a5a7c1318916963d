//! A Detector's view of the state features: a transform of each window, applied before the
//! normalisation, that a Detector stores with its weights so training and checking always see
//! the same inputs.
//!
//! Why: the detectors of the paper read the raw state, including absolute localisation and
//! odometry (`loc_x`, `loc_y`, `odom_*`). In SeR the tables never move, so a detector fine-tuned
//! there learns "a finished move ends at these map coordinates"; in VeR (tables moved) or in a
//! longer task (`move_2` ends at another table) the same successful action then looks like a
//! failure. [`InputView::relative`] replaces such features by their change relative to the
//! window's last row: the shape of the motion that ended the action, which does not depend on
//! where the action happened; [`InputView::dropping`] hides features altogether. Everything is computed from the window itself (sensor values
//! only, never ground truth).

use crate::data::{Normalizer, Window};
use crate::error::{NnError, Result};
use serde::{Deserialize, Serialize};

/// Which features of a window are made relative (see the module documentation). The identity
/// view (`Default`) leaves the window as it is: the paper's raw state.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputView {
    /// Feature indices replaced by `x_t - x_last` (the value minus the window's last row), in
    /// increasing order.
    #[serde(default)]
    pub relative: Vec<usize>,
    /// Of the relative features, the angles: their differences are wrapped into [-pi, pi).
    #[serde(default)]
    pub angles: Vec<usize>,
    /// Feature indices set to 0 (the detector does not see them at all), in increasing order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub dropped: Vec<usize>,
    /// Names of the columns the caller appends after the state features, in order (e.g. the
    /// action's goal in the robot's frame, which no window of states holds): the last
    /// `appended.len()` inputs of the detector. The view does not compute them; it records
    /// them, so a caller can tell what to append and a loader can refuse a mismatch. Empty (the
    /// default, absent in older files) = the window is the state alone.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub appended: Vec<String>,
}

impl InputView {
    /// The identity view (the raw state).
    pub fn identity() -> Self {
        Self::default()
    }

    /// The view making `relative` features relative to the window's last row, `angles` of them
    /// wrapped; both are sorted and deduplicated.
    pub fn relative(relative: Vec<usize>, angles: Vec<usize>) -> Self {
        let mut r = relative;
        r.sort_unstable();
        r.dedup();
        let mut a = angles;
        a.sort_unstable();
        a.dedup();
        Self {
            relative: r,
            angles: a,
            ..Self::default()
        }
    }

    /// The view setting the `dropped` features to 0 (sorted and deduplicated).
    pub fn dropping(dropped: Vec<usize>) -> Self {
        let mut d = dropped;
        d.sort_unstable();
        d.dedup();
        Self {
            dropped: d,
            ..Self::default()
        }
    }

    /// The same view with `names` recorded as the appended columns (see
    /// [`InputView::appended`]).
    pub fn appending(mut self, names: Vec<String>) -> Self {
        self.appended = names;
        self
    }

    /// True for the default view: the state as it is, nothing appended (what older files
    /// without a view hold).
    pub fn is_plain(&self) -> bool {
        self.is_identity() && self.appended.is_empty()
    }

    /// True when the view leaves every window as it is (it may still record appended
    /// columns, which the caller supplies).
    pub fn is_identity(&self) -> bool {
        self.relative.is_empty() && self.dropped.is_empty()
    }

    /// Checks the indices against a feature dimension (and that every angle is relative).
    pub fn validate(&self, dim: usize) -> Result<()> {
        for (field, list) in [
            ("view.relative", &self.relative),
            ("view.dropped", &self.dropped),
        ] {
            if let Some(&i) = list.iter().find(|&&i| i >= dim) {
                return Err(NnError::Config {
                    field,
                    reason: format!("feature index {i} is outside the {dim} features"),
                });
            }
        }
        if self.appended.len() >= dim {
            return Err(NnError::Config {
                field: "view.appended",
                reason: format!(
                    "{} appended columns leave none of the {dim} inputs for the state",
                    self.appended.len()
                ),
            });
        }
        if let Some(&i) = self.dropped.iter().find(|i| self.relative.contains(i)) {
            return Err(NnError::Config {
                field: "view.dropped",
                reason: format!("feature {i} is both relative and dropped"),
            });
        }
        if let Some(&i) = self.angles.iter().find(|i| !self.relative.contains(i)) {
            return Err(NnError::Config {
                field: "view.angles",
                reason: format!("feature {i} is listed as an angle but is not relative"),
            });
        }
        Ok(())
    }

    /// The window as this view sees it (a copy; the identity view returns it unchanged).
    pub fn apply(&self, w: &Window) -> Result<Window> {
        self.view(w).map(std::borrow::Cow::into_owned)
    }

    /// The window as this view sees it, borrowed as it is under the identity view (most
    /// detectors), so a check copies nothing it does not change.
    pub fn view<'a>(&self, w: &'a Window) -> Result<std::borrow::Cow<'a, Window>> {
        if self.is_identity() {
            return Ok(std::borrow::Cow::Borrowed(w));
        }
        self.validate(w.dim)?;
        if w.len == 0 || w.data.len() != w.len * w.dim {
            return Err(NnError::Shape {
                what: "window given to a view".into(),
                expected: format!("{} x {} values", w.len, w.dim),
                found: format!("{} values", w.data.len()),
            });
        }
        let mut data = w.data.clone();
        let last = w.data[(w.len - 1) * w.dim..].to_vec();
        for row in data.chunks_exact_mut(w.dim) {
            for &j in &self.relative {
                let mut d = row[j] - last[j];
                if self.angles.binary_search(&j).is_ok() {
                    d = wrap_angle(d);
                }
                row[j] = d;
            }
            for &j in &self.dropped {
                row[j] = 0.0;
            }
        }
        Ok(std::borrow::Cow::Owned(Window {
            data,
            len: w.len,
            dim: w.dim,
        }))
    }

    /// `norm` with the statistics of the relative features refitted on `windows` (already seen
    /// through this view), so those features are standardised at their own scale (a change of a
    /// few centimetres, not a position in a room of several metres). Other features keep the
    /// meta-learned model's statistics.
    pub fn refit_normalizer(&self, norm: &Normalizer, windows: &[&Window]) -> Result<Normalizer> {
        if self.is_identity() || windows.is_empty() {
            return Ok(norm.clone());
        }
        let dim = norm.dim();
        self.validate(dim)?;
        let fitted = Normalizer::fit(windows.iter().map(|w| &w.data[..]), dim)?;
        let mut out = norm.clone();
        for &j in &self.relative {
            out.mean[j] = fitted.mean[j];
            out.std[j] = fitted.std[j];
        }
        for &j in &self.dropped {
            out.mean[j] = 0.0;
            out.std[j] = 1.0;
        }
        Ok(out)
    }
}

/// `a` wrapped into [-pi, pi).
fn wrap_angle(a: f32) -> f32 {
    let two_pi = std::f32::consts::TAU;
    let mut x = (a + std::f32::consts::PI) % two_pi;
    if x < 0.0 {
        x += two_pi;
    }
    x - std::f32::consts::PI
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_view_subtracts_the_last_row_and_wraps_angles() {
        // Two features: a position and an angle, three rows.
        let w = Window::new(vec![1.0, 3.0, 2.0, -3.0, 4.0, 3.1], 3, 2).unwrap();
        let v = InputView::relative(vec![1, 0], vec![1]);
        assert_eq!(v.relative, vec![0, 1]);
        let o = v.apply(&w).unwrap();
        assert_eq!(o.data[4], 0.0);
        assert_eq!(o.data[5], 0.0);
        assert_eq!(o.data[0], -3.0);
        assert!((o.data[1] - (3.0 - 3.1)).abs() < 1e-5);
        // -3 - 3.1 = -6.1 wraps to 2*pi - 6.1.
        assert!((o.data[3] - (std::f32::consts::TAU - 6.1)).abs() < 1e-5);
        // Shifting the positions and angles by a constant does not change the view.
        let shifted =
            Window::new(w.data.iter().map(|x| x + 5.0).collect::<Vec<f32>>(), 3, 2).unwrap();
        let o2 = v.apply(&shifted).unwrap();
        for (a, b) in o.data.iter().zip(&o2.data) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
    }

    #[test]
    fn dropping_view_zeroes_features() {
        let w = Window::new(vec![1.0, 2.0, 3.0, 4.0], 2, 2).unwrap();
        let v = InputView::dropping(vec![0]);
        assert!(!v.is_identity());
        assert_eq!(v.apply(&w).unwrap().data, vec![0.0, 2.0, 0.0, 4.0]);
        let both = InputView {
            dropped: vec![0],
            ..InputView::relative(vec![0], vec![])
        };
        assert!(both.validate(2).is_err());
    }

    #[test]
    fn identity_view_and_bad_indices() {
        let w = Window::new(vec![1.0, 2.0], 1, 2).unwrap();
        assert_eq!(InputView::identity().apply(&w).unwrap(), w);
        assert!(matches!(
            InputView::relative(vec![2], vec![]).apply(&w),
            Err(NnError::Config { .. })
        ));
        assert!(InputView::relative(vec![0], vec![1]).validate(2).is_err());
    }

    #[test]
    fn appended_columns_are_recorded_not_computed() {
        let w = Window::new(vec![1.0, 2.0, 3.0, 4.0], 2, 2).unwrap();
        let v = InputView::identity().appending(vec!["goal".into()]);
        assert!(v.is_identity() && !v.is_plain());
        assert_eq!(v.apply(&w).unwrap(), w);
        assert!(v.validate(2).is_ok());
        // Every input appended leaves no state: refused.
        let all = InputView::identity().appending(vec!["a".into(), "b".into()]);
        assert!(matches!(
            all.validate(2),
            Err(NnError::Config {
                field: "view.appended",
                ..
            })
        ));
        // Older files have no `appended` key.
        let old: InputView = serde_json::from_str(r#"{"relative":[0],"angles":[]}"#).unwrap();
        assert!(old.appended.is_empty());
    }

    #[test]
    fn refit_normalizer_only_touches_relative_features() {
        let norm = Normalizer {
            mean: vec![10.0, 20.0],
            std: vec![2.0, 4.0],
        };
        let w = Window::new(vec![0.0, 1.0, 2.0, 3.0], 2, 2).unwrap();
        let v = InputView::relative(vec![1], vec![]);
        let n = v.refit_normalizer(&norm, &[&w]).unwrap();
        assert_eq!(n.mean[0], 10.0);
        assert_eq!(n.std[0], 2.0);
        assert_eq!(n.mean[1], 2.0);
        assert_eq!(n.std[1], 1.0);
    }
}
