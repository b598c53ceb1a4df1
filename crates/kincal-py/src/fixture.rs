//! `kincal.Fixture`: the measurement set-up (chucks, spheres, bars) with its noise sigmas.

use std::path::PathBuf;

use kincal::io::{self, FixtureFile};
use kincal::{NoiseSigmas, samples};
use nalgebra::Vector3;
use numpy::IntoPyArray;
use numpy::PyArray2;
use numpy::ndarray::Array2;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{KincalError, io_err};

/// Chucks (world frame, mm), spheres (end-point frame, mm), ball-bars, and the noise sigmas
/// that weight each kind of reading.
#[pyclass(name = "Fixture", module = "kincal", frozen)]
#[derive(Clone)]
pub struct PyFixture {
    pub file: FixtureFile,
}

fn points(py: Python<'_>, p: &[Vector3<f64>]) -> Py<PyArray2<f64>> {
    let flat: Vec<f64> = p.iter().flat_map(|v| [v.x, v.y, v.z]).collect();
    Array2::from_shape_vec((p.len(), 3), flat)
        .expect("three values per point")
        .into_pyarray(py)
        .unbind()
}

/// The sigma override keys, as in the fixture TOML's `[sigma]` table.
const SIGMA_KEYS: &str = "ballbar_mm, position_mm, pose_position_mm, pose_orientation_deg";

/// `sigmas` with the entries of `overrides` (a dict over [`SIGMA_KEYS`]) replaced.
pub fn override_sigmas(
    mut sigmas: NoiseSigmas,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<NoiseSigmas> {
    let Some(d) = overrides else {
        return Ok(sigmas);
    };
    for (k, v) in d.iter() {
        let key: String = k.extract()?;
        let v: f64 = v.extract()?;
        let slot = match key.as_str() {
            "ballbar_mm" => &mut sigmas.ballbar_mm,
            "position_mm" => &mut sigmas.position_mm,
            "pose_position_mm" => &mut sigmas.pose_position_mm,
            "pose_orientation_deg" => &mut sigmas.pose_orientation_deg,
            _ => {
                return Err(KincalError::new_err(format!(
                    "sigmas: unknown key {key:?}; keys: {SIGMA_KEYS}"
                )));
            }
        };
        *slot = v;
    }
    Ok(sigmas)
}

#[pymethods]
impl PyFixture {
    /// The built-in fixture of the paper (`"paper"`): 3 chucks, 3 spheres, bars bar460 and bar610.
    #[staticmethod]
    fn builtin(name: &str) -> PyResult<PyFixture> {
        if name != "paper" {
            return Err(KincalError::new_err(format!(
                "{name:?}: not a built-in fixture (paper)"
            )));
        }
        Ok(PyFixture {
            file: FixtureFile {
                fixture: samples::paper_fixture(),
                sigmas: NoiseSigmas::default(),
                root_in_world: None,
                stations: Default::default(),
            },
        })
    }

    /// Reads a fixture TOML file.
    #[staticmethod]
    fn from_toml(path: PathBuf) -> PyResult<PyFixture> {
        io::load_fixture(&path)
            .map(|file| PyFixture { file })
            .map_err(io_err)
    }

    /// Parses fixture TOML text (`name` stands for the file in messages).
    #[staticmethod]
    #[pyo3(signature = (text, name = "<string>"))]
    fn from_toml_string(text: &str, name: &str) -> PyResult<PyFixture> {
        io::parse_fixture(text, name.as_ref())
            .map(|file| PyFixture { file })
            .map_err(io_err)
    }

    /// The fixture as TOML text (lossless).
    fn to_toml(&self) -> String {
        io::fixture_to_toml(&self.file)
    }

    /// `(chucks, 3)` array: chuck centres in the world frame (mm).
    #[getter]
    fn chucks_mm(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        points(py, &self.file.fixture.chucks_mm)
    }

    /// `(spheres, 3)` array: sphere centres in the end-point frame (mm).
    #[getter]
    fn spheres_mm(&self, py: Python<'_>) -> Py<PyArray2<f64>> {
        points(py, &self.file.fixture.spheres_mm)
    }

    /// The bars: `[{"name", "reference_length_mm", "travel_mm"}]`.
    #[getter]
    fn bars<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        self.file
            .fixture
            .bars
            .iter()
            .map(|b| {
                let d = PyDict::new(py);
                d.set_item("name", &b.name)?;
                d.set_item("reference_length_mm", b.reference_length_mm)?;
                d.set_item("travel_mm", b.travel_mm)?;
                Ok(d)
            })
            .collect()
    }

    /// Noise sigma per kind of reading: `{"ballbar_mm", "position_mm", "pose_position_mm",
    /// "pose_orientation_deg"}` (mm, deg).
    #[getter]
    fn sigmas<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = &self.file.sigmas;
        let d = PyDict::new(py);
        d.set_item("ballbar_mm", s.ballbar_mm)?;
        d.set_item("position_mm", s.position_mm)?;
        d.set_item("pose_position_mm", s.pose_position_mm)?;
        d.set_item("pose_orientation_deg", s.pose_orientation_deg)?;
        Ok(d)
    }

    /// The URDF root's pose in the world `(x, y, z mm, alpha, beta, gamma deg)`, or None.
    #[getter]
    fn root_in_world(&self) -> Option<[f64; 6]> {
        self.file.root_in_world.map(|p| p.to_array())
    }

    fn __repr__(&self) -> String {
        let f = &self.file.fixture;
        format!(
            "<kincal.Fixture: {} chucks, {} spheres, {} bars>",
            f.chucks_mm.len(),
            f.spheres_mm.len(),
            f.bars.len()
        )
    }
}
