//! Levenberg-Marquardt identification (paper eq. 7-10), Ceres style: a [`Problem`], plain
//! [`CalibrationOptions`], and a [`CalibrationSummary`] that says what happened.
//!
//! The unknowns are the chart coordinates of [`crate::model::chart`] (link rotations as small
//! rotations about orthonormal axes, re-centred after every step), so no link geometry makes the
//! problem singular. Each iteration solves, on the free parameters only,
//! `(J^T J + lambda D) dp = J^T r`, with `D` the running maximum of `diag(J^T J)` over the
//! iterations (Marquardt's scaling as MINPACK keeps it), so that mm, degrees and unitless scales
//! are damped alike. The system is solved in the scaled variables `y = D^(1/2) dp`, where the
//! matrix has a unit diagonal, by Cholesky; if the factorisation fails (a singular `J^T J` with a
//! too small lambda) lambda is raised and the step retried. This is what lets the solve run with
//! all 54 PUMA parameters free although `J^T J` has rank 36: lambda keeps the system regular and
//! the undetermined directions simply see no gradient.
//!
//! A trial step is accepted when the cost falls by at least `min_relative_decrease` of the fall
//! the linear model predicts; then lambda is multiplied by `lambda_decrease`, otherwise by
//! `lambda_increase`. After an accepted step the next trial is evaluated with its Jacobian
//! straight away (it is usually accepted too, and the pass then serves as the next iteration's
//! normal equations); after a rejected one, with a residual-only pass.

use std::fmt::Write as _;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::measure::problem::Problem;
use crate::measure::problem::ProblemError;
use crate::model::chart::retract;
use crate::model::{FreeSet, LINK_PARAMS};
use crate::solve::diagnostics::{InlierFit, ResidualStats, inlier_fit, residual_statistics};
use crate::solve::experiment::experiment_limits;
use crate::solve::loss::{Loss, LossError};
use crate::solve::normal::{
    NormalEquations, accumulate, accumulate_free, all_residuals, evaluate_cost,
};
use crate::solve::null_projection::NullConstraint;
use crate::solve::placement::{SensorPlacement, sensor_placement};
use crate::solve::rank::{
    DEFAULT_RANK_TOLERANCE, NORMAL_EQUATIONS_FLOOR, ScaledFactor, free_and_all_ranks,
};

/// Most LM iterations a solve may be given ([`CalibrationOptions::max_iterations`]).
pub const MAX_ITERATIONS: usize = 10_000;

/// How to run the identification. Every field has a documented default.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrationOptions {
    /// Most LM iterations, accepted or rejected; the solve stops with
    /// [`Termination::MaxIterations`] after it. Default 50.
    pub max_iterations: usize,
    /// Starting lambda, relative to the scaled curvature (1 = damping equal to `diag(J^T J)`).
    /// Default 1e-4 (Ceres' initial trust region of 1e4): still large next to the weakest
    /// identifiable directions of a ball-bar problem (scaled curvature about 5e-5), as the paper
    /// starts "with a large lambda", yet small enough that the well-determined directions take
    /// Gauss-Newton steps at once. On the PUMA benchmark it converges in 3 iterations where 1e-2
    /// takes 4.
    pub initial_lambda: f64,
    /// Lambda is multiplied by this after an accepted step. Default 0.1.
    pub lambda_decrease: f64,
    /// Lambda is multiplied by this after a rejected step. Default 10.
    pub lambda_increase: f64,
    /// Lambda never drops below this (keeps Cholesky of a singular `J^T J` regular). Default 1e-14.
    pub min_lambda: f64,
    /// The solve fails when lambda must rise above this. Default 1e16.
    pub max_lambda: f64,
    /// Converged when a step changes the cost by less than `function_tolerance * cost`, or when
    /// the linear model predicts less than that. Default 1e-8 (the parameters are then within
    /// about `sqrt(2e-8 cost)` standard deviations of the minimum).
    pub function_tolerance: f64,
    /// Converged when a step satisfies `|dp| <= parameter_tolerance * (|p| + parameter_tolerance)`
    /// (free parameters, interface units). Default 1e-12.
    pub parameter_tolerance: f64,
    /// Converged when `max_j |J_j^T r| / (|J_j| |r|) <= gradient_tolerance` (MINPACK's cosine
    /// between the residual and each free column). Default 1e-10.
    pub gradient_tolerance: f64,
    /// A trial step is accepted when the actual cost decrease is at least this fraction of the
    /// predicted one. Default 1e-3.
    pub min_relative_decrease: f64,
    /// Robust loss on each reading's weighted residual block. Default [`Loss::Squared`].
    pub loss: Loss,
    /// Which unknowns move (one flag per unknown of the problem). Default `None`: the problem's
    /// declared free set ([`Problem::declared_free`]: the model file's fixed parameters held,
    /// bar offsets free).
    pub free: Option<FreeSet>,
    /// Worker threads (`None`: rayon's global pool). Results do not depend on it.
    pub threads: Option<usize>,
    /// The result is usable only if `2 cost / (m - rank)` (the reduced chi-square of the
    /// weighted residuals) is at most this. Default 4 (RMS residual twice the stated sigmas).
    pub max_reduced_chi_square: f64,
    /// Singular values of the column-scaled Jacobian at or below `rank_tolerance * max` count as
    /// zero when the rank and degrees of freedom are reported (the rank service,
    /// [`crate::solve::rank`], on the factor at the solution). Default
    /// [`DEFAULT_RANK_TOLERANCE`].
    pub rank_tolerance: f64,
    /// The result is usable only if the data determine everything data of their kind can: the
    /// rank over all unknowns, free or fixed ([`CalibrationSummary::rank_all_unknowns`]), must
    /// reach [`crate::solve::experiment::ExperimentLimits::kind_max_identifiable`] (36 for the PUMA with ball-bar or pose
    /// data), or the residual count if smaller. A set-up with collinear chucks, one pairing or a
    /// joint that never moved then gives a not-usable verdict that says how many directions are
    /// missing, whichever parameters are held fixed. Default true; set false to use a
    /// deliberately partial experiment.
    pub require_identified: bool,
    /// When the readings are positions or poses (no ball-bar lengths) and all of L1 is free,
    /// start from the closed-form placement of the sensor frame ([`crate::solve::placement`]):
    /// a tracker or camera may stand anywhere. Default true.
    pub place_sensor_frame: bool,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        CalibrationOptions {
            max_iterations: 50,
            initial_lambda: 1e-4,
            lambda_decrease: 0.1,
            lambda_increase: 10.0,
            min_lambda: 1e-14,
            max_lambda: 1e16,
            function_tolerance: 1e-8,
            parameter_tolerance: 1e-12,
            gradient_tolerance: 1e-10,
            min_relative_decrease: 1e-3,
            loss: Loss::Squared,
            free: None,
            threads: None,
            max_reduced_chi_square: 4.0,
            rank_tolerance: DEFAULT_RANK_TOLERANCE,
            require_identified: true,
            place_sensor_frame: true,
        }
    }
}

/// Why a solve cannot start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error("the data set has no readings")]
    NoData,
    /// The data do not fit the model or set-up (joint count, chuck/sphere/bar ids, sigmas).
    #[error(transparent)]
    Problem(#[from] ProblemError),
    #[error("{residuals} residuals cannot determine {free} free parameters")]
    TooFewResiduals { residuals: usize, free: usize },
    #[error("every parameter is fixed")]
    NothingFree,
    #[error("starting parameter {name} is not finite ({value})")]
    NonFiniteStart { name: String, value: f64 },
    #[error("reading {reading} (pose {pose_id}) gives a non-finite residual at the start")]
    NonFiniteResidual { reading: usize, pose_id: u64 },
    #[error("the free set covers {got} unknowns, the problem has {expected}")]
    FreeSetLength { expected: usize, got: usize },
    #[error("option {field}: {reason}")]
    InvalidOption { field: &'static str, reason: String },
    #[error("loss: {0}")]
    Loss(#[from] LossError),
    #[error("cannot build a thread pool: {0}")]
    ThreadPool(String),
}

impl CalibrationOptions {
    /// Checks every field; names the first bad one.
    pub fn validate(&self) -> Result<(), SolveError> {
        let bad = |field: &'static str, reason: &str| {
            Err(SolveError::InvalidOption {
                field,
                reason: reason.to_string(),
            })
        };
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(1..=MAX_ITERATIONS).contains(&self.max_iterations) {
            return bad("max_iterations", "must be from 1 to 10000");
        }
        if !positive(self.initial_lambda) {
            return bad("initial_lambda", "must be finite and positive");
        }
        if !(positive(self.lambda_decrease) && self.lambda_decrease < 1.0) {
            return bad("lambda_decrease", "must be in (0, 1)");
        }
        if !(self.lambda_increase.is_finite() && self.lambda_increase > 1.0) {
            return bad("lambda_increase", "must be finite and above 1");
        }
        if !(positive(self.min_lambda) && self.min_lambda <= self.initial_lambda) {
            return bad("min_lambda", "must be positive and at most initial_lambda");
        }
        if !(self.max_lambda.is_finite() && self.max_lambda > self.initial_lambda) {
            return bad("max_lambda", "must be finite and above initial_lambda");
        }
        for (field, v) in [
            ("function_tolerance", self.function_tolerance),
            ("parameter_tolerance", self.parameter_tolerance),
            ("gradient_tolerance", self.gradient_tolerance),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, "must be finite and not negative");
            }
        }
        if !(self.min_relative_decrease.is_finite()
            && (0.0..1.0).contains(&self.min_relative_decrease))
        {
            return bad("min_relative_decrease", "must be in [0, 1)");
        }
        if self.threads == Some(0) {
            return bad("threads", "must be at least 1");
        }
        if !positive(self.max_reduced_chi_square) {
            return bad("max_reduced_chi_square", "must be finite and positive");
        }
        if !(positive(self.rank_tolerance) && self.rank_tolerance < 1.0) {
            return bad("rank_tolerance", "must be in (0, 1)");
        }
        self.loss.validate()?;
        Ok(())
    }

    /// The free set over `problem.n_params()` unknowns.
    pub fn free_set(&self, problem: &Problem) -> Result<FreeSet, SolveError> {
        match &self.free {
            None => Ok(problem.declared_free()),
            Some(f) if f.len() == problem.n_params() => Ok(f.clone()),
            Some(f) => Err(SolveError::FreeSetLength {
                expected: problem.n_params(),
                got: f.len(),
            }),
        }
    }
}

/// How the solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// The relative cost decrease of an accepted step fell below `function_tolerance` (or the
    /// cost reached zero).
    FunctionTolerance,
    /// The step fell below `parameter_tolerance`.
    ParameterTolerance,
    /// The scaled gradient fell below `gradient_tolerance`.
    GradientTolerance,
    /// `max_iterations` ran out first.
    MaxIterations,
    /// Lambda rose above `max_lambda`: no step lowers the cost.
    LambdaOverflow,
    /// The cost or the parameters became non-finite.
    NonFinite,
}

impl Termination {
    /// Whether this is one of the three convergence tests.
    pub fn is_converged(self) -> bool {
        matches!(
            self,
            Termination::FunctionTolerance
                | Termination::ParameterTolerance
                | Termination::GradientTolerance
        )
    }
}

/// One LM iteration (a trial step, accepted or not). Iteration 0 is the start.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct IterationRecord {
    pub iteration: usize,
    /// The cost at the trial point (`1/2 sum rho`).
    pub cost: f64,
    /// The lambda the step was solved with.
    pub lambda: f64,
    /// `|D^(1/2) dp|`, the step in scaled variables.
    pub step_norm_scaled: f64,
    pub accepted: bool,
    /// MINPACK's scaled gradient `max_j |J_j^T r| / (|J_j| |r|)` at the point the step left.
    pub gradient_max_norm: f64,
}

/// What a calibration did and found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrationSummary {
    pub termination: Termination,
    /// Whether the parameters can be used: converged, finite, residuals near the noise.
    pub usable: bool,
    /// Why (or why not) usable.
    pub usable_reason: String,
    /// `1/2 sum rho` at the start and at the end.
    pub initial_cost: f64,
    pub final_cost: f64,
    /// Accepted steps (the paper's iteration count).
    pub iterations: usize,
    /// All trial steps, accepted or rejected.
    pub total_iterations: usize,
    pub trace: Vec<IterationRecord>,
    /// Final unknowns (model parameters then bar offsets), interface units.
    pub params: Vec<f64>,
    pub param_names: Vec<String>,
    /// The free set the solve used.
    pub free: FreeSet,
    pub n_residuals: usize,
    pub n_free: usize,
    /// Numerical rank of the scaled free Jacobian at the end (`rank_tolerance`).
    pub rank: usize,
    /// The same at the start; a result whose two ranks differ is not usable.
    pub rank_start: usize,
    /// `n_free - rank`: free directions the data do not determine. LM leaves them at their
    /// start values (they see no gradient).
    pub undetermined: usize,
    /// The rank the kind of data could reach with a complete set-up
    /// ([`crate::solve::experiment::ExperimentLimits::kind_max_identifiable`]).
    pub kind_max_identifiable: usize,
    /// Numerical rank of the scaled Jacobian over every unknown, free or fixed, the smaller of
    /// its values at the start and at the solution: what these data
    /// determine whatever is held.
    pub rank_all_unknowns: usize,
    /// `n_residuals - rank`.
    pub degrees_of_freedom: usize,
    /// `2 final_cost / degrees_of_freedom`; about 1 when the sigmas are right. 0 when no degree of
    /// freedom is left (the verdict then says not usable), so the summary never holds a NaN.
    pub reduced_chi_square: f64,
    /// Final residual statistics per kind in physical units (mm / deg).
    pub residuals: Vec<ResidualStats>,
    pub loss: Loss,
    /// Free directions the data did not determine at the start, which every step was kept out
    /// of, so that they hold their start values ([`crate::solve::null_projection`]); 0 when the
    /// free set is identifiable.
    pub held_directions: usize,
    /// For a robust loss: the fit on its inliers, on which the verdict is judged (absent from
    /// the JSON for plain least squares).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inlier: Option<InlierFit>,
    /// The scaled factor at the solution, when the ranks needed one (`None` when the normal
    /// equations decided them, or the solution is not finite); the uncertainty figures reuse it.
    #[serde(skip)]
    pub factor: Option<ScaledFactor>,
    /// The closed-form placement of the sensor frame the solve started from, if it applied
    /// ([`CalibrationOptions::place_sensor_frame`]).
    pub sensor_placement: Option<SensorPlacement>,
}

impl CalibrationSummary {
    /// One line: termination, iterations, costs, RMS.
    pub fn brief_report(&self) -> String {
        let rms = self
            .residuals
            .iter()
            .map(|s| format!("{:?} RMS {:.4} {}", s.kind, s.rms, s.unit))
            .collect::<Vec<_>>()
            .join(", ");
        format!(
            "LM: {:?} after {} iterations ({} trials), cost {:.6e} -> {:.6e}, {}, rank {}/{} free, {}",
            self.termination,
            self.iterations,
            self.total_iterations,
            self.initial_cost,
            self.final_cost,
            rms,
            self.rank,
            self.n_free,
            if self.usable { "usable" } else { "NOT usable" }
        )
    }

    /// A multi-line report like Ceres' `FullReport`.
    pub fn full_report(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "Calibration report");
        let _ = writeln!(s, "  residuals            {}", self.n_residuals);
        let _ = writeln!(
            s,
            "  unknowns             {} ({} free, rank {})",
            self.params.len(),
            self.n_free,
            self.rank
        );
        let _ = writeln!(s, "  loss                 {:?}", self.loss);
        if let Some(p) = &self.sensor_placement {
            let _ = writeln!(s, "  sensor frame         {}", p.describe());
        }
        let _ = writeln!(s, "  initial cost         {:.6e}", self.initial_cost);
        let _ = writeln!(s, "  final cost           {:.6e}", self.final_cost);
        let _ = writeln!(s, "  reduced chi-square   {:.4}", self.reduced_chi_square);
        let _ = writeln!(
            s,
            "  iterations           {} accepted, {} total",
            self.iterations, self.total_iterations
        );
        let _ = writeln!(s, "  termination          {:?}", self.termination);
        let _ = writeln!(
            s,
            "  usable               {} ({})",
            self.usable, self.usable_reason
        );
        let _ = writeln!(
            s,
            "\n iter      cost          lambda     |step|     gradient  accepted"
        );
        for r in &self.trace {
            let _ = writeln!(
                s,
                "{:5}  {:.6e}  {:.2e}  {:.3e}  {:.3e}  {}",
                r.iteration, r.cost, r.lambda, r.step_norm_scaled, r.gradient_max_norm, r.accepted
            );
        }
        let _ = writeln!(
            s,
            "\n kind              count        mean         RMS      max|r|    p99|r|"
        );
        for st in &self.residuals {
            let _ = writeln!(
                s,
                "{:16} {:6}  {:+.4e}  {:.4e}  {:.4e}  {:.4e} {}",
                format!("{:?}", st.kind),
                st.count,
                st.mean,
                st.rms,
                st.max_abs,
                st.p99_abs,
                st.unit
            );
        }
        s
    }
}

/// A trial whose predicted decrease is within this factor of the function tolerance is taken
/// for the last step and evaluated over every column (see `calibrate_on_pool`).
const LAST_STEP_GUESS: f64 = 1e3;

/// Runs the identification. See the module docs for the method.
pub fn calibrate(
    problem: &Problem,
    options: &CalibrationOptions,
) -> Result<CalibrationSummary, SolveError> {
    options.validate()?;
    match options.threads {
        None => calibrate_on_pool(problem, options),
        Some(k) => rayon::ThreadPoolBuilder::new()
            .num_threads(k)
            .build()
            .map_err(|e| SolveError::ThreadPool(e.to_string()))?
            .install(|| calibrate_on_pool(problem, options)),
    }
}

/// The free block of `J^T J` in scaled variables (unit-ish diagonal) and `S = D^(-1/2)`.
fn scaled_free_system(
    ne: &NormalEquations,
    free_idx: &[usize],
    dmax: &[f64],
) -> (DMatrix<f64>, DVector<f64>, Vec<f64>) {
    let nf = free_idx.len();
    let s: Vec<f64> = dmax
        .iter()
        .map(|&d| if d > 0.0 { 1.0 / d.sqrt() } else { 1.0 })
        .collect();
    let a = DMatrix::from_fn(nf, nf, |i, j| {
        ne.jtj[(free_idx[i], free_idx[j])] * s[i] * s[j]
    });
    let g = DVector::from_fn(nf, |i, _| ne.jtr[free_idx[i]] * s[i]);
    (a, g, s)
}

/// MINPACK's gradient measure: `max_j |g_j| / (sqrt(JtJ_jj) |r|)`.
fn gradient_measure(ne: &NormalEquations, free_idx: &[usize]) -> f64 {
    let rnorm = (2.0 * ne.cost).sqrt();
    if rnorm == 0.0 {
        return 0.0;
    }
    free_idx
        .iter()
        .map(|&j| {
            let d = ne.jtj[(j, j)].sqrt();
            if d > 0.0 {
                ne.jtr[j].abs() / (d * rnorm)
            } else {
                0.0
            }
        })
        .fold(0.0, f64::max)
}

fn first_non_finite(problem: &Problem, params: &[f64]) -> SolveError {
    let r = all_residuals(problem, params);
    // The first reading with a non-finite residual; if all are finite their sum overflowed.
    let reading = problem
        .row_blocks()
        .find(|b| {
            r[b.first_row..b.first_row + b.rows]
                .iter()
                .any(|v| !v.is_finite())
        })
        .map_or(0, |b| b.reading);
    SolveError::NonFiniteResidual {
        reading,
        pose_id: problem.data.reading(reading).pose_id,
    }
}

fn calibrate_on_pool(
    problem: &Problem,
    options: &CalibrationOptions,
) -> Result<CalibrationSummary, SolveError> {
    if problem.data.is_empty() {
        return Err(SolveError::NoData);
    }
    let free = options.free_set(problem)?;
    let free_idx = free.free_indices();
    if free_idx.is_empty() {
        return Err(SolveError::NothingFree);
    }
    let m = problem.n_residuals();
    if m < free_idx.len() {
        return Err(SolveError::TooFewResiduals {
            residuals: m,
            free: free_idx.len(),
        });
    }
    let mut p = problem.initial_params();
    if let Some(i) = p.iter().position(|v| !v.is_finite()) {
        return Err(SolveError::NonFiniteStart {
            name: problem.param_name(i),
            value: p[i],
        });
    }
    problem.check(&p)?;
    let l1_free = (0..LINK_PARAMS).all(|i| free.is_free(i));
    let sensor_placement = if options.place_sensor_frame && l1_free {
        sensor_placement(problem, &p)
    } else {
        None
    };
    if let Some(s) = &sensor_placement {
        p[..LINK_PARAMS].copy_from_slice(&s.l1_after);
    }
    let loss = options.loss;
    // The steps need the free columns only; the rank over every unknown at the end needs all.
    // A trial that looks like the last one (its predicted decrease near the tolerance) gets all
    // columns, so that the last pass usually serves both.
    let all_free = free_idx.len() == free.len();
    let normal = |at: &[f64], full: bool| {
        if full || all_free {
            accumulate(problem, at, &loss)
        } else {
            accumulate_free(problem, at, &loss, free.free_mask())
        }
    };
    let looks_last = |predicted: f64, cost: f64| {
        predicted <= LAST_STEP_GUESS * options.function_tolerance * cost
    };
    // The start's ranks need every column, as the end's do.
    let mut ne = normal(&p, true);
    let mut ne_full = true;
    if !ne.cost.is_finite() || ne.jtj.iter().any(|v| !v.is_finite()) {
        return Err(first_non_finite(problem, &p));
    }
    let initial_cost = ne.cost;
    // The ranks at the start: the free set must be as determined there as at the solution.
    let kind_max_identifiable = experiment_limits(problem).kind_max_identifiable;
    let (rank_start, rank_all_start, _) = free_and_all_ranks(
        problem,
        &p,
        &ne.jtj,
        &free_idx,
        &options.loss,
        options.rank_tolerance,
        kind_max_identifiable,
    )?;
    let mut dmax: Vec<f64> = free_idx.iter().map(|&j| ne.jtj[(j, j)]).collect();
    // J^T J resolves no null direction below its floor (rounding squares the condition).
    let null_tol = options.rank_tolerance.max(NORMAL_EQUATIONS_FLOOR);
    let null_constraint = NullConstraint::at_start(&ne, &free_idx, null_tol);
    let held_directions = null_constraint
        .as_ref()
        .map_or(0, NullConstraint::directions);
    let mut lambda = options.initial_lambda;
    let mut trace = vec![IterationRecord {
        iteration: 0,
        cost: ne.cost,
        lambda,
        step_norm_scaled: 0.0,
        accepted: true,
        gradient_max_norm: gradient_measure(&ne, &free_idx),
    }];
    let mut accepted_steps = 0;
    let mut last_accepted = true;
    let mut termination = Termination::MaxIterations;
    let mut iteration = 0;
    while iteration < options.max_iterations {
        let gradient = gradient_measure(&ne, &free_idx);
        if ne.cost == 0.0 {
            termination = Termination::FunctionTolerance;
            break;
        }
        if gradient <= options.gradient_tolerance {
            termination = Termination::GradientTolerance;
            break;
        }
        iteration += 1;
        let (mut a, mut g, s) = scaled_free_system(&ne, &free_idx, &dmax);
        let projector = null_constraint
            .as_ref()
            .map(|c| c.restrict(&mut a, &mut g, &s));
        for i in 0..a.nrows() {
            a[(i, i)] += lambda;
        }
        let Some(chol) = a.cholesky() else {
            // No trial point: the record keeps the current cost and a zero step.
            trace.push(IterationRecord {
                iteration,
                cost: ne.cost,
                lambda,
                step_norm_scaled: 0.0,
                accepted: false,
                gradient_max_norm: gradient,
            });
            lambda *= options.lambda_increase;
            if lambda > options.max_lambda {
                termination = Termination::LambdaOverflow;
                break;
            }
            last_accepted = false;
            continue;
        };
        let mut y = chol.solve(&g);
        if let Some(p) = &projector {
            p.apply(&mut y);
        }
        let step_norm_scaled = y.norm();
        let mut trial = p.clone();
        let mut step = vec![0.0; p.len()];
        let mut dp_norm2 = 0.0;
        let mut p_norm2 = 0.0;
        for (k, &j) in free_idx.iter().enumerate() {
            let dp = y[k] * s[k];
            step[j] = dp;
            dp_norm2 += dp * dp;
            p_norm2 += p[j] * p[j];
        }
        // The step is in chart coordinates, re-centred on `p` (model::chart).
        retract(problem.model, &mut trial, &step);
        problem.retract(&p, &mut trial);
        let ptol = options.parameter_tolerance;
        if dp_norm2.sqrt() <= ptol * (p_norm2.sqrt() + ptol) {
            termination = Termination::ParameterTolerance;
            break;
        }
        if trial.iter().any(|v| !v.is_finite()) {
            termination = Termination::NonFinite;
            break;
        }
        // Predicted decrease of the linear model: 1/2 (y^T g + lambda |y|^2). When even the
        // model promises less than the function tolerance, the solve has converged (and the
        // trial need not be evaluated).
        let predicted = 0.5 * (y.dot(&g) + lambda * y.norm_squared());
        if predicted <= options.function_tolerance * ne.cost {
            termination = Termination::FunctionTolerance;
            break;
        }
        let full = looks_last(predicted, ne.cost);
        let (trial_cost, trial_ne) = if last_accepted {
            let t = normal(&trial, full);
            // A trial whose normal equations are not finite cannot be accepted.
            let cost = if t.jtj.iter().chain(t.jtr.iter()).all(|v| v.is_finite()) {
                t.cost
            } else {
                f64::INFINITY
            };
            (cost, Some(t))
        } else {
            (evaluate_cost(problem, &trial, &loss).cost, None)
        };
        let decrease = ne.cost - trial_cost;
        let accept = trial_cost.is_finite()
            && decrease > 0.0
            && decrease >= options.min_relative_decrease * predicted;
        trace.push(IterationRecord {
            iteration,
            cost: trial_cost,
            lambda,
            step_norm_scaled,
            accepted: accept,
            gradient_max_norm: gradient,
        });
        if accept {
            let old_cost = ne.cost;
            let t = match trial_ne {
                Some(t) => t,
                None => normal(&trial, full),
            };
            if !t.jtj.iter().chain(t.jtr.iter()).all(|v| v.is_finite()) {
                termination = Termination::NonFinite;
                break;
            }
            p = trial;
            ne = t;
            ne_full = full || all_free;
            accepted_steps += 1;
            last_accepted = true;
            for (d, &j) in dmax.iter_mut().zip(&free_idx) {
                *d = d.max(ne.jtj[(j, j)]);
            }
            lambda = (lambda * options.lambda_decrease).max(options.min_lambda);
            if decrease <= options.function_tolerance * old_cost {
                termination = Termination::FunctionTolerance;
                break;
            }
        } else {
            last_accepted = false;
            // A rejected step that changes the cost by less than the tolerance either way: the
            // cost is at its floor of rounding.
            if trial_cost.is_finite() && decrease.abs() <= options.function_tolerance * ne.cost {
                termination = Termination::FunctionTolerance;
                break;
            }
            lambda *= options.lambda_increase;
            if lambda > options.max_lambda {
                termination = Termination::LambdaOverflow;
                break;
            }
        }
    }
    let finite = ne.cost.is_finite() && p.iter().all(|v| v.is_finite());
    if !finite {
        termination = Termination::NonFinite;
    }
    // The rank over every unknown needs the held columns too: one more pass when the last
    // step was not guessed.
    if finite && !ne_full {
        ne = accumulate(problem, &p, &loss);
    }
    let (rank, rank_all_end, factor) = if finite {
        free_and_all_ranks(
            problem,
            &p,
            &ne.jtj,
            &free_idx,
            &options.loss,
            options.rank_tolerance,
            kind_max_identifiable,
        )?
    } else {
        (0, 0, None)
    };
    let rank_all_unknowns = rank_all_end.min(rank_all_start);
    let dof = m.saturating_sub(rank);
    let reduced_chi_square = if dof > 0 {
        2.0 * ne.cost / dof as f64
    } else {
        0.0
    };
    let undetermined = free_idx.len().saturating_sub(rank);
    let residuals = if finite {
        residual_statistics(problem, &p)
    } else {
        Vec::new()
    };
    // A robust fit is judged on the readings it treats as Gaussian.
    let inlier = match loss {
        Loss::Huber { scale } | Loss::Cauchy { scale } if finite => {
            Some(inlier_fit(problem, &p, scale, rank))
        }
        _ => None,
    };
    let judged_chi_square = inlier.map_or(reduced_chi_square, |f| f.reduced_chi_square);
    let judged_on = inlier.map_or(String::new(), |f| {
        format!(
            " on the {} inliers ({} readings beyond the loss scale down-weighted)",
            f.inliers, f.downweighted
        )
    });
    let wanted_rank = kind_max_identifiable.min(m);
    let (usable, usable_reason) = if !finite {
        (false, "non-finite parameters or cost".to_string())
    } else if !termination.is_converged() {
        (false, format!("did not converge ({termination:?})"))
    } else if dof == 0 {
        (
            false,
            "no degrees of freedom left to check the fit".to_string(),
        )
    } else if rank < rank_start {
        (
            false,
            format!(
                "the free parameters have rank {rank_start} at the start and {rank} at the \
                 solution: the estimate moved through parameters the data cannot resolve"
            ),
        )
    } else if options.require_identified && rank_all_unknowns < wanted_rank {
        (
            false,
            format!(
                "the data determine only {rank_all_unknowns} of the {wanted_rank} parameters \
                 data of this kind can identify: see the identifiability analysis for what the \
                 experiment lacks ({undetermined} free directions held at their start values)"
            ),
        )
    } else if judged_chi_square.is_nan() || judged_chi_square > options.max_reduced_chi_square {
        (
            false,
            format!(
                "residuals far above the noise: reduced chi-square {judged_chi_square:.3}{judged_on} \
                 > {}",
                options.max_reduced_chi_square
            ),
        )
    } else {
        let held = if held_directions > 0 {
            format!(
                "; {held_directions} free directions not determined by the data at the start, \
                 held at their start values (every step was kept out of them)"
            )
        } else if undetermined > 0 {
            format!(
                "; {undetermined} free directions not determined by the data, held at their \
                 start values"
            )
        } else {
            String::new()
        };
        (
            true,
            format!("converged, reduced chi-square {judged_chi_square:.3}{judged_on}{held}"),
        )
    };
    Ok(CalibrationSummary {
        termination,
        usable,
        usable_reason,
        initial_cost,
        final_cost: ne.cost,
        iterations: accepted_steps,
        total_iterations: iteration,
        trace,
        param_names: (0..p.len()).map(|i| problem.param_name(i)).collect(),
        params: p,
        free,
        n_residuals: m,
        n_free: free_idx.len(),
        rank,
        rank_start,
        undetermined,
        kind_max_identifiable,
        rank_all_unknowns,
        degrees_of_freedom: dof,
        reduced_chi_square,
        residuals,
        loss,
        held_directions,
        inlier,
        factor,
        sensor_placement,
    })
}
