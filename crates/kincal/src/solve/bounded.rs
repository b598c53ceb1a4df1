//! Matrix decompositions with a bound on their work. nalgebra's SVD and symmetric eigen-solver
//! iterate until convergence, without limit by default; on a matrix holding NaN or values near
//! overflow they never get there. Here the matrix is checked finite, scaled to a largest entry of
//! 1 (decompositions commute with a scale), and the iteration count is bounded: a failure is a
//! `None` the caller turns into an error, never a hang.

use nalgebra::{DMatrix, SVD, SymmetricEigen};

/// Iterations allowed: far above the few per singular value that convergence takes.
fn max_iterations(n: usize) -> usize {
    1000 + 200 * n
}

/// Largest entry magnitude, or `None` if an entry is not finite.
fn finite_scale(m: &DMatrix<f64>) -> Option<f64> {
    m.iter()
        .try_fold(0.0f64, |acc, v| v.is_finite().then(|| acc.max(v.abs())))
}

/// Singular values of `m`, descending; `None` if `m` is not finite or the SVD does not converge.
pub fn singular_values(m: &DMatrix<f64>) -> Option<Vec<f64>> {
    if m.nrows() == 0 || m.ncols() == 0 {
        return Some(Vec::new());
    }
    let scale = finite_scale(m)?;
    if scale == 0.0 {
        return Some(vec![0.0; m.nrows().min(m.ncols())]);
    }
    let n = m.nrows().max(m.ncols());
    let svd = (m / scale).try_svd(false, false, f64::EPSILON, max_iterations(n))?;
    let mut s: Vec<f64> = svd.singular_values.iter().map(|v| v * scale).collect();
    s.sort_by(|a, b| b.total_cmp(a));
    Some(s)
}

/// Eigenvalues of the symmetric matrix `m`, descending; `None` if `m` is not finite. Without
/// eigenvectors, a third cheaper than the singular values of the same matrix. nalgebra bounds
/// no iteration here, but on a finite matrix scaled to 1 the shifted tridiagonal QR converges
/// (the NaN and overflow that keep it from converging are what the check and the scale rule
/// out).
pub fn symmetric_eigenvalues(m: &DMatrix<f64>) -> Option<Vec<f64>> {
    let scale = finite_scale(m)?;
    if m.is_empty() || scale == 0.0 {
        return Some(vec![0.0; m.nrows()]);
    }
    let mut e: Vec<f64> = (m / scale)
        .symmetric_eigenvalues()
        .iter()
        .map(|v| v * scale)
        .collect();
    e.sort_by(|a, b| b.total_cmp(a));
    Some(e)
}

/// The SVD of `m` (with `U`, `V^T` as asked); `None` if `m` is not finite or the SVD does not
/// converge. Singular values come unsorted, as nalgebra gives them.
pub fn svd(m: &DMatrix<f64>, u: bool, v: bool) -> Option<SVD<f64, nalgebra::Dyn, nalgebra::Dyn>> {
    let scale = finite_scale(m)?;
    let n = m.nrows().max(m.ncols());
    if scale == 0.0 || m.is_empty() {
        return m.clone().try_svd(u, v, f64::EPSILON, 1);
    }
    let mut svd = (m / scale).try_svd(u, v, f64::EPSILON, max_iterations(n))?;
    svd.singular_values *= scale;
    Some(svd)
}

/// Eigen-decomposition of the symmetric matrix `m`; `None` if `m` is not finite or the solver
/// does not converge.
pub fn symmetric_eigen(m: DMatrix<f64>) -> Option<SymmetricEigen<f64, nalgebra::Dyn>> {
    let scale = finite_scale(&m)?;
    let n = m.nrows();
    if scale == 0.0 || n == 0 {
        return SymmetricEigen::try_new(m, f64::EPSILON, 1);
    }
    let mut eig = SymmetricEigen::try_new(m / scale, f64::EPSILON, max_iterations(n))?;
    eig.eigenvalues *= scale;
    Some(eig)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extreme_scales_give_scaled_values_and_nan_gives_none() {
        let base = DMatrix::from_row_slice(3, 2, &[3.0, 1.0, 0.0, 2.0, 1.0, 0.0]);
        // B^T B = [[10, 3], [3, 5]]: eigenvalues (15 +- sqrt(61)) / 2.
        let reference = [
            ((15.0 + 61f64.sqrt()) / 2.0).sqrt(),
            ((15.0 - 61f64.sqrt()) / 2.0).sqrt(),
        ];
        for scale in [1.0, 1e-160, 1e160, 1e300] {
            let s = singular_values(&(&base * scale)).unwrap();
            for (a, b) in s.iter().zip(&reference) {
                assert!((a / scale - b).abs() < 1e-12 * b, "{a} vs {b} at {scale}");
            }
        }
        let mut bad = base.clone();
        bad[(1, 1)] = f64::NAN;
        assert!(singular_values(&bad).is_none());
        assert!(symmetric_eigen(DMatrix::from_element(2, 2, f64::INFINITY)).is_none());
        let gram = base.transpose() * &base * 1e200;
        let eig = symmetric_eigen(gram).unwrap();
        let mut ev: Vec<f64> = eig.eigenvalues.iter().map(|v| v / 1e200).collect();
        ev.sort_by(|a, b| b.total_cmp(a));
        for (e, s) in ev.iter().zip(&reference) {
            assert!((e - s * s).abs() < 1e-10 * s * s);
        }
        // The eigenvalues alone: descending, scaled back, against the closed form.
        for scale in [1.0, 1e-150, 1e150] {
            let gram = base.transpose() * &base * scale;
            let e = symmetric_eigenvalues(&gram).unwrap();
            for (e, s) in e.iter().zip(&reference) {
                assert!((e / scale - s * s).abs() < 1e-12 * s * s, "{e} at {scale}");
            }
        }
        assert!(symmetric_eigenvalues(&DMatrix::from_element(2, 2, f64::NAN)).is_none());
        assert_eq!(
            symmetric_eigenvalues(&DMatrix::zeros(2, 2)),
            Some(vec![0.0, 0.0])
        );
    }
}
