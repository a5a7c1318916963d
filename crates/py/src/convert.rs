//! numpy and JSON at the boundary.

use numpy::{AllowTypeChange, PyArrayLike1, PyArrayLike2, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::err;

/// The rows of a 2-D array (any dtype numpy can cast to float64), checked finite; `what`
/// names the argument in errors.
pub fn rows(a: &PyArrayLike2<'_, f64, AllowTypeChange>, what: &str) -> PyResult<Vec<Vec<f64>>> {
    let v = a.as_array();
    if v.nrows() == 0 || v.ncols() == 0 {
        return Err(err(format!(
            "{what}: an array of shape {:?}; expected (steps, features) with both > 0",
            a.shape()
        )));
    }
    let mut out = Vec::with_capacity(v.nrows());
    for (i, r) in v.rows().into_iter().enumerate() {
        if let Some((j, x)) = r.iter().enumerate().find(|(_, x)| !x.is_finite()) {
            return Err(err(format!("{what}: row {i}, column {j} is {x}")));
        }
        out.push(r.to_vec());
    }
    Ok(out)
}

/// A 1-D array as a Vec, checked finite.
pub fn vector(a: &PyArrayLike1<'_, f64, AllowTypeChange>, what: &str) -> PyResult<Vec<f64>> {
    let v: Vec<f64> = a.as_array().to_vec();
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(err(format!("{what}: value {i} is {x}")));
    }
    Ok(v)
}

/// A JSON value as the Python object `json.loads` makes of it.
pub fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(v).map_err(err)?;
    py.import("json")?.call_method1("loads", (text,))
}
