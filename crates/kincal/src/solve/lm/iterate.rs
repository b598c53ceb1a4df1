//! The Levenberg-Marquardt iterations: damped steps in scaled chart coordinates, accepted
//! or not, until a test ends them.

use nalgebra::{DMatrix, DVector};

use super::options::CalibrationOptions;
use super::summary::{IterationRecord, Termination};
use crate::measure::problem::Problem;
use crate::model::FreeSet;
use crate::model::chart::retract;
use crate::solve::normal::{
    NormalEquations, accumulate, accumulate_free, accumulate_keeping, accumulate_with_factor,
    evaluate_cost,
};
use crate::solve::null_projection::NullConstraint;
use crate::solve::rank::NORMAL_EQUATIONS_FLOOR;
use crate::solve::rank::{RankOptions, ScaledFactor};
use crate::solve::timing::Progress;

/// A trial whose predicted decrease is within this factor of the function tolerance is taken
/// for the last step and evaluated over every column (see `calibrate_on_pool`).
const LAST_STEP_GUESS: f64 = 1e3;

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

/// The fixed inputs of the iterations.
pub(super) struct Lm<'a> {
    pub(super) problem: &'a Problem<'a>,
    pub(super) options: &'a CalibrationOptions,
    pub(super) free: &'a FreeSet,
    pub(super) free_idx: &'a [usize],
    /// Whether every unknown is free (then every pass has all columns).
    pub(super) all_free: bool,
    /// What the last-step guess's pass builds besides the normal equations.
    pub(super) end_pass: EndPass,
    pub(super) null_constraint: Option<NullConstraint>,
}

/// What the pass of the step that looks like the last one builds, for the figures at the
/// solution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum EndPass {
    /// The normal equations only.
    Plain,
    /// And the rows' residuals and bar sums.
    KeepRows,
    /// And those rows and the rank service's factor (the free set's `J^T J` alone does not
    /// decide the uncertainty figures).
    Factor,
}

/// The state of the iterations.
pub(super) struct Iterate {
    pub(super) p: Vec<f64>,
    pub(super) ne: NormalEquations,
    /// Whether `ne` holds every column (the rank over every unknown needs them).
    pub(super) ne_full: bool,
    /// The rank service's factor at `p`, when the pass that gave `ne` built it (the last-step
    /// guess): the end's ranks and the uncertainty figures need no pass of their own.
    pub(super) factor: Option<ScaledFactor>,
    /// Running maximum of the free diagonal of `J^T J` (Marquardt's scaling).
    pub(super) dmax: Vec<f64>,
    pub(super) lambda: f64,
    pub(super) trace: Vec<IterationRecord>,
    pub(super) accepted_steps: usize,
    pub(super) last_accepted: bool,
    pub(super) iteration: usize,
}

impl Iterate {
    /// The state at the start `p`, with its normal equations `ne` over every column.
    pub(super) fn at_start(
        p: Vec<f64>,
        ne: NormalEquations,
        lambda: f64,
        free_idx: &[usize],
    ) -> Self {
        Iterate {
            dmax: free_idx.iter().map(|&j| ne.jtj[(j, j)]).collect(),
            trace: vec![IterationRecord {
                iteration: 0,
                cost: ne.cost,
                lambda,
                step_norm_scaled: 0.0,
                accepted: true,
                gradient_max_norm: gradient_measure(&ne, free_idx),
            }],
            p,
            ne,
            ne_full: true,
            factor: None,
            lambda,
            accepted_steps: 0,
            last_accepted: true,
            iteration: 0,
        }
    }
}

/// A trial point and what the linear model promised for it.
struct Trial {
    params: Vec<f64>,
    step_norm_scaled: f64,
    predicted_decrease: f64,
}

impl<'a> Lm<'a> {
    /// The iterations' inputs; the directions the data do not determine at the start (`ne`)
    /// are held there.
    pub(super) fn new(
        problem: &'a Problem<'a>,
        options: &'a CalibrationOptions,
        (free, free_idx): (&'a FreeSet, &'a [usize]),
        end_pass: EndPass,
        ne: &NormalEquations,
    ) -> Self {
        // J^T J resolves no null direction below its floor (rounding squares the condition).
        let null_tol = options.rank_tolerance.max(NORMAL_EQUATIONS_FLOOR);
        Lm {
            problem,
            options,
            free,
            free_idx,
            all_free: free_idx.len() == free.len(),
            end_pass,
            null_constraint: NullConstraint::at_start(ne, free_idx, null_tol),
        }
    }
}

impl Lm<'_> {
    /// The normal equations at `at`: the free columns only, unless `full`. A trial that looks
    /// like the last one (its predicted decrease near the tolerance) gets all columns and what
    /// [`EndPass`] asks, so that the last pass usually serves the end's ranks and the
    /// figures at the solution too.
    fn normal(&self, at: &[f64], full: bool) -> (NormalEquations, Option<ScaledFactor>) {
        let loss = &self.options.loss;
        if full && self.end_pass == EndPass::Factor {
            let opts = RankOptions {
                rank_tolerance: self.options.rank_tolerance,
                ..RankOptions::default()
            };
            accumulate_with_factor(self.problem, at, loss, &opts)
        } else if full && self.end_pass == EndPass::KeepRows {
            (accumulate_keeping(self.problem, at, loss), None)
        } else if full || self.all_free {
            (accumulate(self.problem, at, loss), None)
        } else {
            let ne = accumulate_free(self.problem, at, loss, self.free.free_mask());
            (ne, None)
        }
    }

    /// Runs the iterations from `it` until a test ends them.
    pub(super) fn run(
        &self,
        it: &mut Iterate,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Termination {
        while it.iteration < self.options.max_iterations {
            progress(Progress::Iteration {
                iteration: it.iteration + 1,
                cost: it.ne.cost,
            });
            if let Some(t) = self.iterate(it) {
                return t;
            }
        }
        Termination::MaxIterations
    }

    /// One iteration: a trial step, accepted or not; `Some` when a test ends the solve.
    fn iterate(&self, it: &mut Iterate) -> Option<Termination> {
        let o = self.options;
        let gradient = gradient_measure(&it.ne, self.free_idx);
        if it.ne.cost == 0.0 {
            return Some(Termination::FunctionTolerance);
        }
        if gradient <= o.gradient_tolerance {
            return Some(Termination::GradientTolerance);
        }
        it.iteration += 1;
        let trial = match self.trial(it) {
            Ok(Some(t)) => t,
            Ok(None) => {
                // No factorisation: the record keeps the current cost and a zero step.
                it.trace.push(IterationRecord {
                    iteration: it.iteration,
                    cost: it.ne.cost,
                    lambda: it.lambda,
                    step_norm_scaled: 0.0,
                    accepted: false,
                    gradient_max_norm: gradient,
                });
                it.last_accepted = false;
                return self.raise_lambda(it);
            }
            Err(t) => return Some(t),
        };
        let full = trial.predicted_decrease <= LAST_STEP_GUESS * o.function_tolerance * it.ne.cost;
        let (trial_cost, trial_ne) = if it.last_accepted {
            let t = self.normal(&trial.params, full);
            // A trial whose normal equations are not finite cannot be accepted.
            let cost = if finite_normal(&t.0) {
                t.0.cost
            } else {
                f64::INFINITY
            };
            (cost, Some(t))
        } else {
            let cost = evaluate_cost(self.problem, &trial.params, &o.loss).cost;
            (cost, None)
        };
        let decrease = it.ne.cost - trial_cost;
        let accept = trial_cost.is_finite()
            && decrease > 0.0
            && decrease >= o.min_relative_decrease * trial.predicted_decrease;
        it.trace.push(IterationRecord {
            iteration: it.iteration,
            cost: trial_cost,
            lambda: it.lambda,
            step_norm_scaled: trial.step_norm_scaled,
            accepted: accept,
            gradient_max_norm: gradient,
        });
        if !accept {
            it.last_accepted = false;
            // A rejected step that changes the cost by less than the tolerance either way: the
            // cost is at its floor of rounding.
            if trial_cost.is_finite() && decrease.abs() <= o.function_tolerance * it.ne.cost {
                return Some(Termination::FunctionTolerance);
            }
            return self.raise_lambda(it);
        }
        let old_cost = it.ne.cost;
        let (t, factor) = trial_ne.unwrap_or_else(|| self.normal(&trial.params, full));
        if !finite_normal(&t) {
            return Some(Termination::NonFinite);
        }
        it.p = trial.params;
        it.ne = t;
        it.factor = factor;
        it.ne_full = full || self.all_free;
        it.accepted_steps += 1;
        it.last_accepted = true;
        for (d, &j) in it.dmax.iter_mut().zip(self.free_idx) {
            *d = d.max(it.ne.jtj[(j, j)]);
        }
        it.lambda = (it.lambda * o.lambda_decrease).max(o.min_lambda);
        (decrease <= o.function_tolerance * old_cost).then_some(Termination::FunctionTolerance)
    }

    /// The damped step from `it.p`: `Ok(None)` when the damped system does not factor, `Err`
    /// when a test ends the solve before the trial is evaluated.
    fn trial(&self, it: &Iterate) -> Result<Option<Trial>, Termination> {
        let o = self.options;
        let (mut a, mut g, s) = scaled_free_system(&it.ne, self.free_idx, &it.dmax);
        let projector = self
            .null_constraint
            .as_ref()
            .map(|c| c.restrict(&mut a, &mut g, &s));
        for i in 0..a.nrows() {
            a[(i, i)] += it.lambda;
        }
        let Some(chol) = a.cholesky() else {
            return Ok(None);
        };
        let mut y = chol.solve(&g);
        if let Some(p) = &projector {
            p.apply(&mut y);
        }
        let p = &it.p;
        let mut params = p.clone();
        let mut step = vec![0.0; p.len()];
        let mut dp_norm2 = 0.0;
        let mut p_norm2 = 0.0;
        for (k, &j) in self.free_idx.iter().enumerate() {
            let dp = y[k] * s[k];
            step[j] = dp;
            dp_norm2 += dp * dp;
            p_norm2 += p[j] * p[j];
        }
        // The step is in chart coordinates, re-centred on `p` (model::chart).
        retract(self.problem.model, &mut params, &step);
        self.problem.retract(p, &mut params);
        let ptol = o.parameter_tolerance;
        if dp_norm2.sqrt() <= ptol * (p_norm2.sqrt() + ptol) {
            return Err(Termination::ParameterTolerance);
        }
        if params.iter().any(|v| !v.is_finite()) {
            return Err(Termination::NonFinite);
        }
        // Predicted decrease of the linear model: 1/2 (y^T g + lambda |y|^2). When even the
        // model promises less than the function tolerance, the solve has converged (and the
        // trial need not be evaluated).
        let predicted_decrease = 0.5 * (y.dot(&g) + it.lambda * y.norm_squared());
        if predicted_decrease <= o.function_tolerance * it.ne.cost {
            return Err(Termination::FunctionTolerance);
        }
        Ok(Some(Trial {
            params,
            step_norm_scaled: y.norm(),
            predicted_decrease,
        }))
    }

    fn raise_lambda(&self, it: &mut Iterate) -> Option<Termination> {
        it.lambda *= self.options.lambda_increase;
        (it.lambda > self.options.max_lambda).then_some(Termination::LambdaOverflow)
    }
}

fn finite_normal(ne: &NormalEquations) -> bool {
    ne.jtj.iter().chain(ne.jtr.iter()).all(|v| v.is_finite())
}
