//! The pass at one set of unknowns that builds the normal equations and the rank service's
//! streamed factor from one evaluation of the rows ([`accumulate_with_factor`]).

use std::ops::Range;

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use super::{
    Buffers, CHUNK_READINGS, NormalEquations, RowSums, TASK_READINGS, accumulate, add_bar_rows,
    bar_columns, task_ranges,
};
use crate::measure::problem::Problem;
use crate::model::kinematics::Chain;
use crate::solve::loss::Loss;
use crate::solve::qr::StreamedQr;
use crate::solve::rank::{RankOptions, ScaledFactor};
use crate::solve::rank_k::{add_jtr, padded};

/// One task's sums in [`accumulate_with_factor`]: its rows' sums and the `R` factor of each of
/// its blocks with the block's cost (`None` when a block's Jacobian is not finite).
struct TaskSums {
    rows: RowSums,
    blocks: Option<Vec<(StreamedQr, f64)>>,
}

/// [`accumulate`] and [`scaled_factor`](crate::solve::rank::scaled_factor) at the same unknowns
/// from one evaluation of the rows. The factor is bit for bit `scaled_factor`'s: the rows of a
/// block of `opts.block_readings` readings feed the block's Householder factor whole, merged in
/// block order. `J^T J` is that factor's `R^T R` (the rank-k update's sum to rounding, without
/// its cost); `J^T r`, the cost and the kept rows are bit for bit those of their own passes. The
/// factor is `None` where `scaled_factor` would fail (unknowns out of range, a non-finite
/// Jacobian entry: call it for the error; `J^T J` is then NaN) or when the blocks do not tile
/// the tasks (then it is not built and the normal equations are [`accumulate`]'s).
pub fn accumulate_with_factor(
    problem: &Problem,
    params: &[f64],
    loss: &Loss,
    opts: &RankOptions,
) -> (NormalEquations, Option<ScaledFactor>) {
    let block = opts.block_readings;
    let tiles =
        block > 0 && TASK_READINGS.is_multiple_of(block) && block.is_multiple_of(CHUNK_READINGS);
    if !tiles || problem.check(params).is_err() {
        return (accumulate(problem, params, loss), None);
    }
    let np = problem.n_params();
    let chain = problem.chain(params);
    // Waves of tasks bound the block factors held at once, as `scaled_factor`'s waves do.
    const WAVE_TASKS: usize = 32;
    let mut total = RowSums::new(np, bar_columns(problem) * np, problem.n_residuals());
    let mut qr = Some(StreamedQr::new(np));
    let mut factor_cost = 0.0;
    for wave in task_ranges(problem.data.len()).chunks(WAVE_TASKS) {
        let partials: Vec<TaskSums> = wave
            .par_iter()
            .map_init(
                || Buffers::new(&chain, np),
                |buf, task| task_with_factor(problem, &chain, params, loss, task, block, buf),
            )
            .collect();
        // Task sums in task order, block factors in block order: as the separate passes.
        for t in partials {
            total.add(&t.rows);
            match (&mut qr, t.blocks) {
                (Some(q), Some(blocks)) => {
                    for (part, c) in &blocks {
                        q.merge(part);
                        factor_cost += c;
                    }
                }
                _ => qr = None,
            }
        }
    }
    // J^T J is the factor's R^T R; a Jacobian that is not finite (no factor) leaves it so.
    let jtj = qr
        .as_ref()
        .map_or_else(|| DMatrix::from_element(np, np, f64::NAN), StreamedQr::gram);
    let mut ne = NormalEquations {
        jtj,
        jtr: DVector::from_vec(std::mem::take(&mut total.jtr)),
        cost: total.cost,
        n_residuals: total.n_residuals,
        kept: None,
    };
    let factor = qr.map(|q| ScaledFactor::from_qr(problem, &q, factor_cost, opts.rank_tolerance));
    if factor.is_some() {
        ne.kept = Some(total.into_kept(problem));
    }
    (ne, factor)
}

/// The readings `task` of [`accumulate_with_factor`], block by block, chunk by chunk.
fn task_with_factor(
    problem: &Problem,
    chain: &Chain,
    params: &[f64],
    loss: &Loss,
    task: &Range<usize>,
    block: usize,
    buf: &mut Buffers,
) -> TaskSums {
    let np = problem.n_params();
    let w = padded(np);
    let mut sums = RowSums::new(np, bar_columns(problem) * np, 0);
    let mut blocks = Some(Vec::new());
    // A block's rows are evaluated into one buffer (padded, `w` apart), chunk by chunk: each
    // chunk feeds the normal equations, the whole block the factor, without a copy.
    let mut block_rows = std::mem::take(&mut buf.block_rows);
    for block_start in task.clone().step_by(block) {
        let block_end = (block_start + block).min(task.end);
        block_rows.clear();
        // Room for the block at once: grown by doubling, it would be copied and its fresh
        // memory faulted in more than once.
        let rows: usize = (block_start..block_end)
            .map(|i| problem.data.reading(i).observation.dim())
            .sum();
        block_rows.reserve(rows * w);
        let mut block_rho = 0.0;
        let mut finite = true;
        for start in (block_start..block_end).step_by(CHUNK_READINGS) {
            let end = (start + CHUNK_READINGS).min(block_end);
            buf.residuals.clear();
            let first = block_rows.len();
            problem.evaluate_rows_strided(
                chain,
                &mut buf.ws,
                params,
                start..end,
                &mut buf.residuals,
                Some(&mut block_rows),
                w,
            );
            let jacobian = &mut block_rows[first..];
            finite &= jacobian.iter().all(|v| v.is_finite());
            sums.residuals.extend_from_slice(&buf.residuals);
            add_bar_rows(problem, start..end, jacobian, w, &mut sums.bar_sums);
            // Each reading's rho enters the chunk's sum (the normal equations) and the block's
            // (the factor), each in reading order.
            let mut chunk_rho = 0.0;
            let mut row = 0;
            for i in start..end {
                let d = problem.data.reading(i).observation.dim();
                let rho = loss.correct_block(
                    &mut buf.residuals[row..row + d],
                    &mut jacobian[row * w..(row + d) * w],
                    w,
                );
                chunk_rho += rho;
                block_rho += rho;
                row += d;
            }
            sums.cost += 0.5 * chunk_rho;
            sums.n_residuals += buf.residuals.len();
            add_jtr(jacobian, &buf.residuals, w, np, &mut sums.jtr);
        }
        if let (Some(parts), true) = (&mut blocks, finite) {
            let mut part = StreamedQr::new(np);
            part.add_strided_rows_using(&block_rows, w, &mut buf.qr_scratch);
            parts.push((part, 0.5 * block_rho));
        } else {
            blocks = None;
        }
    }
    buf.block_rows = block_rows;
    TaskSums { rows: sums, blocks }
}
