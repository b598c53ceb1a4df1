//! A calibration problem: a model's structure, the set-up, the data and the noise weights, with
//! the residual rows evaluated in chunks of readings (the building block of the solver, the
//! identifiability analysis and the uncertainty figures).
//!
//! The unknowns are the model's parameters (flat layout of [`crate::model`]) followed, when
//! `identify_bar_offsets` is set, by one length offset (mm) per ball-bar: the true centre-to-centre
//! length is `reading + offset`, for the bar's reference is only known to the accuracy of its
//! setting.

use std::ops::Range;

use crate::measure::fixture::Fixture;
use crate::measure::measurement::{Dataset, Observation};
use crate::measure::residual::{NoiseSigmas, weighted_residuals};
use crate::model::Model;
use crate::model::kinematics::{Chain, Workspace};

/// Everything a solve needs, borrowed.
#[derive(Clone, Copy, Debug)]
pub struct Problem<'a> {
    /// The model whose structure (joints, kinds) is calibrated; its values are the start.
    pub model: &'a Model,
    pub fixture: &'a Fixture,
    pub data: &'a Dataset,
    pub sigmas: NoiseSigmas,
    /// Also estimate one length offset (mm) per bar.
    pub identify_bar_offsets: bool,
}

impl<'a> Problem<'a> {
    pub fn new(
        model: &'a Model,
        fixture: &'a Fixture,
        data: &'a Dataset,
        sigmas: NoiseSigmas,
    ) -> Problem<'a> {
        Problem {
            model,
            fixture,
            data,
            sigmas,
            identify_bar_offsets: false,
        }
    }

    /// Number of unknowns: model parameters, plus one offset per bar if identified.
    pub fn n_params(&self) -> usize {
        self.model.n_params() + self.n_bar_offsets()
    }

    pub fn n_bar_offsets(&self) -> usize {
        if self.identify_bar_offsets {
            self.fixture.bars.len()
        } else {
            0
        }
    }

    /// Name of unknown `i`: a model parameter name (link rotations by their chart name, `L3.rz`;
    /// see [`crate::model::chart`]), or `bar460.offset` for a bar offset.
    pub fn param_name(&self, i: usize) -> String {
        let m = self.model.n_params();
        if i < m {
            crate::model::chart::unknown_name(self.model, i)
        } else {
            format!("{}.offset", self.fixture.bars[i - m].name)
        }
    }

    /// Index of the unknown named `name` (a chart name `L3.rz`, a model parameter name such as
    /// `L3.alpha` for the same unknown, or `bar460.offset`).
    pub fn find_param(&self, name: &str) -> Option<usize> {
        crate::model::chart::find_unknown(self.model, name).or_else(|| {
            (self.model.n_params()..self.n_params()).find(|&i| self.param_name(i) == name)
        })
    }

    /// The starting unknowns: the model's values and zero bar offsets.
    pub fn initial_params(&self) -> Vec<f64> {
        let mut p = self.model.params().to_vec();
        p.resize(self.n_params(), 0.0);
        p
    }

    /// Total scalar residuals.
    pub fn n_residuals(&self) -> usize {
        self.data.n_residuals()
    }

    /// Builds the per-update cache for unknowns `params`.
    pub fn chain(&self, params: &[f64]) -> Chain {
        assert_eq!(params.len(), self.n_params(), "unknown count");
        Chain::with_params(self.model, &params[..self.model.n_params()])
    }

    /// Appends the weighted residuals of readings `range` to `residuals` and, if `jacobian` is
    /// given, their rows (row-major, `n_params()` per row) to it. `params` are the unknowns the
    /// `chain` was built from (bar offsets are read from its tail).
    pub fn evaluate_rows(
        &self,
        chain: &Chain,
        ws: &mut Workspace,
        params: &[f64],
        range: Range<usize>,
        residuals: &mut Vec<f64>,
        jacobian: Option<&mut Vec<f64>>,
    ) {
        self.evaluate_rows_strided(
            chain,
            ws,
            params,
            range,
            residuals,
            jacobian,
            self.n_params(),
        );
    }

    /// [`Problem::evaluate_rows`] with Jacobian rows `row_stride >= n_params()` apart, the tail
    /// of each row zero: the accumulation kernel's padded layout, written in place.
    pub(crate) fn evaluate_rows_strided(
        &self,
        chain: &Chain,
        ws: &mut Workspace,
        params: &[f64],
        range: Range<usize>,
        residuals: &mut Vec<f64>,
        mut jacobian: Option<&mut Vec<f64>>,
        row_stride: usize,
    ) {
        let np_model = self.model.n_params();
        debug_assert!(row_stride >= self.n_params());
        let mut r = [0.0; 6];
        let mut rows = vec![0.0; 6 * np_model];
        for i in range {
            let obs = &self.data.reading(i).observation;
            let q = self.data.q(i);
            let want_jac = jacobian.is_some();
            let n = weighted_residuals(
                chain,
                ws,
                self.fixture,
                &self.sigmas,
                q,
                obs,
                &mut r,
                want_jac.then_some(&mut rows[..]),
            );
            let bar = match *obs {
                Observation::BallBar { bar, .. } if self.identify_bar_offsets => Some(bar),
                _ => None,
            };
            if let Some(b) = bar {
                r[0] += params[np_model + b] / self.sigmas.ballbar_mm;
            }
            residuals.extend_from_slice(&r[..n]);
            if let Some(jac) = jacobian.as_deref_mut() {
                for k in 0..n {
                    jac.extend_from_slice(&rows[k * np_model..(k + 1) * np_model]);
                    let start = jac.len();
                    jac.resize(start + (row_stride - np_model), 0.0);
                    if let Some(b) = bar {
                        // The offset adds to the measured length: d(computed)/d(offset) = -1.
                        jac[start + b] = -1.0 / self.sigmas.ballbar_mm;
                    }
                }
            }
        }
    }
}
