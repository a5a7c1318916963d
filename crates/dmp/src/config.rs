//! DMP parameters: formulation, gains, canonical system and basis functions.

use serde::{Deserialize, Serialize};

use crate::error::{DmpError, Result};

/// Which transformation system the DMP uses.
///
/// Both share the canonical system `tau x' = -alpha_x x` and the forcing function
/// `f(x) = sum_i psi_i(x) w_i x / sum_i psi_i(x)`; they differ in how the forcing enters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Formulation {
    /// The paper's form (Park et al. 2008, Hoffmann et al. 2009):
    /// `tau^2 y'' = alpha_y (beta_y (g - y) - tau y') + K f(x) - K x (g - y0)`, `K = alpha_y beta_y`.
    /// The forcing is in absolute units, so it works when `g == y0` (a motion that returns to its
    /// start) and moving the goal does not flip or blow up the shape; a rollout is exactly
    /// translation invariant (shift start and goal by c, the whole motion shifts by c).
    #[default]
    Park2008,
    /// The classic Ijspeert/Schaal form: `tau^2 y'' = alpha_y (beta_y (g - y) - tau y') + f(x) (g - y0)`.
    /// A new start and goal give an exact affine image of the original rollout (scaled by
    /// `(g' - y0') / (g - y0)`), but a DoF with `g == y0` in the demo cannot be reproduced (its
    /// forcing is multiplied by zero) and a goal on the other side of the start mirrors the motion.
    Ijspeert,
}

impl Formulation {
    /// The name used on the command line and in model files.
    pub fn name(self) -> &'static str {
        match self {
            Formulation::Park2008 => "park2008",
            Formulation::Ijspeert => "ijspeert",
        }
    }
}

impl std::str::FromStr for Formulation {
    type Err = DmpError;

    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "park2008" | "park" | "hoffmann2009" => Ok(Formulation::Park2008),
            "ijspeert" | "schaal" | "classic" => Ok(Formulation::Ijspeert),
            other => Err(DmpError::InvalidArgument {
                what: "formulation",
                message: format!("unknown formulation `{other}` (use park2008 or ijspeert)"),
            }),
        }
    }
}

/// How the forcing weights are fitted to the demos ([`crate::Dmp::fit`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Regression {
    /// Joint weighted least squares over all basis functions (with `ridge` as a ridge penalty),
    /// fitting the blended forcing `sum psi_i w_i x / sum psi_i` the rollout uses. The default:
    /// with 10 basis functions it reproduces a minimum-jerk demo to 0.03% of its range, where
    /// locally weighted regression is at 3%.
    #[default]
    LeastSquares,
    /// Locally weighted regression, one basis function at a time (Schaal's LWR, the paper's
    /// `J_i`). Smoother than the demo when basis functions are few and wide; kept for
    /// comparison, and for models whose files predate the choice.
    LocallyWeighted,
}

impl Regression {
    /// The name used on the command line and in model files.
    pub fn name(self) -> &'static str {
        match self {
            Regression::LeastSquares => "least_squares",
            Regression::LocallyWeighted => "locally_weighted",
        }
    }

    /// The basis overlap used when [`DmpConfig::overlap`] is `None`: 0.9 for least squares, 0.5
    /// for locally weighted regression. Measured with 10 basis functions (tests/fit_quality.rs,
    /// docs/controllers.md): least squares reproduces a minimum-jerk demo to 0.79% of its range
    /// at 0.5 and 0.18% at 0.9, while locally weighted regression goes from 3.0% to 27%.
    pub fn default_overlap(self) -> f64 {
        match self {
            Regression::LeastSquares => 0.9,
            Regression::LocallyWeighted => 0.5,
        }
    }

    /// What a config file without a `regression` field meant: files written before the choice
    /// existed were fitted by locally weighted regression, and keep that meaning.
    fn legacy() -> Self {
        Regression::LocallyWeighted
    }
}

impl std::str::FromStr for Regression {
    type Err = DmpError;

    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().replace('-', "_").as_str() {
            "least_squares" | "ls" | "ridge" | "joint" => Ok(Regression::LeastSquares),
            "locally_weighted" | "lwr" => Ok(Regression::LocallyWeighted),
            other => Err(DmpError::InvalidArgument {
                what: "regression",
                message: format!(
                    "unknown regression `{other}` (use least_squares or locally_weighted)"
                ),
            }),
        }
    }
}

/// The default `alpha_x = alpha_y / 3 = 25/3` (Ijspeert et al. 2013): the phase falls from 1 to
/// 2.4e-4 at `t = tau`, so the `K x (g - y0)` term of the Park form and the forcing term have
/// vanished by the end and a rollout to a new goal arrives on time. (With the also common
/// `-ln(0.01) = 4.6`, a Park rollout whose goal moved by `D` is still about `0.025 D` short at
/// `t = tau`: the spring lags its still-moving target.)
pub const DEFAULT_ALPHA_X: f64 = 25.0 / 3.0;

/// The DMP's parameters. Build with `DmpConfig::default()` and struct update, or the `with_*`
/// methods; [`DmpConfig::base_pose`] and [`DmpConfig::arm_torso`] are presets for the robot.
///
/// ```
/// use planguard_dmp::{DmpConfig, Formulation};
/// let cfg = DmpConfig { n_basis: 20, ..DmpConfig::default() }.with_formulation(Formulation::Ijspeert);
/// assert_eq!(cfg.beta_y, cfg.alpha_y / 4.0); // critically damped by default
/// cfg.validate()?;
/// # Ok::<(), planguard_dmp::DmpError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DmpConfig {
    /// Transformation system. Default [`Formulation::Park2008`] (the paper's).
    pub formulation: Formulation,
    /// Number of Gaussian basis functions per DoF. Default 30: enough for the RMS reproduction
    /// error of smooth demos to stay well under 1% of their range; more basis functions follow
    /// finer detail (and noise).
    pub n_basis: usize,
    /// Spring-damper gain `alpha_y`. Default 25 (the usual value in the DMP literature).
    pub alpha_y: f64,
    /// Spring gain `beta_y`. Default `alpha_y / 4` = 6.25, which makes the unforced system
    /// critically damped (no overshoot of the goal).
    pub beta_y: f64,
    /// Canonical-system decay `alpha_x`. Default [`DEFAULT_ALPHA_X`] (phase 2.4e-4 at `t = tau`).
    pub alpha_x: f64,
    /// Height (in (0, 1)) of each Gaussian at the midpoint to the next centre (so neighbours
    /// cross at about that height), which sets their widths
    /// `h_i = -4 ln(overlap) / (c_{i+1} - c_i)^2`. Ignored when `widths` is given. Default
    /// `None`: the regression's own ([`Regression::default_overlap`]), 0.9 for least squares
    /// (wide, strongly overlapping Gaussians reproduce best when fitted jointly) and 0.5 for
    /// locally weighted regression (which blurs wide ones).
    #[serde(default)]
    pub overlap: Option<f64>,
    /// Custom basis centres in phase space (each in (0, 1]); default `None` = `n_basis` centres
    /// evenly spaced in time, `c_i = exp(-alpha_x i / (n_basis - 1))`.
    pub centres: Option<Vec<f64>>,
    /// Custom widths `h_i` (`psi_i(x) = exp(-h_i (x - c_i)^2)`), one per centre; default `None`
    /// = derived from the centres and `overlap`.
    pub widths: Option<Vec<f64>>,
    /// Names of the DoFs that are angles (e.g. `yaw`): they are unwrapped in the demos, and at
    /// rollout their goal is taken as the 2 pi representative that best matches the demo's
    /// rotation, so a yaw crossing +-pi never jumps. Default empty.
    pub angular_dofs: Vec<String>,
    /// Ridge term: added to each locally weighted regression's denominator, or to the diagonal of
    /// the joint least-squares normal equations, so a basis function without data (or a DoF
    /// whose demos do not move, in the Ijspeert form) gets weight 0 instead of NaN. Default
    /// 1e-12 (small against the late-phase sums, which scale with `x^2` and are about 1e-9 for
    /// the last basis function).
    pub ridge: f64,
    /// Width in seconds of the local-quadratic smoothing window used to estimate positions,
    /// velocities and accelerations of noisy demos ([`crate::smoothed_derivatives`]); 0 (the
    /// default) uses exact finite differences ([`crate::finite_differences`]). Double
    /// differencing amplifies noise by `1/dt^2`: for sensor noise of about a millimetre at 100 Hz
    /// or faster, a window of 0.1 to 0.2 s keeps the fit within about 1% of the range.
    #[serde(default)]
    pub smoothing_window: f64,
    /// How the weights are fitted. Default [`Regression::LeastSquares`]; a config file without
    /// this field means [`Regression::LocallyWeighted`], the only fit before the field existed.
    #[serde(default = "Regression::legacy")]
    pub regression: Regression,
}

impl Default for DmpConfig {
    fn default() -> Self {
        Self {
            formulation: Formulation::Park2008,
            n_basis: 30,
            alpha_y: 25.0,
            beta_y: 25.0 / 4.0,
            alpha_x: DEFAULT_ALPHA_X,
            overlap: None,
            centres: None,
            widths: None,
            angular_dofs: Vec::new(),
            ridge: 1e-12,
            smoothing_window: 0.0,
            regression: Regression::LeastSquares,
        }
    }
}

/// DoF names of the mobile base pose in the map frame, in the order the base-pose DMP expects.
pub const BASE_POSE_DOFS: [&str; 3] = ["x", "y", "yaw"];

/// DoF names of the torso and the 7 arm joints (Fetch joint names), torso first.
pub const ARM_TORSO_DOFS: [&str; 8] = [
    "torso_lift_joint",
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "upperarm_roll_joint",
    "elbow_flex_joint",
    "forearm_roll_joint",
    "wrist_flex_joint",
    "wrist_roll_joint",
];

impl DmpConfig {
    /// Preset for base motions over `(x, y, yaw)` ([`BASE_POSE_DOFS`]): `yaw` is angular.
    pub fn base_pose() -> Self {
        Self {
            angular_dofs: vec!["yaw".into()],
            ..Self::default()
        }
    }

    /// Preset for arm motions over the torso and 7 joints ([`ARM_TORSO_DOFS`]). No DoF is
    /// treated as angular: joint positions from the robot are continuous already, and the goal
    /// from inverse kinematics is used exactly as given. Add the continuous joints
    /// (`upperarm_roll_joint`, `forearm_roll_joint`, `wrist_roll_joint`) to `angular_dofs` if
    /// your source reports them wrapped to (-pi, pi].
    pub fn arm_torso() -> Self {
        Self::default()
    }

    /// Sets the formulation.
    pub fn with_formulation(mut self, formulation: Formulation) -> Self {
        self.formulation = formulation;
        self
    }

    /// Sets the number of basis functions (centres and widths are re-derived).
    pub fn with_basis(mut self, n_basis: usize) -> Self {
        self.n_basis = n_basis;
        self.centres = None;
        self.widths = None;
        self
    }

    /// Sets `alpha_y` and keeps the system critically damped (`beta_y = alpha_y / 4`).
    pub fn with_alpha_y(mut self, alpha_y: f64) -> Self {
        self.alpha_y = alpha_y;
        self.beta_y = alpha_y / 4.0;
        self
    }

    /// Sets `beta_y`.
    pub fn with_beta_y(mut self, beta_y: f64) -> Self {
        self.beta_y = beta_y;
        self
    }

    /// Sets the smoothing window in seconds (0 = exact finite differences).
    pub fn with_smoothing_window(mut self, seconds: f64) -> Self {
        self.smoothing_window = seconds;
        self
    }

    /// Sets how the weights are fitted.
    pub fn with_regression(mut self, regression: Regression) -> Self {
        self.regression = regression;
        self
    }

    /// Sets `alpha_x`.
    pub fn with_alpha_x(mut self, alpha_x: f64) -> Self {
        self.alpha_x = alpha_x;
        self
    }

    /// Sets the angular DoFs by name.
    pub fn with_angular_dofs<S: Into<String>>(
        mut self,
        names: impl IntoIterator<Item = S>,
    ) -> Self {
        self.angular_dofs = names.into_iter().map(Into::into).collect();
        self
    }

    /// The overlap the basis widths are derived from: `overlap`, or the regression's default.
    pub fn effective_overlap(&self) -> f64 {
        self.overlap
            .unwrap_or_else(|| self.regression.default_overlap())
    }

    /// Sets the basis overlap (see [`DmpConfig::overlap`]).
    pub fn with_overlap(mut self, overlap: f64) -> Self {
        self.overlap = Some(overlap);
        self
    }

    /// Checks every parameter, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |field: &'static str, message: String| Err(DmpError::InvalidConfig { field, message });
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                bad(field, format!("must be finite and > 0, got {v}"))
            }
        };
        positive("alpha_y", self.alpha_y)?;
        positive("beta_y", self.beta_y)?;
        positive("alpha_x", self.alpha_x)?;
        if !(self.smoothing_window.is_finite() && self.smoothing_window >= 0.0) {
            return bad(
                "smoothing_window",
                format!(
                    "must be finite and >= 0 seconds, got {}",
                    self.smoothing_window
                ),
            );
        }
        if !(self.ridge.is_finite() && self.ridge >= 0.0) {
            return bad(
                "ridge",
                format!("must be finite and >= 0, got {}", self.ridge),
            );
        }
        if let Some(overlap) = self.overlap {
            if !(overlap > 0.0 && overlap < 1.0) {
                return bad("overlap", format!("must be in (0, 1), got {overlap}"));
            }
        }
        let n = match &self.centres {
            Some(c) => {
                if c.is_empty() {
                    return bad("centres", "is empty".into());
                }
                if let Some(v) = c
                    .iter()
                    .find(|v| !(v.is_finite() && **v > 0.0 && **v <= 1.0))
                {
                    return bad("centres", format!("must each be in (0, 1], found {v}"));
                }
                c.len()
            }
            None => {
                if self.n_basis == 0 {
                    return bad("n_basis", "must be at least 1".into());
                }
                self.n_basis
            }
        };
        if let Some(w) = &self.widths {
            if w.len() != n {
                return bad("widths", format!("has {} values for {n} centres", w.len()));
            }
            if let Some(v) = w.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return bad("widths", format!("must each be finite and > 0, found {v}"));
            }
        }
        let mut seen = Vec::new();
        for name in &self.angular_dofs {
            if seen.contains(&name) {
                return bad("angular_dofs", format!("lists `{name}` twice"));
            }
            seen.push(name);
        }
        Ok(())
    }

    /// The basis functions these parameters describe (after validation).
    pub fn basis(&self) -> Result<Basis> {
        self.validate()?;
        let centres = match &self.centres {
            Some(c) => c.clone(),
            None if self.n_basis == 1 => vec![(-0.5 * self.alpha_x).exp()],
            None => (0..self.n_basis)
                .map(|i| (-self.alpha_x * i as f64 / (self.n_basis - 1) as f64).exp())
                .collect(),
        };
        let widths = match &self.widths {
            Some(w) => w.clone(),
            None => derive_widths(&centres, self.effective_overlap()),
        };
        Ok(Basis { centres, widths })
    }
}

fn derive_widths(centres: &[f64], overlap: f64) -> Vec<f64> {
    let n = centres.len();
    if n == 1 {
        // A single Gaussian covering the whole phase range [0, 1].
        return vec![-4.0 * overlap.ln()];
    }
    (0..n)
        .map(|i| {
            let d = if i + 1 < n {
                centres[i + 1] - centres[i]
            } else {
                centres[i] - centres[i - 1]
            };
            let d = d.abs().max(1e-12);
            -4.0 * overlap.ln() / (d * d)
        })
        .collect()
}

/// Gaussian basis functions over the phase `x`: `psi_i(x) = exp(-h_i (x - c_i)^2)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Basis {
    /// Centres `c_i` in phase space.
    pub centres: Vec<f64>,
    /// Widths `h_i`.
    pub widths: Vec<f64>,
}

impl Basis {
    /// Number of basis functions.
    pub fn len(&self) -> usize {
        self.centres.len()
    }

    /// True when there is no basis function (never for a validated config).
    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    /// Writes the activations `psi_i(x)` into `out` (length `len()`).
    pub fn activations(&self, x: f64, out: &mut [f64]) {
        for ((o, c), h) in out.iter_mut().zip(&self.centres).zip(&self.widths) {
            let d = x - c;
            *o = (-h * d * d).exp();
        }
    }

    /// The normalised forcing value `sum psi_i w_i x / sum psi_i` for one DoF's weights, given
    /// precomputed activations. Returns 0 where every activation has underflowed (far past the
    /// end of the motion), instead of 0/0.
    pub fn forcing(psi: &[f64], weights: &[f64], x: f64) -> f64 {
        let mut num = 0.0;
        let mut den = 0.0;
        for (p, w) in psi.iter().zip(weights) {
            num += p * w;
            den += p;
        }
        if den > 1e-300 {
            num * x / den
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_basis_has_the_regressions_height_at_midpoints() {
        for (regression, height) in [
            (Regression::LeastSquares, 0.9),
            (Regression::LocallyWeighted, 0.5),
        ] {
            let b = DmpConfig::default()
                .with_regression(regression)
                .basis()
                .unwrap();
            assert_eq!(b.len(), 30);
            assert_eq!(b.centres[0], 1.0);
            assert!((b.centres[29] - (-25.0f64 / 3.0).exp()).abs() < 1e-15);
            let mid = 0.5 * (b.centres[3] + b.centres[4]);
            let mut psi = vec![0.0; 30];
            b.activations(mid, &mut psi);
            assert!((psi[3] - height).abs() < 1e-9);
            // The next Gaussian is slightly narrower (centres get closer in phase): a bit under.
            assert!(psi[4] > 0.4 * height && psi[4] < height, "{}", psi[4]);
        }
    }

    #[test]
    fn a_config_file_without_regression_means_the_old_fit() {
        let mut v = serde_json::to_value(DmpConfig::default()).unwrap();
        let obj = v.as_object_mut().unwrap();
        obj.remove("regression");
        obj.insert("overlap".into(), serde_json::json!(0.5));
        let old: DmpConfig = serde_json::from_value(v).unwrap();
        assert_eq!(old.regression, Regression::LocallyWeighted);
        assert_eq!(old.effective_overlap(), 0.5);
        assert_eq!(DmpConfig::default().regression, Regression::LeastSquares);
    }

    #[test]
    fn validate_names_the_bad_field() {
        let e = DmpConfig {
            alpha_y: f64::NAN,
            ..DmpConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(matches!(
            e,
            DmpError::InvalidConfig {
                field: "alpha_y",
                ..
            }
        ));
        let e = DmpConfig::default().with_basis(0).validate().unwrap_err();
        assert!(matches!(
            e,
            DmpError::InvalidConfig {
                field: "n_basis",
                ..
            }
        ));
        let e = DmpConfig {
            centres: Some(vec![0.5, 1.5]),
            ..DmpConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(matches!(
            e,
            DmpError::InvalidConfig {
                field: "centres",
                ..
            }
        ));
        let e = DmpConfig {
            widths: Some(vec![1.0]),
            ..DmpConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(matches!(
            e,
            DmpError::InvalidConfig {
                field: "widths",
                ..
            }
        ));
    }

    #[test]
    fn formulation_parses_its_names() {
        for f in [Formulation::Park2008, Formulation::Ijspeert] {
            assert_eq!(f.name().parse::<Formulation>().unwrap(), f);
        }
        assert!("bogus".parse::<Formulation>().is_err());
    }

    #[test]
    fn forcing_is_zero_not_nan_when_activations_underflow() {
        assert_eq!(Basis::forcing(&[0.0, 0.0], &[1.0, 2.0], 1e-9), 0.0);
    }
}
