//! Undetermined directions held at their start. With more parameters free than the data
//! determine (`--all-free`), `J^T J` at the start has null directions (at design values, `L1.z`
//! and `L2.z` both move the arm along joint 1's axis). Damping alone does not keep the solve out
//! of them: once other parameters tilt that axis slightly, the pair becomes barely determined,
//! and over many iterations the solve can trade +-3 m between them for a rounding-level gain.
//! The data cannot tell such a drift from none, so every step is projected onto the complement
//! of the start's null space: those directions keep their start values, as if a minimal set had
//! been held fixed, and the summary counts them. The null directions are read from the scaled
//! `J^T J` at the start, at a relative singular value of at most
//! [`crate::solve::rank::NORMAL_EQUATIONS_FLOOR`] (below it, `J^T J` cannot tell a weak direction
//! from an exact redundancy).

use nalgebra::{DMatrix, DVector};

use crate::solve::normal::NormalEquations;

/// The null directions of the free block of `J^T J` at the start, as constraints on a step.
pub(crate) struct NullConstraint {
    /// Orthonormal null vectors `v_k` in the start's scaled variables `y0 = dp / s0`, one per
    /// column.
    null_scaled: DMatrix<f64>,
    /// The start's scaling `s0 = 1 / sqrt(diag(J^T J))` over the free parameters.
    s0: Vec<f64>,
    /// Free parameters whose column is zero at the start (a joint that never moved): their
    /// steps are set to exactly 0, so that they keep their start values bit for bit.
    dead: Vec<usize>,
}

/// The projector of one iteration, applied to its solved step.
pub(crate) struct StepProjector<'c> {
    p: DMatrix<f64>,
    dead: &'c [usize],
}

impl StepProjector<'_> {
    /// `y <- P y`: removes the rounding the damped solve leaves along the held directions
    /// (divided by a small lambda, it would otherwise become a drift).
    pub(crate) fn apply(&self, y: &mut DVector<f64>) {
        *y = &self.p * &*y;
        for &i in self.dead {
            y[i] = 0.0;
        }
    }
}

impl NullConstraint {
    /// The null directions at the start: eigenvalues of the scaled free `J^T J` at most `tol^2`
    /// of the largest (singular values below `tol` of the largest). `None` if there are none
    /// (every free direction is determined) or the decomposition fails.
    pub(crate) fn at_start(ne: &NormalEquations, free_idx: &[usize], tol: f64) -> Option<Self> {
        let nf = free_idx.len();
        let s0: Vec<f64> = free_idx
            .iter()
            .map(|&j| {
                let d = ne.jtj[(j, j)];
                if d > 0.0 { 1.0 / d.sqrt() } else { 1.0 }
            })
            .collect();
        let a = DMatrix::from_fn(nf, nf, |i, k| {
            ne.jtj[(free_idx[i], free_idx[k])] * s0[i] * s0[k]
        });
        let eig = crate::solve::bounded::symmetric_eigen(a)?;
        let max = eig.eigenvalues.iter().fold(0.0f64, |m, &v| m.max(v));
        let null: Vec<usize> = (0..nf)
            .filter(|&k| eig.eigenvalues[k] <= tol * tol * max)
            .collect();
        if null.is_empty() || null.len() == nf {
            return None;
        }
        let null_scaled = DMatrix::from_fn(nf, null.len(), |i, c| eig.eigenvectors[(i, null[c])]);
        let dead = (0..nf)
            .filter(|&i| ne.jtj[(free_idx[i], free_idx[i])] == 0.0)
            .collect();
        Some(NullConstraint {
            null_scaled,
            s0,
            dead,
        })
    }

    /// How many directions are held.
    pub(crate) fn directions(&self) -> usize {
        self.null_scaled.ncols()
    }

    /// Restricts the damped system `a y = g`, in scaled variables `y = dp / s`, to steps with no
    /// component along the start's null directions: with `P` the projector onto the allowed
    /// steps, `a <- P a P` and `g <- P g`. Then `(P a P + lambda I) y = P g` has its solution
    /// in the range of `P`, and the solve goes on as before; the returned projector cleans the
    /// solved step.
    pub(crate) fn restrict(
        &self,
        a: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
        s: &[f64],
    ) -> StepProjector<'_> {
        // A step y leaves null direction k alone when v_k . (s * y / s0) = 0.
        let nf = s.len();
        let c = DMatrix::from_fn(nf, self.directions(), |i, k| {
            self.null_scaled[(i, k)] * s[i] / self.s0[i]
        });
        let q = c.qr().q();
        let p = DMatrix::identity(nf, nf) - &q * q.transpose();
        *a = &p * &*a * &p;
        *g = &p * &*g;
        StepProjector {
            p,
            dead: &self.dead,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two identical columns (one null direction): the restricted step solves the problem in
    /// the remaining directions and moves the pair only along their sum.
    #[test]
    fn restricted_steps_leave_the_null_direction_alone() {
        // J = [1 1 0; 1 1 1; 2 2 1] (columns 0 and 1 identical), r = [1, 2, 3].
        let j = DMatrix::from_row_slice(3, 3, &[1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 2.0, 2.0, 1.0]);
        let r = DVector::from_vec(vec![1.0, 2.0, 3.0]);
        let jtj = j.transpose() * &j;
        let jtr = j.transpose() * &r;
        let ne = NormalEquations {
            jtj: jtj.clone(),
            jtr: jtr.clone(),
            cost: 0.5 * r.norm_squared(),
            n_residuals: 3,
            kept: None,
        };
        let free = [0, 1, 2];
        let c = NullConstraint::at_start(&ne, &free, 1e-6).expect("one null direction");
        assert_eq!(c.directions(), 1);
        let s: Vec<f64> = (0..3).map(|i| 1.0 / jtj[(i, i)].sqrt()).collect();
        let mut a = DMatrix::from_fn(3, 3, |i, k| jtj[(i, k)] * s[i] * s[k]);
        let mut g = DVector::from_fn(3, |i, _| jtr[i] * s[i]);
        let projector = c.restrict(&mut a, &mut g, &s);
        for i in 0..3 {
            a[(i, i)] += 1e-14;
        }
        let mut y = a.cholesky().expect("regular once restricted").solve(&g);
        projector.apply(&mut y);
        let dp: Vec<f64> = (0..3).map(|i| y[i] * s[i]).collect();
        // Independent reference, by hand: with u = dp0 + dp1 the problem is J' = [[1,0],[1,1],
        // [2,1]] in (u, dp2), normal equations [[6,3],[3,2]] (u, dp2) = (9, 5); the two equal
        // columns have equal scales, so the held null direction dp0 - dp1 stays 0: u/2 each.
        let (u, p2) = {
            let (a11, a12, a22, b1, b2) = (6.0, 3.0, 2.0, 9.0, 5.0);
            let det = a11 * a22 - a12 * a12;
            ((b1 * a22 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det)
        };
        assert!((dp[0] - u / 2.0).abs() < 1e-9, "{dp:?} vs {u}");
        assert!((dp[1] - u / 2.0).abs() < 1e-9, "{dp:?} vs {u}");
        assert!((dp[2] - p2).abs() < 1e-9, "{dp:?} vs {p2}");
    }
}
