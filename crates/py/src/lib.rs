//! Python bindings of planguard (`import planguard`).
//!
//! The robot-side half of the toolkit, for people who live in Python: load a failure-aware plan
//! and ask its Detectors whether an action succeeded (once at its end, or online while it
//! runs), segment a demonstration with an Action Model, fit and roll out a DMP, and read a
//! dataset as numpy arrays. Every call goes to the same Rust code the `planguard` command runs,
//! so a verdict in Python is the verdict `planguard run` and `planguard monitor` give.
//!
//! The computing calls (a check, a row of a stream, a segmentation) release the GIL, so a
//! robot's other Python threads keep running meanwhile.
//!
//! Arrays come in as anything numpy can turn into float64 (no copy for a C-contiguous float64
//! array) and go out as numpy arrays. Every error is a `planguard.PlanguardError` carrying the
//! Rust message (which names the file or the argument that is wrong).

use pyo3::prelude::*;

mod convert;
mod dataset;
mod dmp;
mod models;
mod plan;

pyo3::create_exception!(
    _planguard,
    PlanguardError,
    pyo3::exceptions::PyException,
    "An error from planguard; the message says what is wrong and where."
);

/// Turns any planguard error into a `PlanguardError` with its message.
pub(crate) fn err(e: impl std::fmt::Display) -> PyErr {
    PlanguardError::new_err(e.to_string())
}

/// The extension module, re-exported by `planguard/__init__.py`.
#[pymodule]
fn _planguard(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("PlanguardError", m.py().get_type::<PlanguardError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<plan::FailureAwarePlan>()?;
    m.add_class::<plan::Detector>()?;
    m.add_class::<plan::Monitor>()?;
    m.add_class::<models::ActionModel>()?;
    m.add_class::<dmp::Dmp>()?;
    m.add_class::<dataset::Dataset>()?;
    Ok(())
}
