//! Uncertainty of the identified parameters, queried after a solve (Ceres' `Covariance` in
//! spirit): the residual sigma with the right degrees of freedom, the covariance of the free
//! parameters, their standard deviations, the strongest correlations, the directions the data do
//! not determine, and the propagation to the predicted world position of an end-point point
//! (over many configurations: [`crate::solve::endpoint_prediction`]).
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
use crate::solve::rank::{
    DEFAULT_RANK_TOLERANCE, RankOptions, ScaledFactor, clear_normal_spectrum, scaled_factor,
};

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
    if let Some(f) = &summary.factor
        && f.rank_tolerance == options.rank_tolerance
    {
        return uncertainty_from_factor(problem, &summary.params, &summary.free, f, options);
    }
    if let Some(jtj) = &summary.normal_at_solution {
        let from_normal = uncertainty_from_normal(
            problem,
            &summary.params,
            &summary.free,
            jtj,
            summary.final_cost,
            options,
        )?;
        if let Some(u) = from_normal {
            return Ok(u);
        }
    }
    estimate_uncertainty(
        problem,
        &summary.params,
        &summary.free,
        &summary.loss,
        options,
    )
}

/// The uncertainty from the normal equations `jtj` (every column, loss-corrected) at `params`,
/// whose cost (`1/2 sum rho`) is `cost`, when they decide it as well as the factor would
/// ([`crate::solve::rank::clear_normal_spectrum`]); `None` when they do not.
pub fn uncertainty_from_normal(
    problem: &Problem,
    params: &[f64],
    free: &FreeSet,
    jtj: &DMatrix<f64>,
    cost: f64,
    options: &UncertaintyOptions,
) -> Result<Option<Uncertainty>, UncertaintyError> {
    options.validate()?;
    check_lengths(problem, params, free)?;
    if jtj.nrows() != problem.n_params() || jtj.ncols() != problem.n_params() {
        return Ok(None);
    }
    let free_idx = free.free_indices();
    let Some(spectrum) = FreeSpectrum::of_normal(problem, jtj, &free_idx, options.rank_tolerance)
    else {
        return Ok(None);
    };
    let rows = Rows {
        n: problem.n_residuals(),
        cost,
    };
    finish(problem, params, free, &spectrum, rows, options, true).map(Some)
}

/// Uncertainty at unknowns `params` with free set `free` (both over `problem.n_params()`).
pub fn estimate_uncertainty(
    problem: &Problem,
    params: &[f64],
    free: &FreeSet,
    loss: &Loss,
    options: &UncertaintyOptions,
) -> Result<Uncertainty, UncertaintyError> {
    let factor = checked_factor(problem, params, free, loss, options)?;
    uncertainty_from_factor(problem, params, free, &factor, options)
}

/// The options and lengths checked, the scaled factor at `params` under `loss`.
fn checked_factor(
    problem: &Problem,
    params: &[f64],
    free: &FreeSet,
    loss: &Loss,
    options: &UncertaintyOptions,
) -> Result<ScaledFactor, UncertaintyError> {
    options.validate()?;
    check_lengths(problem, params, free)?;
    let rank_options = RankOptions {
        rank_tolerance: options.rank_tolerance,
        ..RankOptions::default()
    };
    scaled_factor(problem, params, loss, &rank_options).map_err(|_| UncertaintyError::NonFinite)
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
    let factor = checked_factor(problem, params, free, &Loss::Squared, options)?;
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
    let spectrum = FreeSpectrum::of(factor, &free.free_indices(), options.rank_tolerance)?;
    let rows = Rows {
        n: factor.n_rows,
        cost: factor.cost,
    };
    finish(
        problem,
        params,
        free,
        &spectrum,
        rows,
        options,
        from_residuals,
    )
}

/// The residual rows behind a spectrum: their number and `1/2 sum rho`.
struct Rows {
    n: usize,
    cost: f64,
}

/// The figures from the free columns' spectrum.
fn finish(
    problem: &Problem,
    params: &[f64],
    free: &FreeSet,
    spectrum: &FreeSpectrum,
    rows: Rows,
    options: &UncertaintyOptions,
    from_residuals: bool,
) -> Result<Uncertainty, UncertaintyError> {
    let free_idx = free.free_indices();
    let unknowns = problem.unknowns();
    let rank = spectrum.kept.len();
    let m = rows.n;
    if from_residuals && m <= rank {
        return Err(UncertaintyError::NoDegreesOfFreedom { residuals: m, rank });
    }
    let dof = m.saturating_sub(rank);
    let s2 = if from_residuals {
        2.0 * rows.cost / dof as f64
    } else {
        1.0
    };
    let cov = spectrum.covariance(s2);
    let determined = spectrum.determined(options.undetermined_component);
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
    let name = |i: usize| unknowns.name(free_idx[i]).to_string();
    Ok(Uncertainty {
        free: free.clone(),
        n_residuals: m,
        rank,
        degrees_of_freedom: dof,
        residual_sigma: s2.sqrt(),
        correlations: strong_correlations(&cov, &determined, options.correlation_threshold, name),
        covariance: cov,
        params: params_out,
        undetermined: spectrum.undetermined_directions(name),
    })
}

/// The SVD `A = U S V^T` of the scaled free columns `A = R_s[:, free]`, split at the rank
/// tolerance into the directions kept and the null (undetermined) ones.
struct FreeSpectrum {
    /// `V^T`: rows are directions, columns the free unknowns (scaled).
    v_t: DMatrix<f64>,
    /// Per free unknown, `1 / |J e_j|` (1 for an unseen column): back to interface units.
    d_inv: Vec<f64>,
    singular_values: Vec<f64>,
    max: f64,
    kept: Vec<usize>,
    null: Vec<usize>,
}

impl FreeSpectrum {
    fn of(
        factor: &ScaledFactor,
        free_idx: &[usize],
        rank_tolerance: f64,
    ) -> Result<FreeSpectrum, UncertaintyError> {
        let svd = crate::solve::bounded::svd(&factor.columns(free_idx), false, true)
            .ok_or(UncertaintyError::NonFinite)?;
        let v_t = svd.v_t.expect("SVD with V");
        let sv: Vec<f64> = svd.singular_values.iter().copied().collect();
        let max = sv.iter().fold(0.0f64, |m, &v| m.max(v));
        let cut = rank_tolerance * max;
        let kept: Vec<usize> = (0..sv.len()).filter(|&k| sv[k] > cut).collect();
        let null: Vec<usize> = (0..sv.len()).filter(|&k| sv[k] <= cut).collect();
        let d_inv = free_idx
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
        Ok(FreeSpectrum {
            v_t,
            d_inv,
            singular_values: sv,
            max,
            kept,
            null,
        })
    }

    /// The same from the normal equations `jtj` (every column), when they decide it
    /// ([`clear_normal_spectrum`]); `None` otherwise.
    fn of_normal(
        problem: &Problem,
        jtj: &DMatrix<f64>,
        free_idx: &[usize],
        rank_tolerance: f64,
    ) -> Option<FreeSpectrum> {
        let spectrum = clear_normal_spectrum(problem, jtj, free_idx, rank_tolerance)?;
        let nf = free_idx.len();
        let singular_values: Vec<f64> = spectrum.eigenvalues.iter().map(|l| l.sqrt()).collect();
        Some(FreeSpectrum {
            v_t: spectrum.eigenvectors.transpose(),
            d_inv: spectrum.column_norms.iter().map(|n| 1.0 / n).collect(),
            max: singular_values[0],
            singular_values,
            kept: (0..nf).collect(),
            null: Vec::new(),
        })
    }

    /// The pseudo-inverse `s2 D^-1 V S^-2 V^T D^-1` over the kept directions, in interface
    /// units (squared), free unknowns in the spectrum's order.
    fn covariance(&self, s2: f64) -> DMatrix<f64> {
        let (v_t, sv, d_inv) = (&self.v_t, &self.singular_values, &self.d_inv);
        let nf = d_inv.len();
        let mut cov = DMatrix::<f64>::zeros(nf, nf);
        for &k in &self.kept {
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
        cov
    }

    /// Per free unknown: is its squared component in the undetermined directions at most
    /// `undetermined_component`? A free direction the SVD does not return (more free columns
    /// than rows) is not determined.
    fn determined(&self, undetermined_component: f64) -> Vec<bool> {
        (0..self.v_t.ncols())
            .map(|i| {
                let in_kept: f64 = self.kept.iter().map(|&k| self.v_t[(k, i)].powi(2)).sum();
                (1.0 - in_kept).max(0.0) <= undetermined_component
            })
            .collect()
    }

    /// The null directions, smallest singular value first, with the unknowns each moves
    /// (`name` of a free position).
    fn undetermined_directions(
        &self,
        name: impl Fn(usize) -> String,
    ) -> Vec<UndeterminedDirection> {
        let (v_t, sv) = (&self.v_t, &self.singular_values);
        let mut null_sorted = self.null.clone();
        null_sorted.sort_by(|&a, &b| sv[a].total_cmp(&sv[b]));
        null_sorted
            .iter()
            .map(|&k| {
                let mut components: Vec<(String, f64)> = (0..v_t.ncols())
                    .filter(|&i| v_t[(k, i)].abs() > 0.1)
                    .map(|i| (name(i), v_t[(k, i)]))
                    .collect();
                components.sort_by(|x, y| y.1.abs().total_cmp(&x.1.abs()));
                UndeterminedDirection {
                    relative_singular_value: if self.max > 0.0 {
                        sv[k] / self.max
                    } else {
                        0.0
                    },
                    components,
                }
            })
            .collect()
    }
}

/// Correlations with `|rho| > threshold` between determined free unknowns, strongest first.
fn strong_correlations(
    cov: &DMatrix<f64>,
    determined: &[bool],
    threshold: f64,
    name: impl Fn(usize) -> String,
) -> Vec<Correlation> {
    let nf = cov.nrows();
    let mut correlations = Vec::new();
    for i in 0..nf {
        for k in i + 1..nf {
            if !(determined[i] && determined[k]) {
                continue;
            }
            let rho = cov[(i, k)] / (cov[(i, i)] * cov[(k, k)]).sqrt();
            if rho.abs() > threshold {
                correlations.push(Correlation {
                    a: name(i),
                    b: name(k),
                    rho,
                });
            }
        }
    }
    correlations.sort_by(|x, y| y.rho.abs().total_cmp(&x.rho.abs()));
    correlations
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
        check_configuration(problem, params, q)?;
        let chain: Chain = problem.chain(params);
        let mut ws = Workspace::new(&chain);
        let pose = forward_kinematics(&chain, &mut ws, q);
        let p = pose.transform_point(point_in_endpoint_mm);
        let mut rows = Vec::new();
        let jf = self.free_point_jacobian(&chain, &ws, &p, &mut rows);
        let c = &jf * &self.covariance * jf.transpose();
        Ok(Matrix3::from_fn(|r, k| c[(r, k)]))
    }

    /// The 3 x free Jacobian (mm per interface unit) of the world point `point_world_mm` fixed
    /// to the end-point, on `ws` after [`forward_kinematics`] of `chain`; `rows` is scratch.
    /// Bar offsets do not move the point: their columns are zero.
    pub(crate) fn free_point_jacobian(
        &self,
        chain: &Chain,
        ws: &Workspace,
        point_world_mm: &Vector3<f64>,
        rows: &mut Vec<f64>,
    ) -> DMatrix<f64> {
        let free_idx = self.free.free_indices();
        let mut jf = vec![0.0; 3 * free_idx.len()];
        self.free_point_rows(chain, ws, point_world_mm, &free_idx, rows, &mut jf);
        DMatrix::from_row_slice(3, free_idx.len(), &jf)
    }

    /// The free point Jacobian into `jf`, row-major (3 rows of the free unknowns
    /// `free_idx`), without allocating.
    fn free_point_rows(
        &self,
        chain: &Chain,
        ws: &Workspace,
        point_world_mm: &Vector3<f64>,
        free_idx: &[usize],
        rows: &mut Vec<f64>,
        jf: &mut [f64],
    ) {
        let np = chain.n_params();
        rows.clear();
        rows.resize(3 * np, 0.0);
        {
            let (a, rest) = rows.split_at_mut(np);
            let (b, c) = rest.split_at_mut(np);
            point_param_jacobian(chain, ws, point_world_mm, [a, b, c]);
        }
        let nf = free_idx.len();
        for k in 0..3 {
            for (i, &j) in free_idx.iter().enumerate() {
                jf[k * nf + i] = if j < np { rows[k * np + j] } else { 0.0 };
            }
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
}

/// `q` has one value per joint and `params` one per unknown of `problem`.
pub(crate) fn check_configuration(
    problem: &Problem,
    params: &[f64],
    q: &[f64],
) -> Result<(), UncertaintyError> {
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
    Ok(())
}
