//! How good can a design of `n` readings from a candidate pool be? A lower bound on criterion I
//! (`tr(W M^-1)`, the predicted mean squared end-point error) from the optimal approximate
//! design.
//!
//! An exact design of `n` distinct candidates has information `M = n M(w)` with `w` the design
//! measure putting `1/n` on each member, so `tr(W M^-1) >= phi* / n`, where `phi*` is the smallest
//! `phi(w) = tr(W M(w)^-1)` over every measure on the pool (weights `w_i >= 0` summing to 1,
//! `M(w) = sum w_i X_i^T X_i`). `phi` is convex in `w`, and its gradient is `-a_i`,
//! `a_i = tr(X_i M^-1 W M^-1 X_i^T)`, with `sum w_i a_i = phi(w)`; so at any `w`,
//! `phi* >= 2 phi(w) - max_i a_i` (the tangent plane's minimum over the simplex). The measure is
//! found by the multiplicative algorithm `w_i <- w_i (a_i / phi)^(1/2)`; whatever the iterate,
//! the bound certifies how close it came.

use nalgebra::DMatrix;
use serde::Serialize;

use crate::cell::exchange::CandidateRows;

/// The optimal approximate design's criterion I and its certified lower bound.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ApproximateBound {
    /// `phi(w)` at the last iterate: an upper bound on `phi*`.
    pub phi: f64,
    /// `2 phi(w) - max_i a_i`: a lower bound on `phi*`, hence `lower_bound / n` on the criterion
    /// I of every exact design of `n` readings from the pool.
    pub lower_bound: f64,
    pub iterations: usize,
    /// Candidates carrying at least 1/1000 of the uniform weight at the end: the approximate
    /// design's support.
    pub support: usize,
}

impl ApproximateBound {
    /// The bound on the predicted RMS end-point error (mm, when `W` is in mm^2) of any design
    /// of `n` readings from the pool.
    pub fn rms_bound_mm(&self, n: usize) -> f64 {
        (self.lower_bound.max(0.0) / n.max(1) as f64).sqrt()
    }
}

/// Runs the multiplicative algorithm from the uniform measure until the certified gap
/// `(phi - lower_bound) / phi` is below `relative_gap` or after `max_iterations`. `None` when
/// the pool's information is singular.
pub fn approximate_i_bound(
    c: &CandidateRows,
    weight: &DMatrix<f64>,
    relative_gap: f64,
    max_iterations: usize,
) -> Option<ApproximateBound> {
    let n = c.len();
    let p = c.dim;
    if n == 0 || weight.nrows() != p || weight.ncols() != p {
        return None;
    }
    let mut w = vec![1.0 / n as f64; n];
    let mut a = vec![0.0; n];
    let mut out = None;
    for it in 0..max_iterations.max(1) {
        let mut m = DMatrix::zeros(p, p);
        for (i, wi) in w.iter().enumerate() {
            for r in c.starts[i]..c.starts[i + 1] {
                let x = &c.rows[r * p..(r + 1) * p];
                for s in 0..p {
                    let xs = wi * x[s];
                    for t in s..p {
                        m[(s, t)] += xs * x[t];
                    }
                }
            }
        }
        for s in 0..p {
            for t in 0..s {
                m[(s, t)] = m[(t, s)];
            }
        }
        let minv = m.cholesky()?.inverse();
        let b = &minv * weight * &minv;
        let phi = (weight * &minv).trace();
        let mut max_a: f64 = 0.0;
        for (i, ai) in a.iter_mut().enumerate() {
            let mut v = 0.0;
            for r in c.starts[i]..c.starts[i + 1] {
                let x = &c.rows[r * p..(r + 1) * p];
                for s in 0..p {
                    let mut bs = 0.0;
                    for t in 0..p {
                        bs += b[(s, t)] * x[t];
                    }
                    v += x[s] * bs;
                }
            }
            *ai = v;
            max_a = max_a.max(v);
        }
        let lower = 2.0 * phi - max_a;
        let floor = 1e-3 / n as f64;
        out = Some(ApproximateBound {
            phi,
            lower_bound: lower,
            iterations: it + 1,
            support: w.iter().filter(|&&x| x >= floor).count(),
        });
        if (phi - lower) <= relative_gap * phi {
            break;
        }
        let mut sum = 0.0;
        for (wi, ai) in w.iter_mut().zip(&a) {
            *wi *= (ai / phi).max(0.0).sqrt();
            sum += *wi;
        }
        for wi in &mut w {
            *wi /= sum;
        }
    }
    out
}
