//! kincal for Python: a thin layer over the `kincal` library. Every figure comes from the
//! library; this crate only converts arguments (numpy arrays, names, options) and results
//! (serde structs as dicts and JSON, matrices as numpy arrays), and turns the library's errors
//! into Python exceptions carrying its message.
//!
//! Units as everywhere in kincal: lengths in mm, angles in degrees (joint readings may come in
//! radians with `units="rad"`), chucks, spheres and bars numbered from 1 as in the CSV files.

use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

mod arrays;
mod fixture;
mod model;
mod readings;
mod report;
mod workflow;

create_exception!(
    kincal,
    KincalError,
    PyValueError,
    "Bad input or a failed analysis; the message is the library's (file, line, field where it has them)."
);
create_exception!(
    kincal,
    FileFormatError,
    KincalError,
    "A file that could not be read or written; `path`, `line` (or None) and `field` (or None) say where."
);

/// Any library error as a [`KincalError`] with its message.
pub(crate) fn kincal_err(e: impl std::fmt::Display) -> PyErr {
    KincalError::new_err(e.to_string())
}

/// A file error as a [`FileFormatError`] with `path`, `line` and `field` attributes.
pub(crate) fn io_err(e: kincal::io::IoError) -> PyErr {
    Python::attach(|py| {
        let err = FileFormatError::new_err(e.to_string());
        let value = err.value(py);
        let path = e.path.display().to_string();
        let field = e.field.as_ref().map(|f| f.name().to_string());
        let set = value
            .setattr("path", path)
            .and_then(|_| value.setattr("line", e.line))
            .and_then(|_| value.setattr("field", field));
        match set {
            Ok(()) => err,
            Err(other) => other,
        }
    })
}

/// `value` as a Python object, through its JSON form (dicts, lists, floats, strings, None).
pub(crate) fn to_py<'py, T: serde::Serialize>(
    py: Python<'py>,
    value: &T,
) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(kincal_err)?;
    py.import("json")?.call_method1("loads", (text,))
}

/// `value` as indented JSON text.
pub(crate) fn to_json<T: serde::Serialize>(value: &T) -> PyResult<String> {
    serde_json::to_string_pretty(value).map_err(kincal_err)
}

#[pymodule(name = "kincal")]
fn kincal_py(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("KincalError", py.get_type::<KincalError>())?;
    m.add("FileFormatError", py.get_type::<FileFormatError>())?;
    m.add_class::<model::PyModel>()?;
    m.add_class::<model::Parameters>()?;
    m.add_class::<fixture::PyFixture>()?;
    m.add_class::<readings::Readings>()?;
    m.add_class::<report::PyCalibrationReport>()?;
    m.add_class::<report::PyIdentifiability>()?;
    m.add_class::<workflow::PyPlan>()?;
    m.add_class::<workflow::Simulation>()?;
    m.add_function(wrap_pyfunction!(workflow::calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(workflow::identifiability, m)?)?;
    m.add_function(wrap_pyfunction!(workflow::plan, m)?)?;
    m.add_function(wrap_pyfunction!(workflow::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(workflow::validate, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
