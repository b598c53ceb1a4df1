//! Systematic residuals: whether one bar's (or one station's) readings sit off the fit as a
//! group, the sign of a bar whose reference length is wrong or a set-up that moved.
//!
//! For a bar the test is the score test of its length offset: the mean of its residuals against
//! their scatter, with the part the free unknowns already absorb (a common length shift the link
//! lengths can take) taken out. Its figure is the offset freeing it would find (mm), with its
//! standard deviation; a bar whose offset the free unknowns absorb whole is "not testable". For
//! a station it is the mean 3-D residual of its readings against their scatter.

use std::ops::Range;

use nalgebra::{DVector, Vector3};
use rayon::prelude::*;
use serde::Serialize;

use crate::measure::measurement::Observation;
use crate::measure::problem::Problem;
use crate::model::kinematics::{Chain, Workspace};
use crate::solve::diagnostics::Residuals;
use crate::solve::normal::add_bar_rows;
use crate::solve::uncertainty::Uncertainty;

/// A group whose |z| is at least this is reported as systematic: 3.5 sigma, so that clean data
/// (z about normal) flag a bar about once in 2000 fits.
pub const SYSTEMATIC_Z: f64 = 3.5;

/// ... and whose offset (or mean) is at least this fraction of the stated sigma: on noise-free
/// data both the offset and its scatter are rounding, and their ratio means nothing.
pub const SYSTEMATIC_MIN_SIGMA_FRACTION: f64 = 0.1;

/// A bar's readings tested for a length offset the fit lacks.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BarBias {
    pub bar: String,
    pub readings: usize,
    /// Mean signed residual (measured - computed, mm) of the bar's readings, and their RMS.
    pub mean_mm: f64,
    pub rms_mm: f64,
    /// The length offset (mm, added to the readings) that freeing `<bar>.offset` would find, and
    /// its standard deviation (at the fit's residual sigma); `None` when not testable.
    pub offset_mm: Option<f64>,
    pub offset_sigma_mm: Option<f64>,
    /// `offset_mm / offset_sigma_mm`.
    pub z: Option<f64>,
    /// `|z| >= SYSTEMATIC_Z` and `|offset_mm|` at least [`SYSTEMATIC_MIN_SIGMA_FRACTION`] of
    /// the stated ball-bar sigma.
    pub significant: bool,
}

/// A station's 3-D residuals tested for a common shift.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StationBias {
    pub station: String,
    /// Readings with a 3-D position residual (position, pose, socket).
    pub readings: usize,
    /// Mean residual vector (mm, the station's frame).
    pub mean_mm: [f64; 3],
    /// The largest `|mean| / (scatter / sqrt(n))` over the three axes.
    pub z: f64,
    pub significant: bool,
}

/// Bars and stations whose readings sit off the fit, and what to do about it.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SystematicResiduals {
    /// Every bar the ball-bar readings use (empty when the bar offsets are unknowns already).
    pub bars: Vec<BarBias>,
    /// Every station, when the data have more than one.
    pub stations: Vec<StationBias>,
    /// The threshold of `significant` ([`SYSTEMATIC_Z`]).
    pub threshold_z: f64,
    /// One sentence per finding: the bar or station, its figure, the remedy.
    pub hints: Vec<String>,
}

/// The diagnosis of `problem`'s residuals at the solution `params`, with the solution's
/// uncertainty (its free set and covariance; without it the bars are not tested).
pub fn systematic_residuals(
    problem: &Problem,
    params: &[f64],
    unc: Option<&Uncertainty>,
) -> SystematicResiduals {
    systematic_residuals_from(&Residuals::at(problem, params), params, unc, None)
}

/// [`systematic_residuals`] from the residuals at the solution `params`, already evaluated, and
/// the bars' Jacobian sums there if a pass kept them
/// ([`crate::solve::normal::KeptRows::bar_jacobian_sums`]; else one more pass).
pub fn systematic_residuals_from(
    residuals: &Residuals,
    params: &[f64],
    unc: Option<&Uncertainty>,
    bar_jacobian_sums: Option<&[f64]>,
) -> SystematicResiduals {
    let (problem, weighted) = (residuals.problem(), residuals.weighted());
    let mut out = SystematicResiduals {
        threshold_z: SYSTEMATIC_Z,
        ..Default::default()
    };
    if !problem.identify_bar_offsets {
        out.bars = bar_biases(problem, params, unc, weighted, bar_jacobian_sums);
    }
    if problem.data.station_names.len() > 1 {
        out.stations = station_biases(problem, weighted);
    }
    let flagged: Vec<String> = out
        .bars
        .iter()
        .filter(|b| b.significant)
        .map(|b| {
            format!(
                "{} ({:+.3} +- {:.3} mm, z = {:.1})",
                b.bar,
                b.offset_mm.unwrap_or(0.0),
                b.offset_sigma_mm.unwrap_or(0.0),
                b.z.unwrap_or(0.0)
            )
        })
        .collect();
    if !flagged.is_empty() {
        out.hints.push(format!(
            "the residuals correlate with the bar: freeing its length offset would find {}; \
             check the bar's reference length or calibrate with --identify-bar-offsets",
            flagged.join(", ")
        ));
    }
    if let [only] = out.bars.as_slice()
        && only.offset_mm.is_none()
    {
        out.hints.push(format!(
            "one bar ({}) only: an error in its reference length is taken up by the link lengths \
             and cannot show in the residuals; its setting must be right (a second bar would \
             tell)",
            only.bar
        ));
    }
    for st in out.stations.iter().filter(|st| st.significant) {
        let [x, y, z] = st.mean_mm;
        out.hints.push(format!(
            "the readings of station {} sit off the fit by ({x:+.4}, {y:+.4}, {z:+.4}) mm on \
             average (z = {:.1}): check that station's set-up, or keep its frame free",
            st.station, st.z
        ));
    }
    out
}

/// Per bar: the score test of its offset over the free columns.
fn bar_biases(
    problem: &Problem,
    params: &[f64],
    unc: Option<&Uncertainty>,
    weighted: &[f64],
    known_sums: Option<&[f64]>,
) -> Vec<BarBias> {
    let n_bars = problem.fixture.bars.len();
    let known = known_sums.filter(|k| k.len() == n_bars * problem.n_params());
    // `(J^T J)^+` of the free columns: the covariance without its `s^2`.
    let (cols, pinv, s) = match unc {
        Some(u) if u.residual_sigma.is_finite() && u.residual_sigma > 0.0 => {
            let s = u.residual_sigma;
            let cols: Vec<usize> = (0..problem.n_params())
                .filter(|&i| u.free.is_free(i))
                .collect();
            (cols, Some(&u.covariance / (s * s)), s)
        }
        _ => (Vec::new(), None, 1.0),
    };
    let p = cols.len();
    let np = problem.n_params();
    let chain = problem.chain(params);
    let n = problem.data.len();
    // Fixed chunks on the pool, summed in chunk order: the same bits for any thread count.
    const CHUNK: usize = 2048;
    let mut chunk_rows = Vec::with_capacity(n.div_ceil(CHUNK));
    for b in problem.row_blocks().step_by(CHUNK) {
        chunk_rows.push(b.first_row);
    }
    let chunk = BarChunk {
        problem,
        chain: &chain,
        params,
        weighted,
        jacobian: pinv.is_some() && known.is_none(),
    };
    let parts: Vec<BarSums> = chunk_rows
        .par_iter()
        .enumerate()
        .map(|(c, &row0)| chunk.sums(c * CHUNK..((c + 1) * CHUNK).min(n), row0, n_bars))
        .collect();
    let mut total = BarSums::new(n_bars, np);
    for part in &parts {
        total.add(part);
    }
    let BarSums {
        count,
        sum,
        sq,
        g,
        aa,
        jacobian_sums,
    } = total;
    // `J^T a` over the free columns, from the pass that kept it or from the chunks'.
    let jacobian_sums = known.unwrap_or(&jacobian_sums);
    let u: Vec<DVector<f64>> = (0..n_bars)
        .map(|b| DVector::from_fn(p, |a, _| jacobian_sums[b * np + cols[a]]))
        .collect();
    (0..n_bars)
        .filter(|&b| count[b] > 0)
        .map(|b| {
            let nb = count[b] as f64;
            // What the free columns leave of the offset's column (its squared norm).
            let d = pinv
                .as_ref()
                .map_or(0.0, |m| aa[b] - (u[b].transpose() * m * &u[b])[(0, 0)]);
            let testable = d > 1e-6 * aa[b];
            let offset = testable.then(|| -g[b] / d);
            let sigma = testable.then(|| s / d.sqrt());
            let z = offset.zip(sigma).map(|(o, sg)| o / sg);
            BarBias {
                bar: problem.fixture.bars[b].name.clone(),
                readings: count[b],
                mean_mm: sum[b] / nb,
                rms_mm: (sq[b] / nb).sqrt(),
                offset_mm: offset,
                offset_sigma_mm: sigma,
                z,
                significant: z.is_some_and(|z| z.abs() >= SYSTEMATIC_Z)
                    && offset.is_some_and(|o| {
                        o.abs() >= SYSTEMATIC_MIN_SIGMA_FRACTION * problem.sigmas.ballbar_mm
                    }),
            }
        })
        .collect()
}

/// One chunk's share of the bar sums: the residuals `weighted` at `params`, and the bars'
/// Jacobian sums when `jacobian` (else they are known).
struct BarChunk<'a> {
    problem: &'a Problem<'a>,
    chain: &'a Chain,
    params: &'a [f64],
    weighted: &'a [f64],
    jacobian: bool,
}

impl BarChunk<'_> {
    /// The sums over the readings `range`, whose first residual row is `row0`.
    fn sums(&self, range: Range<usize>, row0: usize, n_bars: usize) -> BarSums {
        let problem = self.problem;
        let np = problem.n_params();
        let mut sums = BarSums::new(n_bars, np);
        if self.jacobian {
            let (mut res, mut jac) = (Vec::new(), Vec::new());
            let mut ws = Workspace::new(self.chain);
            let (params, r) = (self.params, range.clone());
            problem.evaluate_rows(self.chain, &mut ws, params, r, &mut res, Some(&mut jac));
            add_bar_rows(problem, range.clone(), &jac, np, &mut sums.jacobian_sums);
        }
        let mut row = 0;
        for i in range {
            let obs = problem.data.reading(i).observation;
            if let Observation::BallBar { bar, .. } = obs
                && bar < n_bars
            {
                let sigma = problem.sigmas.row_sigma(&obs, 0);
                let r = self.weighted[row0 + row];
                sums.count[bar] += 1;
                sums.sum[bar] += r * sigma;
                sums.sq[bar] += (r * sigma).powi(2);
                // The offset's weighted column is 1 / sigma on the bar's rows.
                sums.g[bar] += r / sigma;
                sums.aa[bar] += 1.0 / (sigma * sigma);
            }
            row += obs.dim();
        }
        sums
    }
}

/// Per bar: readings, sum of physical residuals and their squares, `a^T r`, `a^T a`, and `J^T a`
/// over every unknown (`n_bars x P`, as [`crate::solve::normal::KeptRows::bar_jacobian_sums`]).
struct BarSums {
    count: Vec<usize>,
    sum: Vec<f64>,
    sq: Vec<f64>,
    g: Vec<f64>,
    aa: Vec<f64>,
    jacobian_sums: Vec<f64>,
}

impl BarSums {
    fn new(n_bars: usize, np: usize) -> BarSums {
        BarSums {
            count: vec![0; n_bars],
            sum: vec![0.0; n_bars],
            sq: vec![0.0; n_bars],
            g: vec![0.0; n_bars],
            aa: vec![0.0; n_bars],
            jacobian_sums: vec![0.0; n_bars * np],
        }
    }

    fn add(&mut self, o: &BarSums) {
        for b in 0..self.count.len() {
            self.count[b] += o.count[b];
            self.sum[b] += o.sum[b];
            self.sq[b] += o.sq[b];
            self.g[b] += o.g[b];
            self.aa[b] += o.aa[b];
        }
        let sums = self.jacobian_sums.iter_mut().zip(&o.jacobian_sums);
        sums.for_each(|(u, v)| *u += v);
    }
}

/// Per station: the mean 3-D residual of its position, pose and socket readings.
fn station_biases(problem: &Problem, weighted: &[f64]) -> Vec<StationBias> {
    let names = &problem.data.station_names;
    let mut acc = vec![(0usize, Vector3::zeros(), Vector3::zeros(), 0.0); names.len()];
    for b in problem.row_blocks() {
        let obs = problem.data.reading(b.reading).observation;
        let three_d = matches!(
            obs,
            Observation::Position { .. } | Observation::Pose { .. } | Observation::Socket { .. }
        );
        if !three_d {
            continue;
        }
        let v =
            Vector3::from_fn(|k, _| weighted[b.first_row + k] * problem.sigmas.row_sigma(&obs, k));
        let a = &mut acc[problem.data.station(b.reading)];
        a.0 += 1;
        a.1 += v;
        a.2 += v.component_mul(&v);
        a.3 += problem.sigmas.row_sigma(&obs, 0);
    }
    names
        .iter()
        .zip(acc)
        .filter(|(_, a)| a.0 > 1)
        .map(|(name, (n, sum, sq, sigma_sum))| {
            let nf = n as f64;
            let mean: Vector3<f64> = sum / nf;
            let big_enough = mean.amax() >= SYSTEMATIC_MIN_SIGMA_FRACTION * sigma_sum / nf;
            let z = (0..3)
                .map(|k| {
                    let var = (sq[k] / nf - mean[k] * mean[k]).max(0.0);
                    let se = (var / nf).sqrt();
                    if se > 0.0 { mean[k].abs() / se } else { 0.0 }
                })
                .fold(0.0, f64::max);
            StationBias {
                station: name.clone(),
                readings: n,
                mean_mm: [mean.x, mean.y, mean.z],
                z,
                significant: z >= SYSTEMATIC_Z && big_enough,
            }
        })
        .collect()
}
