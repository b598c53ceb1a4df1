//! The calibration workflow in one call, as Ceres' `Solve(options, problem, &summary)`: choose
//! what to hold fixed (the identifiability analysis, or everything free), solve, and compute
//! every figure a report shows: residuals before and after, the parameter table with standard
//! deviations, correlations, undetermined directions and outliers. The CLI only renders the
//! [`CalibrationReport`]; `paper::reproduce` runs the same call.

use serde::Serialize;

use crate::measure::problem::Problem;
use crate::measure::residual::NoiseSigmas;
use crate::measure::unknowns::Unknowns;
use crate::model::{FreeSet, Model, ModelError};
use crate::solve::diagnostics::{GroupStats, Outlier, PointErrorStats, ResidualStats, Residuals};
use crate::solve::endpoint_prediction::{
    DataAccuracy, EndpointPrediction, PREDICTION_MAX_CONFIGURATIONS, PredictionSites,
};
use crate::solve::experiment::{ExperimentIssue, ExperimentLimits, experiment_limits};
use crate::solve::gauge::Gauge;
use crate::solve::identifiability::{
    self, Identifiability, IdentifiabilityError, IdentifiabilityOptions,
};
use crate::solve::lm::{self, CalibrationOptions, CalibrationSummary, SolveError, StartPass};
use crate::solve::loss::Loss;
use crate::solve::normal::{KeptRows, accumulate_with_factor};
use crate::solve::rank::DEFAULT_BLOCK_READINGS;
use crate::solve::sockets::{StationSocketFigures, socket_figures};
use crate::solve::systematic::{SystematicResiduals, systematic_residuals_from};
use crate::solve::timing::{Progress, StageClock, StageTimes, no_progress};
use crate::solve::uncertainty::{self, Uncertainty, UncertaintyOptions};

/// How the held-fixed set is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum HeldChoice {
    /// The identifiability analysis at the start values holds what the data cannot tell apart
    /// (paper.md's Table II for the PUMA), plus the model file's fixed list and `fix`.
    Identifiability,
    /// Only the model file's fixed list and `fix` are held; the solver's damping leaves the
    /// undetermined directions where they start.
    AllFree,
}

/// Everything the workflow needs besides the problem. Every field has a documented default.
#[derive(Clone, Debug, PartialEq)]
pub struct WorkflowOptions {
    /// The solver's options; its `free` is replaced by the workflow's choice.
    pub solver: CalibrationOptions,
    /// Default [`HeldChoice::Identifiability`].
    pub choice: HeldChoice,
    /// Unknowns to hold fixed besides the model file's (`L3.x`, `bar460.offset`). Default empty.
    pub fix: Vec<String>,
    /// Unknowns to keep free: they override the model file's fixed list and are forced free in
    /// the identifiability choice (an error if the data cannot tell them apart). Default empty.
    pub free: Vec<String>,
    /// The analysis' settings (rank tolerance, preferences); its forced lists are filled from
    /// `fix`, `free` and the model file. Default [`IdentifiabilityOptions::default`].
    pub identifiability: IdentifiabilityOptions,
    /// Default [`UncertaintyOptions::default`].
    pub uncertainty: UncertaintyOptions,
    /// Readings whose weighted residual exceeds this many sigma are listed. Default 4.
    pub outlier_threshold_sigma: f64,
    /// A usable result is flagged "poorly determined" (and made not usable) when the predicted
    /// end-point position uncertainty over the joints' ranges
    /// ([`CalibrationReport::predicted_workspace`], mm RMS) is above this. Default 1 mm: several
    /// times what a ball-bar or tracker calibration of a 1 m arm reaches.
    pub max_predicted_error_mm: f64,
}

impl Default for WorkflowOptions {
    fn default() -> Self {
        WorkflowOptions {
            solver: CalibrationOptions::default(),
            choice: HeldChoice::Identifiability,
            fix: Vec::new(),
            free: Vec::new(),
            identifiability: IdentifiabilityOptions::default(),
            uncertainty: UncertaintyOptions::default(),
            outlier_threshold_sigma: 4.0,
            max_predicted_error_mm: 1.0,
        }
    }
}

/// Why the workflow could not run to a result (a result that is not usable is not an error: it
/// comes back with `summary.usable == false`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorkflowError {
    #[error(
        "{field}: unknown parameter {name:?} (names look like L3.x, L2.rz (or L2.alpha), J2.offset, J6.scale, bar460.offset)"
    )]
    UnknownName { field: &'static str, name: String },
    #[error("{0} is given both to fix and to keep free")]
    FixedAndFree(String),
    #[error("option outlier_threshold_sigma = {0}: want a finite positive number")]
    OutlierThreshold(f64),
    #[error("option max_predicted_error_mm = {0}: want a finite positive number")]
    PredictedThreshold(f64),
    #[error("choosing the parameters to hold fixed (identifiability analysis): {0}")]
    Identifiability(#[from] IdentifiabilityError),
    #[error(transparent)]
    Solve(#[from] SolveError),
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// One row of the parameter table: an unknown before and after, in its unit. Link angles are
/// the model's (alpha, beta, gamma, as the model file writes them), their deviations propagated
/// from the chart coordinates the solve used ([`Uncertainty::model_std_devs`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ParameterRow {
    pub name: String,
    /// `"mm"`, `"deg"` or `"-"`.
    pub unit: String,
    /// The start value (the model's design value, or 0 for a bar offset).
    pub before: f64,
    pub after: f64,
    /// `after - before`.
    pub change: f64,
    /// Standard deviation of `after`; `None` when held fixed or not determined by the data.
    pub std_dev: Option<f64>,
    pub fixed: bool,
}

/// Everything a calibration did and found. `kincal calibrate --json` prints it as a
/// `kincal.calibration` document ([`crate::io::json`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrationReport {
    pub model_name: String,
    pub n_readings: usize,
    pub held_fixed_by: HeldChoice,
    /// Names of the unknowns held at their start value.
    pub held_fixed: Vec<String>,
    /// Present when [`HeldChoice::Identifiability`] chose the held set.
    pub identifiability: Option<Identifiability>,
    /// Residual statistics at the start values (mm / deg).
    pub residuals_before: Vec<ResidualStats>,
    pub summary: CalibrationSummary,
    pub parameters: Vec<ParameterRow>,
    pub uncertainty: Option<Uncertainty>,
    /// Why there are no uncertainty figures, when there are none.
    pub uncertainty_error: Option<String>,
    /// The correlation threshold of `uncertainty.correlations`.
    pub correlation_threshold: f64,
    pub outlier_threshold_sigma: f64,
    /// Readings beyond `outlier_threshold_sigma` of the stated sigmas, largest first.
    pub outliers: Vec<Outlier>,
    /// The stated sigmas (the weights) the outliers are counted against.
    pub stated_sigmas: NoiseSigmas,
    /// Readings beyond `outlier_threshold_sigma` of the fitted sigma (the stated sigmas times
    /// `uncertainty.residual_sigma`): those that stand out of the fit's own scatter. Equals
    /// `outliers.len()` when there are no uncertainty figures.
    pub outliers_beyond_fitted_sigma: usize,
    /// Per-point 3-D position errors (laser-tracker and pose readings) before and after.
    pub point_errors_before: Vec<PointErrorStats>,
    pub point_errors_after: Vec<PointErrorStats>,
    /// Residual statistics per pairing (chuck, sphere, bar), tracked sphere or pose, after.
    pub groups: Vec<GroupStats>,
    /// The predicted end-point accuracy over the data's configurations (none without
    /// uncertainty figures).
    pub predicted_accuracy: Option<DataAccuracy>,
    /// Whether the bar offsets are among the unknowns (they are not part of a model file).
    pub bar_offsets_identified: bool,
    /// Readings per station (name, count), when the problem has stations.
    pub station_readings: Vec<(String, usize)>,
    /// Socket figures per station (readings per socket, consistency, distance error) of the
    /// start model and of the calibrated one, when the data hold socket readings.
    pub sockets_before: Vec<StationSocketFigures>,
    pub sockets_after: Vec<StationSocketFigures>,
    /// The predicted end-point position uncertainty (mm) at the readings' configurations and
    /// points, from the covariance; `None` without covariance.
    pub predicted_at_readings: Option<EndpointPrediction>,
    /// The same over 400 configurations drawn within the joint limits (seeded): what the
    /// calibrated robot is good for across its workspace, judged against
    /// [`WorkflowOptions::max_predicted_error_mm`].
    pub predicted_workspace: Option<EndpointPrediction>,
    /// Joints whose readings barely moved (jitter, not excitation): their scales are held at
    /// their start values unless `free` names them.
    pub unexcited_joints: Vec<ExperimentIssue>,
    /// Bars and stations whose readings sit off the fit, with hints.
    pub systematic: SystematicResiduals,
    /// Wall time of the stages run here (identifiability, solve, uncertainty, report); a caller
    /// that reads and writes files adds its own.
    pub stage_times_s: StageTimes,
}

impl CalibrationReport {
    /// `model` with the calibrated parameter values.
    pub fn calibrated_model(&self, model: &Model) -> Result<Model, ModelError> {
        calibrated_model(model, &self.summary)
    }
}

fn calibrated_model(model: &Model, summary: &CalibrationSummary) -> Result<Model, ModelError> {
    model.with_params(&summary.params[..model.n_params()])
}

/// The free set the workflow starts from: the model file's fixed list, less `free`, plus `fix`.
fn requested_free_set(
    problem: &Problem,
    options: &WorkflowOptions,
    unexcited: &[ExperimentIssue],
) -> Result<(FreeSet, Vec<usize>, Vec<usize>), WorkflowError> {
    let unknowns = problem.unknowns();
    let resolve = |field, names: &[String]| {
        unknowns
            .resolve(field, names)
            .map_err(|e| WorkflowError::UnknownName {
                field: e.field,
                name: e.name,
            })
    };
    let fix = resolve("fix", &options.fix)?;
    let free = resolve("free", &options.free)?;
    if let Some(&i) = fix.iter().find(|i| free.contains(i)) {
        return Err(WorkflowError::FixedAndFree(unknowns.name(i).to_string()));
    }
    let mut set = problem.declared_free();
    for &i in &free {
        set.release(i);
    }
    for &i in &fix {
        set.fix(i);
    }
    // A joint that only jitters would have its scale fitted to noise.
    for joint in unexcited.iter().filter_map(jitter_joint) {
        let scale = unknowns.find(&format!("J{joint}.scale"));
        if let Some(i) = scale.filter(|i| !free.contains(i)) {
            set.fix(i);
        }
    }
    // The convention that fixes what the data never see holds in every choice.
    for n in crate::solve::gauge::world_gauge(problem)
        .iter()
        .flat_map(|g| &g.fixed)
    {
        if let Some(i) = unknowns.find(n) {
            set.fix(i);
        }
    }
    Ok((set, fix, free))
}

impl WorkflowOptions {
    /// Checks the workflow's own thresholds (the solver checks its options itself).
    pub fn validate(&self) -> Result<(), WorkflowError> {
        let threshold = self.outlier_threshold_sigma;
        if !(threshold.is_finite() && threshold > 0.0) {
            return Err(WorkflowError::OutlierThreshold(threshold));
        }
        let max_mm = self.max_predicted_error_mm;
        if !(max_mm.is_finite() && max_mm > 0.0) {
            return Err(WorkflowError::PredictedThreshold(max_mm));
        }
        Ok(())
    }
}

/// The readings beyond `threshold` stated sigmas, and how many lie beyond as many fitted
/// sigmas (the fit's own scatter), from one residual pass.
fn outliers_both_ways(
    residuals: &Residuals,
    threshold: f64,
    unc: Option<&Uncertainty>,
) -> (Vec<Outlier>, usize) {
    let outliers = residuals.outliers(threshold);
    let beyond_fitted = match unc {
        Some(u) if u.residual_sigma > 0.0 => residuals.outliers(threshold * u.residual_sigma).len(),
        _ => outliers.len(),
    };
    (outliers, beyond_fitted)
}

/// Runs the whole calibration of `problem` (its model's values are the start).
pub fn calibrate_with_report(
    problem: &Problem,
    options: &WorkflowOptions,
) -> Result<CalibrationReport, WorkflowError> {
    calibrate_with_progress(problem, options, &no_progress)
}

/// [`calibrate_with_report`], telling `progress` each stage and iteration as it starts.
pub fn calibrate_with_progress(
    problem: &Problem,
    options: &WorkflowOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<CalibrationReport, WorkflowError> {
    solve_workflow(problem, options, progress)?.report(progress)
}

/// The workflow up to the solution: the held-fixed choice and the solve. Its
/// [`report`](SolvedWorkflow::report) computes the figures; in between, a caller can already
/// use the calibrated values (say, write the model while the figures are computed).
pub fn solve_workflow<'a>(
    problem: &'a Problem<'a>,
    options: &'a WorkflowOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<SolvedWorkflow<'a>, WorkflowError> {
    options.validate()?;
    let mut clock = StageClock::start();
    let mut times = StageTimes::default();
    let initial = problem.initial_params();
    if options.choice == HeldChoice::Identifiability {
        progress(Progress::Identifiability);
    }
    // What the data and set-up alone allow: once, for the analysis, the solve and the report.
    let limits = experiment_limits(problem);
    let unexcited_joints = unexcited_joints(&limits);
    let (free, identifiability, mut start) =
        choose_free(problem, options, &initial, &limits, &unexcited_joints)?;
    // The start pass's residuals are those at the design values, for the figures "before".
    let before_kept = start.as_mut().and_then(|s| s.ne.kept.take());
    times.identifiability_s = clock.lap();
    let solver = CalibrationOptions {
        free: Some(free.clone()),
        ..options.solver.clone()
    };
    let summary = lm::calibrate_from(problem, &solver, start, progress)?;
    times.solve_s = clock.lap();
    Ok(SolvedWorkflow {
        problem,
        options,
        initial,
        unexcited_joints,
        free,
        identifiability,
        before_kept,
        summary,
        clock,
        times,
    })
}

/// The workflow solved, before its figures: see [`solve_workflow`].
pub struct SolvedWorkflow<'a> {
    problem: &'a Problem<'a>,
    options: &'a WorkflowOptions,
    initial: Vec<f64>,
    unexcited_joints: Vec<ExperimentIssue>,
    free: FreeSet,
    identifiability: Option<Identifiability>,
    /// The start pass's rows, for the figures "before".
    before_kept: Option<KeptRows>,
    summary: CalibrationSummary,
    clock: StageClock,
    times: StageTimes,
}

impl SolvedWorkflow<'_> {
    /// The solver's summary (its `usable` is final only in the report, which also judges the
    /// predicted accuracy).
    pub fn summary(&self) -> &CalibrationSummary {
        &self.summary
    }

    /// `model` with the calibrated parameter values, as [`CalibrationReport::calibrated_model`].
    pub fn calibrated_model(&self, model: &Model) -> Result<Model, ModelError> {
        calibrated_model(model, &self.summary)
    }

    /// Every figure of the report: residuals before and after, the covariance, the predicted
    /// accuracy (which may make the result not usable) and the parameter table.
    pub fn report(
        mut self,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<CalibrationReport, WorkflowError> {
        let (problem, options) = (self.problem, self.options);
        let threshold = options.outlier_threshold_sigma;
        let unknowns = problem.unknowns();
        progress(Progress::Report);
        let before = match self.before_kept {
            Some(k) => Residuals::from_weighted(problem, k.weighted_residuals),
            None => Residuals::at(problem, &self.initial),
        };
        let (after, bar_jacobian_sums) = match self.summary.at_solution.take() {
            Some(k) => (
                Residuals::from_weighted(problem, k.weighted_residuals),
                k.bar_jacobian_sums,
            ),
            None => (Residuals::at(problem, &self.summary.params), None),
        };
        self.times.report_s = self.clock.lap();
        // The covariance beside the residual figures that do without it.
        let ((unc, uncertainty_s), plain) = rayon::join(
            || {
                let own = StageClock::start();
                let unc =
                    uncertainty::summary_uncertainty(problem, &self.summary, &options.uncertainty);
                (unc, own.total())
            },
            || PlainFigures {
                before: before.statistics(),
                point_errors_before: before.point_errors(),
                point_errors_after: after.point_errors(),
                groups: after.groups(),
            },
        );
        // The stages add up to the total: the figures beside it count as the report's.
        let joined_s = self.clock.lap();
        self.times.uncertainty_s = uncertainty_s.min(joined_s);
        self.times.report_s += joined_s - self.times.uncertainty_s;
        let (unc, uncertainty_error) = match unc {
            Ok(u) => (Some(u), None),
            Err(e) => (None, Some(e.to_string())),
        };
        // The predictions (on the pool) beside the figures that need the covariance.
        let (
            (predicted_accuracy, predicted_at_readings, predicted_workspace),
            (outliers, systematic),
        ) = rayon::join(
            || predictions(problem, &self.summary.params, unc.as_ref()),
            || {
                (
                    outliers_both_ways(&after, threshold, unc.as_ref()),
                    systematic_residuals_from(
                        &after,
                        &self.summary.params,
                        unc.as_ref(),
                        bar_jacobian_sums.as_deref(),
                    ),
                )
            },
        );
        let (outliers, outliers_beyond_fitted_sigma) = outliers;
        let PlainFigures {
            before: residuals_before,
            point_errors_before,
            point_errors_after,
            groups,
        } = plain;
        let gauge = self.identifiability.as_ref().and_then(|i| i.gauge.as_ref());
        judge_prediction(
            &mut self.summary,
            predicted_workspace.as_ref(),
            options.max_predicted_error_mm,
            gauge,
        );
        let parameters = parameter_rows(problem, &self.summary, unc.as_ref(), &self.initial);
        let (station_readings, sockets_before, sockets_after) =
            station_figures(problem, &self.summary.params)?;
        note_unexcited_joints(&mut self.summary, &unknowns, &self.unexcited_joints);
        self.summary.at_solution = Some(KeptRows {
            weighted_residuals: after.into_weighted(),
            bar_jacobian_sums,
        });
        Ok(CalibrationReport {
            unexcited_joints: self.unexcited_joints,
            systematic,
            station_readings,
            sockets_before,
            sockets_after,
            model_name: problem.model.name().to_string(),
            n_readings: problem.data.len(),
            held_fixed_by: options.choice,
            held_fixed: unknowns.fixed_names(&self.free),
            identifiability: self.identifiability,
            residuals_before,
            summary: self.summary,
            parameters,
            uncertainty: unc,
            uncertainty_error,
            correlation_threshold: options.uncertainty.correlation_threshold,
            outlier_threshold_sigma: threshold,
            outliers,
            stated_sigmas: problem.sigmas,
            outliers_beyond_fitted_sigma,
            point_errors_before,
            point_errors_after,
            groups,
            predicted_accuracy,
            bar_offsets_identified: problem.identify_bar_offsets,
            predicted_at_readings,
            predicted_workspace,
            stage_times_s: StageTimes {
                report_s: self.times.report_s + self.clock.lap(),
                total_s: self.clock.total(),
                ..self.times
            },
        })
    }
}

/// The report's figures made from the residuals before and at the solution alone (the outliers
/// and the systematic residuals also need the covariance).
struct PlainFigures {
    before: Vec<ResidualStats>,
    point_errors_before: Vec<PointErrorStats>,
    point_errors_after: Vec<PointErrorStats>,
    groups: Vec<GroupStats>,
}

/// The predicted end-point errors the report shows: at the readings (the data's accuracy and
/// its summary, from one prediction) and over the joints' ranges.
fn predictions(
    problem: &Problem,
    params: &[f64],
    unc: Option<&Uncertainty>,
) -> (
    Option<DataAccuracy>,
    Option<EndpointPrediction>,
    Option<EndpointPrediction>,
) {
    let Some(u) = unc else {
        return (None, None, None);
    };
    let at = |sites: PredictionSites| u.predicted_position_errors(problem, params, &sites).ok();
    let at_readings = at(PredictionSites::Readings {
        max_configs: PREDICTION_MAX_CONFIGURATIONS,
    });
    let workspace = at(PredictionSites::Workspace {
        n: PREDICTION_CONFIGS,
        seed: PREDICTION_SEED,
    });
    (
        at_readings
            .as_ref()
            .map(|e| DataAccuracy::from_errors(problem.data.len(), e)),
        at_readings.map(EndpointPrediction::from),
        workspace.map(EndpointPrediction::from),
    )
}

/// Says in the verdict's reason, for each joint that barely moved, whether its scale was held.
fn note_unexcited_joints(
    summary: &mut CalibrationSummary,
    unknowns: &Unknowns,
    issues: &[ExperimentIssue],
) {
    for issue in issues {
        if let ExperimentIssue::JointBarelyMoved { joint, range, unit } = issue {
            let held = unknowns
                .find(&format!("J{joint}.scale"))
                .is_some_and(|i| summary.free.is_fixed(i));
            summary.usable_reason += &format!(
                "; joint {joint} barely moved (q{joint} spans {range:.3} {unit}: jitter, not \
                 excitation): J{joint}.scale {}",
                if held {
                    "held at its start value"
                } else {
                    "is fitted to noise"
                }
            );
        }
    }
}

/// The experiment's joints that barely moved (see [`ExperimentIssue::JointBarelyMoved`]).
fn unexcited_joints(limits: &ExperimentLimits) -> Vec<ExperimentIssue> {
    limits
        .issues
        .iter()
        .filter(|i| jitter_joint(i).is_some())
        .cloned()
        .collect()
}

/// The 1-based joint of a barely-moved issue.
fn jitter_joint(issue: &ExperimentIssue) -> Option<usize> {
    match issue {
        ExperimentIssue::JointBarelyMoved { joint, .. } => Some(*joint),
        _ => None,
    }
}

/// The free set the solve gets: the requested one as it is (`HeldChoice::AllFree`), or the
/// identifiability analysis' choice within it, with that analysis and the pass it was made on
/// when the solve can start from it.
fn choose_free(
    problem: &Problem,
    options: &WorkflowOptions,
    initial: &[f64],
    limits: &ExperimentLimits,
    unexcited: &[ExperimentIssue],
) -> Result<(FreeSet, Option<Identifiability>, Option<StartPass>), WorkflowError> {
    let (requested, _, free_names) = requested_free_set(problem, options, unexcited)?;
    let unknowns = problem.unknowns();
    Ok(match options.choice {
        HeldChoice::AllFree => (requested, None, None),
        HeldChoice::Identifiability => {
            let opts = IdentifiabilityOptions {
                force_fixed: unknowns.fixed_names(&requested),
                force_free: free_names
                    .iter()
                    .map(|&i| unknowns.name(i).to_string())
                    .collect(),
                ..options.identifiability.clone()
            };
            let (ident, start) = analyze_at_start(problem, options, initial, &opts, limits)?;
            (ident.free_set(), Some(ident), start)
        }
    })
}

/// The identifiability analysis at the design values `initial`. For the plain least-squares
/// solve, the pass that builds its factor also accumulates the normal equations the solve
/// starts from (the same rows), so the data are evaluated once for both.
fn analyze_at_start(
    problem: &Problem,
    options: &WorkflowOptions,
    initial: &[f64],
    opts: &IdentifiabilityOptions,
    limits: &ExperimentLimits,
) -> Result<(Identifiability, Option<StartPass>), WorkflowError> {
    // Bad options or a bad problem: the separate analysis reports them as it always has.
    if options.solver.loss != Loss::Squared
        || options.solver.validate().is_err()
        || problem.check(initial).is_err()
    {
        return Ok((identifiability::analyze(problem, initial, opts)?, None));
    }
    let rank_options = opts.rank_options();
    let (ne, factor) = lm::on_pool(&options.solver, || {
        accumulate_with_factor(problem, initial, &Loss::Squared, &rank_options)
    })?;
    let Some(factor) = factor else {
        // The separate analysis says why there is no factor.
        return Ok((identifiability::analyze(problem, initial, opts)?, None));
    };
    let ident = identifiability::analyze_factor_with(problem, &factor, opts, limits)?;
    // The solve's ranks use the factor only if it is the one they would build.
    let same_factor = rank_options.block_readings == DEFAULT_BLOCK_READINGS;
    let start = StartPass {
        params: initial.to_vec(),
        loss: Loss::Squared,
        ne,
        factor: same_factor.then_some(factor),
        limits: Some(limits.clone()),
    };
    Ok((ident, Some(start)))
}

/// One row per unknown: before, after, change and sigma in its unit, held or not.
fn parameter_rows(
    problem: &Problem,
    summary: &CalibrationSummary,
    unc: Option<&Uncertainty>,
    initial: &[f64],
) -> Vec<ParameterRow> {
    let unknowns = problem.unknowns();
    let model_std = unc.map(|u| u.model_std_devs(problem, &summary.params));
    let n_model = problem.model.n_params();
    let std_of = |i: usize| match &model_std {
        Some(m) if i < n_model => m[i].filter(|_| summary.free.is_free(i)),
        _ => unc
            .and_then(|u| u.params.iter().find(|p| p.index == i))
            .and_then(|p| p.std_dev),
    };
    unknowns
        .iter()
        .enumerate()
        .map(|(i, u)| ParameterRow {
            name: if i < n_model {
                problem.model.param_name(i)
            } else {
                u.name.clone()
            },
            unit: u.unit.to_string(),
            before: initial[i],
            after: summary.params[i],
            change: summary.params[i] - initial[i],
            std_dev: std_of(i),
            fixed: summary.free.is_fixed(i),
        })
        .collect()
}

/// Readings per station and the socket figures before and after, when the problem has stations.
type StationFigures = (
    Vec<(String, usize)>,
    Vec<StationSocketFigures>,
    Vec<StationSocketFigures>,
);

fn station_figures(problem: &Problem, params: &[f64]) -> Result<StationFigures, WorkflowError> {
    Ok(match problem.stations {
        None => Default::default(),
        Some(st) => {
            let mut counts = vec![0; st.stations().len()];
            for i in 0..problem.data.len() {
                counts[problem.data.station(i)] += 1;
            }
            let calibrated = problem
                .model
                .with_params(&params[..problem.model.n_params()])?;
            (
                st.stations()
                    .iter()
                    .zip(counts)
                    .map(|(s, n)| (s.name.clone(), n))
                    .collect(),
                socket_figures(problem.model, problem.fixture, problem.data),
                socket_figures(&calibrated, problem.fixture, problem.data),
            )
        }
    })
}

/// Configurations the predicted end-point uncertainty is taken over.
const PREDICTION_CONFIGS: usize = 400;
/// Seed of the configurations within the joint limits.
const PREDICTION_SEED: u64 = 0x5eed_0e0d;

/// A usable result whose predicted end-point uncertainty over the joints' ranges is above
/// `max_mm` becomes "poorly determined", naming the unknowns that contribute most; a usable one
/// gets the figure in its reason. When the data do not see the world (`gauge`: every socket
/// unknown), positions relative to the base are not what they measure: the figure is stated as a
/// caveat and does not decide the verdict.
fn judge_prediction(
    summary: &mut CalibrationSummary,
    e: Option<&EndpointPrediction>,
    max_mm: f64,
    gauge: Option<&Gauge>,
) {
    let Some(e) = e.filter(|_| summary.usable) else {
        return;
    };
    if e.rms_mm <= max_mm {
        summary.usable_reason += &format!(
            "; predicted end-point uncertainty {:.4} mm RMS over the joints' ranges",
            e.rms_mm
        );
        return;
    }
    let worst: Vec<String> = e
        .contributions_mm
        .iter()
        .take(3)
        .map(|(name, mm)| format!("{name} ({mm:.3} mm)"))
        .collect();
    if let Some(g) = gauge {
        summary.usable_reason += &format!(
            "; caveat: {} is not seen ({}), so positions relative to the base are poorly \
             determined: {:.3} mm RMS predicted over the joints' ranges (worst: {}); readings \
             at known points (a known socket, a tracker) would fix them",
            g.what,
            g.convention,
            e.rms_mm,
            worst.join(", ")
        );
        return;
    }
    summary.usable = false;
    summary.usable_reason = format!(
        "poorly determined: the predicted end-point uncertainty is {:.3} mm RMS over the joints' \
         ranges (max {:.3} mm) > {max_mm} mm; worst determined: {}",
        e.rms_mm,
        e.max_mm,
        worst.join(", ")
    );
}
