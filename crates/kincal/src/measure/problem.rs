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
use crate::measure::measurement::{Dataset, Observation, ReadingRef};
use crate::measure::residual::{
    BarReading, NoiseSigmas, ballbar_residuals_lanes, weighted_residuals,
};
use crate::measure::station_residual::{Columns, station_rows};
use crate::measure::stations::{CellState, Stations};
use crate::measure::unknowns::{Unknown, UnknownKind, Unknowns};
use crate::model::kinematics::{Chain, Workspace};
use crate::model::lanes::{LANES, LaneFrames};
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
    /// `index` is 0-based; the message counts from 1, as fixture files and the CSV do.
    #[error("{reading}: {field} {} does not exist (the fixture has {available})", .index + 1)]
    BadIndex {
        reading: ReadingRef,
        field: &'static str,
        index: usize,
        available: usize,
    },
    #[error(
        "{reading}: the Jacobian has a non-finite entry for {param} (check its joint readings)"
    )]
    NonFiniteJacobian { reading: ReadingRef, param: String },
    #[error("{reading}: {what}")]
    Stations { reading: ReadingRef, what: String },
    #[error("the data name station {name:?} as station {index}, the set-up has {found:?} there")]
    StationMismatch {
        index: usize,
        name: String,
        found: Option<String>,
    },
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
    /// Stations and fixture points ([`crate::measure::stations`]); `None`: one world frame,
    /// every fixture point known. Needed for socket, distance and prior readings.
    pub stations: Option<&'a Stations>,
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
            stations: None,
        }
    }

    /// Column of the first station unknown (after the model's parameters and bar offsets).
    pub fn first_station_column(&self) -> usize {
        self.model.n_params() + self.n_bar_offsets()
    }

    /// Number of station and fixture-point unknowns.
    pub fn n_station_unknowns(&self) -> usize {
        self.stations.map_or(0, |s| s.n_unknowns())
    }

    /// Frames and points at unknowns `params`.
    pub fn cell_state(&self, params: &[f64]) -> Option<CellState> {
        let st = self.stations?;
        let c0 = self.first_station_column();
        Some(st.state(
            &self.fixture.chucks_mm,
            &self.fixture.spheres_mm,
            &params[c0..c0 + st.n_unknowns()],
        ))
    }

    /// `trial` (= `current` plus a step) with every station rotation re-centred: the step's
    /// rotation part composed onto the current frame ([`Stations::retract`]).
    pub fn retract(&self, current: &[f64], trial: &mut [f64]) {
        if let Some(st) = self.stations {
            let c0 = self.first_station_column();
            let n = st.n_unknowns();
            st.retract(&current[c0..c0 + n], &mut trial[c0..c0 + n]);
        }
    }

    /// Number of unknowns: model parameters, plus one offset per bar if identified.
    pub fn n_params(&self) -> usize {
        self.model.n_params() + self.n_bar_offsets() + self.n_station_unknowns()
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
        Unknowns::with_stations(
            self.model,
            self.fixture,
            self.identify_bar_offsets,
            self.stations,
        )
    }

    /// Unknown `i` (see [`Unknown::of`]).
    pub fn unknown(&self, i: usize) -> Unknown {
        if i < self.first_station_column() {
            Unknown::of(self.model, self.fixture, i)
        } else {
            self.unknowns().get(i).clone()
        }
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
        let (model, data) = (self.model, self.data);
        self.check_unknowns(params)?;
        if data.is_empty() {
            return Err(ProblemError::NoReadings);
        }
        if data.n_joints() != model.n_readings() {
            return Err(ProblemError::JointCount {
                data: data.n_joints(),
                model: model.n_readings(),
            });
        }
        self.check_station_names()?;
        let unknowns = self.stations.map(|_| self.unknowns());
        let mut used = SigmasUsed::default();
        for (i, reading) in data.readings().iter().enumerate() {
            self.check_reading(i, &reading.observation, unknowns.as_ref(), &mut used)?;
        }
        self.check_sigmas(&used)
    }

    /// The number of unknowns `params`, and each a valid value.
    fn check_unknowns(&self, params: &[f64]) -> Result<(), ProblemError> {
        if params.len() != self.n_params() {
            return Err(ProblemError::ParamCount {
                expected: self.n_params(),
                got: params.len(),
            });
        }
        let np_model = self.model.n_params();
        self.model.check_params(&params[..np_model])?;
        for (i, &v) in params.iter().enumerate().skip(np_model) {
            if !v.is_finite() {
                return Err(ProblemError::NotFinite {
                    field: self.param_name(i),
                    value: v,
                });
            }
        }
        Ok(())
    }

    /// Reading `i`'s indices into the fixture and the set-up, and its own values; marks the
    /// noise sigmas it is weighted by in `used`. `unknowns`: the problem's, when it has stations.
    fn check_reading(
        &self,
        i: usize,
        observation: &Observation,
        unknowns: Option<&Unknowns>,
        used: &mut SigmasUsed,
    ) -> Result<(), ProblemError> {
        let fixture = self.fixture;
        let check = |field, index: usize, available: usize| {
            if index < available {
                Ok(())
            } else {
                Err(ProblemError::BadIndex {
                    reading: self.data.reading_ref(i),
                    field,
                    index,
                    available,
                })
            }
        };
        let bad = |what: String| ProblemError::Stations {
            reading: self.data.reading_ref(i),
            what,
        };
        let station = self.data.station(i);
        check(
            "station",
            station,
            self.stations.map_or(1, |s| s.stations().len()),
        )?;
        let socket = |id: usize| {
            self.stations
                .and_then(|st| st.socket_index(station, id))
                .ok_or_else(|| {
                    bad(format!(
                        "socket {id} of station {} is not in the set-up",
                        station + 1
                    ))
                })
        };
        match *observation {
            Observation::BallBar {
                chuck, sphere, bar, ..
            } => {
                check("chuck", chuck, fixture.chucks_mm.len())?;
                check("sphere", sphere, fixture.spheres_mm.len())?;
                if self.identify_bar_offsets {
                    check("bar", bar, fixture.bars.len())?;
                }
                used.ballbar = true;
            }
            Observation::Position { sphere, .. } => {
                check("sphere", sphere, fixture.spheres_mm.len())?;
                used.position = true;
            }
            Observation::Pose { .. } => {
                self.check_pose_station(station).map_err(bad)?;
                used.pose = true
            }
            Observation::Socket { sphere, socket: id } => {
                check("sphere", sphere, fixture.spheres_mm.len())?;
                socket(id)?;
                used.socket = true;
            }
            Observation::Distance {
                a,
                b,
                length_mm,
                sigma_mm,
            } => {
                if socket(a)? == socket(b)? {
                    return Err(bad("a distance joins two different sockets".into()));
                }
                if !(length_mm.is_finite() && sigma_mm > 0.0 && sigma_mm.is_finite()) {
                    return Err(bad(format!(
                        "distance {length_mm} mm, sigma {sigma_mm} mm: want finite values and a positive sigma"
                    )));
                }
            }
            Observation::Prior {
                unknown,
                value,
                sigma,
            } => {
                let list =
                    unknowns.ok_or_else(|| bad("a prior needs the stations' set-up".into()))?;
                check("unknown", unknown, list.len())?;
                check_prior(list, unknown, value, sigma).map_err(bad)?;
            }
        }
        Ok(())
    }

    /// Pose readings are in the world frame: their station must be known and at the identity.
    fn check_pose_station(&self, station: usize) -> Result<(), String> {
        if let Some(st) = self.stations {
            let s = &st.stations()[station];
            let f = &s.world_from_station;
            if s.unknown
                || f.translation_mm.norm() > 0.0
                || f.rotation != nalgebra::Matrix3::identity()
            {
                return Err(
                    "pose readings are in the world frame: their station must be known and at the identity".into(),
                );
            }
        }
        Ok(())
    }

    /// Every noise sigma the readings are weighted by is in range.
    fn check_sigmas(&self, used: &SigmasUsed) -> Result<(), ProblemError> {
        let s = &self.sigmas;
        let sigmas: [(&'static str, f64, bool); 5] = [
            ("ballbar_mm", s.ballbar_mm, used.ballbar),
            ("position_mm", s.position_mm, used.position),
            ("pose_position_mm", s.pose_position_mm, used.pose),
            ("pose_orientation_deg", s.pose_orientation_deg, used.pose),
            ("socket_mm", s.socket_mm, used.socket),
        ];
        for (field, value, in_use) in sigmas {
            if in_use && !crate::NoiseSigmas::in_range(value) {
                return Err(ProblemError::BadSigma { field, value });
            }
        }
        Ok(())
    }

    /// The data's station names must be the set-up's first stations, in order.
    fn check_station_names(&self) -> Result<(), ProblemError> {
        let names = &self.data.station_names;
        let found = |k: usize| {
            self.stations
                .and_then(|s| s.stations().get(k))
                .map(|s| s.name.clone())
        };
        for (index, name) in names.iter().enumerate() {
            if found(index).as_deref() != Some(name.as_str()) {
                return Err(ProblemError::StationMismatch {
                    index,
                    name: name.clone(),
                    found: found(index),
                });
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
        p.resize(self.first_station_column(), 0.0);
        if let Some(st) = self.stations {
            p.extend(st.initial_values(&self.fixture.chucks_mm, &self.fixture.spheres_mm));
        }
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
        if let Some(st) = self.stations {
            self.evaluate_station_rows(
                st, chain, ws, params, range, residuals, jacobian, row_stride,
            );
            return;
        }
        let np_model = self.model.n_params();
        debug_assert!(row_stride >= self.n_params());
        let want_jac = jacobian.is_some();
        let offset = |bar: Option<usize>, r: f64| match bar {
            // The offset adds to the measured length: d(computed)/d(offset) = -1.
            Some(b) => r + params[np_model + b] / self.sigmas.ballbar_mm,
            None => r,
        };
        let bar_column = |row: &mut [f64], bar: Option<usize>| {
            if let Some(b) = bar {
                row[np_model + b] = -1.0 / self.sigmas.ballbar_mm;
            }
        };
        let mut r = [0.0; 6];
        let mut rows = vec![0.0; 6 * np_model];
        let mut frames = LaneFrames::new(chain);
        let mut i = range.start;
        while i < range.end {
            if let Some(bars) = self.bar_lanes(i, range.end) {
                let mut r4 = [0.0; LANES];
                // The lanes write their rows in place, after the rows so far.
                let mut block = jacobian.as_deref_mut().map(|jac| {
                    let start = jac.len();
                    jac.resize(start + LANES * row_stride, 0.0);
                    &mut jac[start..]
                });
                ballbar_residuals_lanes(
                    chain,
                    &mut frames,
                    self.fixture,
                    &self.sigmas,
                    std::array::from_fn(|k| self.data.q(i + k)),
                    &bars.map(|b| b.0),
                    &mut r4,
                    block.as_deref_mut().map(|b| (b, row_stride)),
                );
                for (k, (_, bar)) in bars.iter().enumerate() {
                    residuals.push(offset(*bar, r4[k]));
                    if let Some(b) = block.as_deref_mut() {
                        bar_column(&mut b[k * row_stride..(k + 1) * row_stride], *bar);
                    }
                }
                i += LANES;
                continue;
            }
            let obs = &self.data.reading(i).observation;
            let n = weighted_residuals(
                chain,
                ws,
                self.fixture,
                &self.sigmas,
                self.data.q(i),
                obs,
                &mut r,
                want_jac.then_some(&mut rows[..]),
            );
            let bar = self.bar_offset_column(obs);
            residuals.push(offset(bar, r[0]));
            residuals.extend_from_slice(&r[1..n]);
            if let Some(jac) = jacobian.as_deref_mut() {
                for row in rows[..n * np_model].chunks_exact(np_model) {
                    let start = jac.len();
                    jac.extend_from_slice(row);
                    jac.resize(start + row_stride, 0.0);
                    bar_column(&mut jac[start..], bar);
                }
            }
            i += 1;
        }
    }

    /// The bar whose offset column reading `obs` has, if bar offsets are unknowns.
    fn bar_offset_column(&self, obs: &Observation) -> Option<usize> {
        match *obs {
            Observation::BallBar { bar, .. } if self.identify_bar_offsets => Some(bar),
            _ => None,
        }
    }

    /// Readings `i..i + LANES` (all before `end`) when every one is a ball-bar reading: each one's
    /// chuck, sphere and length, and its bar offset column.
    fn bar_lanes(&self, i: usize, end: usize) -> Option<[(BarReading, Option<usize>); LANES]> {
        if i + LANES > end {
            return None;
        }
        let mut out = [(
            BarReading {
                chuck: 0,
                sphere: 0,
                length_mm: 0.0,
            },
            None,
        ); LANES];
        for (k, slot) in out.iter_mut().enumerate() {
            let obs = &self.data.reading(i + k).observation;
            let Observation::BallBar {
                chuck,
                sphere,
                length_mm,
                ..
            } = *obs
            else {
                return None;
            };
            *slot = (
                BarReading {
                    chuck,
                    sphere,
                    length_mm,
                },
                self.bar_offset_column(obs),
            );
        }
        Some(out)
    }

    /// [`Problem::evaluate_rows_strided`] with stations: every reading through
    /// [`station_rows`], pose readings through the plain path.
    #[allow(clippy::too_many_arguments)]
    fn evaluate_station_rows(
        &self,
        st: &Stations,
        chain: &Chain,
        ws: &mut Workspace,
        params: &[f64],
        range: Range<usize>,
        residuals: &mut Vec<f64>,
        mut jacobian: Option<&mut Vec<f64>>,
        row_stride: usize,
    ) {
        let np_model = self.model.n_params();
        let state = self.cell_state(params).expect("stations");
        let mut r = [0.0; 6];
        let mut rows = vec![0.0; 6 * np_model];
        for i in range {
            let obs = &self.data.reading(i).observation;
            let q = self.data.q(i);
            let cols = Columns {
                stations: st,
                first: self.first_station_column(),
                bar_offset: match *obs {
                    Observation::BallBar { bar, .. } if self.identify_bar_offsets => {
                        Some(np_model + bar)
                    }
                    _ => None,
                },
                stride: row_stride,
            };
            let dim = obs.dim();
            let jac_block = jacobian.as_deref_mut().map(|jac| {
                let start = jac.len();
                jac.resize(start + dim * row_stride, 0.0);
                start
            });
            let jac_rows = match (jac_block, jacobian.as_deref_mut()) {
                (Some(start), Some(jac)) => Some(&mut jac[start..]),
                _ => None,
            };
            let n = station_rows(
                chain,
                ws,
                &state,
                &cols,
                &self.sigmas,
                q,
                self.data.station(i),
                obs,
                params,
                &mut r,
                jac_rows,
            );
            if n.is_none() {
                // A pose reading: the model's rows alone.
                let want = jac_block.is_some();
                weighted_residuals(
                    chain,
                    ws,
                    self.fixture,
                    &self.sigmas,
                    q,
                    obs,
                    &mut r,
                    want.then_some(&mut rows[..]),
                );
                if let (Some(start), Some(jac)) = (jac_block, jacobian.as_deref_mut()) {
                    for k in 0..dim {
                        let at = start + k * row_stride;
                        jac[at..at + np_model]
                            .copy_from_slice(&rows[k * np_model..(k + 1) * np_model]);
                    }
                }
            }
            residuals.extend_from_slice(&r[..dim]);
        }
    }
}

/// Which noise sigmas the readings are weighted by.
#[derive(Default)]
struct SigmasUsed {
    ballbar: bool,
    position: bool,
    /// Both pose sigmas (position mm, orientation deg).
    pose: bool,
    socket: bool,
}

/// A prior of `value` with `sigma` on unknown `unknown` (an index into `list`): not on a
/// station's rotation, finite, with a positive sigma.
fn check_prior(list: &Unknowns, unknown: usize, value: f64, sigma: f64) -> Result<(), String> {
    if let UnknownKind::StationFrame { axis, .. } = list.get(unknown).kind
        && axis >= 3
    {
        return Err(format!(
            "{}: priors on a station's rotation are not supported",
            list.name(unknown)
        ));
    }
    if !(value.is_finite() && sigma > 0.0 && sigma.is_finite()) {
        return Err(format!(
            "prior on {}: value {value}, sigma {sigma}: want finite values and a positive sigma",
            list.name(unknown)
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measure::measurement::Reading;
    use crate::samples::{paper_fixture, puma560};
    use nalgebra::Vector3;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Runs of ball-bar readings go four at a time, the rest one at a time: the rows of a range
    /// are those of its readings evaluated alone, bit for bit, bar offsets and padding included.
    #[test]
    fn rows_of_a_range_are_those_of_its_readings_one_by_one() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let model = puma560();
        let mut fixture = paper_fixture();
        fixture.bars.push(fixture.bars[0].clone());
        let mut data = Dataset::new(6);
        for i in 0..61 {
            let q: Vec<f64> = (0..6).map(|_| rng.random_range(-150.0..150.0)).collect();
            let observation = if i % 9 == 4 {
                Observation::Position {
                    sphere: i % 3,
                    position_mm: Vector3::new(100.0, -200.0, 300.0),
                }
            } else {
                Observation::BallBar {
                    chuck: i % 3,
                    sphere: (i / 3) % 3,
                    bar: i % 2,
                    length_mm: rng.random_range(400.0..500.0),
                }
            };
            data.push(
                &q,
                Reading {
                    pose_id: i as u64,
                    observation,
                },
            );
        }
        for offsets in [false, true] {
            let mut problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
            problem.identify_bar_offsets = offsets;
            let mut params = problem.initial_params();
            for v in &mut params[model.n_params()..] {
                *v = rng.random_range(-0.5..0.5);
            }
            params[9] += 0.3;
            let chain = problem.chain(&params);
            let mut ws = Workspace::new(&chain);
            let stride = problem.n_params() + 3;
            let (mut r, mut jac) = (Vec::new(), Vec::new());
            let range = 2..data.len();
            problem.evaluate_rows_strided(
                &chain,
                &mut ws,
                &params,
                range.clone(),
                &mut r,
                Some(&mut jac),
                stride,
            );
            let (mut r1, mut jac1) = (Vec::new(), Vec::new());
            for i in range {
                problem.evaluate_rows_strided(
                    &chain,
                    &mut ws,
                    &params,
                    i..i + 1,
                    &mut r1,
                    Some(&mut jac1),
                    stride,
                );
            }
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&r), bits(&r1), "residuals, offsets {offsets}");
            assert_eq!(bits(&jac), bits(&jac1), "rows, offsets {offsets}");
            // Without rows, the same residuals.
            let mut r0 = Vec::new();
            problem.evaluate_rows_strided(&chain, &mut ws, &params, 2..61, &mut r0, None, stride);
            assert_eq!(bits(&r0), bits(&r1));
            // The offset's column and value are there.
            if offsets {
                let first_bar_row = &jac[..stride];
                let sigma = problem.sigmas.ballbar_mm;
                assert!(first_bar_row[model.n_params()..].contains(&(-1.0 / sigma)));
            }
        }
    }
}
