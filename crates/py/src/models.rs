//! `ActionModel`: segmentation of a sequence into action fragments.

use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArrayLike2};
use pyo3::prelude::*;

use planguard_nn as nn;

use crate::convert::rows;
use crate::err;

/// A trained Action Model (a folder written by `planguard train action-model`, or a learned
/// plan's cache, `PLAN.cache/action_model`).
#[pyclass(module = "planguard", frozen)]
pub struct ActionModel {
    inner: nn::TrainedActionModel,
}

impl ActionModel {
    fn sequence(&self, x: &PyArrayLike2<'_, f64, AllowTypeChange>) -> PyResult<nn::Sequence> {
        let rows = rows(x, "sequence")?;
        let want = self.inner.model.config.input_dim;
        if rows[0].len() != want {
            return Err(err(format!(
                "sequence: {} features per step, the Action Model reads {want}",
                rows[0].len()
            )));
        }
        let data = rows.iter().flatten().map(|v| *v as f32).collect();
        nn::Sequence::new(data, want).map_err(err)
    }

    fn labels(
        &self,
        x: &PyArrayLike2<'_, f64, AllowTypeChange>,
        decode: &str,
        switch_penalty: f64,
        min_segment: usize,
    ) -> PyResult<Vec<usize>> {
        let method = match decode {
            "vote" => nn::DecodeMethod::Vote,
            "viterbi" => nn::DecodeMethod::Viterbi,
            other => {
                return Err(err(format!(
                    "decode: `{other}`; expected `vote` or `viterbi`"
                )))
            }
        };
        let decoding = nn::Decoding {
            method,
            switch_penalty,
            min_segment,
        };
        let seq = self.sequence(x)?;
        let model = &self.inner;
        x.py()
            .detach(|| model.label_steps_with(&seq, &decoding))
            .map_err(err)
    }
}

#[pymethods]
impl ActionModel {
    /// Loads an Action Model folder.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(Self {
            inner: nn::load_action_model(&path).map_err(err)?,
        })
    }

    /// Features per step the model reads.
    #[getter]
    fn input_dim(&self) -> usize {
        self.inner.model.config.input_dim
    }

    /// Number of action labels.
    #[getter]
    fn num_classes(&self) -> usize {
        self.inner.model.config.num_classes
    }

    /// One label per step of `sequence` (steps, features): the paper's window vote, or with
    /// `decode="viterbi"` the best label path under `switch_penalty` per change; segments
    /// shorter than `min_segment` steps are merged into a neighbour (docs/models.md,
    /// "Decoding").
    #[pyo3(signature = (sequence, decode="vote", switch_penalty=0.0, min_segment=0))]
    fn label_steps<'py>(
        &self,
        py: Python<'py>,
        sequence: PyArrayLike2<'_, f64, AllowTypeChange>,
        decode: &str,
        switch_penalty: f64,
        min_segment: usize,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let labels = self.labels(&sequence, decode, switch_penalty, min_segment)?;
        Ok(labels
            .into_iter()
            .map(|l| l as i64)
            .collect::<Vec<_>>()
            .into_pyarray(py))
    }

    /// The action fragments of `sequence`: `(label, start, end)` per run of equal step
    /// labels (`end` exclusive), decoded as in `label_steps`.
    #[pyo3(signature = (sequence, decode="vote", switch_penalty=0.0, min_segment=0))]
    fn segment(
        &self,
        sequence: PyArrayLike2<'_, f64, AllowTypeChange>,
        decode: &str,
        switch_penalty: f64,
        min_segment: usize,
    ) -> PyResult<Vec<(usize, usize, usize)>> {
        let labels = self.labels(&sequence, decode, switch_penalty, min_segment)?;
        Ok(runs(&labels))
    }
}

/// Runs of equal labels as `(label, start, end)`.
fn runs(labels: &[usize]) -> Vec<(usize, usize, usize)> {
    let mut out: Vec<(usize, usize, usize)> = Vec::new();
    for (i, &l) in labels.iter().enumerate() {
        match out.last_mut() {
            Some(last) if last.0 == l => last.2 = i + 1,
            _ => out.push((l, i, i + 1)),
        }
    }
    out
}
