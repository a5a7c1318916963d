//! `Dataset`: a planguard dataset's episodes as numpy arrays.

use numpy::{IntoPyArray, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use planguard_data as data;

use crate::convert::json_to_py;
use crate::err;

/// A dataset folder (random executions or demonstrations, docs/dataset.md).
#[pyclass(module = "planguard", frozen)]
pub struct Dataset {
    inner: data::Dataset,
}

#[pymethods]
impl Dataset {
    /// Opens a dataset folder, checking its metadata.
    #[staticmethod]
    fn open(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(Self {
            inner: data::Dataset::open(&path).map_err(err)?,
        })
    }

    /// meta/info.json as a dict (fps, state and command names, action labels, ...).
    #[getter]
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = serde_json::to_value(self.inner.info()).map_err(err)?;
        json_to_py(py, &v)
    }

    /// The state feature names.
    #[getter]
    fn state_names(&self) -> Vec<String> {
        self.inner.info().state_names.clone()
    }

    /// The action label names (a step's `labels` value indexes them; -1 = unlabelled).
    #[getter]
    fn action_labels(&self) -> Vec<String> {
        self.inner.info().action_labels.clone()
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// The episode indices, in order.
    fn indices(&self) -> Vec<u64> {
        self.inner
            .episodes()
            .iter()
            .map(|m| m.episode_index)
            .collect()
    }

    /// One episode (by its index) as a dict: `states` (steps, state features) float32,
    /// `commands` (steps, commands) float32, `timestamps` float32, `labels` int32 (-1 =
    /// unlabelled), and `meta` (task, scenario, seed, outcomes, verdict, ...). Every data file
    /// is checked against its recorded checksum.
    fn episode<'py>(&self, py: Python<'py>, index: u64) -> PyResult<Bound<'py, PyDict>> {
        let ep = self.inner.read_episode(index).map_err(err)?;
        episode_dict(py, ep)
    }

    /// Every episode, in order (see `episode`).
    fn episodes<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        self.inner
            .iter()
            .map(|ep| episode_dict(py, ep.map_err(err)?))
            .collect()
    }
}

fn episode_dict(py: Python<'_>, ep: data::Episode) -> PyResult<Bound<'_, PyDict>> {
    let n = ep.len();
    let d = PyDict::new(py);
    let shaped = |v: Vec<f32>, w: usize| {
        v.into_pyarray(py)
            .reshape([n, w])
            .map_err(|e| err(format!("episode {}: {e}", ep.meta.episode_index)))
    };
    d.set_item("index", ep.meta.episode_index)?;
    d.set_item("states", shaped(ep.states.clone(), ep.state_dim)?)?;
    d.set_item("commands", shaped(ep.commands.clone(), ep.command_dim)?)?;
    d.set_item("timestamps", ep.timestamps.clone().into_pyarray(py))?;
    d.set_item("labels", ep.labels.clone().into_pyarray(py))?;
    let meta = serde_json::to_value(&ep.meta).map_err(err)?;
    d.set_item("meta", json_to_py(py, &meta)?)?;
    Ok(d)
}
