//! `FailureAwarePlan`, its `Detector`s and the streaming `Monitor`.

use std::sync::Arc;

use numpy::{AllowTypeChange, PyArrayLike1, PyArrayLike2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use planguard_plan as pl;
use planguard_plan::{end_window, ActionChecker};
use planguard_sim::ActionKind;

use crate::convert::{json_to_py, rows, vector};
use crate::err;

/// A failure-aware plan bundle (a folder written by `planguard learn`): the task, one
/// controller and one Detector per action kind.
#[pyclass(module = "planguard", frozen)]
pub struct FailureAwarePlan {
    inner: Arc<pl::FailureAwarePlan>,
}

#[pymethods]
impl FailureAwarePlan {
    /// Loads a plan folder, checking every file against its recorded checksum.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        let inner = pl::FailureAwarePlan::load(&path).map_err(err)?;
        Ok(Self {
            inner: Arc::new(inner),
        })
    }

    /// The task's action names, in order (`move`, `pick`, ...).
    #[getter]
    fn actions(&self) -> Vec<String> {
        self.inner
            .manifest()
            .actions
            .iter()
            .map(|a| a.name.clone())
            .collect()
    }

    /// The names of a state row's values, in order: the state features, then any columns
    /// the detectors read after them (the action's goal).
    #[getter]
    fn features(&self) -> Vec<String> {
        self.inner.input_names()
    }

    /// Steps per detector window.
    #[getter]
    fn window_len(&self) -> usize {
        self.inner.manifest().window_len
    }

    /// Each kind's decision threshold on the success probability.
    #[getter]
    fn thresholds<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, v) in &self.inner.manifest().thresholds {
            d.set_item(k, v)?;
        }
        Ok(d)
    }

    /// The whole plan.json as a dict (task, provenance, checksums, ...).
    #[getter]
    fn manifest<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = serde_json::to_value(self.inner.manifest()).map_err(err)?;
        json_to_py(py, &v)
    }

    /// The Detector that judges `action`: an action name of the task (`pick_2`) or a kind.
    fn detector(&self, action: &str) -> PyResult<Detector> {
        let kind = self.inner.action_kind(action).map_err(err)?;
        Ok(Detector {
            plan: self.inner.clone(),
            kind,
            action: action.to_string(),
        })
    }

    /// A streaming monitor: `start(action)`, `push(row)` per control step, `end()`.
    /// With `online=True` the running action is also checked every `period_s` seconds on
    /// its last `window_s` seconds (default: what the plan's online monitors were trained
    /// on, else 1 s); `confirm` failing checks in a row raise an alarm.
    #[pyo3(signature = (online=false, period_s=0.1, window_s=None, rate_hz=50.0, confirm=3, online_kinds=None))]
    fn monitor(
        &self,
        online: bool,
        period_s: f64,
        window_s: Option<f64>,
        rate_hz: f64,
        confirm: u32,
        online_kinds: Option<Vec<String>>,
    ) -> PyResult<Monitor> {
        let window_s = window_s
            .or(self.inner.manifest().monitor_window_s)
            .unwrap_or(1.0);
        let online_kinds = online_kinds
            .map(|ks| {
                ks.iter()
                    .map(|k| {
                        ActionKind::from_label(k).ok_or_else(|| {
                            err(format!("online_kinds: unknown action kind `{k}` (known: move, pick, transport, place)"))
                        })
                    })
                    .collect::<PyResult<Vec<_>>>()
            })
            .transpose()?;
        let settings = pl::StreamSettings {
            monitor: if online {
                pl::Monitor::Online { period_s, window_s }
            } else {
                pl::Monitor::End
            },
            rate_hz,
            confirm,
            online_kinds,
        };
        let inner = pl::StreamMonitor::new(self.inner.clone(), settings).map_err(err)?;
        Ok(Monitor { inner })
    }

    /// A readable summary of the plan (what `planguard plan show` prints).
    fn describe(&self) -> String {
        self.inner.describe()
    }

    fn __repr__(&self) -> String {
        let m = self.inner.manifest();
        format!(
            "FailureAwarePlan(task={:?}, actions={:?}, features={}, window_len={})",
            m.task.name,
            self.actions(),
            self.inner.input_names().len(),
            m.window_len
        )
    }
}

/// One action kind's Detector in a plan.
#[pyclass(module = "planguard", frozen)]
pub struct Detector {
    plan: Arc<pl::FailureAwarePlan>,
    kind: ActionKind,
    action: String,
}

#[pymethods]
impl Detector {
    /// Judges an action from its state rows, `(steps, features)`: the end-stage window of
    /// the rows, exactly as the executor checks an action. Returns `(success, probability)`.
    fn check(
        &self,
        py: Python<'_>,
        states: PyArrayLike2<'_, f64, AllowTypeChange>,
    ) -> PyResult<(bool, f64)> {
        let rows = rows(&states, "states")?;
        let want = self.plan.input_names().len();
        if rows[0].len() != want {
            return Err(err(format!(
                "states: {} columns, but the plan reads {want} (plan.features)",
                rows[0].len()
            )));
        }
        // The check runs without the GIL: other Python threads (the robot's control loop) go on.
        let v = py
            .detach(|| {
                let checker = self.plan.detectors();
                let w = end_window(&rows, checker.window_len())?;
                checker.check(self.kind, &w)
            })
            .map_err(err)?;
        Ok((v.success, v.probability))
    }

    /// The kind whose Detector this is.
    #[getter]
    fn kind(&self) -> &'static str {
        self.kind.label()
    }

    /// The decision threshold on the success probability.
    #[getter]
    fn threshold(&self) -> f64 {
        self.plan
            .detector(self.kind)
            .map_or(f64::NAN, |d| d.threshold)
    }

    fn __repr__(&self) -> String {
        format!(
            "Detector(action={:?}, kind={:?}, threshold={})",
            self.action,
            self.kind.label(),
            self.threshold()
        )
    }
}

/// A streaming check of a plan's actions (see `FailureAwarePlan.monitor`).
#[pyclass(module = "planguard")]
pub struct Monitor {
    inner: pl::StreamMonitor,
}

#[pymethods]
impl Monitor {
    /// Starts an action (an action name of the task, or a kind).
    fn start(&mut self, action: &str) -> PyResult<()> {
        self.inner.start(action).map_err(err)
    }

    /// Adds one state row of the running action; returns the alarm as a dict
    /// (`action`, `row`, `probability`) when an online check raises one, else None.
    fn push<'py>(
        &mut self,
        py: Python<'py>,
        row: PyArrayLike1<'_, f64, AllowTypeChange>,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        let row = vector(&row, "row")?;
        let inner = &mut self.inner;
        match py.detach(|| inner.push(&row)).map_err(err)? {
            Some(a) => Ok(Some(json_to_py(
                py,
                &serde_json::to_value(&a).map_err(err)?,
            )?)),
            None => Ok(None),
        }
    }

    /// Ends the running action; returns its verdict as a dict (`action`, `kind`, `success`,
    /// `probability`, `threshold`, `rows`, `alarm`).
    fn end<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let inner = &mut self.inner;
        let c = py.detach(|| inner.end()).map_err(err)?;
        json_to_py(py, &serde_json::to_value(&c).map_err(err)?)
    }

    /// The running action's name, or None.
    #[getter]
    fn running(&self) -> Option<String> {
        self.inner.running().map(str::to_string)
    }
}
