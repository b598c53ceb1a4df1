//! `kincal.Model`: a serial robot (built-in, TOML or URDF), its parameters and forward
//! kinematics.

use std::path::PathBuf;

use kincal::io::scales_toml;
use kincal::io::urdf::{self, ImportOptions};
use kincal::io::urdf_export::{self, ExportOptions};
use kincal::model::kinematics::DEG;
use kincal::{Chain, JointKind, Model, Workspace, forward_kinematics, io, samples};
use numpy::ndarray::{Array1, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray3};
use pyo3::prelude::*;

use crate::arrays::Rows;
use crate::{KincalError, io_err, kincal_err, to_py};

/// A serial robot: joints, limits and the value of every kinematic parameter (mm, deg, scales).
#[pyclass(name = "Model", module = "kincal", frozen)]
#[derive(Clone)]
pub struct PyModel {
    pub model: Model,
    /// URDF link names, when imported from a URDF, so that `to_urdf` gives them back.
    pub link_names: Option<Vec<String>>,
}

impl PyModel {
    pub fn new(model: Model) -> PyModel {
        PyModel {
            model,
            link_names: None,
        }
    }

    /// Joint readings of an `(n, joints)` array in the controller's units (deg, mm), converting
    /// revolute columns from radians when `units == "rad"`.
    pub fn joint_readings(&self, rows: &Rows<'_>, units: &str) -> PyResult<Vec<f64>> {
        let kinds: Vec<JointKind> = self.model.reading_joints().map(|j| j.kind).collect();
        let mut q = rows.values().into_owned();
        match units {
            "deg" => {}
            "rad" => {
                for row in q.chunks_exact_mut(kinds.len()) {
                    for (v, kind) in row.iter_mut().zip(&kinds) {
                        if *kind == JointKind::Revolute {
                            *v /= DEG;
                        }
                    }
                }
            }
            other => {
                return Err(KincalError::new_err(format!(
                    "units = {other:?}: want \"deg\" or \"rad\" (prismatic joints are always mm)"
                )));
            }
        }
        Ok(q)
    }

    /// A checked `(n, joints)` array of joint readings.
    pub fn joints_array<'py>(&self, q: &Bound<'py, PyAny>, name: &str) -> PyResult<Rows<'py>> {
        let what = format!(
            "joint readings of {}'s {} actuated joints: deg for revolute, mm for prismatic",
            self.model.name(),
            self.model.n_readings()
        );
        Rows::new(q, name, Some(self.model.n_readings()), &what)
    }
}

/// The unknowns of a model (or a calibration): names, units, values and whether held fixed.
#[pyclass(module = "kincal", frozen, get_all)]
pub struct Parameters {
    /// `L3.x`, `L2.beta`, `J2.offset`, `J6.scale`, `bar460.offset`, ...
    pub names: Vec<String>,
    /// `"mm"`, `"deg"` or `"-"` (scales).
    pub units: Vec<String>,
    /// float64 array, in `units`.
    pub values: Py<PyArray1<f64>>,
    /// bool array: held fixed.
    pub fixed: Py<PyArray1<bool>>,
}

impl Parameters {
    pub fn new(
        py: Python<'_>,
        names: Vec<String>,
        units: Vec<String>,
        values: Vec<f64>,
        fixed: Vec<bool>,
    ) -> Parameters {
        Parameters {
            names,
            units,
            values: Array1::from(values).into_pyarray(py).unbind(),
            fixed: Array1::from(fixed).into_pyarray(py).unbind(),
        }
    }
}

#[pymethods]
impl Parameters {
    fn __len__(&self) -> usize {
        self.names.len()
    }

    /// The value of the parameter named `name`.
    fn __getitem__(&self, py: Python<'_>, name: &str) -> PyResult<f64> {
        let i = self.names.iter().position(|n| n == name).ok_or_else(|| {
            pyo3::exceptions::PyKeyError::new_err(format!(
                "{name:?}: no such parameter (names look like L3.x, L2.beta, J2.offset, J6.scale)"
            ))
        })?;
        self.values.bind(py).get_item(i)?.extract()
    }

    /// `{name: {"unit": ..., "value": ..., "fixed": ...}}`.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let values: Vec<f64> = self.values.bind(py).extract()?;
        let fixed: Vec<bool> = self.fixed.bind(py).extract()?;
        let mut map = serde_json::Map::new();
        for (i, name) in self.names.iter().enumerate() {
            map.insert(
                name.clone(),
                serde_json::json!({"unit": self.units[i], "value": values[i], "fixed": fixed[i]}),
            );
        }
        to_py(py, &map)
    }

    fn __repr__(&self) -> String {
        format!("<kincal.Parameters: {} unknowns>", self.names.len())
    }
}

#[pymethods]
impl PyModel {
    /// A built-in model by name (`"puma560"`).
    #[staticmethod]
    fn builtin(name: &str) -> PyResult<PyModel> {
        samples::model(name).map(PyModel::new).ok_or_else(|| {
            KincalError::new_err(format!(
                "{name:?}: not a built-in model ({})",
                samples::MODEL_NAMES.join(", ")
            ))
        })
    }

    /// Reads a kincal model TOML file.
    #[staticmethod]
    fn from_toml(path: PathBuf) -> PyResult<PyModel> {
        io::load_model(&path).map(PyModel::new).map_err(io_err)
    }

    /// Parses kincal model TOML text (`name` stands for the file in messages).
    #[staticmethod]
    #[pyo3(signature = (text, name = "<string>"))]
    fn from_toml_string(text: &str, name: &str) -> PyResult<PyModel> {
        io::parse_model(text, name.as_ref())
            .map(PyModel::new)
            .map_err(io_err)
    }

    /// Imports the serial chain of a URDF from `base_link` (default: the root link) to `tip_link`
    /// (default: the one leaf), exactly re-parameterised. `root_in_world` places the base link
    /// in the world frame: `(x, y, z)` mm then `(alpha, beta, gamma)` deg (a fixture's
    /// `root_in_world`). Encoder scales come from the `<name>.scales.toml` beside the file, if
    /// there is one, as in the command-line tool.
    #[staticmethod]
    #[pyo3(signature = (path, *, base_link = None, tip_link = None, root_in_world = None))]
    fn from_urdf(
        path: PathBuf,
        base_link: Option<String>,
        tip_link: Option<String>,
        root_in_world: Option<[f64; 6]>,
    ) -> PyResult<PyModel> {
        let options = ImportOptions {
            base_link,
            tip_link,
            root_in_world: root_in_world.unwrap_or([0.0; 6]),
            ..ImportOptions::default()
        };
        options.validate().map_err(kincal_err)?;
        let mut import = urdf::read_urdf(&path, &options).map_err(kincal_err)?;
        let side = scales_toml::scales_path(&path);
        if side.is_file() {
            let list = scales_toml::read_scales(&side).map_err(io_err)?;
            scales_toml::apply_scales(&mut import.model, &list, &side).map_err(io_err)?;
        }
        Ok(PyModel {
            model: import.model,
            link_names: Some(import.link_names),
        })
    }

    /// The model as kincal TOML text (lossless: every value reads back bit for bit).
    fn to_toml(&self) -> String {
        io::model_to_toml(&self.model)
    }

    /// The model as URDF text (joint origins and axes; encoder scales are not URDF, see
    /// `scales_toml`). A model imported from a URDF keeps its link names.
    #[pyo3(signature = (robot_name = None))]
    fn to_urdf(&self, robot_name: Option<String>) -> PyResult<String> {
        let options = ExportOptions {
            robot_name,
            link_names: self.link_names.clone(),
            ..ExportOptions::default()
        };
        options.validate(&self.model).map_err(kincal_err)?;
        urdf_export::urdf_string(&self.model, &options).map_err(kincal_err)
    }

    /// The encoder scales as the TOML side file `to_urdf` leaves out.
    fn scales_toml(&self) -> String {
        scales_toml::scales_toml_string(&self.model)
    }

    #[getter]
    fn name(&self) -> String {
        self.model.name().to_string()
    }

    #[getter]
    fn n_joints(&self) -> usize {
        self.model.n_joints()
    }

    /// Joint readings per configuration: the actuated joints (a mimic joint has none).
    #[getter]
    fn n_readings(&self) -> usize {
        self.model.n_readings()
    }

    /// `"revolute"` or `"prismatic"` for each joint.
    #[getter]
    fn joint_kinds(&self) -> Vec<&'static str> {
        self.model
            .joints()
            .iter()
            .map(|j| match j.kind {
                JointKind::Revolute => "revolute",
                JointKind::Prismatic => "prismatic",
            })
            .collect()
    }

    /// Every parameter: names, units, values, fixed.
    #[getter]
    fn parameters(&self, py: Python<'_>) -> Parameters {
        let m = &self.model;
        let n = m.n_params();
        Parameters::new(
            py,
            m.param_names(),
            (0..n).map(|i| m.param_unit(i).to_string()).collect(),
            m.params().to_vec(),
            (0..n).map(|i| m.free_set().is_fixed(i)).collect(),
        )
    }

    /// The same model with every parameter set to `values` (in `parameters.units`).
    fn with_values(&self, values: Vec<f64>) -> PyResult<PyModel> {
        let model = self.model.with_params(&values).map_err(kincal_err)?;
        Ok(PyModel {
            model,
            link_names: self.link_names.clone(),
        })
    }

    /// World-from-end-point transforms for joint readings `q`: an `(n, joints)` array gives an
    /// `(n, 4, 4)` array, one reading `(joints,)` a `(4, 4)` array; translations in mm. Joint
    /// readings in deg (revolute) and mm (prismatic), or radians with `units="rad"`.
    #[pyo3(signature = (q, *, units = "deg"))]
    fn forward_kinematics<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        units: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let one = numpy::PyArrayLikeDyn::<f64, numpy::AllowTypeChange>::extract(q.as_borrowed())
            .is_ok_and(|a| a.as_array().ndim() == 1);
        let q = if one {
            q.call_method1("reshape", ((1, -1),))?
        } else {
            q.clone()
        };
        let rows = self.joints_array(&q, "q")?;
        let values = self.joint_readings(&rows, units)?;
        let nj = self.model.n_readings();
        let n = rows.n;
        let model = &self.model;
        let out = py.detach(|| {
            let chain = Chain::new(model);
            let mut ws = Workspace::new(&chain);
            let mut out = Vec::with_capacity(16 * n);
            for row in values.chunks_exact(nj.max(1)).take(n) {
                let pose = forward_kinematics(&chain, &mut ws, row);
                for r in 0..3 {
                    out.extend((0..3).map(|c| pose.rotation[(r, c)]));
                    out.push(pose.translation_mm[r]);
                }
                out.extend([0.0, 0.0, 0.0, 1.0]);
            }
            out
        });
        let array: Bound<'py, PyArray3<f64>> = Array3::from_shape_vec((n, 4, 4), out)
            .map_err(kincal_err)?
            .into_pyarray(py);
        if one {
            Ok(array.get_item(0)?)
        } else {
            Ok(array.into_any())
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "<kincal.Model {:?}: {} joints, {} parameters>",
            self.model.name(),
            self.model.n_joints(),
            self.model.n_params()
        )
    }
}
