//! What a solve did and found ([`CalibrationSummary`]), with its text reports.

use std::fmt::Write as _;

use serde::Serialize;

use crate::model::FreeSet;
use crate::solve::diagnostics::{InlierFit, ResidualStats};
use crate::solve::loss::Loss;
use crate::solve::normal::KeptRows;
use crate::solve::placement::SensorPlacement;
use crate::solve::rank::ScaledFactor;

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
    /// The scaled factor at the solution, when the ranks needed one or the last pass built it
    /// ([`crate::solve::lm::calibrate_from`]); `None` when the normal equations decided the
    /// ranks, or the solution is not finite. The uncertainty figures reuse it.
    #[serde(skip)]
    pub factor: Option<ScaledFactor>,
    /// `J^T J` over every unknown at the solution (loss-corrected, interface units); `None`
    /// when the solution is not finite. Where no factor was built, the uncertainty figures come
    /// from it when it decides them as well
    /// ([`crate::solve::uncertainty::uncertainty_from_normal`]).
    #[serde(skip)]
    pub normal_at_solution: Option<nalgebra::DMatrix<f64>>,
    /// The residuals at the solution (and the bars' Jacobian sums, when its last pass kept
    /// them), which the residual figures reuse; `None` when the solution is not finite.
    #[serde(skip)]
    pub at_solution: Option<KeptRows>,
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
