//! The normal equations `J^T J`, `J^T r` and the cost, accumulated in chunks of readings.
//!
//! The full n x P Jacobian is never held: readings are taken [`CHUNK_READINGS`] at a time, their
//! rows are corrected by the robust loss ([`crate::solve::loss`]) and folded into the upper triangle of
//! `J^T J` and into `J^T r` by a rank-k update that takes four rows per pass over the
//! accumulator (AVX2/FMA when the CPU has them). Only the upper triangle is computed; it is
//! mirrored at the end.
//!
//! Determinism: the readings are cut into tasks of [`TASK_READINGS`] (a constant, never the thread
//! count). Each task folds its chunks in order into its own sums; the task sums are then added in
//! task order. The result is therefore bit-identical for any number of threads.
//!
//! [`accumulate_with_factor`] builds the rank service's `R` factor ([`crate::solve::rank`]) from
//! the same rows in the same pass, and takes `J^T J` from it.

use std::ops::Range;

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::measure::measurement::Observation;
use crate::measure::problem::Problem;
use crate::model::kinematics::{Chain, Workspace};
use crate::solve::loss::Loss;
use crate::solve::rank_k::{add_padded_chunk, padded};

mod with_factor;
pub use with_factor::accumulate_with_factor;

/// Readings per chunk: the row block folded into `J^T J` by one matrix product.
pub const CHUNK_READINGS: usize = 256;
/// Readings per parallel task (a whole number of chunks); fixed so that sums do not depend on
/// the thread count.
pub const TASK_READINGS: usize = 8 * CHUNK_READINGS;

/// The accumulated normal equations at one parameter vector.
#[derive(Clone, Debug, PartialEq)]
pub struct NormalEquations {
    /// `J^T J` (P x P, symmetric, both triangles filled) of the loss-corrected rows.
    pub jtj: DMatrix<f64>,
    /// `J^T r` (P) of the loss-corrected rows and residuals; the Gauss-Newton step solves
    /// `J^T J dp = J^T r`.
    pub jtr: DVector<f64>,
    /// `1/2 sum rho(s_i)` over readings (`1/2 sum r^2` for plain least squares).
    pub cost: f64,
    /// Number of scalar residuals.
    pub n_residuals: usize,
    /// What the pass kept of its rows: [`accumulate_keeping`], and [`accumulate_with_factor`]
    /// with its factor.
    pub kept: Option<KeptRows>,
}

/// What a pass keeps of its rows, so that the figures at its unknowns need no pass of their own.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct KeptRows {
    /// Every weighted residual (in sigma, before the loss) in reading order.
    pub weighted_residuals: Vec<f64>,
    /// Per bar, the sum over its ball-bar rows of the weighted Jacobian row divided by the row's
    /// sigma (`n_bars x P`, row-major): the bar offsets' columns against every unknown, for the
    /// test of a bar's offset ([`crate::solve::systematic`]). `None` when the pass did not keep
    /// them, or the bar offsets are unknowns already.
    pub bar_jacobian_sums: Option<Vec<f64>>,
}

/// The cost alone (no Jacobian), for checking a trial step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostEvaluation {
    /// `1/2 sum rho(s_i)`.
    pub cost: f64,
    /// `1/2 sum r^2` of the raw weighted residuals (equal to `cost` for plain least squares).
    pub squared_cost: f64,
    pub n_residuals: usize,
}

/// Per-task buffers, reused across the chunks of a task.
struct Buffers {
    ws: Workspace,
    residuals: Vec<f64>,
    jacobian: Vec<f64>,
    /// A block's rows and the factor's scratch ([`accumulate_with_factor`] only).
    block_rows: Vec<f64>,
    qr_scratch: Vec<f64>,
}

/// A worker's vectors of [`Buffers`] between passes.
type SpareVectors = [Vec<f64>; 4];

thread_local! {
    /// Each worker thread keeps its buffers' vectors from one pass to the next: fresh ones cost
    /// a page fault per 4 kB written (about 1 100 of a run's 1 800 at 8000 readings).
    static SPARE: std::cell::RefCell<Vec<SpareVectors>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl Buffers {
    fn new(chain: &Chain, np: usize) -> Buffers {
        let spare = SPARE.with(|s| s.borrow_mut().pop());
        let [mut residuals, mut jacobian, mut block_rows, mut qr_scratch] =
            spare.unwrap_or_default();
        for v in [
            &mut residuals,
            &mut jacobian,
            &mut block_rows,
            &mut qr_scratch,
        ] {
            v.clear();
        }
        residuals.reserve(6 * CHUNK_READINGS);
        jacobian.reserve(6 * CHUNK_READINGS * padded(np));
        Buffers {
            ws: Workspace::new(chain),
            residuals,
            jacobian,
            block_rows,
            qr_scratch,
        }
    }
}

impl Drop for Buffers {
    fn drop(&mut self) {
        let vectors = [
            std::mem::take(&mut self.residuals),
            std::mem::take(&mut self.jacobian),
            std::mem::take(&mut self.block_rows),
            std::mem::take(&mut self.qr_scratch),
        ];
        // At most a few sets a thread (a pass splits its tasks into a few jobs a worker).
        SPARE.with(|s| {
            let mut s = s.borrow_mut();
            if s.len() < 4 {
                s.push(vectors);
            }
        });
    }
}

fn task_ranges(n: usize) -> Vec<Range<usize>> {
    (0..n.div_ceil(TASK_READINGS))
        .map(|t| t * TASK_READINGS..((t + 1) * TASK_READINGS).min(n))
        .collect()
}

/// Applies the loss to every reading's residual block of a chunk; returns `sum rho` and
/// `sum r^2` (raw), both in reading order.
fn correct_chunk(
    problem: &Problem,
    loss: &Loss,
    range: Range<usize>,
    residuals: &mut [f64],
    jacobian: &mut [f64],
    np: usize,
) -> (f64, f64) {
    let mut rho_sum = 0.0;
    let mut sq_sum = 0.0;
    let with_jac = !jacobian.is_empty();
    let mut row = 0;
    for i in range {
        let d = problem.data.reading(i).observation.dim();
        let r = &mut residuals[row..row + d];
        sq_sum += r.iter().map(|v| v * v).sum::<f64>();
        let j: &mut [f64] = if with_jac {
            &mut jacobian[row * np..(row + d) * np]
        } else {
            &mut []
        };
        rho_sum += loss.correct_block(r, j, np);
        row += d;
    }
    (rho_sum, sq_sum)
}

/// Accumulates the loss-corrected normal equations at unknowns `params` (`problem.n_params()`
/// entries). Runs on the current rayon pool; the result does not depend on its size.
pub fn accumulate(problem: &Problem, params: &[f64], loss: &Loss) -> NormalEquations {
    accumulate_over(problem, params, loss, None, false)
}

/// [`accumulate`] that also keeps the rows' residuals and bar sums ([`NormalEquations::kept`]),
/// bit for bit those [`accumulate_with_factor`] keeps, for the figures at `params`.
pub fn accumulate_keeping(problem: &Problem, params: &[f64], loss: &Loss) -> NormalEquations {
    accumulate_over(problem, params, loss, None, true)
}

/// [`accumulate`] for the unknowns `free` marks only: the rows and columns of the others are
/// zero in `jtj` and `jtr`, and cost nothing in the rank-k update (whose work goes with the
/// square of the columns: 36 free of 54 is under half). The free entries, the cost and the
/// residual count are bit for bit those of [`accumulate`].
pub fn accumulate_free(
    problem: &Problem,
    params: &[f64],
    loss: &Loss,
    free: &[bool],
) -> NormalEquations {
    assert_eq!(free.len(), problem.n_params(), "free mask length");
    let cols: Vec<usize> = (0..free.len()).filter(|&i| free[i]).collect();
    if cols.len() == free.len() {
        return accumulate(problem, params, loss);
    }
    accumulate_over(problem, params, loss, Some(&cols), false)
}

/// Moves columns `cols` (ascending) of every padded row of `xp` (`stride` apart) to the row's
/// front and zeroes the rest of the first `width` entries.
fn compact_rows(xp: &mut [f64], stride: usize, cols: &[usize], width: usize) {
    for row in xp.chunks_exact_mut(stride) {
        for (t, &c) in cols.iter().enumerate() {
            // t <= c: the copy never overwrites a column still to move.
            row[t] = row[c];
        }
        row[cols.len()..width].iter_mut().for_each(|v| *v = 0.0);
    }
}

/// What a pass adds up of its rows besides `J^T J`, a task's or the running total of the
/// tasks: `J^T r`, the cost and residual count, and what the pass keeps (the weighted residuals
/// and each bar's Jacobian sums; both empty when it keeps nothing).
struct RowSums {
    jtr: Vec<f64>,
    cost: f64,
    n_residuals: usize,
    residuals: Vec<f64>,
    bar_sums: Vec<f64>,
}

impl RowSums {
    /// Zero sums: `n_jtr` gradient entries, `n_bar_sums` bar sums, room for `kept` residuals.
    fn new(n_jtr: usize, n_bar_sums: usize, kept: usize) -> RowSums {
        RowSums {
            jtr: vec![0.0; n_jtr],
            cost: 0.0,
            n_residuals: 0,
            residuals: Vec::with_capacity(kept),
            bar_sums: vec![0.0; n_bar_sums],
        }
    }

    /// Adds the next task's sums (tasks in order: the same bits for any thread count).
    fn add(&mut self, task: &RowSums) {
        self.jtr
            .iter_mut()
            .zip(&task.jtr)
            .for_each(|(u, v)| *u += v);
        self.cost += task.cost;
        self.n_residuals += task.n_residuals;
        self.residuals.extend_from_slice(&task.residuals);
        self.bar_sums
            .iter_mut()
            .zip(&task.bar_sums)
            .for_each(|(u, v)| *u += v);
    }

    /// The kept rows (the bar sums only where the bar offsets are not unknowns already).
    fn into_kept(self, problem: &Problem) -> KeptRows {
        KeptRows {
            weighted_residuals: self.residuals,
            bar_jacobian_sums: (!problem.identify_bar_offsets).then_some(self.bar_sums),
        }
    }
}

/// One task's sums in [`accumulate_over`]: the row-major upper triangle of its `J^T J` and the
/// rest.
struct ColumnSums {
    upper: Vec<f64>,
    rows: RowSums,
}

/// The accumulation over every column (`cols` = `None`) or over `cols` only; `keep`: the
/// weighted residuals and bar sums too, as [`accumulate_with_factor`] keeps them.
fn accumulate_over(
    problem: &Problem,
    params: &[f64],
    loss: &Loss,
    cols: Option<&[usize]>,
    keep: bool,
) -> NormalEquations {
    let np = problem.n_params();
    // Columns in the kernel: all, or the chosen ones packed to the front of each row.
    let nk = cols.map_or(np, <[usize]>::len);
    let wk = padded(nk);
    let chain = problem.chain(params);
    let tasks = task_ranges(problem.data.len());
    let n_bar_sums = if keep { bar_columns(problem) * np } else { 0 };
    // Task sums added in task order: the same for any thread count. Waves of tasks bound the
    // partial sums held at once.
    const WAVE_TASKS: usize = 32;
    let mut upper = vec![0.0; wk * wk];
    let kept = if keep { problem.n_residuals() } else { 0 };
    let mut total = RowSums::new(nk, n_bar_sums, kept);
    for wave in tasks.chunks(WAVE_TASKS) {
        let partials: Vec<ColumnSums> = wave
            .par_iter()
            .map_init(
                || Buffers::new(&chain, np),
                |buf, task| {
                    // The rows are written straight into the kernel's padded layout (stride w).
                    let w = padded(np);
                    let mut upper = vec![0.0; wk * wk];
                    let mut sums = RowSums::new(nk, n_bar_sums, 0);
                    let mut start = task.start;
                    while start < task.end {
                        let end = (start + CHUNK_READINGS).min(task.end);
                        buf.residuals.clear();
                        buf.jacobian.clear();
                        problem.evaluate_rows_strided(
                            &chain,
                            &mut buf.ws,
                            params,
                            start..end,
                            &mut buf.residuals,
                            Some(&mut buf.jacobian),
                            w,
                        );
                        if keep {
                            sums.residuals.extend_from_slice(&buf.residuals);
                            add_bar_rows(problem, start..end, &buf.jacobian, w, &mut sums.bar_sums);
                        }
                        // The zero padding stays zero under the loss correction.
                        let (rho, _) = correct_chunk(
                            problem,
                            loss,
                            start..end,
                            &mut buf.residuals,
                            &mut buf.jacobian,
                            w,
                        );
                        sums.cost += 0.5 * rho;
                        sums.n_residuals += buf.residuals.len();
                        if let Some(cols) = cols {
                            compact_rows(&mut buf.jacobian, w, cols, wk);
                        }
                        add_padded_chunk(
                            &buf.jacobian,
                            &buf.residuals,
                            w,
                            nk,
                            &mut upper,
                            &mut sums.jtr,
                        );
                        start = end;
                    }
                    ColumnSums { upper, rows: sums }
                },
            )
            .collect();
        for t in &partials {
            upper.iter_mut().zip(&t.upper).for_each(|(u, v)| *u += v);
            total.add(&t.rows);
        }
    }
    let g = std::mem::take(&mut total.jtr);
    let mut ne = normal_equations(&upper, g, np, cols, total.cost, total.n_residuals);
    if keep {
        ne.kept = Some(total.into_kept(problem));
    }
    ne
}

/// The normal equations from the row-major upper triangle `upper` (width `padded` of the kernel's
/// columns) and `g`, over every column or over `cols` only.
fn normal_equations(
    upper: &[f64],
    g: Vec<f64>,
    np: usize,
    cols: Option<&[usize]>,
    cost: f64,
    n_residuals: usize,
) -> NormalEquations {
    let wk = padded(cols.map_or(np, <[usize]>::len));
    let (jtj, jtr) = match cols {
        None => (
            DMatrix::from_fn(np, np, |r, c| {
                let (i, j) = if r <= c { (r, c) } else { (c, r) };
                upper[i * wk + j]
            }),
            DVector::from_vec(g),
        ),
        Some(cols) => {
            let mut jtj = DMatrix::zeros(np, np);
            let mut jtr = DVector::zeros(np);
            for (a, &i) in cols.iter().enumerate() {
                jtr[i] = g[a];
                for (b, &j) in cols.iter().enumerate() {
                    jtj[(i, j)] = upper[a.min(b) * wk + a.max(b)];
                }
            }
            (jtj, jtr)
        }
    };
    NormalEquations {
        jtj,
        jtr,
        cost,
        n_residuals,
        kept: None,
    }
}

/// Bars whose offsets [`NormalEquations::bar_jacobian_sums`] covers: every bar of the fixture,
/// or none when the offsets are unknowns.
fn bar_columns(problem: &Problem) -> usize {
    if problem.identify_bar_offsets {
        0
    } else {
        problem.fixture.bars.len()
    }
}

/// Adds the weighted Jacobian rows (stride `w`) of the readings `range` to their bars' sums
/// (see [`KeptRows::bar_jacobian_sums`]; `sums` is `n_bars x P`).
pub(crate) fn add_bar_rows(
    problem: &Problem,
    range: Range<usize>,
    jacobian: &[f64],
    w: usize,
    sums: &mut [f64],
) {
    let np = problem.n_params();
    let n_bars = sums.len() / np.max(1);
    if n_bars == 0 {
        return;
    }
    // Every ball-bar row has the same sigma: the chunk's rows are summed, then divided once.
    let sigma = problem.sigmas.ballbar_mm;
    let mut chunk = vec![0.0; n_bars * np];
    let mut row = 0;
    for i in range {
        let obs = problem.data.reading(i).observation;
        if let Observation::BallBar { bar, .. } = obs
            && bar < n_bars
        {
            let jr = &jacobian[row * w..row * w + np];
            for (u, v) in chunk[bar * np..(bar + 1) * np].iter_mut().zip(jr) {
                *u += v;
            }
        }
        row += obs.dim();
    }
    for (u, v) in sums.iter_mut().zip(&chunk) {
        *u += v / sigma;
    }
}

/// The cost at unknowns `params` without any Jacobian (a forward-kinematics pass only).
pub fn evaluate_cost(problem: &Problem, params: &[f64], loss: &Loss) -> CostEvaluation {
    let np = problem.n_params();
    let chain = problem.chain(params);
    let tasks = task_ranges(problem.data.len());
    let partials: Vec<(f64, f64, usize)> = tasks
        .into_par_iter()
        .map_init(
            || Buffers::new(&chain, np),
            |buf, task| {
                let (mut rho, mut sq, mut m) = (0.0, 0.0, 0);
                let mut start = task.start;
                while start < task.end {
                    let end = (start + CHUNK_READINGS).min(task.end);
                    buf.residuals.clear();
                    problem.evaluate_rows(
                        &chain,
                        &mut buf.ws,
                        params,
                        start..end,
                        &mut buf.residuals,
                        None,
                    );
                    let (a, b) =
                        correct_chunk(problem, loss, start..end, &mut buf.residuals, &mut [], np);
                    rho += a;
                    sq += b;
                    m += buf.residuals.len();
                    start = end;
                }
                (rho, sq, m)
            },
        )
        .collect();
    let (mut rho, mut sq, mut m) = (0.0, 0.0, 0);
    for (a, b, c) in &partials {
        rho += a;
        sq += b;
        m += c;
    }
    CostEvaluation {
        cost: 0.5 * rho,
        squared_cost: 0.5 * sq,
        n_residuals: m,
    }
}

/// Weighted residuals of every reading in order (no loss applied), for outlier reports and
/// statistics.
pub fn all_residuals(problem: &Problem, params: &[f64]) -> Vec<f64> {
    let chain = problem.chain(params);
    let np = problem.n_params();
    let tasks = task_ranges(problem.data.len());
    let parts: Vec<Vec<f64>> = tasks
        .into_par_iter()
        .map_init(
            || Buffers::new(&chain, np),
            |buf, task| {
                let mut out = Vec::new();
                problem.evaluate_rows(&chain, &mut buf.ws, params, task, &mut out, None);
                out
            },
        )
        .collect();
    parts.concat()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measure::fixture::Fixture;
    use crate::measure::measurement::{Dataset, Observation, Reading};
    use crate::measure::residual::NoiseSigmas;
    use crate::samples::{paper_fixture, puma560};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn data(n: usize, fixture: &Fixture) -> Dataset {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let model = puma560();
        let mut d = Dataset::new(6);
        for i in 0..n {
            let q: Vec<f64> = model
                .joints()
                .iter()
                .map(|j| rng.random_range(j.lower..j.upper))
                .collect();
            let observation = match i % 5 {
                4 => Observation::Position {
                    sphere: i % 3,
                    position_mm: nalgebra::Vector3::new(100.0, 50.0, 300.0),
                },
                _ => Observation::BallBar {
                    chuck: i % 3,
                    sphere: (i / 3) % 3,
                    bar: i % fixture.bars.len(),
                    length_mm: 500.0 + rng.random_range(-50.0..50.0),
                },
            };
            d.push(
                &q,
                Reading {
                    pose_id: i as u64,
                    observation,
                },
            );
        }
        d
    }

    /// The test problem, with the bar offsets as unknowns or not, and unknowns a little off
    /// its design values.
    fn perturbed<'a>(
        model: &'a crate::model::Model,
        fixture: &'a Fixture,
        data: &'a Dataset,
        offsets: bool,
    ) -> (Problem<'a>, Vec<f64>) {
        let mut problem = Problem::new(model, fixture, data, NoiseSigmas::default());
        problem.identify_bar_offsets = offsets;
        let mut params = problem.initial_params();
        params[3] += 0.01;
        (problem, params)
    }

    #[test]
    fn chunked_parallel_sums_equal_the_dense_product() {
        let fixture = paper_fixture();
        let model = puma560();
        // Not a whole number of chunks or tasks.
        let data = data(2 * TASK_READINGS + 300, &fixture);
        // 56 unknowns with the bar offsets (no padding in the kernel), 54 without (padded).
        for (offsets, loss) in [
            (true, Loss::Squared),
            (true, Loss::Cauchy { scale: 200.0 }),
            (false, Loss::Squared),
            (false, Loss::Cauchy { scale: 200.0 }),
        ] {
            let (problem, params) = perturbed(&model, &fixture, &data, offsets);
            let np = problem.n_params();
            // Dense reference: the whole J, loss-corrected, then J^T J by plain loops.
            let chain = problem.chain(&params);
            let mut ws = Workspace::new(&chain);
            let (mut r, mut j) = (Vec::new(), Vec::new());
            problem.evaluate_rows(
                &chain,
                &mut ws,
                &params,
                0..data.len(),
                &mut r,
                Some(&mut j),
            );
            let (rho, _) = correct_chunk(&problem, &loss, 0..data.len(), &mut r, &mut j, np);
            let m = r.len();
            let mut dense = DMatrix::<f64>::zeros(np, np);
            let mut g = DVector::<f64>::zeros(np);
            for k in 0..m {
                let row = &j[k * np..(k + 1) * np];
                for a in 0..np {
                    g[a] += row[a] * r[k];
                    for b in 0..np {
                        dense[(a, b)] += row[a] * row[b];
                    }
                }
            }
            let one = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .unwrap()
                .install(|| accumulate(&problem, &params, &loss));
            let two = rayon::ThreadPoolBuilder::new()
                .num_threads(2)
                .build()
                .unwrap()
                .install(|| accumulate(&problem, &params, &loss));
            assert_eq!(one, two, "thread count changed the sums");
            assert_eq!(one.n_residuals, m);
            let rel = (&one.jtj - &dense).amax() / dense.amax();
            assert!(rel < 1e-9, "J^T J differs by {rel}");
            let rel = (&one.jtr - &g).amax() / g.amax();
            assert!(rel < 1e-9, "J^T r differs by {rel}");
            assert!((one.cost - 0.5 * rho).abs() < 1e-9 * one.cost);
            let c = evaluate_cost(&problem, &params, &loss);
            assert!((c.cost - one.cost).abs() < 1e-9 * one.cost);
            assert_eq!(c.n_residuals, m);
            // Free columns only (every third held, and the first): the same bits there, zeros
            // elsewhere.
            let free: Vec<bool> = (0..np).map(|i| i % 3 != 1 && i != 0).collect();
            let part = accumulate_free(&problem, &params, &loss, &free);
            assert_eq!((part.cost, part.n_residuals), (one.cost, one.n_residuals));
            for i in 0..np {
                let want = if free[i] { one.jtr[i] } else { 0.0 };
                assert_eq!(part.jtr[i].to_bits(), want.to_bits(), "jtr {i}");
                for j in 0..np {
                    let want = if free[i] && free[j] {
                        one.jtj[(i, j)]
                    } else {
                        0.0
                    };
                    assert_eq!(part.jtj[(i, j)].to_bits(), want.to_bits(), "jtj {i} {j}");
                }
            }
        }
    }

    #[test]
    fn the_keeping_pass_keeps_what_the_factor_pass_keeps() {
        use crate::solve::rank::RankOptions;
        let fixture = paper_fixture();
        let model = puma560();
        let data = data(2 * TASK_READINGS + 300, &fixture);
        for (offsets, loss) in [
            (false, Loss::Squared),
            (true, Loss::Cauchy { scale: 200.0 }),
        ] {
            let (problem, params) = perturbed(&model, &fixture, &data, offsets);
            let (with_factor, _) =
                accumulate_with_factor(&problem, &params, &loss, &RankOptions::default());
            let plain = accumulate(&problem, &params, &loss);
            for threads in [1, 2] {
                let ne = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap()
                    .install(|| accumulate_keeping(&problem, &params, &loss));
                assert_eq!(ne.kept, with_factor.kept, "kept rows, {threads} threads");
                assert_eq!(
                    NormalEquations { kept: None, ..ne },
                    plain,
                    "normal equations, {threads} threads"
                );
            }
        }
    }

    #[test]
    fn one_pass_gives_the_separate_passes() {
        use crate::solve::rank::{RankOptions, scaled_factor};
        let fixture = paper_fixture();
        let model = puma560();
        // Not a whole number of chunks, blocks or tasks.
        let data = data(2 * TASK_READINGS + 300, &fixture);
        for (offsets, loss, block) in [
            (false, Loss::Squared, 1024),
            (true, Loss::Cauchy { scale: 200.0 }, 1024),
            (false, Loss::Huber { scale: 50.0 }, 256),
        ] {
            let (problem, params) = perturbed(&model, &fixture, &data, offsets);
            let opts = RankOptions {
                block_readings: block,
                ..RankOptions::default()
            };
            let separate = (
                accumulate(&problem, &params, &loss),
                scaled_factor(&problem, &params, &loss, &opts).unwrap(),
            );
            let mut one_thread = None;
            for threads in [1, 2] {
                let (ne, factor) = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap()
                    .install(|| accumulate_with_factor(&problem, &params, &loss, &opts));
                // The residuals it keeps are those of a residual pass, before the loss.
                let kept = ne.kept.clone().expect("kept with the factor");
                assert_eq!(
                    kept.weighted_residuals,
                    all_residuals(&problem, &params),
                    "residuals, {threads} threads"
                );
                // The bars' Jacobian sums: every ball-bar row of a bar, divided by its sigma.
                let np = problem.n_params();
                let n_bars = if offsets { 0 } else { fixture.bars.len() };
                let mut want = vec![0.0; n_bars * np];
                let (mut r, mut jac) = (Vec::new(), Vec::new());
                let chain = problem.chain(&params);
                let mut ws = crate::model::kinematics::Workspace::new(&chain);
                let n = problem.data.len();
                problem.evaluate_rows(&chain, &mut ws, &params, 0..n, &mut r, Some(&mut jac));
                for b in problem.row_blocks() {
                    let obs = problem.data.reading(b.reading).observation;
                    if let (Observation::BallBar { bar, .. }, true) = (obs, n_bars > 0) {
                        let sigma = problem.sigmas.row_sigma(&obs, 0);
                        for c in 0..np {
                            want[bar * np + c] += jac[b.first_row * np + c] / sigma;
                        }
                    }
                }
                let sums = kept.bar_jacobian_sums.unwrap_or_default();
                assert_eq!(sums.len(), want.len());
                for (got, w) in sums.iter().zip(&want) {
                    assert!((got - w).abs() <= 1e-12 * w.abs().max(1.0), "{got} vs {w}");
                }
                let ne = NormalEquations { kept: None, ..ne };
                // J^T r and the cost bit for bit; J^T J (the factor's R^T R) to rounding of the
                // diagonal scale, against the rank-k update's sum.
                let sep = &separate.0;
                assert_eq!(ne.jtr, sep.jtr, "J^T r, {threads} threads");
                assert_eq!(ne.cost.to_bits(), sep.cost.to_bits());
                assert_eq!(ne.n_residuals, sep.n_residuals);
                for i in 0..np {
                    for j in 0..np {
                        let scale = (sep.jtj[(i, i)] * sep.jtj[(j, j)]).sqrt();
                        let (a, b) = (ne.jtj[(i, j)], sep.jtj[(i, j)]);
                        assert!(
                            (a - b).abs() <= 1e-12 * scale,
                            "J^T J ({i}, {j}): {a} vs {b}"
                        );
                        assert_eq!(a.to_bits(), ne.jtj[(j, i)].to_bits(), "symmetric");
                    }
                }
                // The same bits on any number of threads.
                let first = one_thread.get_or_insert_with(|| ne.clone());
                assert_eq!(&ne, first, "normal equations, {threads} threads");
                assert_eq!(
                    factor.as_ref(),
                    Some(&separate.1),
                    "factor, {threads} threads"
                );
            }
        }
        // Blocks that do not tile the tasks: the normal equations alone.
        let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
        let params = problem.initial_params();
        let opts = RankOptions {
            block_readings: 1000,
            ..RankOptions::default()
        };
        let (ne, factor) = accumulate_with_factor(&problem, &params, &Loss::Squared, &opts);
        assert_eq!(ne, accumulate(&problem, &params, &Loss::Squared));
        assert!(factor.is_none());
        // Unknowns whose Jacobian is not finite: no factor where scaled_factor has an error.
        let mut bad = params.clone();
        bad[problem.model.n_params() - 1] = f64::NAN;
        let opts = RankOptions::default();
        let (_, factor) = accumulate_with_factor(&problem, &bad, &Loss::Squared, &opts);
        assert!(factor.is_none());
        assert!(scaled_factor(&problem, &bad, &Loss::Squared, &opts).is_err());
    }
}
