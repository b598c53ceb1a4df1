//! The library's analyses as functions: `calibrate` (the one calibration workflow),
//! `identifiability`, `plan`, `simulate` and `validate`. Solves run with the GIL released.

use kincal::cell::plan::{Pairing, Plan, PlanOptions, PlanReport, plan_shells};
use kincal::cell::simulate::{self as sim, NoiseModel, READINGS_SEED_SALT, ToleranceModel};
use kincal::io::plan_csv::write_plan_csv;
use kincal::solve::calibration::{HeldChoice, WorkflowOptions, calibrate_with_report};
use kincal::solve::diagnostics::residual_statistics;
use kincal::solve::identifiability::{self as ident, IdentifiabilityOptions};
use kincal::solve::lm::CalibrationOptions;
use kincal::solve::loss::Loss;
use kincal::solve::rank::DEFAULT_RANK_TOLERANCE;
use kincal::{Fixture, Problem};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::fixture::{PyFixture, override_sigmas};
use crate::model::PyModel;
use crate::readings::Readings;
use crate::report::{PyCalibrationReport, PyIdentifiability};
use crate::{KincalError, kincal_err, to_py};

/// The problem's pieces: the model, the fixture, the data and the weights (the fixture's
/// sigmas with `sigmas` overriding them).
fn problem<'a>(
    model: &'a PyModel,
    fixture: &'a PyFixture,
    readings: &'a Readings,
    sigmas: Option<&Bound<'_, PyDict>>,
    identify_bar_offsets: bool,
) -> PyResult<Problem<'a>> {
    let sigmas = override_sigmas(fixture.file.sigmas, sigmas)?;
    Ok(Problem {
        identify_bar_offsets,
        ..Problem::new(&model.model, &fixture.file.fixture, &readings.data, sigmas)
    })
}

fn parse_loss(loss: &str, scale: Option<f64>) -> PyResult<Loss> {
    let need = || {
        scale.ok_or_else(|| KincalError::new_err(format!("loss {loss:?} needs loss_scale (sigma)")))
    };
    let l = match loss {
        "squared" => Loss::Squared,
        "huber" => Loss::Huber { scale: need()? },
        "cauchy" => Loss::Cauchy { scale: need()? },
        _ => {
            return Err(KincalError::new_err(format!(
                "loss {loss:?}: want \"squared\", \"huber\" or \"cauchy\""
            )));
        }
    };
    l.validate().map_err(kincal_err)?;
    Ok(l)
}

/// Calibrates `model` (its values are the start) from `readings` taken with `fixture`: the
/// identifiability analysis chooses what to hold fixed (or `all_free=True` frees everything but
/// `fix` and the model's fixed list), Levenberg-Marquardt solves, and the report holds the
/// parameters with standard deviations, covariance, residuals, outliers and the verdict. The
/// same workflow and defaults as `kincal calibrate`. `loss` is "squared", "huber" or "cauchy"
/// with `loss_scale` in sigma; `sigmas` overrides the fixture's noise sigmas (mm, deg).
#[pyfunction]
#[pyo3(signature = (model, fixture, readings, *, fix = Vec::new(), free = Vec::new(),
    all_free = false, identify_bar_offsets = false, loss = "squared", loss_scale = None,
    max_iterations = None, allow_partial = false, outlier_threshold_sigma = 4.0, sigmas = None))]
pub fn calibrate(
    py: Python<'_>,
    model: &PyModel,
    fixture: &PyFixture,
    readings: &Readings,
    fix: Vec<String>,
    free: Vec<String>,
    all_free: bool,
    identify_bar_offsets: bool,
    loss: &str,
    loss_scale: Option<f64>,
    max_iterations: Option<usize>,
    allow_partial: bool,
    outlier_threshold_sigma: f64,
    sigmas: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyCalibrationReport> {
    let problem = problem(model, fixture, readings, sigmas, identify_bar_offsets)?;
    let defaults = CalibrationOptions::default();
    let options = WorkflowOptions {
        solver: CalibrationOptions {
            max_iterations: max_iterations.unwrap_or(defaults.max_iterations),
            loss: parse_loss(loss, loss_scale)?,
            require_identified: !allow_partial,
            ..defaults
        },
        choice: if all_free {
            HeldChoice::AllFree
        } else {
            HeldChoice::Identifiability
        },
        fix,
        free,
        outlier_threshold_sigma,
        ..WorkflowOptions::default()
    };
    let report = py
        .detach(|| calibrate_with_report(&problem, &options))
        .map_err(kincal_err)?;
    Ok(PyCalibrationReport {
        report,
        start: model.clone(),
    })
}

/// How many unknowns `readings` identify, which to hold fixed and what the held ones cannot be
/// told apart from, at the model's values. `rank_tolerance` is relative to the largest
/// singular value of the column-scaled Jacobian.
#[pyfunction]
#[pyo3(signature = (model, fixture, readings, *, fix = Vec::new(), free = Vec::new(),
    identify_bar_offsets = false, rank_tolerance = DEFAULT_RANK_TOLERANCE, sigmas = None))]
pub fn identifiability(
    py: Python<'_>,
    model: &PyModel,
    fixture: &PyFixture,
    readings: &Readings,
    fix: Vec<String>,
    free: Vec<String>,
    identify_bar_offsets: bool,
    rank_tolerance: f64,
    sigmas: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyIdentifiability> {
    let problem = problem(model, fixture, readings, sigmas, identify_bar_offsets)?;
    let opts = IdentifiabilityOptions {
        rank_tolerance,
        force_fixed: fix,
        force_free: free,
        ..IdentifiabilityOptions::default()
    };
    let result = py
        .detach(|| ident::analyze(&problem, &problem.initial_params(), &opts))
        .map_err(kincal_err)?;
    Ok(PyIdentifiability { result })
}

/// A bar by name, or by its number from 1.
fn bar_index(fixture: &Fixture, bar: &Bound<'_, PyAny>) -> PyResult<usize> {
    let names = || {
        fixture
            .bars
            .iter()
            .map(|b| b.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    if let Ok(name) = bar.extract::<String>() {
        return fixture.bar_index(&name).ok_or_else(|| {
            KincalError::new_err(format!("bar {name:?}: the fixture's bars are {}", names()))
        });
    }
    let k: usize = bar.extract()?;
    if k >= 1 && k <= fixture.bars.len() {
        Ok(k - 1)
    } else {
        Err(KincalError::new_err(format!(
            "bar {k}: bars are numbered from 1 to {} ({})",
            fixture.bars.len(),
            names()
        )))
    }
}

/// A planned experiment: the points the robot visits (data and via points) and the planner's
/// report.
#[pyclass(name = "Plan", module = "kincal", frozen)]
pub struct PyPlan {
    pub plan: Plan,
    pub report: PlanReport,
    pub model: PyModel,
}

#[pymethods]
impl PyPlan {
    /// Data points (a reading each).
    #[getter]
    fn n_data(&self) -> usize {
        self.plan.n_data()
    }

    /// Via points (moves only).
    #[getter]
    fn n_via(&self) -> usize {
        self.plan.n_via()
    }

    /// `(points, joints)` array of the commanded joint readings of every point, in visiting
    /// order (deg, mm).
    #[getter]
    fn joints<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let nj = self.model.model.n_readings();
        let flat: Vec<f64> = self.plan.points.iter().flat_map(|p| p.q.clone()).collect();
        Ok(Array2::from_shape_vec((self.plan.points.len(), nj), flat)
            .map_err(kincal_err)?
            .into_pyarray(py))
    }

    /// The planner's report as a dict (as `kincal plan --json`).
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.report)
    }

    /// The plan as the CSV `kincal plan` writes.
    fn to_csv(&self) -> PyResult<String> {
        let mut out = Vec::new();
        write_plan_csv(&self.plan, &self.model.model, &mut out).map_err(kincal_err)?;
        String::from_utf8(out).map_err(kincal_err)
    }

    fn __repr__(&self) -> String {
        format!(
            "<kincal.Plan: {} data points, {} via points>",
            self.plan.n_data(),
            self.plan.n_via()
        )
    }
}

/// Plans ball-bar shells off-line (IK, joint limits, singularities, via points) for bar `bar`
/// (name or number from 1): the shell radius is its reference length. `latitudes_deg` and
/// `longitudes_deg` are the grid (default 12..72 deg in 7 lines, 120..240 deg in 15 lines);
/// `pairings` lists `(chuck, sphere)` pairs numbered from 1 (default: all). `approach_deg`
/// (default 0: none) puts a via point before each reading at its joints minus that angle on
/// every revolute joint, so that each comes to every reading turning positively and a gear
/// backlash is one constant offset (as `kincal plan --approach-deg`).
#[pyfunction]
#[pyo3(signature = (model, fixture, *, bar = None, latitudes_deg = None, longitudes_deg = None,
    pairings = None, approach_deg = None))]
pub fn plan(
    py: Python<'_>,
    model: &PyModel,
    fixture: &PyFixture,
    bar: Option<&Bound<'_, PyAny>>,
    latitudes_deg: Option<Vec<f64>>,
    longitudes_deg: Option<Vec<f64>>,
    pairings: Option<Vec<(usize, usize)>>,
    approach_deg: Option<f64>,
) -> PyResult<PyPlan> {
    let fx = &fixture.file.fixture;
    let defaults = PlanOptions::default();
    let pairings = pairings
        .unwrap_or_default()
        .into_iter()
        .map(|(c, s)| match (c.checked_sub(1), s.checked_sub(1)) {
            (Some(chuck), Some(sphere)) => Ok(Pairing { chuck, sphere }),
            _ => Err(KincalError::new_err(
                "pairings: chucks and spheres are numbered from 1",
            )),
        })
        .collect::<PyResult<_>>()?;
    let opts = PlanOptions {
        bar: match bar {
            Some(b) => bar_index(fx, b)?,
            None => defaults.bar,
        },
        latitudes_deg: latitudes_deg.unwrap_or(defaults.latitudes_deg.clone()),
        longitudes_deg: longitudes_deg.unwrap_or(defaults.longitudes_deg.clone()),
        pairings,
        approach_deg: approach_deg.unwrap_or(defaults.approach_deg),
        ..defaults
    };
    let m = &model.model;
    let (plan, report) = py
        .detach(|| plan_shells(m, fx, &opts))
        .map_err(kincal_err)?;
    Ok(PyPlan {
        plan,
        report,
        model: model.clone(),
    })
}

/// A simulated experiment: the readings, the true robot they came from, and the plan points the
/// device refused (true length outside the bar's travel).
#[pyclass(module = "kincal", frozen, get_all)]
pub struct Simulation {
    pub readings: Py<Readings>,
    /// The perturbed model (the robot as built).
    pub truth: Py<PyModel>,
    /// Plan indices of refused data points.
    pub out_of_travel: Vec<usize>,
}

/// Overrides of a serde-friendly struct's numeric fields from a dict, naming the allowed keys.
fn set_fields(d: &Bound<'_, PyDict>, what: &str, slots: &mut [(&str, &mut f64)]) -> PyResult<()> {
    for (k, v) in d.iter() {
        let key: String = k.extract()?;
        let v: f64 = v.extract()?;
        match slots.iter_mut().find(|(name, _)| *name == key) {
            Some((_, slot)) => **slot = v,
            None => {
                let keys: Vec<&str> = slots.iter().map(|(n, _)| *n).collect();
                return Err(KincalError::new_err(format!(
                    "{what}: unknown key {key:?}; keys: {}",
                    keys.join(", ")
                )));
            }
        }
    }
    Ok(())
}

fn noise_model(noise: Option<&Bound<'_, PyAny>>) -> PyResult<NoiseModel> {
    let Some(obj) = noise else {
        return Ok(NoiseModel::default());
    };
    if obj.extract::<String>().is_ok_and(|s| s == "none") {
        return Ok(NoiseModel::none());
    }
    let d = obj.cast::<PyDict>()?;
    let mut n = NoiseModel::default();
    let mut compliance = n.compliance_deg_per_nmm.unwrap_or(0.0);
    set_fields(
        d,
        "noise",
        &mut [
            ("lvdt_mm", &mut n.lvdt_mm),
            ("repeatability_deg", &mut n.repeatability_deg),
            ("backlash_deg", &mut n.backlash_deg),
            ("counts_per_deg", &mut n.counts_per_deg),
            ("compliance_deg_per_nmm", &mut compliance),
        ],
    )?;
    if d.contains("compliance_deg_per_nmm")? {
        n.compliance_deg_per_nmm = Some(compliance);
    }
    n.validate()
        .map_err(|e| KincalError::new_err(format!("noise: {e}")))?;
    Ok(n)
}

fn tolerance_model(tolerance: Option<&Bound<'_, PyAny>>) -> PyResult<ToleranceModel> {
    let Some(obj) = tolerance else {
        return Ok(ToleranceModel::default());
    };
    let mut t = ToleranceModel::default();
    if obj.extract::<String>().is_ok_and(|s| s == "none") {
        t = ToleranceModel {
            length_mm: 0.0,
            angle_deg: 0.0,
            encoder_offset: 0.0,
            scale: 0.0,
        };
    } else {
        set_fields(
            obj.cast::<PyDict>()?,
            "tolerance",
            &mut [
                ("length_mm", &mut t.length_mm),
                ("angle_deg", &mut t.angle_deg),
                ("encoder_offset", &mut t.encoder_offset),
                ("scale", &mut t.scale),
            ],
        )?;
    }
    t.validate()
        .map_err(|e| KincalError::new_err(format!("tolerance: {e}")))?;
    Ok(t)
}

/// Simulates a robot with manufacturing errors (`tolerance`: a dict over length_mm, angle_deg,
/// encoder_offset, scale, or "none") running `plan`, or taking `random` readings at random
/// configurations with bar `bar`, with measurement and robot noise (`noise`: a dict over
/// lvdt_mm, repeatability_deg, backlash_deg, counts_per_deg, compliance_deg_per_nmm, or
/// "none"). `seed` draws the perturbation, `readings_seed` (default `seed` mixed with a fixed
/// salt, as in `kincal simulate --seed`) the noise and the random configurations.
#[pyfunction]
#[pyo3(signature = (model, fixture, plan = None, *, random = None, bar = None, seed = 1,
    readings_seed = None, noise = None, tolerance = None))]
pub fn simulate(
    py: Python<'_>,
    model: &PyModel,
    fixture: &PyFixture,
    plan: Option<&PyPlan>,
    random: Option<usize>,
    bar: Option<&Bound<'_, PyAny>>,
    seed: u64,
    readings_seed: Option<u64>,
    noise: Option<&Bound<'_, PyAny>>,
    tolerance: Option<&Bound<'_, PyAny>>,
) -> PyResult<Simulation> {
    let noise = noise_model(noise)?;
    let tolerance = tolerance_model(tolerance)?;
    let fx = &fixture.file.fixture;
    let bar = match bar {
        Some(b) => bar_index(fx, b)?,
        None => 0,
    };
    let truth = sim::perturb(&model.model, &tolerance, seed);
    let readings_seed = readings_seed.unwrap_or(seed ^ READINGS_SEED_SALT);
    let (data, refused) = match (plan, random) {
        (Some(p), None) => {
            let run = py
                .detach(|| sim::simulate(&truth, fx, &p.plan, &noise, readings_seed))
                .map_err(kincal_err)?;
            (run.data, run.out_of_travel)
        }
        (None, Some(n)) => {
            let data = py
                .detach(|| sim::random_ballbar_dataset(&truth, fx, bar, n, &noise, readings_seed))
                .map_err(kincal_err)?;
            (data, Vec::new())
        }
        _ => return Err(KincalError::new_err("give a plan or random=N, not both")),
    };
    Ok(Simulation {
        readings: Py::new(
            py,
            Readings {
                data,
                warnings: Vec::new(),
            },
        )?,
        truth: Py::new(py, PyModel::new(truth))?,
        out_of_travel: refused,
    })
}

/// Residual statistics of `readings` under `model` (and under `reference`, if given), per kind
/// in mm and deg: `{"model": [...], "reference": [...] or None}`.
#[pyfunction]
#[pyo3(signature = (model, fixture, readings, *, reference = None, sigmas = None))]
pub fn validate<'py>(
    py: Python<'py>,
    model: &PyModel,
    fixture: &PyFixture,
    readings: &Readings,
    reference: Option<&PyModel>,
    sigmas: Option<&Bound<'_, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let p = problem(model, fixture, readings, sigmas, false)?;
    p.check(model.model.params()).map_err(kincal_err)?;
    let out = PyDict::new(py);
    out.set_item(
        "model",
        to_py(py, &residual_statistics(&p, model.model.params()))?,
    )?;
    let before = match reference {
        Some(r) => {
            let rp = problem(r, fixture, readings, sigmas, false)?;
            rp.check(r.model.params()).map_err(kincal_err)?;
            Some(to_py(py, &residual_statistics(&rp, r.model.params()))?)
        }
        None => None,
    };
    out.set_item("reference", before)?;
    Ok(out)
}
