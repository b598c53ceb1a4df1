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

/// Uncertainty from a scaled factor of the problem at `params` ([`scaled_factor`]).
pub fn uncertainty_from_factor(
    problem: &Problem,
    params: &[f64],
    free: &FreeSet,
    factor: &ScaledFactor,
    options: &UncertaintyOptions,
) -> Result<Uncertainty, UncertaintyError> {
    options.validate()?;
    check_lengths(problem, params, free)?;
    if !factor.cost.is_finite() || factor.r_scaled.iter().any(|v| !v.is_finite()) {
        return Err(UncertaintyError::NonFinite);
    }
    let free_idx = free.free_indices();
    let nf = free_idx.len();
    let unknowns = problem.unknowns();
    let svd = factor.columns(&free_idx).svd(false, true);
    let v_t = svd.v_t.as_ref().expect("SVD with V");
    let sv: Vec<f64> = svd.singular_values.iter().copied().collect();
    let max = sv.iter().fold(0.0f64, |m, &v| m.max(v));
    let cut = options.rank_tolerance * max;
    let kept: Vec<usize> = (0..sv.len()).filter(|&k| sv[k] > cut).collect();
    let null: Vec<usize> = (0..sv.len()).filter(|&k| sv[k] <= cut).collect();
    let rank = kept.len();
    let m = factor.n_rows;
    if m <= rank {
        return Err(UncertaintyError::NoDegreesOfFreedom { residuals: m, rank });
    }
    let dof = m - rank;
    let s2 = 2.0 * factor.cost / dof as f64;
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

impl Uncertainty {
    /// Covariance (mm^2, world frame) of the predicted world position of `point_in_endpoint_mm`
    /// at joint readings `q`, propagated from the parameter covariance at unknowns `params`.
    pub fn position_covariance_mm2(
        &self,
        problem: &Problem,
        params: &[f64],
        q: &[f64],
        point_in_endpoint_mm: &Vector3<f64>,
    ) -> Result<Matrix3<f64>, UncertaintyError> {
        let nj = problem.model.n_joints();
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
            p95_mm: at(0.95),
            max_mm: at(1.0),
            per_configuration_mm,
        }
    }
}
