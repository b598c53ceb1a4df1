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

/// One LM iteration, for the trace the demo prints.
#[derive(Clone, Debug, Serialize)]
pub struct TraceRow {
    pub iteration: usize,
    pub cost: f64,
    pub lambda: f64,
    pub step_norm: f64,
    pub accepted: bool,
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
    pub trace: Vec<TraceRow>,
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
