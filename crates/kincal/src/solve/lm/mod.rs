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

use nalgebra::DMatrix;

use crate::measure::problem::Problem;
use crate::model::{FreeSet, LINK_PARAMS};
use crate::solve::diagnostics::{InlierFit, ResidualStats, Residuals};
use crate::solve::experiment::{ExperimentLimits, experiment_limits};
use crate::solve::loss::Loss;
use crate::solve::normal::{
    KeptRows, NormalEquations, accumulate, accumulate_keeping, all_residuals,
};
use crate::solve::null_projection::NullConstraint;
use crate::solve::placement::{SensorPlacement, sensor_placement};
use crate::solve::rank::{ScaledFactor, free_and_all_ranks, normal_spectrum_is_clear};
use crate::solve::timing::{Progress, no_progress};
use iterate::{EndPass, Iterate, Lm};

mod iterate;
mod options;
mod summary;

pub use options::{CalibrationOptions, MAX_ITERATIONS, SolveError};
pub use summary::{CalibrationSummary, IterationRecord, Termination};

/// Runs the identification. See the module docs for the method.
pub fn calibrate(
    problem: &Problem,
    options: &CalibrationOptions,
) -> Result<CalibrationSummary, SolveError> {
    calibrate_on(problem, options, None, false, &no_progress)
}

/// A pass over the data made before the solve (by the identifiability analysis at the design
/// values) that the solve may start from: the normal equations at `params` with `loss`, over
/// every column, and the rank service's factor there if it was built.
#[derive(Clone, Debug)]
pub struct StartPass {
    pub params: Vec<f64>,
    pub loss: Loss,
    pub ne: NormalEquations,
    pub factor: Option<ScaledFactor>,
    /// The problem's [`experiment_limits`], when the caller has them.
    pub limits: Option<ExperimentLimits>,
}

/// [`calibrate`] for a caller that also wants the uncertainty figures: it starts from `start`
/// when that was made at the solve's start point with its loss (else it is ignored), and the
/// pass of the step that looks like the last one also keeps its rows
/// ([`CalibrationSummary::at_solution`]) and, where the free columns' `J^T J` does not decide
/// the figures, builds the rank service's factor ([`CalibrationSummary::factor`]). The result is
/// the same as [`calibrate`]'s, with one pass over the data fewer at each end.
/// `progress` is told each iteration as it starts.
pub fn calibrate_from(
    problem: &Problem,
    options: &CalibrationOptions,
    start: Option<StartPass>,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<CalibrationSummary, SolveError> {
    calibrate_on(problem, options, start, true, progress)
}

fn calibrate_on(
    problem: &Problem,
    options: &CalibrationOptions,
    start: Option<StartPass>,
    end_figures: bool,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<CalibrationSummary, SolveError> {
    options.validate()?;
    on_pool(options, || {
        calibrate_on_pool(problem, options, start, end_figures, progress)
    })?
}

/// Runs `f` on a pool of `options.threads` threads, or on the current pool.
pub fn on_pool<T: Send>(
    options: &CalibrationOptions,
    f: impl FnOnce() -> T + Send,
) -> Result<T, SolveError> {
    match options.threads {
        None => Ok(f()),
        Some(k) => Ok(rayon::ThreadPoolBuilder::new()
            .num_threads(k)
            .build()
            .map_err(|e| SolveError::ThreadPool(e.to_string()))?
            .install(f)),
    }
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
        reading: problem.data.reading_ref(reading),
        pose_id: problem.data.reading(reading).pose_id,
    }
}

/// Where a solve starts: the free set, its flat indices and the start point.
struct Start {
    free: FreeSet,
    free_idx: Vec<usize>,
    params: Vec<f64>,
    sensor_placement: Option<SensorPlacement>,
}

/// Checks the problem and the options and finds the start (the model's values, with the sensor
/// frame placed in closed form where that applies).
fn start(problem: &Problem, options: &CalibrationOptions) -> Result<Start, SolveError> {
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
    let mut params = problem.initial_params();
    if let Some(i) = params.iter().position(|v| !v.is_finite()) {
        return Err(SolveError::NonFiniteStart {
            name: problem.param_name(i),
            value: params[i],
        });
    }
    problem.check(&params)?;
    let l1_free = (0..LINK_PARAMS).all(|i| free.is_free(i));
    let sensor_placement = if options.place_sensor_frame && l1_free {
        sensor_placement(problem, &params)
    } else {
        None
    };
    if let Some(s) = &sensor_placement {
        params[..LINK_PARAMS].copy_from_slice(&s.l1_after);
    }
    Ok(Start {
        free,
        free_idx,
        params,
        sensor_placement,
    })
}

/// The normal equations (every column) at the start, and the factor, from the caller's pass
/// when it was made at this start with this loss, else from a pass of its own.
fn start_normal(
    problem: &Problem,
    params: &[f64],
    loss: Loss,
    start_pass: Option<StartPass>,
) -> Result<(NormalEquations, Option<ScaledFactor>), SolveError> {
    let (ne, factor) = match start_pass {
        Some(s) if s.params == params && s.loss == loss => (s.ne, s.factor),
        _ => (accumulate(problem, params, &loss), None),
    };
    if !ne.cost.is_finite() || ne.jtj.iter().any(|v| !v.is_finite()) {
        return Err(first_non_finite(problem, params));
    }
    Ok((ne, factor))
}

fn calibrate_on_pool(
    problem: &Problem,
    options: &CalibrationOptions,
    mut start_pass: Option<StartPass>,
    end_figures: bool,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<CalibrationSummary, SolveError> {
    let known_limits = start_pass.as_mut().and_then(|s| s.limits.take());
    let Start {
        free,
        free_idx,
        params,
        sensor_placement,
    } = start(problem, options)?;
    let m = problem.n_residuals();
    let loss = options.loss;
    let (ne, start_factor) = start_normal(problem, &params, loss, start_pass)?;
    let initial_cost = ne.cost;
    // The ranks at the start: the free set must be as determined there as at the solution.
    let limits = known_limits.unwrap_or_else(|| experiment_limits(problem));
    let kind_max_identifiable = limits.kind_max_identifiable;
    let ranks = |at: &[f64], jtj: &DMatrix<f64>, known: Option<ScaledFactor>| {
        free_and_all_ranks(
            problem,
            at,
            jtj,
            &free_idx,
            &options.loss,
            options.rank_tolerance,
            kind_max_identifiable,
            known,
        )
    };
    // The factor at the end only where the free columns' J^T J does not decide the figures
    // there (it costs a QR of every column, the normal equations a rank-k update); that test
    // beside the ranks at the start.
    let (start_ranks, clear) = rayon::join(
        || ranks(&params, &ne.jtj, start_factor),
        || {
            end_figures
                && normal_spectrum_is_clear(problem, &ne.jtj, &free_idx, options.rank_tolerance)
        },
    );
    let (rank_start, rank_all_start, _) = start_ranks?;
    let end_pass = if !end_figures {
        EndPass::Plain
    } else if clear {
        EndPass::KeepRows
    } else {
        EndPass::Factor
    };
    let lm = Lm::new(problem, options, (&free, &free_idx), end_pass, &ne);
    let held_directions = lm
        .null_constraint
        .as_ref()
        .map_or(0, NullConstraint::directions);
    let mut it = Iterate::at_start(params, ne, options.initial_lambda, &free_idx);
    let mut termination = lm.run(&mut it, progress);
    let Iterate {
        p,
        mut ne,
        ne_full,
        factor: last_factor,
        ..
    } = it;
    let finite = ne.cost.is_finite() && p.iter().all(|v| v.is_finite());
    if !finite {
        termination = Termination::NonFinite;
    }
    // The rank over every unknown needs the held columns too: one more pass when the last
    // step was not guessed.
    let last_factor = if finite && !ne_full {
        ne = if end_pass == EndPass::Plain {
            accumulate(problem, &p, &loss)
        } else {
            accumulate_keeping(problem, &p, &loss)
        };
        None
    } else {
        last_factor
    };
    // The ranks at the solution beside its residuals' statistics.
    let kept = ne.kept.take();
    let (end_ranks, fit) = rayon::join(
        || {
            if finite {
                ranks(&p, &ne.jtj, last_factor)
            } else {
                Ok((0, 0, None))
            }
        },
        || fit_residuals(problem, &p, finite, kept),
    );
    let (rank, rank_all_end, factor) = end_ranks?;
    let rank_all_unknowns = rank_all_end.min(rank_all_start);
    let dof = m.saturating_sub(rank);
    let reduced_chi_square = if dof > 0 {
        2.0 * ne.cost / dof as f64
    } else {
        0.0
    };
    let undetermined = free_idx.len().saturating_sub(rank);
    let (residuals, inlier, at_solution) =
        fit.map_or((Vec::new(), None, None), |f| f.finish(&loss, rank));
    let (usable, usable_reason) = verdict(&Verdict {
        options,
        finite,
        termination,
        dof,
        rank,
        rank_start,
        rank_all_unknowns,
        wanted_rank: kind_max_identifiable.min(m),
        undetermined,
        held_directions,
        reduced_chi_square,
        inlier,
        experiment_issues: limits.issues.iter().map(ToString::to_string).collect(),
    });
    Ok(CalibrationSummary {
        termination,
        usable,
        usable_reason,
        initial_cost,
        final_cost: ne.cost,
        iterations: it.accepted_steps,
        total_iterations: it.iteration,
        trace: it.trace,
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
        normal_at_solution: finite.then(|| ne.jtj.clone()),
        at_solution,
        sensor_placement,
    })
}

/// The residuals at the solution and their statistics.
struct Fit<'a> {
    residuals: Residuals<'a>,
    statistics: Vec<ResidualStats>,
    /// The bar sums the last pass kept.
    bar_jacobian_sums: Option<Vec<f64>>,
}

impl Fit<'_> {
    /// The statistics, for a robust loss the fit of its inliers (a robust fit is judged on the
    /// readings it treats as Gaussian) with the free set's `rank`, and the rows kept for the
    /// report.
    fn finish(
        self,
        loss: &Loss,
        rank: usize,
    ) -> (Vec<ResidualStats>, Option<InlierFit>, Option<KeptRows>) {
        let inlier = match *loss {
            Loss::Huber { scale } | Loss::Cauchy { scale } => {
                Some(self.residuals.inlier_fit(scale, rank))
            }
            Loss::Squared => None,
        };
        let kept = KeptRows {
            weighted_residuals: self.residuals.into_weighted(),
            bar_jacobian_sums: self.bar_jacobian_sums,
        };
        (self.statistics, inlier, Some(kept))
    }
}

/// The residuals at the solution `p` (what the last pass there kept, else one residual pass)
/// and their statistics; `None` when the solution is not finite.
fn fit_residuals<'a>(
    problem: &'a Problem<'a>,
    p: &[f64],
    finite: bool,
    kept: Option<KeptRows>,
) -> Option<Fit<'a>> {
    if !finite {
        return None;
    }
    let (residuals, bar_jacobian_sums) = match kept {
        Some(k) => (
            Residuals::from_weighted(problem, k.weighted_residuals),
            k.bar_jacobian_sums,
        ),
        None => (Residuals::at(problem, p), None),
    };
    Some(Fit {
        statistics: residuals.statistics(),
        residuals,
        bar_jacobian_sums,
    })
}

/// What the verdict of a solve is judged on.
struct Verdict<'a> {
    options: &'a CalibrationOptions,
    finite: bool,
    termination: Termination,
    dof: usize,
    rank: usize,
    rank_start: usize,
    rank_all_unknowns: usize,
    wanted_rank: usize,
    undetermined: usize,
    held_directions: usize,
    reduced_chi_square: f64,
    inlier: Option<InlierFit>,
    /// What the experiment lacks (`solve::experiment`), said when the rank falls short.
    experiment_issues: Vec<String>,
}

/// Whether the result is usable, and why: converged, as determined at the solution as at the
/// start, identified as far as the data kind allows (if required), residuals at the noise.
fn verdict(v: &Verdict) -> (bool, String) {
    let judged_chi_square = v
        .inlier
        .map_or(v.reduced_chi_square, |f| f.reduced_chi_square);
    let judged_on = v.inlier.map_or(String::new(), |f| {
        format!(
            " on the {} inliers ({} readings beyond the loss scale down-weighted)",
            f.inliers, f.downweighted
        )
    });
    let (rank, rank_start, termination) = (v.rank, v.rank_start, v.termination);
    let (rank_all_unknowns, wanted_rank) = (v.rank_all_unknowns, v.wanted_rank);
    let (undetermined, held_directions) = (v.undetermined, v.held_directions);
    if !v.finite {
        (false, "non-finite parameters or cost".to_string())
    } else if !termination.is_converged() {
        (false, format!("did not converge ({termination:?})"))
    } else if v.dof == 0 {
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
    } else if v.options.require_identified && rank_all_unknowns < wanted_rank {
        (
            false,
            format!(
                "the data determine only {rank_all_unknowns} of the {wanted_rank} parameters \
                 data of this kind can identify: {}; --allow-partial accepts the result with \
                 what the data cannot see held at its start values",
                if v.experiment_issues.is_empty() {
                    "the configurations do not excite every independent parameter (see `kincal \
                     identifiability`)"
                        .to_string()
                } else {
                    v.experiment_issues.join("; ")
                }
            ),
        )
    } else if judged_chi_square.is_nan() || judged_chi_square > v.options.max_reduced_chi_square {
        (
            false,
            format!(
                "residuals far above the noise: reduced chi-square {judged_chi_square:.3}{judged_on} \
                 > {}",
                v.options.max_reduced_chi_square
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
    }
}
