//! The paper, reproduced end to end on a simulated cell: plan the shells, simulate a "true" PUMA
//! 560 with noise, calibrate from design values, and compute every figure paper.md reports.
//! `kincal demo` prints and plots the [`Reproduction`] this returns.

use serde::Serialize;

/// One row of Table II: a parameter's design, true (simulated), optimized value and its
/// standard deviation, in the parameter's unit.
#[derive(Clone, Debug, Serialize)]
pub struct ParameterRow {
    pub name: String,
    pub unit: String,
    pub design: f64,
    /// The simulated robot's value (the truth the calibration did not see).
    pub truth: f64,
    pub optimized: f64,
    /// Standard deviation of the optimized value (None for held-fixed parameters).
    pub std_dev: Option<f64>,
    pub held_fixed: bool,
}

/// Everything the demo computes. Serialised as `summary.json`; the keys the paper's figures map to
/// are documented field by field. Nothing here depends on the clock, so the same seed gives the
/// same bytes.
#[derive(Clone, Debug, Serialize)]
pub struct Reproduction {
    /// Seed of every random choice (truth, noise).
    pub seed: u64,
    /// Table I: identified-parameter counts, rows = chucks 1..3, columns = spheres 1..3.
    pub table1: [[usize; 3]; 3],
    /// Position-only data of one off-axis sphere (paper: 33).
    pub position_only_identified: usize,
    /// Position-only data of a point on joint 6's axis (paper: 32).
    pub position_only_on_axis_identified: usize,
    /// Parameters in the model (54 for the PUMA 560).
    pub n_parameters: usize,
    /// Parameters identified by the 9-pairing data (numerical rank; paper: 36).
    pub identified: usize,
    /// Table II rows.
    pub parameters: Vec<ParameterRow>,
    /// Accepted LM iterations from design values to convergence (paper: within 10).
    pub iterations: usize,
    pub trace: Vec<IterationRecord>,
    /// Data points per shell set (paper: about 800 each).
    pub fit_readings: usize,
    pub crossval_readings: usize,
    /// RMS residual (mm) on the 460 mm shells the model was fitted to (paper: 0.084).
    pub fit_rms_mm: f64,
    /// Mean residual (mm) on the fitted shells (paper: 0.0).
    pub fit_mean_mm: f64,
    /// RMS residual (mm) on the 610 mm shells, predicted with the 460 mm parameters (paper: 0.110).
    pub crossval_rms_mm: f64,
    /// Stewart-platform factor: RMS position error per unit RMS leg error (paper: about 4).
    pub cartesian_factor: f64,
    /// `cartesian_factor * fit_rms_mm` (paper: 0.34 mm).
    pub cartesian_error_from_factor_mm: f64,
    /// RMS end-point position error (mm) on held-out poses with the design model.
    pub position_error_before_mm: f64,
    /// RMS end-point position error (mm) on held-out poses with the calibrated model.
    pub position_error_after_mm: f64,
    /// The same after calibration, predicted from the parameter covariance (mm).
    pub position_error_predicted_mm: f64,
    /// Noise settings of the simulation, in words.
    pub noise: String,
}

impl Reproduction {
    /// How many times smaller the held-out position error is after calibration than before.
    pub fn position_error_improvement(&self) -> f64 {
        self.position_error_before_mm / self.position_error_after_mm.max(1e-12)
    }

    /// The true held-out position error after calibration over the covariance's prediction.
    pub fn position_error_true_over_predicted(&self) -> f64 {
        self.position_error_after_mm / self.position_error_predicted_mm.max(1e-12)
    }

    /// The backlash part of [`Reproduction::noise`] ("backlash 0.004 deg").
    pub fn backlash_words(&self) -> &str {
        self.noise
            .split(", ")
            .find(|p| p.starts_with("backlash"))
            .unwrap_or("backlash 0 deg")
    }
}

use nalgebra::Vector3;

use crate::cell::plan::{self, PlanOptions, PlanReport};
use crate::cell::simulate::{self, NoiseModel, ToleranceModel};
use crate::cell::stewart;
use crate::measure::fixture::Fixture;
use crate::measure::measurement::{Dataset, Observation, Reading};
use crate::measure::problem::Problem;
use crate::measure::residual::NoiseSigmas;
use crate::model::Model;
use crate::samples;
use crate::solve::calibration::{
    CalibrationReport, WorkflowError, WorkflowOptions, calibrate_with_report,
};
use crate::solve::endpoint_prediction::{PredictedAccuracy, PredictionSites};
use crate::solve::identifiability::{self, IdentifiabilityOptions};
use crate::solve::lm::{CalibrationOptions, CalibrationSummary, IterationRecord};
use crate::solve::uncertainty;
use crate::solve::validate;

/// How to run the reproduction. [`ReproductionOptions::paper`] is the paper's scale.
#[derive(Clone, Debug)]
pub struct ReproductionOptions {
    /// Seed of the true robot and of the noise.
    pub seed: u64,
    /// The 460 mm shells (bar 0) and the 610 mm shells (bar 1, with the extension rod).
    pub plan_fit: PlanOptions,
    pub plan_crossval: PlanOptions,
    /// Manufacturing tolerances of the simulated robot.
    pub tolerances: ToleranceModel,
    /// Noise of the simulated cell.
    pub noise: NoiseModel,
    /// The ball-bar sigma (mm) the calibration weighs readings by; it scales the uncertainty
    /// figures and the usable verdict, not the estimate.
    pub ballbar_sigma_mm: f64,
    pub solver: CalibrationOptions,
}

impl ReproductionOptions {
    /// The paper's experiment: 9 pairings, about 800 data poses per shell set.
    pub fn paper(seed: u64) -> ReproductionOptions {
        let plan_fit = PlanOptions {
            bar: 0,
            ..PlanOptions::default()
        };
        let plan_crossval = PlanOptions {
            bar: 1,
            latitudes_deg: plan::linspace(12.0, 72.0, 8),
            longitudes_deg: plan::linspace(120.0, 240.0, 16),
            ..PlanOptions::default()
        };
        ReproductionOptions {
            seed,
            plan_fit,
            plan_crossval,
            tolerances: paper_tolerances(),
            noise: paper_noise(),
            ballbar_sigma_mm: 0.084,
            solver: CalibrationOptions::default(),
        }
    }

    /// A smaller grid (about half the points) for tests and quick looks.
    pub fn quick(seed: u64) -> ReproductionOptions {
        let mut o = ReproductionOptions::paper(seed);
        o.plan_fit.latitudes_deg = plan::linspace(15.0, 70.0, 5);
        o.plan_fit.longitudes_deg = plan::linspace(125.0, 235.0, 9);
        o.plan_crossval.latitudes_deg = plan::linspace(15.0, 70.0, 5);
        o.plan_crossval.longitudes_deg = plan::linspace(125.0, 235.0, 9);
        o
    }
}

/// Noise chosen so that the fit residual comes out near the paper's 0.084 mm (paper-notes.md:
/// "choose noise that gives about 0.084 mm at 460 mm and show that the rest follows"). The paper
/// puts its residuals down to "random errors such as repeatability and gear backlash"; here they
/// are direction-dependent backlash of 0.004 deg per joint, a coarse encoder (50 counts/deg, so
/// the logged reading is off by up to 0.01 deg), 0.05 mm of bar noise, and 0.02 deg of servo
/// repeatability (which the encoders see, so it only moves the data).
pub fn paper_noise() -> NoiseModel {
    NoiseModel {
        lvdt_mm: 0.05,
        repeatability_deg: 0.02,
        backlash_deg: 0.004,
        counts_per_deg: 50.0,
        compliance_deg_per_nmm: None,
    }
}

/// Manufacturing errors of the simulated robot (standard deviations): 1 mm on link lengths,
/// 0.15 deg on link angles and encoder offsets, 5e-4 on encoder scales. Paper.md's Table II shows
/// optimized values several mm and degrees from design, so these are if anything mild.
pub fn paper_tolerances() -> ToleranceModel {
    ToleranceModel {
        length_mm: 1.0,
        angle_deg: 0.15,
        encoder_offset: 0.15,
        scale: 5e-4,
    }
}

/// Where the reproduction is, for progress displays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    Planning,
    Simulating,
    Identifiability,
    Calibrating,
    Uncertainty,
    Validating,
}

/// The bulky results the report's figures and files are made from.
#[derive(Clone, Debug)]
pub struct ReproductionData {
    pub nominal: Model,
    pub truth: Model,
    pub calibrated: Model,
    pub fixture: Fixture,
    pub fit_data: Dataset,
    pub crossval_data: Dataset,
    pub plan_fit_report: PlanReport,
    pub plan_crossval_report: PlanReport,
    /// Residual (mm, measured - computed) of every fitted reading after calibration.
    pub fit_residuals_mm: Vec<f64>,
    /// Longitude (deg) of every fitted reading on its shell.
    pub fit_longitude_deg: Vec<f64>,
    /// Residual (mm) of every cross-validation reading with the calibrated model.
    pub crossval_residuals_mm: Vec<f64>,
    /// Held-out end-point position errors (mm) before and after calibration.
    pub held_out_before_mm: Vec<f64>,
    pub held_out_after_mm: Vec<f64>,
    pub solver_summary: CalibrationSummary,
    pub identifiability: identifiability::Identifiability,
    pub stewart: stewart::StewartAnalysis,
}

/// Why the reproduction stopped.
#[derive(Debug, thiserror::Error)]
pub enum PaperError {
    #[error("planning: {0}")]
    Plan(#[from] plan::PlanError),
    #[error("simulation: {0}")]
    Simulate(#[from] simulate::SimulateError),
    #[error("identifiability: {0}")]
    Identifiability(#[from] identifiability::IdentifiabilityError),
    #[error("calibration: {0}")]
    Calibration(#[from] WorkflowError),
    #[error("uncertainty: {0}")]
    Uncertainty(String),
    #[error("uncertainty: {0}")]
    Propagation(#[from] uncertainty::UncertaintyError),
    #[error("validation: {0}")]
    Validate(#[from] validate::ValidateError),
    #[error("Stewart-platform analysis: {0}")]
    Stewart(#[from] stewart::StewartError),
    #[error("{0}")]
    Model(#[from] crate::model::ModelError),
}

/// Position readings of `point` at every configuration of `data` (values from `model`; only
/// the rank is used, and it does not depend on them).
fn position_only(model: &Model, fixture: &Fixture, data: &Dataset) -> Dataset {
    let chain = crate::model::kinematics::Chain::new(model);
    let mut ws = crate::model::kinematics::Workspace::new(&chain);
    let mut out = Dataset::new(model.n_joints());
    for i in 0..data.len() {
        let q = data.q(i);
        let p =
            crate::model::kinematics::point_world_mm(&chain, &mut ws, q, &fixture.spheres_mm[0]);
        out.push(
            q,
            Reading {
                pose_id: data.reading(i).pose_id,
                observation: Observation::Position {
                    sphere: 0,
                    position_mm: p,
                },
            },
        );
    }
    out
}

/// The paper's counts of identified parameters (Table I and the position-only cases).
struct IdentifiedCounts {
    table1: [[usize; 3]; 3],
    position_only: usize,
    position_only_on_axis: usize,
}

fn identified_counts(
    nominal: &Model,
    fixture: &Fixture,
    fit_data: &Dataset,
    sigmas: NoiseSigmas,
    id_opts: &IdentifiabilityOptions,
) -> Result<IdentifiedCounts, PaperError> {
    let table = identifiability::pairing_table(nominal, fixture, fit_data, id_opts)?;
    let mut table1 = [[0usize; 3]; 3];
    for (k, row) in table1.iter_mut().enumerate() {
        for (m, cell) in row.iter_mut().enumerate() {
            *cell = table.counts[k][m];
        }
    }
    let count_positions = |fixture: &Fixture| -> Result<usize, PaperError> {
        let data = position_only(nominal, fixture, fit_data);
        let problem = Problem::new(nominal, fixture, &data, sigmas);
        Ok(identifiability::count_identified(
            &problem,
            &problem.initial_params(),
            id_opts,
        )?)
    };
    let mut on_axis = fixture.clone();
    on_axis.spheres_mm = vec![Vector3::new(0.0, 0.0, fixture.spheres_mm[0].z)];
    Ok(IdentifiedCounts {
        table1,
        position_only: count_positions(fixture)?,
        position_only_on_axis: count_positions(&on_axis)?,
    })
}

/// Runs the whole paper. `progress` is told each stage as it starts.
pub fn reproduce(
    opts: &ReproductionOptions,
    progress: &mut dyn FnMut(Stage),
) -> Result<(Reproduction, ReproductionData), PaperError> {
    let nominal = samples::puma560();
    let fixture = samples::paper_fixture();
    let id_opts = IdentifiabilityOptions::default();

    progress(Stage::Planning);
    let (plan_fit, plan_fit_report) = plan::plan_shells(&nominal, &fixture, &opts.plan_fit)?;
    let (plan_cv, plan_crossval_report) =
        plan::plan_shells(&nominal, &fixture, &opts.plan_crossval)?;

    progress(Stage::Simulating);
    let truth = simulate::perturb(&nominal, &opts.tolerances, opts.seed);
    let fit_data =
        simulate::simulate(&truth, &fixture, &plan_fit, &opts.noise, opts.seed ^ 0x460)?.data;
    let crossval_data =
        simulate::simulate(&truth, &fixture, &plan_cv, &opts.noise, opts.seed ^ 0x610)?.data;

    progress(Stage::Identifiability);
    let sigmas = NoiseSigmas {
        ballbar_mm: opts.ballbar_sigma_mm,
        ..NoiseSigmas::default()
    };
    let counts = identified_counts(&nominal, &fixture, &fit_data, sigmas, &id_opts)?;

    let fit_problem = Problem::new(&nominal, &fixture, &fit_data, sigmas);
    progress(Stage::Calibrating);
    let workflow = WorkflowOptions {
        solver: opts.solver.clone(),
        identifiability: id_opts.clone(),
        ..WorkflowOptions::default()
    };
    let report = calibrate_with_report(&fit_problem, &workflow)?;
    let calibrated = report.calibrated_model(&nominal)?;
    let ident = report
        .identifiability
        .clone()
        .expect("the workflow ran the identifiability choice");

    progress(Stage::Uncertainty);
    let unc = report.uncertainty.clone().ok_or_else(|| {
        PaperError::Uncertainty(report.uncertainty_error.clone().unwrap_or_default())
    })?;
    let summary = report.summary.clone();

    progress(Stage::Validating);
    let fit_residuals_mm = residuals_mm(&fit_problem, &summary.params, opts.ballbar_sigma_mm);
    let fit_longitude_deg = longitudes_deg(&fit_data);
    let cv_problem = Problem::new(&calibrated, &fixture, &crossval_data, sigmas);
    let crossval_residuals_mm =
        residuals_mm(&cv_problem, calibrated.params(), opts.ballbar_sigma_mm);
    let fit_rms_mm = rms(&fit_residuals_mm);
    let fit_mean_mm = fit_residuals_mm.iter().sum::<f64>() / fit_residuals_mm.len().max(1) as f64;
    let crossval_rms_mm = rms(&crossval_residuals_mm);
    let models = HeldOutModels {
        nominal: &nominal,
        truth: &truth,
        calibrated: &calibrated,
    };
    let fit = (&fit_problem, summary.params.as_slice(), &unc);
    let held = plate_centre_errors(&models, &fixture, &plan_cv, fit)?;

    let st = stewart::analyze(
        &fixture.chucks_mm,
        &fixture.spheres_mm,
        fixture.bars[0].reference_length_mm,
    )?;

    let parameters = table2_rows(&report, &truth);
    let trace = summary.trace.clone();
    let reproduction = Reproduction {
        seed: opts.seed,
        table1: counts.table1,
        position_only_identified: counts.position_only,
        position_only_on_axis_identified: counts.position_only_on_axis,
        n_parameters: nominal.n_params(),
        identified: ident.rank,
        parameters,
        iterations: summary.iterations,
        trace,
        fit_readings: fit_data.len(),
        crossval_readings: crossval_data.len(),
        fit_rms_mm,
        fit_mean_mm,
        crossval_rms_mm,
        cartesian_factor: st.position_factor,
        cartesian_error_from_factor_mm: st.position_factor * fit_rms_mm,
        position_error_before_mm: held.before.rms_mm,
        position_error_after_mm: held.after.rms_mm,
        position_error_predicted_mm: held.predicted_rms_mm,
        noise: noise_words(&opts.noise),
    };
    let data = ReproductionData {
        nominal,
        truth,
        calibrated,
        fixture,
        fit_data,
        crossval_data,
        plan_fit_report,
        plan_crossval_report,
        fit_residuals_mm,
        fit_longitude_deg,
        crossval_residuals_mm,
        held_out_before_mm: held.before.distances_mm,
        held_out_after_mm: held.after.distances_mm,
        solver_summary: summary,
        identifiability: ident,
        stewart: st,
    };
    Ok((reproduction, data))
}

/// The weighted residuals of `problem` at `params`, in mm (times the ball-bar sigma).
fn residuals_mm(problem: &Problem, params: &[f64], ballbar_sigma_mm: f64) -> Vec<f64> {
    crate::solve::normal::all_residuals(problem, params)
        .iter()
        .map(|r| r * ballbar_sigma_mm)
        .collect()
}

/// Each reading's shell longitude (deg; NaN where the data set has none).
fn longitudes_deg(data: &Dataset) -> Vec<f64> {
    data.extra_f64("longitude_deg")
        .map(|v| v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
        .unwrap_or_default()
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// The three robots the held-out poses compare: design, true and calibrated.
struct HeldOutModels<'a> {
    nominal: &'a Model,
    truth: &'a Model,
    calibrated: &'a Model,
}

/// The plate centre's position error (mm) on the held-out poses, against the true robot.
struct PlateCentreErrors {
    before: validate::EndpointErrors,
    after: validate::EndpointErrors,
    /// RMS predicted from the fit's parameter covariance.
    predicted_rms_mm: f64,
}

/// Held-out poses: the cross-validation plan's data poses, which the fit never saw. The point is
/// the centre of the sphere plate (what a tool on it would be). `fit` is the fitted problem,
/// its unknowns and their uncertainty.
fn plate_centre_errors(
    models: &HeldOutModels,
    fixture: &Fixture,
    plan_cv: &plan::Plan,
    fit: (&Problem, &[f64], &uncertainty::Uncertainty),
) -> Result<PlateCentreErrors, PaperError> {
    let plate_centre = crate::cell::predict::plate_centre_mm(fixture);
    let held_q: Vec<Vec<f64>> = plan_cv
        .points
        .iter()
        .filter(|p| p.kind == plan::PointKind::Data)
        .map(|p| p.q.clone())
        .collect();
    let before =
        validate::endpoint_position_errors(models.truth, models.nominal, &plate_centre, &held_q)?;
    let after = validate::endpoint_position_errors(
        models.truth,
        models.calibrated,
        &plate_centre,
        &held_q,
    )?;
    let held_sites = PredictionSites::Configurations {
        q_list: &held_q,
        point_in_endpoint_mm: plate_centre,
    };
    let (fit_problem, fit_params, unc) = fit;
    let held_errors = unc.predicted_position_errors(fit_problem, fit_params, &held_sites)?;
    Ok(PlateCentreErrors {
        before,
        after,
        predicted_rms_mm: PredictedAccuracy::from(&held_errors).rms_mm,
    })
}

/// Table II: the robot parameters of the calibration report with the true values beside them.
fn table2_rows(report: &CalibrationReport, truth: &Model) -> Vec<ParameterRow> {
    report.parameters[..truth.n_params()]
        .iter()
        .enumerate()
        .map(|(i, row)| ParameterRow {
            name: row.name.clone(),
            unit: row.unit.clone(),
            design: row.before,
            truth: truth.params()[i],
            optimized: row.after,
            std_dev: row.std_dev,
            held_fixed: row.fixed,
        })
        .collect()
}

/// The simulation's noise settings in words.
fn noise_words(n: &NoiseModel) -> String {
    format!(
        "LVDT {} mm, joint repeatability {} deg, backlash {} deg, {} encoder counts/deg",
        n.lvdt_mm, n.repeatability_deg, n.backlash_deg, n.counts_per_deg
    )
}
