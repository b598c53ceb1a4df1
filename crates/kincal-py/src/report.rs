//! The library's reports as Python objects: attributes for the figures people use, numpy for
//! vectors and matrices, and the whole report as a dict or JSON through its serde form.

use kincal::io::json::Versioned;
use kincal::solve::calibration::CalibrationReport;
use kincal::solve::identifiability::Identifiability;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;

use crate::model::{Parameters, PyModel};
use crate::{kincal_err, to_json, to_py};

/// What `calibrate` did and found: the library's `CalibrationReport` (as a document of schema
/// `kincal.calibration/1`, the same as `kincal calibrate --json`).
#[pyclass(name = "CalibrationReport", module = "kincal", frozen)]
pub struct PyCalibrationReport {
    pub report: CalibrationReport,
    /// The start model, whose structure the calibrated model keeps.
    pub start: PyModel,
}

#[pymethods]
impl PyCalibrationReport {
    /// The unknowns after calibration (model parameters, then bar offsets if identified):
    /// names, units, values, fixed.
    #[getter]
    fn parameters(&self, py: Python<'_>) -> Parameters {
        let rows = &self.report.parameters;
        Parameters::new(
            py,
            rows.iter().map(|r| r.name.clone()).collect(),
            rows.iter().map(|r| r.unit.clone()).collect(),
            rows.iter().map(|r| r.after).collect(),
            rows.iter().map(|r| r.fixed).collect(),
        )
    }

    /// The start values of the unknowns (in `parameters.units`).
    #[getter]
    fn initial_values<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let v: Vec<f64> = self.report.parameters.iter().map(|r| r.before).collect();
        Array1::from(v).into_pyarray(py)
    }

    /// Standard deviation of each unknown (its unit); NaN where held fixed or undetermined.
    #[getter]
    fn sigmas<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let v: Vec<f64> = self
            .report
            .parameters
            .iter()
            .map(|r| r.std_dev.unwrap_or(f64::NAN))
            .collect();
        Array1::from(v).into_pyarray(py)
    }

    /// Covariance of the free unknowns (units squared), in the order of `covariance_names`;
    /// None when the report has no uncertainty figures (see `to_dict()["uncertainty_error"]`).
    #[getter]
    fn covariance<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
        let Some(u) = &self.report.uncertainty else {
            return Ok(None);
        };
        let c = &u.covariance;
        // nalgebra stores columns; the matrix is symmetric, but read it row by row anyway.
        let flat: Vec<f64> = (0..c.nrows())
            .flat_map(|r| (0..c.ncols()).map(move |k| c[(r, k)]))
            .collect();
        let a = Array2::from_shape_vec((c.nrows(), c.ncols()), flat).map_err(kincal_err)?;
        Ok(Some(a.into_pyarray(py)))
    }

    /// Names of the free unknowns, the rows and columns of `covariance`.
    #[getter]
    fn covariance_names(&self) -> Vec<String> {
        let rows = &self.report.parameters;
        match &self.report.uncertainty {
            Some(u) => u
                .free
                .free_indices()
                .iter()
                .map(|&i| rows[i].name.clone())
                .collect(),
            None => Vec::new(),
        }
    }

    /// Whether the result can be used: converged, finite, residuals near the stated sigmas.
    #[getter]
    fn usable(&self) -> bool {
        self.report.summary.usable
    }

    /// Why (or why not) the result is usable.
    #[getter]
    fn verdict(&self) -> String {
        self.report.summary.usable_reason.clone()
    }

    /// Why the solver stopped (`"FunctionTolerance"`, `"MaxIterations"`, ...).
    #[getter]
    fn termination(&self) -> String {
        format!("{:?}", self.report.summary.termination)
    }

    /// Accepted Levenberg-Marquardt steps.
    #[getter]
    fn iterations(&self) -> usize {
        self.report.summary.iterations
    }

    /// Every trial step: `[{"iteration", "cost", "lambda", "step_norm_scaled", "accepted",
    /// "gradient_max_norm"}]`.
    #[getter]
    fn trace<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.report.summary.trace)
    }

    /// Names of the unknowns held at their start value.
    #[getter]
    fn held_fixed(&self) -> Vec<String> {
        self.report.held_fixed.clone()
    }

    /// Residual statistics per kind after calibration (mm, deg): `[{"kind", "unit", "count",
    /// "mean", "rms", "max_abs", "p50_abs", "p90_abs", "p99_abs"}]`.
    #[getter]
    fn residuals<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.report.summary.residuals)
    }

    /// The same statistics at the start values.
    #[getter]
    fn residuals_before<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.report.residuals_before)
    }

    /// Readings beyond `outlier_threshold_sigma`, largest first: `[{"reading", "pose_id",
    /// "size_sigma", "size_mm"}]` (reading: 0-based row of the readings).
    #[getter]
    fn outliers<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.report.outliers)
    }

    /// The start model with the calibrated parameter values.
    fn calibrated_model(&self) -> PyResult<PyModel> {
        let model = self
            .report
            .calibrated_model(&self.start.model)
            .map_err(kincal_err)?;
        Ok(PyModel {
            model,
            link_names: self.start.link_names.clone(),
        })
    }

    /// The whole report as a dict: the document `kincal calibrate --json` prints (schema
    /// `kincal.calibration/1`).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &Versioned::new("calibration", &self.report))
    }

    /// The whole report as JSON text.
    fn to_json(&self) -> PyResult<String> {
        to_json(&Versioned::new("calibration", &self.report))
    }

    fn __repr__(&self) -> String {
        format!(
            "<kincal.CalibrationReport {:?}: {} readings, {} iterations, usable: {}>",
            self.report.model_name,
            self.report.n_readings,
            self.report.summary.iterations,
            self.report.summary.usable
        )
    }
}

/// What the data identify: the rank, what to hold fixed and what the held unknowns cannot be
/// told apart from (the library's `Identifiability`).
#[pyclass(name = "Identifiability", module = "kincal", frozen)]
pub struct PyIdentifiability {
    pub result: Identifiability,
}

#[pymethods]
impl PyIdentifiability {
    /// Numerical rank: the number of identified unknowns.
    #[getter]
    fn rank(&self) -> usize {
        self.result.rank
    }

    /// The most end-point data can identify (5 revolute + 3 prismatic + 6).
    #[getter]
    fn max_identifiable(&self) -> usize {
        self.result.max_identifiable
    }

    /// Singular values of the column-scaled Jacobian, descending.
    #[getter]
    fn singular_values<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from(self.result.singular_values.clone()).into_pyarray(py)
    }

    /// Names of the unknowns to keep free.
    #[getter]
    fn free(&self) -> Vec<String> {
        self.result.free.iter().map(|p| p.name.clone()).collect()
    }

    /// Names of the unknowns to hold fixed.
    #[getter]
    fn fixed(&self) -> Vec<String> {
        self.result.fixed.iter().map(|p| p.name.clone()).collect()
    }

    /// Plain-language diagnoses.
    #[getter]
    fn notes(&self) -> Vec<String> {
        self.result.notes.clone()
    }

    /// The whole analysis as a dict (the `analysis` of `kincal identifiability --json`).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.result)
    }

    fn to_json(&self) -> PyResult<String> {
        to_json(&self.result)
    }

    fn __repr__(&self) -> String {
        format!(
            "<kincal.Identifiability: rank {} of {} unknowns>",
            self.result.rank, self.result.n_params
        )
    }
}
