//! Robust losses, Ceres style: a loss maps the squared weighted residual norm `s` of one reading
//! (its residual block) to `rho(s)`, with the derivatives `rho'(s)` and `rho''(s)`. The cost is
//! `1/2 sum rho(s_i)`.
//!
//! The residuals are already divided by their sigma, so a loss scale is in units of sigma: a
//! Huber scale of 3 treats readings within 3 sigma as Gaussian and down-weights the rest.
//!
//! In the normal equations the loss enters through the Triggs correction (Ceres' `Corrector`):
//! with `alpha = 1 - sqrt(1 + 2 s rho''/rho')` the block's residuals become
//! `sqrt(rho') / (1 - alpha) r` and its rows `sqrt(rho') (I - alpha r r^T / s) J`. Where
//! `rho'' <= 0`, as everywhere for Huber and Cauchy, the correction is dropped (alpha = 0) and
//! this is iteratively reweighted least squares with weight `rho'(s)`.

use serde::Serialize;

/// A robust loss on the squared weighted residual norm of one reading.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Loss {
    /// `rho(s) = s`: plain least squares (the default).
    #[default]
    Squared,
    /// `rho(s) = s` for `s <= b`, `2 sqrt(b s) - b` beyond, with `b = scale^2` (scale in sigma).
    Huber { scale: f64 },
    /// `rho(s) = b ln(1 + s / b)`, `b = scale^2` (scale in sigma).
    Cauchy { scale: f64 },
}

/// Why a loss cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LossError {
    #[error("loss scale must be finite and positive (in sigma), got {0}")]
    BadScale(f64),
}

impl Loss {
    /// Checks that the scale is finite and positive.
    pub fn validate(&self) -> Result<(), LossError> {
        match *self {
            Loss::Squared => Ok(()),
            Loss::Huber { scale } | Loss::Cauchy { scale } => {
                if scale.is_finite() && scale > 0.0 {
                    Ok(())
                } else {
                    Err(LossError::BadScale(scale))
                }
            }
        }
    }

    /// Whether this is plain least squares (no correction needed).
    pub fn is_squared(&self) -> bool {
        matches!(self, Loss::Squared)
    }

    /// `[rho(s), rho'(s), rho''(s)]` at squared norm `s >= 0`.
    pub fn evaluate(&self, s: f64) -> [f64; 3] {
        match *self {
            Loss::Squared => [s, 1.0, 0.0],
            Loss::Huber { scale } => {
                let b = scale * scale;
                if s <= b {
                    [s, 1.0, 0.0]
                } else {
                    let r = s.sqrt();
                    let rho1 = (b / s).sqrt();
                    [2.0 * (b.sqrt() * r) - b, rho1, -0.5 * rho1 / s]
                }
            }
            Loss::Cauchy { scale } => {
                let b = scale * scale;
                let inv = 1.0 / (1.0 + s / b);
                [b * (s / b).ln_1p(), inv, -inv * inv / b]
            }
        }
    }

    /// Applies the loss to one residual block in place: scales its residuals `r` and its rows
    /// `jac` (row-major, `r.len()` rows of `n_cols`) by the Triggs correction, and returns
    /// `rho(s)`. With `jac` empty only the residuals are corrected.
    pub fn correct_block(&self, r: &mut [f64], jac: &mut [f64], n_cols: usize) -> f64 {
        let s: f64 = r.iter().map(|v| v * v).sum();
        let [rho, rho1, rho2] = self.evaluate(s);
        if self.is_squared() {
            return rho;
        }
        let sqrt_rho1 = rho1.sqrt();
        let (residual_scaling, alpha_sq_norm) = if s == 0.0 || rho2 <= 0.0 {
            (sqrt_rho1, 0.0)
        } else {
            let alpha = 1.0 - (1.0 + 2.0 * s * rho2 / rho1).sqrt();
            (sqrt_rho1 / (1.0 - alpha), alpha / s)
        };
        if !jac.is_empty() {
            if alpha_sq_norm == 0.0 {
                jac.iter_mut().for_each(|v| *v *= sqrt_rho1);
            } else {
                // J <- sqrt(rho') (J - alpha/s r (r^T J)).
                let m = r.len();
                for c in 0..n_cols {
                    let rtj: f64 = (0..m).map(|k| r[k] * jac[k * n_cols + c]).sum();
                    for k in 0..m {
                        let v = &mut jac[k * n_cols + c];
                        *v = sqrt_rho1 * (*v - alpha_sq_norm * r[k] * rtj);
                    }
                }
            }
        }
        r.iter_mut().for_each(|v| *v *= residual_scaling);
        rho
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_match_finite_differences() {
        for loss in [
            Loss::Squared,
            Loss::Huber { scale: 2.0 },
            Loss::Cauchy { scale: 1.5 },
        ] {
            for &s in &[0.3, 1.0, 3.9, 4.1, 10.0, 250.0] {
                let [_, d1, d2] = loss.evaluate(s);
                let h = 1e-6 * s;
                let f = |x: f64| loss.evaluate(x);
                let n1 = (f(s + h)[0] - f(s - h)[0]) / (2.0 * h);
                let n2 = (f(s + h)[1] - f(s - h)[1]) / (2.0 * h);
                assert!((d1 - n1).abs() < 1e-6 * d1.abs().max(1.0), "{loss:?} {s}");
                assert!((d2 - n2).abs() < 1e-5 * d2.abs().max(1e-3), "{loss:?} {s}");
            }
            // All three agree with least squares near zero.
            let [rho, d1, _] = loss.evaluate(1e-8);
            assert!((rho - 1e-8).abs() < 1e-14 && (d1 - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn corrected_block_gives_the_robust_gradient() {
        // The corrected J^T r must equal rho'(s) J^T r of the raw block.
        let loss = Loss::Cauchy { scale: 1.0 };
        let r0 = [2.0, -1.0, 0.5];
        let j0 = [1.0, 0.5, -0.2, 0.3, 0.7, 1.1];
        let (mut r, mut j) = (r0, j0);
        loss.correct_block(&mut r, &mut j, 2);
        let s: f64 = r0.iter().map(|v| v * v).sum();
        let rho1 = loss.evaluate(s)[1];
        for c in 0..2 {
            let raw: f64 = (0..3).map(|k| j0[k * 2 + c] * r0[k]).sum();
            let corr: f64 = (0..3).map(|k| j[k * 2 + c] * r[k]).sum();
            assert!(
                (corr - rho1 * raw).abs() < 1e-12,
                "{corr} vs {}",
                rho1 * raw
            );
        }
        assert!(Loss::Huber { scale: -1.0 }.validate().is_err());
        assert!(Loss::Cauchy { scale: f64::NAN }.validate().is_err());
    }
}
