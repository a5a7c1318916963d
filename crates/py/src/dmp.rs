//! `Dmp`: fit a Dynamic Movement Primitive to demos and roll it out.

use numpy::{
    AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLike1, PyArrayLike2, PyArrayMethods,
};
use pyo3::prelude::*;

use planguard_dmp as dmp;

use crate::convert::{rows, vector};
use crate::err;

/// A rollout: times `(n,)` and positions `(n, dofs)`.
type Rollout<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>);

/// A Dynamic Movement Primitive over named degrees of freedom.
#[pyclass(module = "planguard", frozen)]
pub struct Dmp {
    inner: dmp::Dmp,
}

#[pymethods]
impl Dmp {
    /// Fits a DMP to one demo: times `t` (n,) and positions `y` (n, dofs). `names` name the
    /// DoFs (default `q0, q1, ...`); `angular` lists the ones that are angles (unwrapped, and
    /// goals taken the short way round). `formulation`: `park2008` (the paper's) or
    /// `ijspeert`; `regression`: `least_squares` or `lwr`.
    #[staticmethod]
    #[pyo3(signature = (t, y, names=None, n_basis=30, angular=None, formulation="park2008", regression="least_squares"))]
    fn fit(
        t: PyArrayLike1<'_, f64, AllowTypeChange>,
        y: PyArrayLike2<'_, f64, AllowTypeChange>,
        names: Option<Vec<String>>,
        n_basis: usize,
        angular: Option<Vec<String>>,
        formulation: &str,
        regression: &str,
    ) -> PyResult<Self> {
        let times = vector(&t, "t")?;
        let samples = rows(&y, "y")?;
        if times.len() != samples.len() {
            return Err(err(format!(
                "t has {} times but y has {} rows",
                times.len(),
                samples.len()
            )));
        }
        let names =
            names.unwrap_or_else(|| (0..samples[0].len()).map(|i| format!("q{i}")).collect());
        let demo = dmp::Trajectory::new(names, times, samples).map_err(err)?;
        let config = dmp::DmpConfig::default()
            .with_basis(n_basis)
            .with_formulation(formulation.parse().map_err(err)?)
            .with_regression(regression.parse().map_err(err)?)
            .with_angular_dofs(angular.unwrap_or_default());
        Ok(Self {
            inner: dmp::Dmp::fit(&config, &[demo]).map_err(err)?,
        })
    }

    /// Loads a DMP model file (`planguard dmp fit --out`).
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(Self {
            inner: dmp::Dmp::load_json(&path).map_err(err)?,
        })
    }

    /// Writes the model as JSON (readable by `planguard dmp rollout`).
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        self.inner.save_json(&path).map_err(err)
    }

    /// Rolls out from `start` to `goal` over `duration` seconds, sampled every `dt`
    /// (defaults: the demo's start, goal and duration, 0.01 s). Returns `(t, y)`.
    #[pyo3(signature = (start=None, goal=None, duration=None, dt=0.01))]
    fn rollout<'py>(
        &self,
        py: Python<'py>,
        start: Option<PyArrayLike1<'_, f64, AllowTypeChange>>,
        goal: Option<PyArrayLike1<'_, f64, AllowTypeChange>>,
        duration: Option<f64>,
        dt: f64,
    ) -> PyResult<Rollout<'py>> {
        let mut spec = dmp::RolloutSpec::new().with_dt(dt);
        if let Some(s) = start {
            spec = spec.with_start(vector(&s, "start")?);
        }
        if let Some(g) = goal {
            spec = spec.with_goal(vector(&g, "goal")?);
        }
        if let Some(d) = duration {
            spec = spec.with_duration(d);
        }
        let out = self.inner.rollout(&spec).map_err(err)?;
        let n = out.len();
        let dof = out.dof();
        let flat: Vec<f64> = out.samples().iter().flatten().copied().collect();
        let y = flat
            .into_pyarray(py)
            .reshape([n, dof])
            .map_err(|e| err(format!("rollout: {e}")))?;
        Ok((out.times().to_vec().into_pyarray(py), y))
    }

    /// The DoF names.
    #[getter]
    fn names(&self) -> Vec<String> {
        self.inner.names().to_vec()
    }

    /// The demo's duration (s), the default of `rollout`.
    #[getter]
    fn duration(&self) -> f64 {
        self.inner.default_duration()
    }
}
