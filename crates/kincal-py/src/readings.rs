//! `kincal.Readings`: a data set, from kincal's measurement CSV or from numpy arrays.

use std::path::PathBuf;

use kincal::io::{self, CsvOptions};
use kincal::{Dataset, Observation, Reading};
use nalgebra::Vector3;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;

use crate::arrays::{Rows, ids};
use crate::fixture::PyFixture;
use crate::model::PyModel;
use crate::{KincalError, io_err, kincal_err};

/// Readings: per row the controller's joint readings and what the instrument saw (a ball-bar
/// length, a sphere position or an end-point pose).
#[pyclass(module = "kincal", frozen)]
pub struct Readings {
    pub data: Dataset,
    /// The CSV reader's warnings (file, line, column: message).
    pub warnings: Vec<String>,
}

/// 1-based ids as 0-based indices, naming the first that is below 1.
fn zero_based(values: Vec<i64>, name: &str) -> PyResult<Vec<usize>> {
    values
        .into_iter()
        .enumerate()
        .map(|(i, v)| {
            usize::try_from(v)
                .ok()
                .filter(|&v| v >= 1)
                .map(|v| v - 1)
                .ok_or_else(|| {
                    KincalError::new_err(format!(
                        "{name}[{i}] = {v}: {name} ids are numbered from 1, as in the CSV files"
                    ))
                })
        })
        .collect()
}

impl Readings {
    fn ids<'py>(
        &self,
        py: Python<'py>,
        id: impl Fn(&Observation) -> Option<usize>,
    ) -> Bound<'py, PyArray1<i64>> {
        let v: Vec<i64> = self
            .data
            .readings()
            .iter()
            .map(|r| id(&r.observation).map_or(0, |i| i as i64 + 1))
            .collect();
        Array1::from(v).into_pyarray(py)
    }
}

#[pymethods]
impl Readings {
    /// Reads a measurement CSV (docs/formats.md) for `model` and `fixture`. `check_units`
    /// rejects data that look like metres or radians.
    #[staticmethod]
    #[pyo3(signature = (path, model, fixture, *, check_units = true))]
    fn from_csv(
        path: PathBuf,
        model: &PyModel,
        fixture: &PyFixture,
        check_units: bool,
    ) -> PyResult<Readings> {
        let options = CsvOptions {
            check_units,
            ..CsvOptions::default()
        };
        let loaded = io::load_dataset(&path, &model.model, &fixture.file.fixture, &options)
            .map_err(io_err)?;
        Ok(Readings {
            data: loaded.value,
            warnings: loaded.warnings.iter().map(|w| w.to_string()).collect(),
        })
    }

    /// Readings from numpy arrays, one row per reading. `joints` is `(n, joints)`: deg for
    /// revolute joints (radians with `units="rad"`), mm for prismatic ones. Give exactly one of
    /// `lengths_mm` `(n,)` (ball-bar lengths, with `chuck`, `sphere` and `bar`), `positions_mm`
    /// `(n, 3)` (world positions of sphere `sphere`) or `poses` `(n, 6)` (world position mm and
    /// rotation vector deg of the end-point frame). Ids are numbered from 1 as in the CSV files,
    /// one for all readings or an `(n,)` array each; `bar` defaults to 1, `sphere` to 1 for
    /// positions; `pose_id` (default 0, 1, 2, ...) groups readings taken at one robot pose.
    #[staticmethod]
    #[pyo3(signature = (model, joints, *, lengths_mm = None, positions_mm = None, poses = None,
        chuck = None, sphere = None, bar = None, pose_id = None, units = "deg"))]
    fn from_arrays(
        model: &PyModel,
        joints: &Bound<'_, PyAny>,
        lengths_mm: Option<&Bound<'_, PyAny>>,
        positions_mm: Option<&Bound<'_, PyAny>>,
        poses: Option<&Bound<'_, PyAny>>,
        chuck: Option<&Bound<'_, PyAny>>,
        sphere: Option<&Bound<'_, PyAny>>,
        bar: Option<&Bound<'_, PyAny>>,
        pose_id: Option<&Bound<'_, PyAny>>,
        units: &str,
    ) -> PyResult<Readings> {
        let q_rows = model.joints_array(joints, "joints")?;
        let n = q_rows.n;
        let q = model.joint_readings(&q_rows, units)?;
        let given = [lengths_mm, positions_mm, poses];
        if given.iter().filter(|g| g.is_some()).count() != 1 {
            return Err(KincalError::new_err(
                "give exactly one of lengths_mm, positions_mm or poses",
            ));
        }
        let (obj, name, cols, what) = if let Some(o) = lengths_mm {
            (o, "lengths_mm", None, "ball-bar lengths, mm")
        } else if let Some(o) = positions_mm {
            (
                o,
                "positions_mm",
                Some(3),
                "world x, y, z of the sphere, mm",
            )
        } else {
            let o = poses.expect("one is given");
            (
                o,
                "poses",
                Some(6),
                "x, y, z mm then rotation vector rx, ry, rz deg",
            )
        };
        let values = Rows::new(obj, name, cols, what)?;
        if values.n != n {
            return Err(KincalError::new_err(format!(
                "{name}: {} rows for {n} rows of joints",
                values.n
            )));
        }
        let id = |obj, id_name: &str, default: Option<i64>| -> PyResult<Option<Vec<usize>>> {
            let v = ids(obj, id_name, n)?.or_else(|| default.map(|d| vec![d; n]));
            v.map(|v| zero_based(v, id_name)).transpose()
        };
        let need = |v: Option<Vec<usize>>, id_name: &str| {
            v.ok_or_else(|| KincalError::new_err(format!("{name} needs {id_name} ids")))
        };
        let pose_ids: Vec<u64> = match ids(pose_id, "pose_id", n)? {
            Some(v) => v
                .into_iter()
                .enumerate()
                .map(|(i, p)| {
                    u64::try_from(p).map_err(|_| {
                        KincalError::new_err(format!("pose_id[{i}] = {p}: must not be negative"))
                    })
                })
                .collect::<PyResult<_>>()?,
            None => (0..n as u64).collect(),
        };
        let v = values.values();
        let c = values.cols;
        let observation: Box<dyn Fn(usize) -> Observation> = match name {
            "lengths_mm" => {
                let chuck = need(id(chuck, "chuck", None)?, "chuck")?;
                let sphere = need(id(sphere, "sphere", None)?, "sphere")?;
                let bar = need(id(bar, "bar", Some(1))?, "bar")?;
                Box::new(move |i| Observation::BallBar {
                    chuck: chuck[i],
                    sphere: sphere[i],
                    bar: bar[i],
                    length_mm: v[i],
                })
            }
            "positions_mm" => {
                let sphere = need(id(sphere, "sphere", Some(1))?, "sphere")?;
                let v = &v;
                Box::new(move |i| Observation::Position {
                    sphere: sphere[i],
                    position_mm: Vector3::new(v[c * i], v[c * i + 1], v[c * i + 2]),
                })
            }
            _ => {
                let v = &v;
                Box::new(move |i| Observation::Pose {
                    position_mm: Vector3::new(v[c * i], v[c * i + 1], v[c * i + 2]),
                    rotation_vector_deg: Vector3::new(v[c * i + 3], v[c * i + 4], v[c * i + 5]),
                })
            }
        };
        let nj = model.model.n_readings();
        let mut data = Dataset::new(nj);
        for i in 0..n {
            let reading = Reading {
                pose_id: pose_ids[i],
                observation: observation(i),
            };
            data.push(&q[i * nj..(i + 1) * nj], reading);
        }
        Ok(Readings {
            data,
            warnings: Vec::new(),
        })
    }

    fn __len__(&self) -> usize {
        self.data.len()
    }

    #[getter]
    fn n_joints(&self) -> usize {
        self.data.n_joints()
    }

    /// `(n, joints)` array of the joint readings (deg, mm).
    #[getter]
    fn joints<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (n, nj) = (self.data.len(), self.data.n_joints());
        let flat: Vec<f64> = (0..n).flat_map(|i| self.data.q(i).to_vec()).collect();
        Ok(Array2::from_shape_vec((n, nj), flat)
            .map_err(kincal_err)?
            .into_pyarray(py))
    }

    /// `(n,)` ball-bar lengths (mm); NaN for readings of another kind.
    #[getter]
    fn lengths_mm<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let v: Vec<f64> = self
            .data
            .readings()
            .iter()
            .map(|r| match r.observation {
                Observation::BallBar { length_mm, .. } => length_mm,
                _ => f64::NAN,
            })
            .collect();
        Array1::from(v).into_pyarray(py)
    }

    /// `(n,)` chuck ids (from 1); 0 for readings that have none.
    #[getter]
    fn chuck<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.ids(py, |o| match *o {
            Observation::BallBar { chuck, .. } => Some(chuck),
            _ => None,
        })
    }

    /// `(n,)` sphere ids (from 1); 0 for readings that have none (poses).
    #[getter]
    fn sphere<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.ids(py, |o| match *o {
            Observation::BallBar { sphere, .. } | Observation::Position { sphere, .. } => {
                Some(sphere)
            }
            _ => None,
        })
    }

    /// `(n,)` bar ids (from 1); 0 for readings that have none.
    #[getter]
    fn bar<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.ids(py, |o| match *o {
            Observation::BallBar { bar, .. } => Some(bar),
            _ => None,
        })
    }

    /// `(n,)` pose ids.
    #[getter]
    fn pose_id<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        let v: Vec<u64> = self.data.readings().iter().map(|r| r.pose_id).collect();
        Array1::from(v).into_pyarray(py)
    }

    /// The kind of each reading: `"ballbar"`, `"position"`, `"pose"`, `"socket"`, `"distance"`
    /// or `"prior"`.
    #[getter]
    fn kinds(&self) -> Vec<&'static str> {
        self.data
            .readings()
            .iter()
            .map(|r| match r.observation {
                Observation::BallBar { .. } => "ballbar",
                Observation::Position { .. } => "position",
                Observation::Pose { .. } => "pose",
                Observation::Socket { .. } => "socket",
                Observation::Distance { .. } => "distance",
                Observation::Prior { .. } => "prior",
            })
            .collect()
    }

    /// The CSV reader's warnings (`file:line: column ...: message`); empty for arrays.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.warnings.clone()
    }

    /// The readings as kincal measurement CSV text (floats read back bit for bit).
    fn to_csv(&self, model: &PyModel, fixture: &PyFixture) -> PyResult<String> {
        io::write_dataset(&self.data, &model.model, &fixture.file.fixture).map_err(io_err)
    }

    fn __repr__(&self) -> String {
        format!("<kincal.Readings: {} readings>", self.data.len())
    }
}
