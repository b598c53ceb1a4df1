//! The rank service: the column-scaled `R` factor of a problem's weighted Jacobian, its singular
//! values and the numerical rank, with one default tolerance. The identifiability analysis, the
//! solver's verdict and the uncertainty figures all count ranks here.
//!
//! 1. **Column scaling.** The columns of `J` are in different units (per mm, per degree, per unit
//!    of encoder scale) and differ in size by orders of magnitude, which would make any singular
//!    value threshold depend on the choice of units. Each column is divided by its Euclidean norm
//!    (`J_s = J D^-1`, `D = diag(|J e_j|)`). A column whose norm is at most `rank_tolerance` times
//!    the largest of its unit (mm, deg, unitless) is one the data do not see at all: it stays zero (never blown up to unit size).
//! 2. **A streamed R factor.** `J` is folded into the `P x P` triangular factor `R` of its QR
//!    decomposition block by block ([`crate::solve::qr::StreamedQr`]), so a million readings never
//!    need the full `J` in memory. `R` has the singular values of `J` to working precision, where
//!    the eigenvalues of `J^T J` would square the condition number. Householder QR is backward
//!    stable column by column, so scaling the columns of `R` after the factorisation (`R D^-1` is
//!    the factor of `J D^-1`) is as accurate as scaling `J` first.
//! 3. **A relative tolerance** ([`DEFAULT_RANK_TOLERANCE`]): singular values of `J_s` (over the
//!    columns asked for) at or below `rank_tolerance * sigma_max` count as zero.

use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::measure::problem::{Problem, ProblemError};
use crate::model::kinematics::Workspace;
use crate::solve::loss::Loss;
use crate::solve::qr::StreamedQr;

/// Default rank tolerance, relative to the largest singular value of the column-scaled Jacobian.
///
/// Measured on noise-free PUMA 560 data (150 to 450 readings per data set at random
/// configurations within the joint limits, see `tests/identifiability.rs`): the exact
/// redundancies of the 54-parameter model sit at or below 1e-15 of `sigma_max` for every kind of
/// data (one to nine ball-bar pairings, positions, poses), while the weakest identified direction
/// sits at 4e-2 to 1.3e-1 (the 36th singular value with all nine pairings is 3.7e-2). `1e-9`
/// lies six decades above the first group, so rounding (which grows slowly with the number of
/// readings) never adds to the count; and seven below the second, so that data confined to a few
/// shells, whose weakest directions are much weaker than random configurations give, are still
/// counted in full. It is also well below `sqrt(eps) = 1.5e-8`, the floor of any analysis through
/// `J^T J`, which is why that route is not taken. [`Identifiability::rank_gap`] reports how
/// clearly a given data set separates the two groups.
pub const DEFAULT_RANK_TOLERANCE: f64 = 1e-9;

/// Readings per block of the streamed factorisation by default. The blocks are fixed by this
/// number alone, never by the thread count, so results do not depend on the machine.
pub const DEFAULT_BLOCK_READINGS: usize = 1024;

/// How a factor is built and a rank counted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RankOptions {
    /// Relative tolerance on the singular values of the column-scaled Jacobian, and on the column
    /// norms for unseen columns. Default [`DEFAULT_RANK_TOLERANCE`]. Must be in (0, 1).
    pub rank_tolerance: f64,
    /// Readings per block. Default [`DEFAULT_BLOCK_READINGS`].
    pub block_readings: usize,
}

impl Default for RankOptions {
    fn default() -> Self {
        RankOptions {
            rank_tolerance: DEFAULT_RANK_TOLERANCE,
            block_readings: DEFAULT_BLOCK_READINGS,
        }
    }
}

/// The column-scaled `R` factor of a problem's weighted (and loss-corrected) Jacobian.
#[derive(Clone, Debug, PartialEq)]
pub struct ScaledFactor {
    /// `P x P` upper-triangular `R D^-1`, whose singular values are those of `J D^-1`.
    pub r_scaled: DMatrix<f64>,
    /// `|J e_j|` of the weighted, unscaled Jacobian.
    pub column_norms: Vec<f64>,
    /// Columns the data do not see (norm at or below `rank_tolerance` times the largest column
    /// of the same unit, mm, deg or unitless): left at zero in `r_scaled`.
    pub unseen: Vec<bool>,
    pub n_rows: usize,
    /// `1/2 sum rho` of the (loss-corrected) residuals at the factor's unknowns.
    pub cost: f64,
    /// The tolerance the unseen columns were judged with.
    pub rank_tolerance: f64,
}

/// Folds the weighted Jacobian of `problem` at unknowns `params`, corrected by `loss` as the
/// solver's normal equations are, into its column-scaled `R` factor, in blocks of
/// `opts.block_readings` readings (evaluated in parallel, merged in block order, so the result
/// does not depend on the thread count).
pub fn scaled_factor(
    problem: &Problem,
    params: &[f64],
    loss: &Loss,
    opts: &RankOptions,
) -> Result<ScaledFactor, ProblemError> {
    problem.check(params)?;
    let np = problem.n_params();
    let chain = problem.chain(params);
    let n = problem.data.len();
    let block = opts.block_readings.max(1);
    let n_blocks = n.div_ceil(block);
    // Waves of blocks bound the memory held at once (one R per block in flight).
    const WAVE: usize = 64;
    let mut qr = StreamedQr::new(np);
    let mut cost = 0.0;
    for wave_start in (0..n_blocks).step_by(WAVE) {
        let wave: Vec<Result<(StreamedQr, f64), ProblemError>> = (wave_start
            ..(wave_start + WAVE).min(n_blocks))
            .into_par_iter()
            .map(|b| {
                let range = b * block..((b + 1) * block).min(n);
                let mut ws = Workspace::new(&chain);
                let mut residuals = Vec::new();
                let mut rows = Vec::new();
                problem.evaluate_rows(
                    &chain,
                    &mut ws,
                    params,
                    range.clone(),
                    &mut residuals,
                    Some(&mut rows),
                );
                if let Some(bad) = rows.iter().position(|v| !v.is_finite()) {
                    let (row, col) = (bad / np, bad % np);
                    let first_row: usize = problem.data.readings()[..range.start]
                        .iter()
                        .map(|r| r.observation.dim())
                        .sum();
                    return Err(ProblemError::NonFiniteJacobian {
                        reading: problem.data.reading_ref(
                            problem
                                .reading_of_row(first_row + row)
                                .unwrap_or(range.start),
                        ),
                        param: problem.param_name(col),
                    });
                }
                let mut rho = 0.0;
                let mut row = 0;
                for i in range {
                    let d = problem.data.reading(i).observation.dim();
                    rho += loss.correct_block(
                        &mut residuals[row..row + d],
                        &mut rows[row * np..(row + d) * np],
                        np,
                    );
                    row += d;
                }
                let mut part = StreamedQr::new(np);
                // The block's scratch goes with `rows`, not with the part kept until the merge.
                let mut scratch = Vec::new();
                part.add_rows_using(&rows, &mut scratch);
                Ok((part, 0.5 * rho))
            })
            .collect();
        for part in wave {
            let (part, c) = part?;
            qr.merge(&part);
            cost += c;
        }
    }
    Ok(ScaledFactor::from_qr(
        problem,
        &qr,
        cost,
        opts.rank_tolerance,
    ))
}

impl ScaledFactor {
    /// The column-scaled factor of the rows `qr` holds, their cost, with unseen columns judged
    /// at `rank_tolerance`.
    pub(crate) fn from_qr(
        problem: &Problem,
        qr: &StreamedQr,
        cost: f64,
        rank_tolerance: f64,
    ) -> ScaledFactor {
        let np = problem.n_params();
        let column_norms = qr.column_norms();
        let unseen = unseen_columns(problem, &column_norms, rank_tolerance);
        let mut r_scaled = qr.r();
        for j in 0..np {
            let s = if unseen[j] {
                0.0
            } else {
                1.0 / column_norms[j]
            };
            r_scaled.column_mut(j).scale_mut(s);
        }
        ScaledFactor {
            r_scaled,
            column_norms,
            unseen,
            n_rows: qr.n_rows(),
            cost,
            rank_tolerance,
        }
    }

    /// Columns `cols` of the scaled factor.
    pub fn columns(&self, cols: &[usize]) -> DMatrix<f64> {
        self.r_scaled.select_columns(cols)
    }

    /// Singular values of the scaled columns `cols`, descending.
    pub fn singular_values(&self, cols: &[usize]) -> Vec<f64> {
        sorted_singular_values(&self.columns(cols))
    }

    /// Numerical rank of the scaled columns `cols` at relative tolerance `rank_tolerance`.
    pub fn rank(&self, cols: &[usize], rank_tolerance: f64) -> usize {
        numerical_rank(&self.singular_values(cols), rank_tolerance)
    }
}

/// The columns the data do not see: a column is unseen when its norm (`column_norms`, one per
/// unknown) is at most `rank_tolerance` times the largest of its own unit's. Norms of mm, deg and
/// unitless columns are not comparable (a joint scale's column is thousands of times a
/// translation's).
pub(crate) fn unseen_columns(
    problem: &Problem,
    column_norms: &[f64],
    rank_tolerance: f64,
) -> Vec<bool> {
    let np = column_norms.len();
    let units: Vec<_> = (0..np).map(|j| problem.param_unit(j)).collect();
    let largest_of = |unit| {
        (0..np)
            .filter(|&j| units[j] == unit)
            .fold(0.0f64, |m, j| m.max(column_norms[j]))
    };
    (0..np)
        .map(|j| column_norms[j] <= rank_tolerance * largest_of(units[j]))
        .collect()
}

/// Singular values of a matrix, descending, with bounded work ([`crate::solve::bounded`]). If
/// the SVD fails (a non-finite entry, or no convergence within its bound; the factors built here
/// are finite and column-scaled, so neither is expected) every value is NaN, which counts as
/// rank 0: a not-usable verdict, never a hang.
pub fn sorted_singular_values(m: &DMatrix<f64>) -> Vec<f64> {
    crate::solve::bounded::singular_values(m)
        .unwrap_or_else(|| vec![f64::NAN; m.nrows().min(m.ncols())])
}

/// The number of singular values `s` (descending) above `rank_tolerance * s[0]`.
pub fn numerical_rank(s: &[f64], rank_tolerance: f64) -> usize {
    let smax = s.first().copied().unwrap_or(0.0);
    s.iter().filter(|&&v| v > rank_tolerance * smax).count()
}

/// Below this relative singular value the scaled normal matrix `J^T J` cannot tell a weak
/// direction from an exact redundancy: forming it squares the condition number, and its rounding
/// (about `1e-14` relative) puts exact zeros near `1e-7`.
pub const NORMAL_EQUATIONS_FLOOR: f64 = 1e-6;

/// The numerical rank of the columns `cols` of `J` from its normal matrix `jtj`, when that is
/// decidable without a factor: every scaled singular value is above [`NORMAL_EQUATIONS_FLOOR`]
/// (then all count), or at least `max_rank` of them are (the most the data can identify, so the
/// others are exact redundancies), or the tolerance is at or above the floor. `None` means:
/// count it on a [`ScaledFactor`] instead.
pub fn rank_from_normal(
    jtj: &DMatrix<f64>,
    cols: &[usize],
    rank_tolerance: f64,
    max_rank: usize,
) -> Option<usize> {
    if cols.is_empty() {
        return Some(0);
    }
    let a = scaled_normal(jtj, cols)?;
    let s = normal_singular_values(&a)?;
    if rank_tolerance >= NORMAL_EQUATIONS_FLOOR {
        return Some(numerical_rank(&s, rank_tolerance));
    }
    let clear = numerical_rank(&s, NORMAL_EQUATIONS_FLOOR);
    (clear == s.len() || clear >= max_rank).then_some(clear)
}

/// The singular values (descending) of `J` from its normal matrix `a = J^T J`: the square roots
/// of its eigenvalues, rounding's negative ones (far below any floor used here) as their size.
fn normal_singular_values(a: &DMatrix<f64>) -> Option<Vec<f64>> {
    let mut s: Vec<f64> = crate::solve::bounded::symmetric_eigenvalues(a)?
        .iter()
        .map(|l| l.abs().sqrt())
        .collect();
    s.sort_by(|a, b| b.total_cmp(a));
    Some(s)
}

/// The columns `cols` of `jtj`, rows and columns scaled to a unit diagonal (the normal matrix of
/// `J D^-1`); `None` when a diagonal entry is not finite and positive.
fn scaled_normal(jtj: &DMatrix<f64>, cols: &[usize]) -> Option<DMatrix<f64>> {
    let d: Vec<f64> = cols.iter().map(|&j| jtj[(j, j)]).collect();
    if d.iter().any(|&v| !(v.is_finite() && v > 0.0)) {
        return None;
    }
    let norms: Vec<f64> = d.iter().map(|v| v.sqrt()).collect();
    Some(DMatrix::from_fn(cols.len(), cols.len(), |i, k| {
        jtj[(cols[i], cols[k])] / (norms[i] * norms[k])
    }))
}

/// The smallest eigenvalue of the column-scaled free `J^T J`, relative to the largest, at which
/// its normal equations decide the free unknowns' figures as well as the factor: the free
/// columns' condition number is then at most 1e3, so every singular value is far above any rank
/// tolerance used (rounding in `J^T J` moves its eigenvalues by about 1e-14 of the largest), and
/// the covariance from `J^T J` is that of the factor to about `1e6 eps`, 1e-10.
pub const NORMAL_MIN_EIGEN_RATIO: f64 = 1e-6;

/// The eigen-decomposition of the column-scaled free `J^T J`, `A = V S^2 V^T`.
pub(crate) struct NormalSpectrum {
    /// `S^2`, descending.
    pub eigenvalues: Vec<f64>,
    /// `V`: a column per eigenvalue, a row per free unknown.
    pub eigenvectors: DMatrix<f64>,
    /// `|J e_j|` of each free unknown.
    pub column_norms: Vec<f64>,
}

/// The spectrum of the free unknowns `free_idx` from the normal equations `jtj` (every column)
/// when it decides their rank and figures without the factor: every free column seen
/// ([`unseen_columns`]) and the smallest eigenvalue at least [`NORMAL_MIN_EIGEN_RATIO`] of the
/// largest (and the singular values ten times clear of `rank_tolerance`); `None` otherwise.
pub(crate) fn clear_normal_spectrum(
    problem: &Problem,
    jtj: &DMatrix<f64>,
    free_idx: &[usize],
    rank_tolerance: f64,
) -> Option<NormalSpectrum> {
    let (a, column_norms) = scaled_free_normal(problem, jtj, free_idx, rank_tolerance)?;
    let nf = free_idx.len();
    let eig = crate::solve::bounded::symmetric_eigen(a)?;
    let mut order: Vec<usize> = (0..nf).collect();
    order.sort_by(|&x, &y| eig.eigenvalues[y].total_cmp(&eig.eigenvalues[x]));
    let eigenvalues: Vec<f64> = order.iter().map(|&k| eig.eigenvalues[k]).collect();
    clear_spectrum(&eigenvalues, rank_tolerance).then(|| NormalSpectrum {
        eigenvalues,
        eigenvectors: DMatrix::from_fn(nf, nf, |i, k| eig.eigenvectors[(i, order[k])]),
        column_norms,
    })
}

/// Whether [`clear_normal_spectrum`] is `Some`, from the eigenvalues alone.
pub(crate) fn normal_spectrum_is_clear(
    problem: &Problem,
    jtj: &DMatrix<f64>,
    free_idx: &[usize],
    rank_tolerance: f64,
) -> bool {
    scaled_free_normal(problem, jtj, free_idx, rank_tolerance)
        .and_then(|(a, _)| crate::solve::bounded::symmetric_eigenvalues(&a))
        .is_some_and(|e| clear_spectrum(&e, rank_tolerance))
}

/// The column-scaled free `J^T J` and its free columns' norms `|J e_j|`; `None` when a free
/// column is unseen, or a norm not finite.
fn scaled_free_normal(
    problem: &Problem,
    jtj: &DMatrix<f64>,
    free_idx: &[usize],
    rank_tolerance: f64,
) -> Option<(DMatrix<f64>, Vec<f64>)> {
    let norms: Vec<f64> = (0..jtj.nrows()).map(|j| jtj[(j, j)].sqrt()).collect();
    if free_idx.is_empty() || norms.iter().any(|n| !n.is_finite()) {
        return None;
    }
    let unseen = unseen_columns(problem, &norms, rank_tolerance);
    if free_idx.iter().any(|&j| unseen[j]) {
        return None;
    }
    let a = scaled_normal(jtj, free_idx)?;
    Some((a, free_idx.iter().map(|&j| norms[j]).collect()))
}

/// Eigenvalues (descending) whose smallest is at least [`NORMAL_MIN_EIGEN_RATIO`] of the largest,
/// and whose singular values are ten times clear of `rank_tolerance`.
fn clear_spectrum(eigenvalues: &[f64], rank_tolerance: f64) -> bool {
    let (Some(&largest), Some(&smallest)) = (eigenvalues.first(), eigenvalues.last()) else {
        return false;
    };
    let min_ratio = NORMAL_MIN_EIGEN_RATIO.max((10.0 * rank_tolerance).powi(2));
    largest > 0.0 && smallest >= min_ratio * largest
}

/// The numerical ranks of the free unknowns `free_idx` and of all unknowns at `params`: from
/// the normal equations `jtj` (every column) where they decide it, else on the scaled factor:
/// `known` (built by the pass that gave `jtj`, with this `loss` and `rank_tolerance`) or one more
/// pass over the data. The factor, if any, is returned for the uncertainty figures to reuse.
#[allow(clippy::too_many_arguments)]
pub fn free_and_all_ranks(
    problem: &Problem,
    params: &[f64],
    jtj: &DMatrix<f64>,
    free_idx: &[usize],
    loss: &Loss,
    rank_tolerance: f64,
    max_rank: usize,
    known: Option<ScaledFactor>,
) -> Result<(usize, usize, Option<ScaledFactor>), ProblemError> {
    let all_idx: Vec<usize> = (0..params.len()).collect();
    let quick = |cols: &[usize]| rank_from_normal(jtj, cols, rank_tolerance, max_rank);
    let (quick_free, quick_all) = rayon::join(|| quick(free_idx), || quick(&all_idx));
    let known = known.filter(|f| f.rank_tolerance == rank_tolerance);
    let factor = if known.is_some() {
        known
    } else if quick_free.is_none() || quick_all.is_none() {
        let opts = RankOptions {
            rank_tolerance,
            ..RankOptions::default()
        };
        Some(scaled_factor(problem, params, loss, &opts)?)
    } else {
        None
    };
    let count = |quick: Option<usize>, cols: &[usize]| {
        quick.unwrap_or_else(|| factor.as_ref().map_or(0, |f| f.rank(cols, rank_tolerance)))
    };
    Ok((
        count(quick_free, free_idx),
        count(quick_all, &all_idx),
        factor,
    ))
}
