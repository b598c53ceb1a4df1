//! How a solve is run ([`CalibrationOptions`]) and why it cannot start ([`SolveError`]).

use serde::Serialize;

use crate::measure::problem::{Problem, ProblemError};
use crate::model::FreeSet;
use crate::solve::loss::{Loss, LossError};
use crate::solve::rank::DEFAULT_RANK_TOLERANCE;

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
    #[error("{reading} (pose {pose_id}) gives a non-finite residual at the start")]
    NonFiniteResidual {
        reading: crate::measure::measurement::ReadingRef,
        pose_id: u64,
    },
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
