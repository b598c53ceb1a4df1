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
use crate::measure::unknowns::{Unknown, Unknowns};
use crate::model::kinematics::{Chain, Workspace};
use crate::model::{FreeSet, Model, ModelError, Unit};

/// Why a problem's data, set-up or unknowns cannot be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProblemError {
    #[error("no readings: an empty data set identifies nothing")]
    NoReadings,
    #[error("the data have {data} joint readings per row but the model has {model} joints")]
    JointCount { data: usize, model: usize },
    #[error("expected {expected} unknowns, got {got}")]
    ParamCount { expected: usize, got: usize },
    #[error("parameters: {0}")]
    Model(#[from] ModelError),
    #[error("unknown {field} = {value} is not finite")]
    NotFinite { field: String, value: f64 },
    #[error("noise sigma {field} = {value} is outside the accepted range [1e-6, 1e3] (mm or deg)")]
    BadSigma { field: &'static str, value: f64 },
    #[error("reading {reading}: {field} {index} does not exist (the fixture has {available})")]
    BadIndex {
        reading: usize,
        field: &'static str,
        index: usize,
        available: usize,
    },
    #[error(
        "reading {reading}: the Jacobian has a non-finite entry for {param} (check its joint readings)"
    )]
    NonFiniteJacobian { reading: usize, param: String },
}

/// The residual rows of one reading.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RowBlock {
    /// Index of the reading in the data set.
    pub reading: usize,
    /// Its first scalar residual row.
    pub first_row: usize,
    /// Its number of rows (1 ball-bar, 3 position, 6 pose).
    pub rows: usize,
}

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

    /// The unknowns, with names, units and kinds ([`Unknowns`]).
    pub fn unknowns(&self) -> Unknowns {
        Unknowns::new(self.model, self.fixture, self.identify_bar_offsets)
    }

    /// Unknown `i` (see [`Unknown::of`]).
    pub fn unknown(&self, i: usize) -> Unknown {
        Unknown::of(self.model, self.fixture, i)
    }

    /// Name of unknown `i`: a model parameter name (link rotations by their chart name, `L3.rz`;
    /// see [`crate::model::chart`]), or `bar460.offset` for a bar offset.
    pub fn param_name(&self, i: usize) -> String {
        self.unknown(i).name
    }

    /// Unit of unknown `i`.
    pub fn param_unit(&self, i: usize) -> Unit {
        self.unknown(i).unit
    }

    /// Index of the unknown named `name` (a chart name `L3.rz`, a model parameter name such as
    /// `L3.alpha` for the same unknown, or `bar460.offset`).
    pub fn find_param(&self, name: &str) -> Option<usize> {
        crate::model::chart::find_unknown(self.model, name).or_else(|| {
            (self.model.n_params()..self.n_params()).find(|&i| self.param_name(i) == name)
        })
    }

    /// The free set the model file declares ([`Unknowns::declared_free`]).
    pub fn declared_free(&self) -> FreeSet {
        self.model.free_set().resized(self.n_params())
    }

    /// Checks the data, the set-up and unknowns `params` before any evaluation, so that bad
    /// input gives an error rather than a panic or a NaN.
    pub fn check(&self, params: &[f64]) -> Result<(), ProblemError> {
        let (model, fixture, data) = (self.model, self.fixture, self.data);
        if params.len() != self.n_params() {
            return Err(ProblemError::ParamCount {
                expected: self.n_params(),
                got: params.len(),
            });
        }
        let np_model = model.n_params();
        model.check_params(&params[..np_model])?;
        for (i, &v) in params.iter().enumerate().skip(np_model) {
            if !v.is_finite() {
                return Err(ProblemError::NotFinite {
                    field: self.param_name(i),
                    value: v,
                });
            }
        }
        if data.is_empty() {
            return Err(ProblemError::NoReadings);
        }
        if data.n_joints() != model.n_readings() {
            return Err(ProblemError::JointCount {
                data: data.n_joints(),
                model: model.n_readings(),
            });
        }
        let mut used = [false; 3];
        for (i, reading) in data.readings().iter().enumerate() {
            let check = |field, index: usize, available: usize| {
                if index < available {
                    Ok(())
                } else {
                    Err(ProblemError::BadIndex {
                        reading: i,
                        field,
                        index,
                        available,
                    })
                }
            };
            match reading.observation {
                Observation::BallBar {
                    chuck, sphere, bar, ..
                } => {
                    check("chuck", chuck, fixture.chucks_mm.len())?;
                    check("sphere", sphere, fixture.spheres_mm.len())?;
                    if self.identify_bar_offsets {
                        check("bar", bar, fixture.bars.len())?;
                    }
                    used[0] = true;
                }
                Observation::Position { sphere, .. } => {
                    check("sphere", sphere, fixture.spheres_mm.len())?;
                    used[1] = true;
                }
                Observation::Pose { .. } => used[2] = true,
            }
        }
        let s = &self.sigmas;
        let sigmas: [(&'static str, f64, bool); 4] = [
            ("ballbar_mm", s.ballbar_mm, used[0]),
            ("position_mm", s.position_mm, used[1]),
            ("pose_position_mm", s.pose_position_mm, used[2]),
            ("pose_orientation_deg", s.pose_orientation_deg, used[2]),
        ];
        for (field, value, in_use) in sigmas {
            if in_use && !crate::NoiseSigmas::in_range(value) {
                return Err(ProblemError::BadSigma { field, value });
            }
        }
        Ok(())
    }

    /// The readings behind residual rows: reading index, its first row and its row count, in
    /// order (the one map from rows back to readings).
    pub fn row_blocks(&self) -> impl Iterator<Item = RowBlock> + '_ {
        let mut row = 0;
        self.data
            .readings()
            .iter()
            .enumerate()
            .map(move |(reading, r)| {
                let rows = r.observation.dim();
                let block = RowBlock {
                    reading,
                    first_row: row,
                    rows,
                };
                row += rows;
                block
            })
    }

    /// The reading whose residual rows include row `row`.
    pub fn reading_of_row(&self, row: usize) -> Option<usize> {
        self.row_blocks()
            .find(|b| row < b.first_row + b.rows)
            .map(|b| b.reading)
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
