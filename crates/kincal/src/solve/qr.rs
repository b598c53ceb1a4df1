//! A streamed QR factorisation: the `P x P` upper-triangular factor `R` of a tall `n x P` matrix
//! `J` fed in blocks of rows, so that `J` is never held in memory (a million readings of the PUMA
//! 560 would be 54 x 1e6 x 8 bytes = 432 MB; `R` is 23 kB).
//!
//! Each block is folded in with Householder reflections of the stacked matrix `[R; block]`, which
//! keeps `R^T R = J^T J` and, more to the point, `J = Q R` with `Q` orthogonal: `R` has exactly
//! the singular values of `J`. Householder QR is backward stable column by column (the computed
//! `R` is the exact factor of `J + E` with `|E e_j| <= c eps |J e_j|` for every column `j`), so the
//! singular values of `R` are as accurate as those of an SVD of `J` itself: a singular value is
//! resolved down to about `eps * sigma_max`. Forming `J^T J` and taking its eigenvalues squares the
//! condition number: its eigenvalues carry errors of `eps * sigma_max^2`, so no singular value
//! below `sqrt(eps) * sigma_max ~ 1.5e-8 sigma_max` can be told from zero, and a weakly identified
//! direction would look like an exact redundancy.

use nalgebra::DMatrix;

/// The running `R` factor of the rows seen so far.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamedQr {
    n_cols: usize,
    /// Upper-triangular `R`, row-major `n_cols x n_cols` (the strict lower part stays zero).
    r: Vec<f64>,
    n_rows: usize,
    /// Scratch: the current block, column-major, so that the reflections run on contiguous data.
    block: Vec<f64>,
}

impl StreamedQr {
    /// An empty factorisation of a matrix with `n_cols` columns (`R = 0`).
    pub fn new(n_cols: usize) -> StreamedQr {
        StreamedQr {
            n_cols,
            r: vec![0.0; n_cols * n_cols],
            n_rows: 0,
            block: Vec::new(),
        }
    }

    pub fn n_cols(&self) -> usize {
        self.n_cols
    }

    /// Rows folded in so far.
    pub fn n_rows(&self) -> usize {
        self.n_rows
    }

    /// Entry `(i, j)` of `R` (zero below the diagonal).
    pub fn r_entry(&self, i: usize, j: usize) -> f64 {
        self.r[i * self.n_cols + j]
    }

    /// `R` as a matrix.
    pub fn r(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(self.n_cols, self.n_cols, &self.r)
    }

    /// Euclidean norm of every column of the matrix seen so far (`|J e_j| = |R e_j|`).
    pub fn column_norms(&self) -> Vec<f64> {
        let n = self.n_cols;
        (0..n)
            .map(|j| {
                (0..=j)
                    .map(|i| self.r[i * n + j].powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect()
    }

    /// Folds in `rows`, row-major with `n_cols` entries per row. Panics if the length is not a
    /// multiple of `n_cols` (a caller's bug, not bad data).
    pub fn add_rows(&mut self, rows: &[f64]) {
        let n = self.n_cols;
        if n == 0 || rows.is_empty() {
            return;
        }
        assert_eq!(rows.len() % n, 0, "rows must have {n} entries each");
        let m = rows.len() / n;
        // Transpose the block into column-major scratch.
        self.block.clear();
        self.block.resize(m * n, 0.0);
        for (i, row) in rows.chunks_exact(n).enumerate() {
            for (j, &v) in row.iter().enumerate() {
                self.block[j * m + i] = v;
            }
        }
        self.n_rows += m;
        let (r, a) = (&mut self.r, &mut self.block);
        for k in 0..n {
            // The reflector zeroes column k of the block against R[k][k]; rows of R above k and
            // the other rows of R are untouched (they are zero in column k already).
            let (head, tail) = a.split_at_mut((k + 1) * m);
            let ak = &mut head[k * m..];
            let s = dot(ak, ak);
            if s == 0.0 {
                continue;
            }
            let rkk = r[k * n + k];
            let norm = (rkk * rkk + s).sqrt();
            // alpha = -sign(rkk) norm, so that v0 = rkk - alpha never cancels.
            let alpha = if rkk >= 0.0 { -norm } else { norm };
            let v0 = rkk - alpha;
            let tau = 2.0 / (v0 * v0 + s);
            for (jj, aj) in tail.chunks_exact_mut(m).enumerate() {
                let j = k + 1 + jj;
                let w = v0 * r[k * n + j] + dot(ak, aj);
                let f = tau * w;
                r[k * n + j] -= f * v0;
                for (y, x) in aj.iter_mut().zip(ak.iter()) {
                    *y -= f * x;
                }
            }
            r[k * n + k] = alpha;
            ak.iter_mut().for_each(|v| *v = 0.0);
        }
    }

    /// Folds in another factorisation of more rows of the same matrix (its `R` rows are rows of
    /// an equivalent matrix). The result depends on the order of merges only through rounding.
    pub fn merge(&mut self, other: &StreamedQr) {
        assert_eq!(self.n_cols, other.n_cols, "column count");
        let rows = other.r.clone();
        let seen = self.n_rows;
        self.add_rows(&rows);
        self.n_rows = seen + other.n_rows;
    }
}

/// `x . y` in eight independent sums, so that the compiler can use SIMD lanes (a single running
/// sum is a chain of dependent additions it may not reorder).
#[inline]
fn dot(x: &[f64], y: &[f64]) -> f64 {
    const L: usize = 8;
    let mut acc = [0.0f64; L];
    let (xs, xt) = x.split_at(x.len() / L * L);
    let (ys, yt) = y.split_at(xs.len());
    for (a, b) in xs.chunks_exact(L).zip(ys.chunks_exact(L)) {
        for l in 0..L {
            acc[l] = crate::model::kinematics::fma(a[l], b[l], acc[l]);
        }
    }
    let tail: f64 = xt.iter().zip(yt).map(|(a, b)| a * b).sum();
    (acc[0] + acc[4]) + (acc[1] + acc[5]) + (acc[2] + acc[6]) + (acc[3] + acc[7]) + tail
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn r_factor_reproduces_the_gram_matrix_and_singular_values() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (m, n) = (301, 7);
        // Columns of very different sizes, and one exact dependency.
        let mut a = DMatrix::<f64>::from_fn(m, n, |_, j| {
            rng.random_range(-1.0..1.0) * 10f64.powi(j as i32 - 3)
        });
        let dependent = a.column(1) * 2.0 - a.column(4) * 0.5;
        a.set_column(6, &dependent);
        let mut qr = StreamedQr::new(n);
        let rows: Vec<f64> = (0..m)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .map(|(i, j)| a[(i, j)])
            .collect();
        // Uneven blocks, and a merge of a separately built part.
        qr.add_rows(&rows[..5 * n]);
        qr.add_rows(&rows[5 * n..200 * n]);
        let mut rest = StreamedQr::new(n);
        rest.add_rows(&rows[200 * n..]);
        qr.merge(&rest);
        assert_eq!(qr.n_rows(), m);
        let r = qr.r();
        for i in 0..n {
            for j in 0..i {
                assert_eq!(r[(i, j)], 0.0);
            }
        }
        let gram = a.transpose() * &a;
        let gram_r = r.transpose() * &r;
        let scale = gram.amax();
        assert!((gram - gram_r).amax() / scale < 1e-13);
        let mut sa: Vec<f64> = a.singular_values().iter().copied().collect();
        let mut sr: Vec<f64> = r.singular_values().iter().copied().collect();
        sa.sort_by(|x, y| y.total_cmp(x));
        sr.sort_by(|x, y| y.total_cmp(x));
        for k in 0..n - 1 {
            // Absolute accuracy eps * sigma_max, as for an SVD of `a` itself.
            assert!(
                (sa[k] - sr[k]).abs() < 1e-13 * sa[0],
                "{k}: {} vs {}",
                sa[k],
                sr[k]
            );
        }
        // The dependency shows as a singular value at rounding level.
        assert!(sr[n - 1] / sr[0] < 1e-14);
        for (norm, column) in qr.column_norms().iter().zip(a.column_iter()) {
            assert!((norm - column.norm()).abs() / column.norm() < 1e-13);
        }
    }
}
