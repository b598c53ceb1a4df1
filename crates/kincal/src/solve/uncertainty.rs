//! Uncertainty of the identified parameters, queried after a solve (Ceres' `Covariance` in
//! spirit): the residual sigma with the right degrees of freedom, the covariance of the free
//! parameters, their standard deviations, the strongest correlations, the directions the data do
//! not determine, and the propagation to the predicted world position of an end-point point.
//!
//! Method: on the column-scaled `R` factor of the rank service ([`crate::solve::rank`]), with
//! `D = diag(|J e_j|)` over the free set, the scaled free columns `A = R_s[:, free]` are split by
//! an SVD `A = U S V^T`. Singular values at or below `rank_tolerance * max` are treated as zero:
//! their directions are reported as undetermined, and the covariance is the pseudo-inverse
//! `s^2 D^-1 V S^-2 V^T D^-1` over the others, `s^2 = 2 cost / (m - rank)`. A parameter with a
//! squared component of more than `undetermined_component` in the zero directions gets no
//! standard deviation (its value is set by the solver's choice along them, not by the data).

use nalgebra::{DMatrix, Matrix3, Vector3};
use serde::Serialize;

use crate::measure::problem::Problem;
use crate::model::FreeSet;
use crate::model::kinematics::{Chain, Workspace, forward_kinematics, point_param_jacobian};
use crate::solve::lm::CalibrationSummary;
use crate::solve::loss::Loss;
use crate::solve::rank::{DEFAULT_RANK_TOLERANCE, RankOptions, ScaledFactor, scaled_factor};

/// How to compute the uncertainty figures.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct UncertaintyOptions {
    /// Relative singular value (of the scaled free Jacobian) at or below which a direction is not
    /// determined. Default [`DEFAULT_RANK_TOLERANCE`], as every rank in kincal.
    pub rank_tolerance: f64,
    /// Correlations with `|rho|` above this are listed. Default 0.9.
    pub correlation_threshold: f64,
    /// A parameter whose squared component in the undetermined directions (scaled, unit
    /// vectors) exceeds this has no standard deviation. Default 1e-6.
    pub undetermined_component: f64,
}

impl Default for UncertaintyOptions {
    fn default() -> Self {
        UncertaintyOptions {
            rank_tolerance: DEFAULT_RANK_TOLERANCE,
            correlation_threshold: 0.9,
            undetermined_component: 1e-6,
        }
    }
}

impl UncertaintyOptions {
    pub fn validate(&self) -> Result<(), UncertaintyError> {
        let ok = |v: f64| v.is_finite() && v > 0.0 && v < 1.0;
        if !ok(self.rank_tolerance) {
            return Err(UncertaintyError::InvalidOption("rank_tolerance"));
        }
        if !ok(self.correlation_threshold) {
            return Err(UncertaintyError::InvalidOption("correlation_threshold"));
        }
        if !ok(self.undetermined_component) {
            return Err(UncertaintyError::InvalidOption("undetermined_component"));
        }
        Ok(())
    }
}

/// Why the uncertainty cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UncertaintyError {
    #[error("the data set has no readings")]
    NoData,
    #[error("expected {expected} unknowns and a mask of as many, got {got}")]
    Length { expected: usize, got: usize },
    #[error("no parameter is free")]
    NothingFree,
    #[error("{residuals} residuals leave no degrees of freedom over rank {rank}")]
    NoDegreesOfFreedom { residuals: usize, rank: usize },
    #[error("the normal equations are not finite at these parameters")]
    NonFinite,
    #[error("option {0} must be in (0, 1)")]
    InvalidOption(&'static str),
    #[error("configuration has {got} joint readings, the model has {expected}")]
    ConfigLength { got: usize, expected: usize },
}

/// One free parameter's value and standard deviation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ParamUncertainty {
    /// Flat index among the problem's unknowns.
    pub index: usize,
    pub name: String,
    /// `"mm"`, `"deg"` or `"-"`.
    pub unit: String,
    pub value: f64,
    /// Standard deviation in the parameter's unit; `None` when the data do not determine it.
    pub std_dev: Option<f64>,
}

/// A strong correlation between two determined free parameters.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Correlation {
    pub a: String,
    pub b: String,
    pub rho: f64,
}

/// A direction of the free parameters the data do not determine.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct UndeterminedDirection {
    /// Its singular value relative to the largest (scaled Jacobian).
    pub relative_singular_value: f64,
    /// The parameters it moves (scaled unit vector components with |w| > 0.1), largest first.
    pub components: Vec<(String, f64)>,
}

/// The uncertainty figures of one solution.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Uncertainty {
    /// The free set; its free indices, ascending, are the order of `covariance`.
    pub free: FreeSet,
    pub n_residuals: usize,
    /// Numerical rank of the free Jacobian.
    pub rank: usize,
    /// `n_residuals - rank`.
    pub degrees_of_freedom: usize,
    /// `s = sqrt(2 cost / dof)`: the observed residual size in units of the stated sigmas
    /// (1 when the sigmas are right). The covariance is scaled by `s^2`.
    pub residual_sigma: f64,
    /// Covariance of the free unknowns (interface units squared), `free.len()` square.
    #[serde(skip)]
    pub covariance: DMatrix<f64>,
    pub params: Vec<ParamUncertainty>,
    /// `|rho| > correlation_threshold`, strongest first.
    pub correlations: Vec<Correlation>,
    pub undetermined: Vec<UndeterminedDirection>,
}

/// The point (end-point frame, mm) reading `i` measures: its sphere, or the end-point origin.
fn reading_point(problem: &Problem, i: usize) -> Vector3<f64> {
    match problem.data.reading(i).observation {
        crate::Observation::BallBar { sphere, .. }
        | crate::Observation::Position { sphere, .. }
        | crate::Observation::Socket { sphere, .. } => problem.fixture.spheres_mm[sphere],
        crate::Observation::Pose { .. }
        | crate::Observation::Distance { .. }
        | crate::Observation::Prior { .. } => Vector3::zeros(),
    }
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

/// Uncertainty of a solve's result (its parameters, free set and loss), on the factor the solve
/// counted its rank on when it built one, else on a new one.
pub fn summary_uncertainty(
    problem: &Problem,
    summary: &CalibrationSummary,
    options: &UncertaintyOptions,
) -> Result<Uncertainty, UncertaintyError> {
    match &summary.factor {
        Some(f) if f.rank_tolerance == options.rank_tolerance => {
            uncertainty_from_factor(problem, &summary.params, &summary.free, f, options)
        }
        _ => estimate_uncertainty(
            problem,
            &summary.params,
            &summary.free,
            &summary.loss,
            options,
        ),
    }
}

/// Uncertainty at unknowns `params` with free set `free` (both over `problem.n_params()`).
pub fn estimate_uncertainty(
    problem: &Problem,
    params: &[f64],
    free: &FreeSet,
    loss: &Loss,
    options: &UncertaintyOptions,
) -> Result<Uncertainty, UncertaintyError> {
    options.validate()?;
    check_lengths(problem, params, free)?;
    let rank_options = RankOptions {
        rank_tolerance: options.rank_tolerance,
        ..RankOptions::default()
    };
    let factor = scaled_factor(problem, params, loss, &rank_options)
        .map_err(|_| UncertaintyError::NonFinite)?;
    uncertainty_from_factor(problem, params, free, &factor, options)
}

fn check_lengths(
    problem: &Problem,
    params: &[f64],
    free: &FreeSet,
) -> Result<(), UncertaintyError> {
    let n = problem.n_params();
    for len in [params.len(), free.len()] {
        if len != n {
            return Err(UncertaintyError::Length {
                expected: n,
                got: len,
            });
        }
    }
    if problem.data.is_empty() {
        return Err(UncertaintyError::NoData);
    }
    if free.n_free() == 0 {
        return Err(UncertaintyError::NothingFree);
    }
    Ok(())
}

/// The uncertainty the stated sigmas predict, before any reading is taken: as
/// [`estimate_uncertainty`] with the residual sigma taken as 1 (the readings' values, and so the
/// residuals, do not enter; the data set gives only the configurations and kinds).
pub fn predicted_uncertainty(
    problem: &Problem,
    params: &[f64],
    free: &FreeSet,
    options: &UncertaintyOptions,
) -> Result<Uncertainty, UncertaintyError> {
    options.validate()?;
    check_lengths(problem, params, free)?;
    let rank_options = RankOptions {
        rank_tolerance: options.rank_tolerance,
        ..RankOptions::default()
    };
    let factor = scaled_factor(problem, params, &Loss::Squared, &rank_options)
        .map_err(|_| UncertaintyError::NonFinite)?;
    from_factor(problem, params, free, &factor, options, false)
}

/// Uncertainty from a scaled factor of the problem at `params` ([`scaled_factor`]).
pub fn uncertainty_from_factor(
    problem: &Problem,
    params: &[f64],
    free: &FreeSet,
    factor: &ScaledFactor,
    options: &UncertaintyOptions,
) -> Result<Uncertainty, UncertaintyError> {
    from_factor(problem, params, free, factor, options, true)
}

/// `from_residuals`: scale by the observed residual sigma (after a solve), else by 1.
fn from_factor(
    problem: &Problem,
    params: &[f64],
    free: &FreeSet,
    factor: &ScaledFactor,
    options: &UncertaintyOptions,
    from_residuals: bool,
) -> Result<Uncertainty, UncertaintyError> {
    options.validate()?;
    check_lengths(problem, params, free)?;
    if !factor.cost.is_finite() || factor.r_scaled.iter().any(|v| !v.is_finite()) {
        return Err(UncertaintyError::NonFinite);
    }
    let free_idx = free.free_indices();
    let nf = free_idx.len();
    let unknowns = problem.unknowns();
    let svd = crate::solve::bounded::svd(&factor.columns(&free_idx), false, true)
        .ok_or(UncertaintyError::NonFinite)?;
    let v_t = svd.v_t.as_ref().expect("SVD with V");
    let sv: Vec<f64> = svd.singular_values.iter().copied().collect();
    let max = sv.iter().fold(0.0f64, |m, &v| m.max(v));
    let cut = options.rank_tolerance * max;
    let kept: Vec<usize> = (0..sv.len()).filter(|&k| sv[k] > cut).collect();
    let null: Vec<usize> = (0..sv.len()).filter(|&k| sv[k] <= cut).collect();
    let rank = kept.len();
    let m = factor.n_rows;
    if from_residuals && m <= rank {
        return Err(UncertaintyError::NoDegreesOfFreedom { residuals: m, rank });
    }
    let dof = m.saturating_sub(rank);
    let s2 = if from_residuals {
        2.0 * factor.cost / dof as f64
    } else {
        1.0
    };
    // Per-column scale back to interface units: J = J_s D.
    let d_inv: Vec<f64> = free_idx
        .iter()
        .map(|&j| {
            let n = factor.column_norms[j];
            if n > 0.0 && !factor.unseen[j] {
                1.0 / n
            } else {
                1.0
            }
        })
        .collect();
    let mut cov = DMatrix::<f64>::zeros(nf, nf);
    for &k in &kept {
        let w = 1.0 / (sv[k] * sv[k]);
        for i in 0..nf {
            let vi = v_t[(k, i)] * w;
            for j in 0..nf {
                cov[(i, j)] += vi * v_t[(k, j)];
            }
        }
    }
    for i in 0..nf {
        for j in 0..nf {
            cov[(i, j)] *= s2 * d_inv[i] * d_inv[j];
        }
    }
    // A free direction SVD does not return (more free columns than rows) is not determined.
    let null_weight: Vec<f64> = (0..nf)
        .map(|i| {
            let in_kept: f64 = kept.iter().map(|&k| v_t[(k, i)].powi(2)).sum();
            (1.0 - in_kept).max(0.0)
        })
        .collect();
    let determined: Vec<bool> = null_weight
        .iter()
        .map(|&w| w <= options.undetermined_component)
        .collect();
    let params_out = free_idx
        .iter()
        .enumerate()
        .map(|(i, &j)| ParamUncertainty {
            index: j,
            name: unknowns.name(j).to_string(),
            unit: unknowns.unit(j).to_string(),
            value: params[j],
            std_dev: determined[i].then(|| cov[(i, i)].sqrt()),
        })
        .collect();
    let mut correlations = Vec::new();
    for i in 0..nf {
        for k in i + 1..nf {
            if !(determined[i] && determined[k]) {
                continue;
            }
            let rho = cov[(i, k)] / (cov[(i, i)] * cov[(k, k)]).sqrt();
            if rho.abs() > options.correlation_threshold {
                correlations.push(Correlation {
                    a: unknowns.name(free_idx[i]).to_string(),
                    b: unknowns.name(free_idx[k]).to_string(),
                    rho,
                });
            }
        }
    }
    correlations.sort_by(|x, y| y.rho.abs().total_cmp(&x.rho.abs()));
    let mut null_sorted = null.clone();
    null_sorted.sort_by(|&a, &b| sv[a].total_cmp(&sv[b]));
    let undetermined = null_sorted
        .iter()
        .map(|&k| {
            let mut components: Vec<(String, f64)> = (0..nf)
                .filter(|&i| v_t[(k, i)].abs() > 0.1)
                .map(|i| (unknowns.name(free_idx[i]).to_string(), v_t[(k, i)]))
                .collect();
            components.sort_by(|x, y| y.1.abs().total_cmp(&x.1.abs()));
            UndeterminedDirection {
                relative_singular_value: if max > 0.0 { sv[k] / max } else { 0.0 },
                components,
            }
        })
        .collect();
    Ok(Uncertainty {
        free: free.clone(),
        n_residuals: m,
        rank,
        degrees_of_freedom: dof,
        residual_sigma: s2.sqrt(),
        covariance: cov,
        params: params_out,
        correlations,
        undetermined,
    })
}

/// At most this many configurations are propagated by [`Uncertainty::predicted_accuracy`]; a
/// larger data set is sampled at an even stride (the figures are statistics, not a list).
pub const PREDICTION_MAX_CONFIGURATIONS: usize = 20_000;

/// The predicted end-point accuracy over a data set's workspace: at each reading's joint values,
/// the 1-sigma position error (mm, `sqrt(trace)` of the propagated 3 x 3 covariance) of the point
/// that reading measured (its sphere, or the end-point frame's origin for a pose reading). It
/// holds only what the noise model holds: independent per-reading noise of the stated (scaled)
/// sigmas; systematic errors the model lacks (backlash, compliance, thermal drift) add to it.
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

impl Uncertainty {
    /// Standard deviation of every model parameter as the model file writes it (link angles as
    /// alpha, beta, gamma; the covariance is in chart coordinates, [`crate::model::chart`]) at
    /// unknowns `params`: `None` for a parameter the data do not determine, `Some(0)` for one
    /// held fixed, and infinity for an angle at gimbal lock, which no data determine alone.
    pub fn model_std_devs(&self, problem: &Problem, params: &[f64]) -> Vec<Option<f64>> {
        let model = problem.model;
        let mut var: Vec<Option<f64>> = vec![Some(0.0); model.n_params()];
        let pos: std::collections::HashMap<usize, usize> = self
            .free
            .free_indices()
            .into_iter()
            .enumerate()
            .map(|(k, j)| (j, k))
            .collect();
        for (k, p) in self.params.iter().enumerate() {
            if p.index < model.n_params() {
                var[p.index] = p.std_dev.map(|_| self.covariance[(k, k)]);
            }
        }
        let stride = crate::model::LINK_PARAMS + crate::model::JOINT_PARAMS;
        for l in 0..model.n_links() {
            let s = stride * l + 3;
            if (s..s + 3).all(|i| !pos.contains_key(&i)) {
                continue;
            }
            let block = Matrix3::from_fn(|a, b| match (pos.get(&(s + a)), pos.get(&(s + b))) {
                (Some(&i), Some(&k)) => self.covariance[(i, k)],
                _ => 0.0,
            });
            let euler = crate::model::chart::euler_covariance(params[s + 1], &block);
            // alpha moves with rz and rx, beta with ry, gamma with rx.
            let needs = [[0, 2], [1, 1], [2, 2]];
            let known: Vec<bool> = (0..3).map(|a| var[s + a].is_some()).collect();
            for (a, n) in needs.iter().enumerate() {
                var[s + a] = (known[n[0]] && known[n[1]]).then(|| euler[(a, a)]);
            }
        }
        var.into_iter()
            .map(|v| v.map(|v| v.max(0.0).sqrt()))
            .collect()
    }

    /// Covariance (mm^2, world frame) of the predicted world position of `point_in_endpoint_mm`
    /// at joint readings `q`, propagated from the parameter covariance at unknowns `params`.
    pub fn position_covariance_mm2(
        &self,
        problem: &Problem,
        params: &[f64],
        q: &[f64],
        point_in_endpoint_mm: &Vector3<f64>,
    ) -> Result<Matrix3<f64>, UncertaintyError> {
        let nj = problem.model.n_readings();
        if q.len() != nj {
            return Err(UncertaintyError::ConfigLength {
                got: q.len(),
                expected: nj,
            });
        }
        if params.len() != problem.n_params() {
            return Err(UncertaintyError::Length {
                expected: problem.n_params(),
                got: params.len(),
            });
        }
        let chain: Chain = problem.chain(params);
        let mut ws = Workspace::new(&chain);
        let pose = forward_kinematics(&chain, &mut ws, q);
        let p = pose.transform_point(point_in_endpoint_mm);
        let np = problem.model.n_params();
        let mut rows = vec![0.0; 3 * np];
        {
            let (a, rest) = rows.split_at_mut(np);
            let (b, c) = rest.split_at_mut(np);
            point_param_jacobian(&chain, &ws, &p, [a, b, c]);
        }
        // Free columns only; bar offsets do not move the point.
        let free_idx = self.free.free_indices();
        let jf = DMatrix::from_fn(3, free_idx.len(), |k, i| {
            let j = free_idx[i];
            if j < np { rows[k * np + j] } else { 0.0 }
        });
        let c = &jf * &self.covariance * jf.transpose();
        Ok(Matrix3::from_fn(|r, k| c[(r, k)]))
    }

    /// The predicted end-point position uncertainty over the configurations of `problem`'s
    /// readings (at most `max_configs` of them, evenly spaced), at each reading's point (its
    /// sphere; the end-point origin for a pose).
    pub fn predicted_over_readings(
        &self,
        problem: &Problem,
        params: &[f64],
        max_configs: usize,
    ) -> EndpointPrediction {
        let n = problem.data.len();
        let step = n.div_ceil(max_configs.max(1)).max(1);
        let items = (0..n)
            .step_by(step)
            .map(|i| (problem.data.q(i).to_vec(), reading_point(problem, i)));
        self.predicted_at(problem, params, items)
    }

    /// The same over `n` configurations drawn uniformly within the joint limits (seeded), the
    /// readings' points taken in turn: what the calibrated robot is good for across its
    /// workspace, not only where it was measured.
    pub fn predicted_over_workspace(
        &self,
        problem: &Problem,
        params: &[f64],
        n: usize,
        seed: u64,
    ) -> EndpointPrediction {
        use rand::RngExt;
        let mut rng = crate::random::rng_from_seed(seed);
        let joints: Vec<&crate::model::Joint> = problem.model.reading_joints().collect();
        let m = problem.data.len().max(1);
        let items: Vec<(Vec<f64>, Vector3<f64>)> = (0..n)
            .map(|k| {
                let q = joints
                    .iter()
                    .map(|j| {
                        let (lo, hi) = j.finite_limits();
                        rng.random_range(lo..=hi)
                    })
                    .collect();
                (q, reading_point(problem, k % m))
            })
            .collect();
        self.predicted_at(problem, params, items.into_iter())
    }

    /// `sqrt(trace)` of the position covariance at each (configuration, end-point point), and
    /// each free unknown's own share of it (its variance alone, mm RMS), largest first.
    fn predicted_at(
        &self,
        problem: &Problem,
        params: &[f64],
        items: impl Iterator<Item = (Vec<f64>, Vector3<f64>)>,
    ) -> EndpointPrediction {
        let chain = problem.chain(params);
        let mut ws = Workspace::new(&chain);
        let np = problem.model.n_params();
        let free_idx = self.free.free_indices();
        let nf = free_idx.len();
        let mut rows = vec![0.0; 3 * np];
        let (mut sum_sq, mut max_mm, mut count) = (0.0, 0.0f64, 0);
        let mut share = vec![0.0; nf];
        for (q, point) in items {
            let pose = forward_kinematics(&chain, &mut ws, &q);
            let p = pose.transform_point(&point);
            {
                let (a, rest) = rows.split_at_mut(np);
                let (b, c) = rest.split_at_mut(np);
                point_param_jacobian(&chain, &ws, &p, [a, b, c]);
            }
            let jf = DMatrix::from_fn(3, nf, |k, c| {
                let j = free_idx[c];
                if j < np { rows[k * np + j] } else { 0.0 }
            });
            let var = (&jf * &self.covariance * jf.transpose()).trace().max(0.0);
            sum_sq += var;
            max_mm = max_mm.max(var.sqrt());
            count += 1;
            for (c, s) in share.iter_mut().enumerate() {
                *s += jf.column(c).norm_squared() * self.covariance[(c, c)].max(0.0);
            }
        }
        let count_f = count.max(1) as f64;
        let mut worst: Vec<(String, f64)> = share
            .iter()
            .enumerate()
            .map(|(c, &s)| (problem.param_name(free_idx[c]), (s / count_f).sqrt()))
            .collect();
        worst.sort_by(|a, b| b.1.total_cmp(&a.1));
        EndpointPrediction {
            rms_mm: (sum_sq / count_f).sqrt(),
            max_mm,
            n_configs: count,
            contributions_mm: worst,
        }
    }

    /// Expected position error (mm): `sqrt(trace)` of [`Uncertainty::position_covariance_mm2`].
    pub fn expected_position_error_mm(
        &self,
        problem: &Problem,
        params: &[f64],
        q: &[f64],
        point_in_endpoint_mm: &Vector3<f64>,
    ) -> Result<f64, UncertaintyError> {
        Ok(self
            .position_covariance_mm2(problem, params, q, point_in_endpoint_mm)?
            .trace()
            .max(0.0)
            .sqrt())
    }

    /// The predicted 1-sigma end-point error over the configurations of `problem`'s data at
    /// unknowns `params` (see [`DataAccuracy`]).
    pub fn predicted_data_accuracy(
        &self,
        problem: &Problem,
        params: &[f64],
    ) -> Result<DataAccuracy, UncertaintyError> {
        use crate::measure::measurement::Observation;
        let n = problem.data.len();
        if n == 0 {
            return Err(UncertaintyError::NoData);
        }
        let stride = n.div_ceil(PREDICTION_MAX_CONFIGURATIONS);
        let mut per = Vec::with_capacity(n / stride + 1);
        for i in (0..n).step_by(stride) {
            let point = match problem.data.reading(i).observation {
                Observation::BallBar { sphere, .. }
                | Observation::Position { sphere, .. }
                | Observation::Socket { sphere, .. } => problem.fixture.spheres_mm[sphere],
                Observation::Pose { .. }
                | Observation::Distance { .. }
                | Observation::Prior { .. } => Vector3::zeros(),
            };
            let q = problem.data.q(i);
            let error_mm = self.expected_position_error_mm(problem, params, q, &point)?;
            let chain = problem.chain(params);
            let mut ws = Workspace::new(&chain);
            let p = forward_kinematics(&chain, &mut ws, q).transform_point(&point);
            per.push(PredictedPoint {
                reading: i,
                point_world_mm: [p.x, p.y, p.z],
                error_mm,
            });
        }
        let errors = per.iter().map(|p| p.error_mm).collect();
        Ok(DataAccuracy {
            n_readings: n,
            accuracy: PredictedAccuracy::from_errors(errors),
            points: per,
        })
    }

    /// The predicted 1-sigma end-point position error (mm) of `point_in_endpoint_mm` over the
    /// configurations `q_list`: each one's `sqrt(trace)` of the propagated covariance, and
    /// their RMS, 95th percentile (nearest rank) and maximum.
    pub fn predicted_position_errors(
        &self,
        problem: &Problem,
        params: &[f64],
        q_list: &[Vec<f64>],
        point_in_endpoint_mm: &Vector3<f64>,
    ) -> Result<PredictedAccuracy, UncertaintyError> {
        let per_configuration_mm = q_list
            .iter()
            .map(|q| self.expected_position_error_mm(problem, params, q, point_in_endpoint_mm))
            .collect::<Result<Vec<f64>, _>>()?;
        Ok(PredictedAccuracy::from_errors(per_configuration_mm))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measure::measurement::{Dataset, Observation, Reading};
    use crate::measure::residual::NoiseSigmas;
    use crate::model::kinematics::point_world_mm;
    use crate::samples::{paper_fixture, puma560};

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
        let data_accuracy = unc.predicted_data_accuracy(&problem, &params).unwrap();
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
}
