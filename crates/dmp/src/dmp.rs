//! The fitted multi-DoF DMP: fitting from demos, whole-trajectory rollout, model files.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::config::{Basis, DmpConfig, Formulation, Regression};
use crate::error::{DmpError, Result};
use crate::regression::{least_squares, locally_weighted, ForcingSample};
use crate::trajectory::{
    finite_differences, nearest_equivalent_angle, smoothed_derivatives, write_atomic, Trajectory,
};

/// The most samples [`Dmp::rollout`] returns (10 million: about a day at 100 Hz, some 0.5 GB
/// for one degree of freedom). Why: `dmp rollout --dt 1e-9 --duration 1000` asked for an 8 TB
/// allocation and aborted with a backtrace instead of saying what was wrong.
pub const MAX_ROLLOUT_SAMPLES: usize = 10_000_000;
/// The `format` tag of model files.
pub const MODEL_FORMAT: &str = "planguard-dmp";
/// The model file version this build writes and reads.
pub const MODEL_VERSION: u64 = 1;

/// A discrete Dynamic Movement Primitive over n degrees of freedom, fitted from demonstrations.
///
/// Every DoF has its own transformation system and weights; all share one canonical system
/// (phase), so the DoFs stay synchronised. The model remembers the demos' mean start, mean goal
/// and mean duration as defaults for rollouts.
///
/// Fit and roll out in a few lines:
///
/// ```
/// use planguard_dmp::{Dmp, DmpConfig, RolloutSpec, Trajectory};
/// // A demo: x goes 0 -> 1 with a bump over 2 s, starting and ending at rest.
/// let times: Vec<f64> = (0..=200).map(|k| k as f64 * 0.01).collect();
/// let rows = times.iter().map(|t| {
///     let s = t / 2.0;
///     vec![s * s * s * (10.0 - 15.0 * s + 6.0 * s * s) + 0.2 * (std::f64::consts::PI * s).sin().powi(3)]
/// }).collect();
/// let demo = Trajectory::new(vec!["x".into()], times, rows)?;
/// let dmp = Dmp::fit(&DmpConfig::default(), &[demo])?;
/// // Same motion, new goal, twice as slow.
/// let out = dmp.rollout(&RolloutSpec::new().with_goal(vec![3.0]).with_duration(4.0))?;
/// let end = out.samples().last().unwrap()[0];
/// assert!((end - 3.0).abs() < 0.01);
/// # Ok::<(), planguard_dmp::DmpError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dmp {
    config: DmpConfig,
    basis: Basis,
    names: Vec<String>,
    /// `weights[d][i]`: weight of basis `i` for DoF `d`.
    weights: Vec<Vec<f64>>,
    start: Vec<f64>,
    goal: Vec<f64>,
    duration: f64,
    demo_count: usize,
}

#[derive(Serialize, Deserialize)]
struct ModelFile {
    format: String,
    version: u64,
    dmp: Dmp,
}

/// Minimum samples per demo: accelerations need a three-point stencil.
const MIN_FIT_SAMPLES: usize = 3;

impl Dmp {
    /// Fits a DMP to one or several demonstrations of the same motion.
    ///
    /// Each demo is time-normalised on its own: its time stamps are shifted to start at 0, its
    /// duration is its `tau`, its first and last samples are its `y0` and `g`, and its phase is
    /// `x = exp(-alpha_x t / tau)`. Velocities and accelerations come from
    /// [`finite_differences`] (explicit one-sided stencils at both ends), or, when
    /// `config.smoothing_window > 0`, from [`smoothed_derivatives`] (then `y0` and `g` are the
    /// smoothed end values too). The target forcing
    /// values of all demos are then pooled, by phase, into one regression per DoF, with `xi = x`
    /// (Park 2008) or `xi = x (g - y0)` (Ijspeert) as the factor of the weights:
    /// - [`Regression::LeastSquares`] (default): the weights that minimise the squared error of
    ///   the blended forcing `sum_i psi_i w_i xi / sum_i psi_i`, plus `ridge |w|^2`;
    /// - [`Regression::LocallyWeighted`]: one regression per basis function (the paper's `J_i`),
    ///   `w_i = sum_t psi_i(x_t) xi_t f_t / (sum_t psi_i(x_t) xi_t^2 + ridge)`.
    ///
    /// Each sample is weighted by its share of its
    /// demo's duration, so every demo counts equally whatever its sampling rate: K demos of the
    /// same motion fit their mean motion.
    ///
    /// Angular DoFs (`config.angular_dofs`) are unwrapped in every demo and each demo is shifted
    /// by a multiple of 2 pi so its start is nearest to the first demo's start.
    ///
    /// Errors: no demo, a demo with fewer than 3 samples, demos with different columns, an
    /// unknown angular DoF name, a bad config, or non-finite weights.
    pub fn fit(config: &DmpConfig, demos: &[Trajectory]) -> Result<Self> {
        let basis = config.basis()?;
        let first = demos.first().ok_or(DmpError::NoDemos)?;
        let names = first.names().to_vec();
        let dof = names.len();
        for name in &config.angular_dofs {
            first.index_of(name)?;
        }
        let angular: Vec<bool> = names
            .iter()
            .map(|n| config.angular_dofs.contains(n))
            .collect();

        let mut samples: Vec<Vec<ForcingSample>> = vec![Vec::new(); dof];
        let mut sum_start = vec![0.0; dof];
        let mut sum_goal = vec![0.0; dof];
        let mut sum_duration = 0.0;
        let mut first_start: Option<Vec<f64>> = None;
        let k_gain = config.alpha_y * config.beta_y;

        for demo in demos {
            if demo.names() != names.as_slice() {
                return Err(DmpError::DemoColumnsMismatch {
                    source_name: demo.source().to_string(),
                    expected: names.clone(),
                    found: demo.names().to_vec(),
                });
            }
            if demo.len() < MIN_FIT_SAMPLES {
                return Err(DmpError::TooFewSamples {
                    source_name: demo.source().to_string(),
                    found: demo.len(),
                    needed: MIN_FIT_SAMPLES,
                    why: "finite-difference accelerations need three samples",
                });
            }
            let demo = demo.unwrapped(&config.angular_dofs)?;
            let t0 = demo.times()[0];
            let times: Vec<f64> = demo.times().iter().map(|t| t - t0).collect();
            let tau = demo.duration();
            let n = times.len();
            // Trapezoid weights: each sample's share of the demo's duration (they sum to 1).
            let share: Vec<f64> = (0..n)
                .map(|k| {
                    let left = if k > 0 { times[k] - times[k - 1] } else { 0.0 };
                    let right = if k + 1 < n {
                        times[k + 1] - times[k]
                    } else {
                        0.0
                    };
                    0.5 * (left + right) / tau
                })
                .collect();
            let phases: Vec<f64> = times
                .iter()
                .map(|t| (-config.alpha_x * t / tau).exp())
                .collect();
            // Angle alignment with the first demo's start.
            let mut shift = vec![0.0; dof];
            let starts = demo.samples()[0].clone();
            match &first_start {
                None => first_start = Some(starts.clone()),
                Some(fs) => {
                    for d in 0..dof {
                        if angular[d] {
                            shift[d] = nearest_equivalent_angle(starts[d], fs[d]) - starts[d];
                        }
                    }
                }
            }
            for d in 0..dof {
                let raw: Vec<f64> = demo.samples().iter().map(|r| r[d] + shift[d]).collect();
                let (y, v, a) = if config.smoothing_window > 0.0 {
                    smoothed_derivatives(&times, &raw, config.smoothing_window)
                } else {
                    let (v, a) = finite_differences(&times, &raw);
                    (raw, v, a)
                };
                let y0 = y[0];
                let g = y[n - 1];
                sum_start[d] += y0;
                sum_goal[d] += g;
                for k in 0..n {
                    let x = phases[k];
                    let spring = config.alpha_y * (config.beta_y * (g - y[k]) - tau * v[k]);
                    let raw = tau * tau * a[k] - spring;
                    let (f, xi) = match config.formulation {
                        Formulation::Park2008 => (raw / k_gain + x * (g - y0), x),
                        Formulation::Ijspeert => (raw, x * (g - y0)),
                    };
                    samples[d].push(ForcingSample {
                        phase: x,
                        xi,
                        target: f,
                        weight: share[k],
                    });
                }
            }
            sum_duration += tau;
        }

        let count = demos.len() as f64;
        let mut weights = Vec::with_capacity(dof);
        for (d, dof_samples) in samples.iter().enumerate() {
            let w = match config.regression {
                Regression::LocallyWeighted => {
                    Ok(locally_weighted(&basis, dof_samples, config.ridge))
                }
                Regression::LeastSquares => least_squares(&basis, dof_samples, config.ridge),
            };
            let w = w.map_err(|message| DmpError::FitFailed {
                dof: names[d].clone(),
                message,
            })?;
            if let Some((i, v)) = w.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(DmpError::FitFailed {
                    dof: names[d].clone(),
                    message: format!(
                        "weight of basis {i} is {v} (demo values too large or degenerate?)"
                    ),
                });
            }
            weights.push(w);
        }
        Ok(Self {
            config: config.clone(),
            basis,
            names,
            weights,
            start: sum_start.iter().map(|s| s / count).collect(),
            goal: sum_goal.iter().map(|s| s / count).collect(),
            duration: sum_duration / count,
            demo_count: demos.len(),
        })
    }

    /// The parameters it was fitted with.
    pub fn config(&self) -> &DmpConfig {
        &self.config
    }

    /// The basis functions (centres and widths in phase space).
    pub fn basis(&self) -> &Basis {
        &self.basis
    }

    /// The DoF names, in order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Number of degrees of freedom.
    pub fn dof(&self) -> usize {
        self.names.len()
    }

    /// The fitted weights, `weights()[d][i]` for DoF `d` and basis `i`.
    pub fn weights(&self) -> &[Vec<f64>] {
        &self.weights
    }

    /// Mean start of the demos (the default rollout start).
    pub fn default_start(&self) -> &[f64] {
        &self.start
    }

    /// Mean goal of the demos (the default rollout goal).
    pub fn default_goal(&self) -> &[f64] {
        &self.goal
    }

    /// Mean duration of the demos in seconds (the default rollout duration).
    pub fn default_duration(&self) -> f64 {
        self.duration
    }

    /// How many demos were pooled in the fit.
    pub fn demo_count(&self) -> usize {
        self.demo_count
    }

    /// Whether DoF `d` is an angle (listed in the config's `angular_dofs`).
    pub fn is_angular(&self, d: usize) -> bool {
        self.config.angular_dofs.contains(&self.names[d])
    }

    /// The goal a rollout from `start` actually converges to: `goal` itself for ordinary DoFs; for
    /// angular DoFs the 2 pi representative of `goal` closest to `start + (demo goal - demo
    /// start)`, i.e. the rotation most like the demo's (a yaw goal of -3.0 from a start of 3.0
    /// becomes 3.28: a small turn through pi, not a near-full turn back).
    pub fn resolve_goal(&self, start: &[f64], goal: &[f64]) -> Vec<f64> {
        (0..self.dof())
            .map(|d| {
                if self.is_angular(d) {
                    nearest_equivalent_angle(goal[d], start[d] + self.goal[d] - self.start[d])
                } else {
                    goal[d]
                }
            })
            .collect()
    }

    /// Acceleration of the transformation system (without coupling terms) for all DoFs, in
    /// physical units (`y''`), given the phase, position, velocity, start, goal, `tau` and a
    /// scratch buffer for the activations (length `basis().len()`).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn acceleration(
        &self,
        x: f64,
        y: &[f64],
        v: &[f64],
        y0: &[f64],
        g: &[f64],
        tau: f64,
        psi: &mut [f64],
        out: &mut [f64],
    ) {
        let c = &self.config;
        let k_gain = c.alpha_y * c.beta_y;
        self.basis.activations(x, psi);
        for d in 0..self.dof() {
            let f = Basis::forcing(psi, &self.weights[d], x);
            let spring = c.alpha_y * (c.beta_y * (g[d] - y[d]) - tau * v[d]);
            let forcing = match c.formulation {
                Formulation::Park2008 => k_gain * f - k_gain * x * (g[d] - y0[d]),
                Formulation::Ijspeert => f * (g[d] - y0[d]),
            };
            out[d] = (spring + forcing) / (tau * tau);
        }
    }

    /// The same DMP with every weight 0: the transformation system alone, which moves each DoF
    /// from its start to its goal along one shared, critically damped profile, so the motion is
    /// a straight line in DoF space whatever start and goal it is given. Why: a leg the demos
    /// never drove (a via-point round an obstacle) should not replay their shape, which this
    /// form adds in absolute units.
    pub fn without_forcing(&self) -> Dmp {
        let mut d = self.clone();
        for w in &mut d.weights {
            w.iter_mut().for_each(|v| *v = 0.0);
        }
        d
    }

    /// Checks internal consistency (shapes, finite numbers, known angular names); used on load.
    pub fn validate(&self, source: &str) -> Result<()> {
        let bad = |message: String| {
            Err(DmpError::InvalidModel {
                source_name: source.to_string(),
                message,
            })
        };
        if let Err(e) = self.config.validate() {
            return bad(e.to_string());
        }
        let nb = self.basis.len();
        if nb == 0 || self.basis.widths.len() != nb {
            return bad(format!(
                "basis has {} centres and {} widths",
                nb,
                self.basis.widths.len()
            ));
        }
        if self
            .basis
            .centres
            .iter()
            .chain(&self.basis.widths)
            .any(|v| !v.is_finite())
        {
            return bad("basis has a non-finite centre or width".into());
        }
        if self.names.is_empty() {
            return bad("no degree of freedom".into());
        }
        for (what, len) in [
            ("weights", self.weights.len()),
            ("start", self.start.len()),
            ("goal", self.goal.len()),
        ] {
            if len != self.names.len() {
                return bad(format!(
                    "`{what}` has {len} entries for {} DoFs",
                    self.names.len()
                ));
            }
        }
        for (d, row) in self.weights.iter().enumerate() {
            if row.len() != nb {
                return bad(format!(
                    "weights of `{}` have {} entries for {nb} basis functions",
                    self.names[d],
                    row.len()
                ));
            }
            if row.iter().any(|w| !w.is_finite()) {
                return bad(format!("weights of `{}` are not finite", self.names[d]));
            }
        }
        if self.start.iter().chain(&self.goal).any(|v| !v.is_finite()) {
            return bad("start or goal is not finite".into());
        }
        if !(self.duration.is_finite() && self.duration > 0.0) {
            return bad(format!("duration must be > 0, got {}", self.duration));
        }
        for name in &self.config.angular_dofs {
            if !self.names.contains(name) {
                return bad(format!(
                    "angular DoF `{name}` is not one of {:?}",
                    self.names
                ));
            }
        }
        Ok(())
    }

    /// The model file text: JSON `{"format": "planguard-dmp", "version": 1, "dmp": {...}}`.
    /// Floats are written in shortest round-trip form, so a load gives back the same bits.
    pub fn to_json_string(&self) -> String {
        #[derive(Serialize)]
        struct Out<'a> {
            format: &'a str,
            version: u64,
            dmp: &'a Dmp,
        }
        serde_json::to_string_pretty(&Out {
            format: MODEL_FORMAT,
            version: MODEL_VERSION,
            dmp: self,
        })
        .expect("a validated DMP always serialises")
    }

    /// Parses model file text; `source` names it in errors.
    pub fn from_json_str(text: &str, source: &Path) -> Result<Self> {
        let path = source.to_path_buf();
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| DmpError::ModelParse {
                path: path.clone(),
                message: e.to_string(),
            })?;
        let format = value.get("format").and_then(|f| f.as_str());
        if format != Some(MODEL_FORMAT) {
            return Err(DmpError::ModelFormat {
                path,
                found: value.get("format").map(|f| f.to_string()),
                expected: MODEL_FORMAT,
            });
        }
        match value.get("version").and_then(|v| v.as_u64()) {
            Some(MODEL_VERSION) => {}
            Some(found) => {
                return Err(DmpError::ModelVersion {
                    path,
                    found,
                    supported: MODEL_VERSION,
                })
            }
            None => {
                return Err(DmpError::ModelParse {
                    path,
                    message: "missing or non-integer `version`".into(),
                })
            }
        }
        let file: ModelFile = serde_json::from_value(value).map_err(|e| DmpError::ModelParse {
            path: path.clone(),
            message: e.to_string(),
        })?;
        file.dmp.validate(&path.display().to_string())?;
        Ok(file.dmp)
    }

    /// Writes the model file atomically (temporary file, then rename).
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<()> {
        write_atomic(path.as_ref(), self.to_json_string().as_bytes())
    }

    /// Reads and validates a model file.
    pub fn load_json(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| DmpError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json_str(&text, path)
    }
}
