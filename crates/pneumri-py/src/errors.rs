//! Error mapping, in one place: core errors become `pneumri.errors.InputError`
//! (a `ValueError`), the same class that the Python layer raises.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyType;

/// Converts a core error into the Python exception users see: input errors
/// become `InputError`, a fault of the model during a run a `RuntimeError`.
pub fn to_py(err: pneumri_core::Error) -> PyErr {
    match err {
        pneumri_core::Error::Fault(msg) => pyo3::exceptions::PyRuntimeError::new_err(msg),
        other => input_error(other.to_string()),
    }
}

/// A `pneumri.errors.InputError` with this message (a plain `ValueError` if the
/// Python package cannot be imported, which only happens in a broken install).
pub fn input_error(msg: impl Into<String>) -> PyErr {
    let msg = msg.into();
    Python::attach(|py| {
        let cls = py
            .import("pneumri.errors")
            .and_then(|m| m.getattr("InputError"))
            .and_then(|c| c.cast_into::<PyType>().map_err(PyErr::from));
        match cls {
            Ok(cls) => PyErr::from_type(cls, msg),
            Err(_) => PyValueError::new_err(msg),
        }
    })
}

/// `Result` of the core, mapped for Python.
pub trait ToPyResult<T> {
    fn py(self) -> PyResult<T>;
}

impl<T> ToPyResult<T> for pneumri_core::Result<T> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}
