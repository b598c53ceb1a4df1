//! The predicted end-point position error: the parameter covariance of an [`Uncertainty`]
//! propagated to the world position of an end-point point, at a set of sites (configurations
//! with the point at each). One call, [`Uncertainty::predicted_position_errors`], serves every
//! form the reports show: over a data set's readings ([`DataAccuracy`]), over the joints' ranges
//! ([`EndpointPrediction`]) and over a region's configurations ([`PredictedAccuracy`]).
//!
//! It holds only what the noise model holds: independent per-reading noise of the stated
//! (scaled) sigmas; systematic errors the model lacks (backlash, compliance, thermal drift) add
//! to it.

use std::array::from_fn;

use nalgebra::{DMatrix, Vector3};
use rayon::prelude::*;
use serde::Serialize;

use crate::measure::measurement::Observation;
use crate::measure::problem::Problem;
use crate::model::lanes::{
    F4, LANES, LaneFrames, add3, forward_kinematics_lanes, point_jacobian_lanes, rotate_point,
};
use crate::solve::uncertainty::{Uncertainty, UncertaintyError, check_configuration};

/// At most this many configurations of a data set are propagated for its [`DataAccuracy`]; a
/// larger data set is sampled at an even stride (the figures are statistics, not a list).
pub const PREDICTION_MAX_CONFIGURATIONS: usize = 2_000;

/// Where the end-point error is predicted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PredictionSites<'a> {
    /// The configurations of the problem's readings (at most `max_configs` of them, at an even
    /// stride), each at the point it measured (its sphere; the end-point origin for a pose).
    Readings { max_configs: usize },
    /// `n` configurations drawn uniformly within the joint limits (seeded), the readings'
    /// points taken in turn: what the calibrated robot is good for across its workspace, not
    /// only where it was measured.
    Workspace { n: usize, seed: u64 },
    /// Given configurations, all at one point of the end-point frame (mm).
    Configurations {
        q_list: &'a [Vec<f64>],
        point_in_endpoint_mm: Vector3<f64>,
    },
}

/// The predicted error at one site.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PredictedSite {
    /// Index of the reading (0-based) for [`PredictionSites::Readings`].
    pub reading: Option<usize>,
    /// The point's predicted world position (mm).
    pub point_world_mm: [f64; 3],
    /// Trace of the propagated 3 x 3 position covariance (mm^2).
    pub variance_mm2: f64,
}

impl PredictedSite {
    /// Its predicted 1-sigma position error (mm): `sqrt(trace)` of the position covariance.
    pub fn error_mm(&self) -> f64 {
        self.variance_mm2.sqrt()
    }
}

/// The predicted end-point position error at every site, and each free unknown's share.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PositionErrors {
    pub sites: Vec<PredictedSite>,
    /// Each free unknown's own share (its variance alone, mm RMS over the sites), largest first.
    pub contributions_mm: Vec<(String, f64)>,
}

impl Uncertainty {
    /// The predicted 1-sigma end-point position error at `sites`, propagated from the
    /// covariance at unknowns `params` of `problem`.
    pub fn predicted_position_errors(
        &self,
        problem: &Problem,
        params: &[f64],
        sites: &PredictionSites,
    ) -> Result<PositionErrors, UncertaintyError> {
        let mut drawn = Vec::new();
        let configurations = site_configurations(problem, sites, &mut drawn)?;
        for (_, q, _) in &configurations {
            check_configuration(problem, params, q)?;
        }
        let chain = problem.chain(params);
        let free_idx = self.free.free_indices();
        let nf = free_idx.len();
        let cov_ok = self.covariance.nrows() == nf && self.covariance.ncols() == nf;
        // C = L L^T (its Cholesky factor) when C is positive definite: each site's variance is
        // then |L^T j|^2 over its three rows, for a chunk's sites at once (the rows of J L).
        let lower = cov_ok
            .then(|| self.covariance.clone().cholesky())
            .flatten()
            .map(|c| c.l().clone_owned());
        // Each free unknown's variance alone, for its share.
        let variances: Vec<f64> = (0..nf).map(|c| self.covariance[(c, c)].max(0.0)).collect();
        // Fixed chunks, summed in chunk order: the same bits for any number of threads.
        let chunks: Vec<(Vec<PredictedSite>, Vec<f64>)> = configurations
            .par_chunks(SITE_CHUNK)
            .map(|chunk| {
                let np = chain.n_params();
                let mut frames = LaneFrames::new(&chain);
                // A group's point Jacobian: per unknown of the chain, its x, y, z rows by lane.
                let mut columns = vec![[F4::default(); 3]; np];
                let mut jf = vec![0.0; 3 * nf];
                let mut scratch = vec![0.0; 3 * nf];
                let mut out = Vec::with_capacity(chunk.len());
                // The chunk's Jacobian rows, three a site (column-major).
                let rows = 3 * chunk.len();
                let mut jacobian = DMatrix::<f64>::zeros(rows, nf);
                // Four sites at a time (the last group filled up with its last site).
                for (g, group) in chunk.chunks(LANES).enumerate() {
                    let site = |k: usize| &group[k.min(group.len() - 1)];
                    forward_kinematics_lanes(&chain, &mut frames, from_fn(|k| site(k).1));
                    let point = from_fn(|a| F4(from_fn(|k| site(k).2[a])));
                    let p = add3(
                        &rotate_point(&frames.rotation, &point),
                        &frames.translation_mm,
                    );
                    point_jacobian_lanes(&chain, &frames, &p, &mut columns);
                    for (k, (reading, _, _)) in group.iter().enumerate() {
                        let s = g * LANES + k;
                        let j = jacobian.as_mut_slice();
                        for (c, &u) in free_idx.iter().enumerate() {
                            for r in 0..3 {
                                // An unknown beyond the chain (a bar offset, a station
                                // frame) moves no point.
                                j[c * rows + 3 * s + r] =
                                    if u < np { columns[u][r].0[k] } else { 0.0 };
                            }
                        }
                        // With the factor, the variance comes from the chunk's product below.
                        let variance_mm2 = if lower.is_some() {
                            0.0
                        } else {
                            for c in 0..nf {
                                for r in 0..3 {
                                    jf[r * nf + c] = j[c * rows + 3 * s + r];
                                }
                            }
                            if cov_ok {
                                propagated_variance(&jf, &self.covariance, &mut scratch)
                            } else {
                                let m = DMatrix::from_row_slice(3, nf, &jf);
                                (&m * &self.covariance * m.transpose()).trace()
                            }
                        };
                        out.push(PredictedSite {
                            reading: *reading,
                            point_world_mm: [p[0].0[k], p[1].0[k], p[2].0[k]],
                            variance_mm2: variance_mm2.max(0.0),
                        });
                    }
                }
                // Each free unknown's own variance, site by site.
                let mut share = vec![0.0; nf];
                let j = jacobian.as_slice();
                for s in 0..chunk.len() {
                    for (c, (sum, v)) in share.iter_mut().zip(&variances).enumerate() {
                        let r = &j[c * rows + 3 * s..][..3];
                        *sum += (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]) * v;
                    }
                }
                if let Some(l) = &lower {
                    let squares = row_squares_times_lower(&jacobian, l);
                    for (site, z) in out.iter_mut().zip(squares.chunks_exact(3)) {
                        site.variance_mm2 = z[0] + z[1] + z[2];
                    }
                }
                (out, share)
            })
            .collect();
        let mut share = vec![0.0; nf];
        let mut out = Vec::with_capacity(configurations.len());
        for (sites, part) in chunks {
            out.extend(sites);
            share.iter_mut().zip(&part).for_each(|(s, p)| *s += p);
        }
        let count = out.len().max(1) as f64;
        let mut contributions_mm: Vec<(String, f64)> = share
            .iter()
            .enumerate()
            .map(|(c, &s)| (problem.param_name(free_idx[c]), (s / count).sqrt()))
            .collect();
        contributions_mm.sort_by(|a, b| b.1.total_cmp(&a.1));
        Ok(PositionErrors {
            sites: out,
            contributions_mm,
        })
    }
}

/// Sites per task of [`Uncertainty::predicted_position_errors`]. A task's Jacobian (3 rows a
/// site) is then about 50 kB, memory the allocator reuses; at 256 sites it was 200 kB, above
/// glibc's default threshold for fresh pages, and faulted in anew for each.
const SITE_CHUNK: usize = 64;

/// Rows of `J L` a strip at a time: a strip's sums stay in registers.
const STRIP: usize = 16;

/// `|row_i(J L)|^2` of every row of the column-major `j` (`m x n`) times the lower triangular
/// `n x n` `l`: each row's `|L^T j_i|^2`, without forming the product (half its multiplications
/// vanish on `L`'s zeros).
fn row_squares_times_lower(j: &DMatrix<f64>, l: &DMatrix<f64>) -> Vec<f64> {
    let (m, n) = j.shape();
    let (js, ls) = (j.as_slice(), l.as_slice());
    let mut out = vec![0.0; m];
    let mut start = 0;
    while start < m {
        let rows = STRIP.min(m - start);
        let mut squares = [0.0; STRIP];
        for k in 0..n {
            // Entry k of L^T j for the strip's rows: sum over i >= k of j_i L[i][k].
            let mut z = [0.0; STRIP];
            for (i, &lik) in ls[k * n..(k + 1) * n].iter().enumerate().skip(k) {
                let col = &js[i * m + start..][..rows];
                if let Ok(col) = <&[f64; STRIP]>::try_from(col) {
                    for r in 0..STRIP {
                        z[r] += col[r] * lik;
                    }
                } else {
                    for (zr, &jr) in z.iter_mut().zip(col) {
                        *zr += jr * lik;
                    }
                }
            }
            for r in 0..STRIP {
                squares[r] += z[r] * z[r];
            }
        }
        out[start..start + rows].copy_from_slice(&squares[..rows]);
        start += rows;
    }
    out
}

/// `trace(J C J^T)` of a 3-row `jf` (row-major, `n` free unknowns a row) and a symmetric `n x n`
/// `cov`: `sum j_r . (C j_r)`.
fn propagated_variance(jf: &[f64], cov: &DMatrix<f64>, scratch: &mut [f64]) -> f64 {
    let n = cov.nrows();
    times_three_rows(cov, jf, scratch);
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let ([j0, j1, j2], [y0, y1, y2]) = (three_rows(jf, n), three_rows(scratch, n));
    dot(j0, y0) + dot(j1, y1) + dot(j2, y2)
}

/// The three `n`-entry rows of `v`.
fn three_rows(v: &[f64], n: usize) -> [&[f64]; 3] {
    [&v[..n], &v[n..2 * n], &v[2 * n..3 * n]]
}

/// `M j_r` of the three rows of `jf` into `out` (three `n`-vectors), `M` column-major `n x n`:
/// one sweep over the columns feeds the three products at once, in contiguous lanes.
fn times_three_rows(m: &DMatrix<f64>, jf: &[f64], out: &mut [f64]) {
    let n = m.nrows();
    let [j0, j1, j2] = three_rows(jf, n);
    let c = m.as_slice();
    out.fill(0.0);
    let (y0, rest) = out.split_at_mut(n);
    let (y1, y2) = rest.split_at_mut(n);
    for b in 0..n {
        let col = &c[b * n..(b + 1) * n];
        let (a0, a1, a2) = (j0[b], j1[b], j2[b]);
        for (((v0, v1), v2), mb) in y0.iter_mut().zip(y1.iter_mut()).zip(y2.iter_mut()).zip(col) {
            *v0 += mb * a0;
            *v1 += mb * a1;
            *v2 += mb * a2;
        }
    }
}

/// The point (end-point frame, mm) reading `i` measures: its sphere, or the end-point origin.
fn reading_point(problem: &Problem, i: usize) -> Vector3<f64> {
    match problem.data.reading(i).observation {
        Observation::BallBar { sphere, .. }
        | Observation::Position { sphere, .. }
        | Observation::Socket { sphere, .. } => problem.fixture.spheres_mm[sphere],
        Observation::Pose { .. } | Observation::Distance { .. } | Observation::Prior { .. } => {
            Vector3::zeros()
        }
    }
}

/// (reading, joint values, point in the end-point frame in mm) of every site.
type Site<'a> = (Option<usize>, &'a [f64], Vector3<f64>);

/// The sites of `sites`; random workspace configurations are drawn into `drawn`.
fn site_configurations<'a>(
    problem: &'a Problem,
    sites: &PredictionSites<'a>,
    drawn: &'a mut Vec<f64>,
) -> Result<Vec<Site<'a>>, UncertaintyError> {
    let n_readings = problem.data.len();
    Ok(match *sites {
        PredictionSites::Readings { max_configs } => {
            if n_readings == 0 {
                return Err(UncertaintyError::NoData);
            }
            let step = n_readings.div_ceil(max_configs.max(1)).max(1);
            (0..n_readings)
                .step_by(step)
                .map(|i| (Some(i), problem.data.q(i), reading_point(problem, i)))
                .collect()
        }
        PredictionSites::Workspace { n, seed } => {
            use rand::RngExt;
            let mut rng = crate::random::rng_from_seed(seed);
            let joints: Vec<&crate::model::Joint> = problem.model.reading_joints().collect();
            let m = n_readings.max(1);
            drawn.clear();
            for _ in 0..n {
                drawn.extend(joints.iter().map(|j| {
                    let (lo, hi) = j.finite_limits();
                    rng.random_range(lo..=hi)
                }));
            }
            let drawn: &'a [f64] = drawn;
            (0..n)
                .map(|k| {
                    let q = &drawn[k * joints.len()..(k + 1) * joints.len()];
                    (None, q, reading_point(problem, k % m))
                })
                .collect()
        }
        PredictionSites::Configurations {
            q_list,
            point_in_endpoint_mm,
        } => q_list
            .iter()
            .map(|q| (None, &q[..], point_in_endpoint_mm))
            .collect(),
    })
}

/// The predicted end-point position uncertainty over a set of configurations.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EndpointPrediction {
    /// RMS and largest (mm) of the per-configuration `sqrt(trace)` of the position covariance.
    pub rms_mm: f64,
    pub max_mm: f64,
    pub n_configs: usize,
    /// Each free unknown's own share (its variance alone, mm RMS), largest first.
    pub contributions_mm: Vec<(String, f64)>,
}

impl From<PositionErrors> for EndpointPrediction {
    fn from(errors: PositionErrors) -> EndpointPrediction {
        let sum_sq: f64 = errors.sites.iter().map(|s| s.variance_mm2).sum();
        let max_mm = errors.sites.iter().fold(0.0f64, |m, s| m.max(s.error_mm()));
        let count = errors.sites.len();
        EndpointPrediction {
            rms_mm: (sum_sq / count.max(1) as f64).sqrt(),
            max_mm,
            n_configs: count,
            contributions_mm: errors.contributions_mm,
        }
    }
}

/// Predicted 1-sigma end-point position errors over a set of configurations (mm).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PredictedAccuracy {
    pub configurations: usize,
    pub rms_mm: f64,
    /// Median (nearest rank).
    pub p50_mm: f64,
    pub p95_mm: f64,
    pub max_mm: f64,
    #[serde(skip)]
    pub per_configuration_mm: Vec<f64>,
}

impl PredictedAccuracy {
    /// Statistics of per-configuration errors (0 for an empty list).
    pub fn from_errors(per_configuration_mm: Vec<f64>) -> PredictedAccuracy {
        let n = per_configuration_mm.len();
        let mut sorted = per_configuration_mm.clone();
        sorted.sort_by(f64::total_cmp);
        let at = |p: f64| {
            if n == 0 {
                0.0
            } else {
                sorted[((p * n as f64).ceil() as usize).clamp(1, n) - 1]
            }
        };
        let rms_mm = (sorted.iter().map(|e| e * e).sum::<f64>() / n.max(1) as f64).sqrt();
        PredictedAccuracy {
            configurations: n,
            rms_mm,
            p50_mm: at(0.5),
            p95_mm: at(0.95),
            max_mm: at(1.0),
            per_configuration_mm,
        }
    }
}

impl From<&PositionErrors> for PredictedAccuracy {
    fn from(errors: &PositionErrors) -> PredictedAccuracy {
        PredictedAccuracy::from_errors(errors.sites.iter().map(PredictedSite::error_mm).collect())
    }
}

/// The predicted end-point accuracy over a data set's workspace: at each reading's joint values,
/// the 1-sigma position error (mm) of the point that reading measured (its sphere, or the
/// end-point frame's origin for a pose reading).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DataAccuracy {
    pub n_readings: usize,
    /// Over the configurations evaluated: every reading, or an even stride of at most
    /// [`PREDICTION_MAX_CONFIGURATIONS`].
    #[serde(flatten)]
    pub accuracy: PredictedAccuracy,
    /// Every configuration evaluated (not in the JSON: it is as long as the data).
    #[serde(skip)]
    pub points: Vec<PredictedPoint>,
}

/// The predicted error at one reading's configuration.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PredictedPoint {
    /// Index of the reading (0-based).
    pub reading: usize,
    /// The measured point's predicted world position (mm).
    pub point_world_mm: [f64; 3],
    /// Its predicted 1-sigma position error (mm).
    pub error_mm: f64,
}

impl DataAccuracy {
    /// The predicted 1-sigma end-point error over the readings of `problem`'s data at unknowns
    /// `params` (at most [`PREDICTION_MAX_CONFIGURATIONS`] of them).
    pub fn of(
        uncertainty: &Uncertainty,
        problem: &Problem,
        params: &[f64],
    ) -> Result<DataAccuracy, UncertaintyError> {
        let sites = PredictionSites::Readings {
            max_configs: PREDICTION_MAX_CONFIGURATIONS,
        };
        let errors = uncertainty.predicted_position_errors(problem, params, &sites)?;
        Ok(DataAccuracy::from_errors(problem.data.len(), &errors))
    }

    /// From the errors predicted at the readings of a data set of `n_readings` readings.
    pub fn from_errors(n_readings: usize, errors: &PositionErrors) -> DataAccuracy {
        let points = errors
            .sites
            .iter()
            .map(|s| PredictedPoint {
                reading: s.reading.expect("a reading site"),
                point_world_mm: s.point_world_mm,
                error_mm: s.error_mm(),
            })
            .collect();
        DataAccuracy {
            n_readings,
            accuracy: PredictedAccuracy::from(errors),
            points,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measure::measurement::{Dataset, Observation, Reading};
    use crate::measure::residual::NoiseSigmas;
    use crate::model::FreeSet;
    use crate::model::kinematics::{Chain, Workspace, forward_kinematics, point_world_mm};
    use crate::samples::{paper_fixture, puma560};
    use nalgebra::DMatrix;

    /// `|L^T j|^2` with `C = L L^T` is `j^T C j` summed over the three rows, against an
    /// explicit triple sum.
    #[test]
    fn the_factored_variance_is_the_quadratic_form() {
        let n = 7;
        let a = DMatrix::from_fn(n + 3, n, |i, j| ((i * 7 + j * 3) % 11) as f64 - 4.5);
        let cov = a.transpose() * &a * 1e-4;
        let jf: Vec<f64> = (0..3 * n)
            .map(|k| ((k * 5) % 13) as f64 * 0.3 - 1.7)
            .collect();
        let mut want = 0.0;
        for r in 0..3 {
            for x in 0..n {
                for y in 0..n {
                    want += jf[r * n + x] * cov[(x, y)] * jf[r * n + y];
                }
            }
        }
        // The rows of J L, L the Cholesky factor (C = L L^T).
        let l = cov.clone().cholesky().expect("positive definite").l();
        let jacobian = DMatrix::from_row_slice(3, n, &jf);
        let got: f64 = row_squares_times_lower(&jacobian, &l).iter().sum();
        assert!((got - want).abs() <= 1e-12 * want, "{got} vs {want}");
        let mut scratch = vec![0.0; 3 * n];
        let plain = propagated_variance(&jf, &cov, &mut scratch);
        assert!((plain - want).abs() <= 1e-12 * want);
        // Rows over whole strips and a part of one: each row's j^T C j, summed here.
        let rows = 2 * STRIP + 5;
        let tall = DMatrix::from_fn(rows, n, |i, j| ((i * 3 + j * 7) % 17) as f64 * 0.2 - 1.3);
        let got = row_squares_times_lower(&tall, &l);
        for (i, g) in got.iter().enumerate() {
            let mut want = 0.0;
            for x in 0..n {
                for y in 0..n {
                    want += tall[(i, x)] * cov[(x, y)] * tall[(i, y)];
                }
            }
            assert!((g - want).abs() <= 1e-12 * want, "row {i}: {g} vs {want}");
        }
    }

    /// The predicted error is `sqrt(trace(J C J^T))` with `J` the point's parameter Jacobian:
    /// checked against central differences of the forward kinematics and an explicit sum.
    #[test]
    fn predicted_accuracy_is_the_covariance_propagated_by_finite_differences() {
        let model = puma560();
        let fixture = paper_fixture();
        let mut data = Dataset::new(6);
        let qs = [
            [10.0, -40.0, 160.0, 20.0, -50.0, 30.0],
            [-60.0, -20.0, 180.0, -70.0, 40.0, 100.0],
            [100.0, -70.0, 140.0, 5.0, 70.0, -120.0],
        ];
        for (k, q) in qs.iter().enumerate() {
            let observation = Observation::BallBar {
                chuck: 0,
                sphere: k,
                bar: 0,
                length_mm: 460.0,
            };
            data.push(
                q,
                Reading {
                    pose_id: k as u64,
                    observation,
                },
            );
        }
        let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
        let free_idx = [0usize, 4, 9, 16, 23, 40];
        let mut free = FreeSet::all_free(problem.n_params());
        for i in 0..problem.n_params() {
            if !free_idx.contains(&i) {
                free.fix(i);
            }
        }
        // A known covariance: SPD, with correlations.
        let nf = free_idx.len();
        let a = DMatrix::from_fn(nf, nf, |i, j| ((i * 7 + j * 3) % 5) as f64 * 0.01 + 0.002);
        let cov = &a * a.transpose() + DMatrix::identity(nf, nf) * 1e-4;
        let unc = Uncertainty {
            free,
            n_residuals: 3,
            rank: nf,
            degrees_of_freedom: 1,
            residual_sigma: 1.0,
            covariance: cov.clone(),
            params: Vec::new(),
            correlations: Vec::new(),
            undetermined: Vec::new(),
        };
        let params = problem.initial_params();
        let data_accuracy = DataAccuracy::of(&unc, &problem, &params).unwrap();
        let got = &data_accuracy.accuracy;
        let mut want = Vec::new();
        for (k, q) in qs.iter().enumerate() {
            let point = fixture.spheres_mm[k];
            let fk = |p: &[f64]| {
                let chain = Chain::with_params(&model, p);
                let mut ws = Workspace::new(&chain);
                point_world_mm(&chain, &mut ws, q, &point)
            };
            let h = 1e-6;
            let cols: Vec<Vector3<f64>> = free_idx
                .iter()
                .map(|&j| {
                    let (mut up, mut down) = (params.clone(), params.clone());
                    up[j] += h;
                    down[j] -= h;
                    (fk(&up) - fk(&down)) / (2.0 * h)
                })
                .collect();
            let mut trace = 0.0;
            for r in 0..3 {
                for i in 0..nf {
                    for j in 0..nf {
                        trace += cols[i][r] * cov[(i, j)] * cols[j][r];
                    }
                }
            }
            want.push(trace.sqrt());
        }
        assert_eq!(got.configurations, 3);
        for (p, w) in data_accuracy.points.iter().zip(&want) {
            assert!(
                (p.error_mm - w).abs() < 1e-6 * w.max(1.0),
                "{} vs {w}",
                p.error_mm
            );
        }
        let rms = (want.iter().map(|w| w * w).sum::<f64>() / 3.0).sqrt();
        let max = want.iter().fold(0.0f64, |m, &w| m.max(w));
        assert!((got.rms_mm - rms).abs() < 1e-6 && (got.max_mm - max).abs() < 1e-6);
        assert_eq!(
            got.p95_mm, got.max_mm,
            "nearest rank of 3: p95 is the largest"
        );
    }
    /// Many sites (several chunks): the same bits on one thread and on two, each site's
    /// variance equal to `trace(J C J^T)` formed by nalgebra from the same Jacobian.
    #[test]
    fn predicted_errors_over_chunks_do_not_depend_on_the_thread_count() {
        use crate::model::kinematics::point_param_jacobian;
        let model = puma560();
        let fixture = paper_fixture();
        let mut data = Dataset::new(6);
        let n = 2 * SITE_CHUNK + 37;
        for k in 0..n {
            let t = k as f64;
            let q = [
                (t * 7.3) % 300.0 - 150.0,
                (t * 3.1) % 200.0 - 200.0,
                (t * 5.7) % 120.0 + 40.0,
                (t * 11.0) % 200.0 - 100.0,
                (t * 2.3) % 180.0 - 90.0,
                (t * 13.0) % 300.0 - 150.0,
            ];
            let observation = Observation::BallBar {
                chuck: k % 3,
                sphere: k % 3,
                bar: 0,
                length_mm: 460.0,
            };
            data.push(
                &q,
                Reading {
                    observation,
                    pose_id: k as u64,
                },
            );
        }
        let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
        let mut free = FreeSet::all_free(problem.n_params());
        for i in (0..problem.n_params()).step_by(3) {
            free.fix(i);
        }
        let free_idx = free.free_indices();
        let nf = free_idx.len();
        let a = DMatrix::from_fn(nf, nf, |i, j| ((i * 5 + j * 11) % 7) as f64 * 0.003 + 0.001);
        let unc = Uncertainty {
            free,
            n_residuals: n,
            rank: nf,
            degrees_of_freedom: n - nf,
            residual_sigma: 1.0,
            covariance: &a * a.transpose() + DMatrix::identity(nf, nf) * 1e-5,
            params: Vec::new(),
            correlations: Vec::new(),
            undetermined: Vec::new(),
        };
        let params = problem.initial_params();
        let sites = PredictionSites::Readings { max_configs: n };
        let on = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| unc.predicted_position_errors(&problem, &params, &sites))
                .unwrap()
        };
        let (one, two) = (on(1), on(2));
        assert_eq!(one, two);
        assert_eq!(one.sites.len(), n);
        let chain = problem.chain(&params);
        let mut ws = Workspace::new(&chain);
        let np = problem.n_params();
        for (i, site) in one.sites.iter().enumerate() {
            let point = fixture.spheres_mm[i % 3];
            let p = forward_kinematics(&chain, &mut ws, data.q(i)).transform_point(&point);
            let (mut x, mut y, mut z) = (vec![0.0; np], vec![0.0; np], vec![0.0; np]);
            point_param_jacobian(&chain, &ws, &p, [&mut x, &mut y, &mut z]);
            let rows = [&x, &y, &z];
            let jf = DMatrix::from_fn(3, nf, |r, c| rows[r][free_idx[c]]);
            let want = (&jf * &unc.covariance * jf.transpose()).trace();
            assert!(
                (site.variance_mm2 - want).abs() <= 1e-12 * want,
                "site {i}: {} vs {want}",
                site.variance_mm2
            );
        }
    }
}
