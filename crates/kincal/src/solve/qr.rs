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

#[cfg(target_arch = "x86_64")]
use crate::solve::qr_simd::avx512::Avx512;
use crate::solve::qr_simd::{self, Baseline, Kernel, lane_sum};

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

    /// `R^T R`: the Gram matrix `A^T A` of the rows folded in, to rounding.
    pub fn gram(&self) -> DMatrix<f64> {
        let n = self.n_cols;
        let mut g = DMatrix::zeros(n, n);
        for i in 0..n {
            for j in i..n {
                // R is upper triangular: only rows k <= i meet both columns.
                let v: f64 = (0..=i).map(|k| self.r[k * n + i] * self.r[k * n + j]).sum();
                g[(i, j)] = v;
                g[(j, i)] = v;
            }
        }
        g
    }

    /// Folds in `rows`, row-major with `n_cols` entries per row. Panics if the length is not a
    /// multiple of `n_cols` (a caller's bug, not bad data).
    pub fn add_rows(&mut self, rows: &[f64]) {
        self.add_rows_on(rows, self.n_cols, Isa::best());
    }

    /// [`StreamedQr::add_rows`] on the given loops (the tests compare them), the rows `stride`
    /// apart (their first `n_cols` entries used).
    fn add_rows_on(&mut self, rows: &[f64], stride: usize, isa: Isa) {
        let n = self.n_cols;
        if n == 0 || rows.is_empty() {
            return;
        }
        assert!(stride >= n, "a row stride of {stride} for {n} columns");
        assert_eq!(
            rows.len() % stride,
            0,
            "rows must have {stride} entries each"
        );
        let m = rows.len() / stride;
        let ld = column_stride(m);
        let a = columns(&mut self.block, n, ld);
        match isa {
            Isa::Baseline => qr_simd::baseline_transpose(rows, n, stride, ld, a),
            // SAFETY: the kernel exists only where the CPU has AVX-512F.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512(kernel) => unsafe {
                qr_simd::avx512::transpose(kernel, rows, n, stride, ld, a)
            },
        }
        self.n_rows += m;
        fold_on(isa, &mut self.r, a, n, ld, m, false);
    }

    /// [`StreamedQr::add_rows`] with the caller's scratch for the block (about
    /// `rows.len() * 8` bytes, reused across many small factorisations, which then hold none).
    pub fn add_rows_using(&mut self, rows: &[f64], scratch: &mut Vec<f64>) {
        self.add_strided_rows_using(rows, self.n_cols, scratch);
    }

    /// [`StreamedQr::add_rows_using`] on rows `stride >= n_cols` apart, of which the first
    /// `n_cols` entries are the row (a padded layout read in place).
    pub fn add_strided_rows_using(&mut self, rows: &[f64], stride: usize, scratch: &mut Vec<f64>) {
        std::mem::swap(&mut self.block, scratch);
        self.add_rows_on(rows, stride, Isa::best());
        std::mem::swap(&mut self.block, scratch);
    }

    /// Folds in another factorisation of more rows of the same matrix (its `R` rows are rows of
    /// an equivalent matrix). The result depends on the order of merges only through rounding.
    pub fn merge(&mut self, other: &StreamedQr) {
        self.merge_on(other, Isa::best());
    }

    /// [`StreamedQr::merge`] on the given loops.
    fn merge_on(&mut self, other: &StreamedQr, isa: Isa) {
        let n = self.n_cols;
        assert_eq!(n, other.n_cols, "column count");
        if n == 0 {
            return;
        }
        let ld = column_stride(n);
        let a = columns(&mut self.block, n, ld);
        a.fill(0.0);
        for (i, row) in other.r.chunks_exact(n).enumerate() {
            for (j, &v) in row.iter().enumerate().skip(i) {
                a[j * ld + i] = v;
            }
        }
        self.n_rows += other.n_rows;
        fold_on(isa, &mut self.r, a, n, ld, n, true);
    }
}

/// Column stride of an `m`-row block: whole cache lines, and not a multiple of 4 kB (columns
/// that far apart share one set of the L1 cache, which holds only a few of them).
fn column_stride(m: usize) -> usize {
    let ld = m.next_multiple_of(8);
    if ld.is_multiple_of(512) { ld + 8 } else { ld }
}

/// The scratch as `n` columns of `ld` entries, the first on a 64-byte boundary (a vector load
/// across two cache lines costs two). Entries are left as they were.
fn columns(block: &mut Vec<f64>, n: usize, ld: usize) -> &mut [f64] {
    let len = n * ld + 7;
    if block.len() < len {
        block.resize(len, 0.0);
    }
    let off = (block.as_ptr() as usize).wrapping_neg() % 64 / 8;
    &mut block[off..off + n * ld]
}

/// Folds the column-major `m`-row block `a` (columns `ld` apart) into `R` (see [`fold`]).
fn fold_on(
    isa: Isa,
    r: &mut [f64],
    a: &mut [f64],
    n: usize,
    ld: usize,
    m: usize,
    triangular: bool,
) {
    match isa {
        Isa::Baseline => fold::<LANES, PANEL, GROUP, _>(Baseline, r, a, n, ld, m, triangular),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the kernel exists only where the CPU has AVX-512F, AVX2 and FMA.
        Isa::Avx512(kernel) => unsafe { fold_avx512(kernel, r, a, n, ld, m, triangular) },
    }
}

/// The vector loops a fold runs on.
#[derive(Clone, Copy)]
enum Isa {
    /// The build's own: AVX2/FMA on this project's machines, plain loops elsewhere.
    Baseline,
    /// Eight lanes, where the CPU has AVX-512F (checked at run time).
    #[cfg(target_arch = "x86_64")]
    Avx512(Avx512),
}

impl Isa {
    /// The widest the CPU has.
    fn best() -> Isa {
        #[cfg(target_arch = "x86_64")]
        if let Some(kernel) = Avx512::new() {
            return Isa::Avx512(kernel);
        }
        Isa::Baseline
    }
}

/// [`fold`] on eight lanes, the whole fold compiled for AVX-512 (its reflector loops too).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn fold_avx512(
    kernel: Avx512,
    r: &mut [f64],
    a: &mut [f64],
    n: usize,
    ld: usize,
    m: usize,
    triangular: bool,
) {
    fold::<8, PANEL, GROUP, _>(kernel, r, a, n, ld, m, triangular);
}

/// Reflectors per panel. Applied one at a time, each reflector costs two passes over every
/// column right of it (a dot product, then an update); a panel applies its four in two passes.
const PANEL: usize = 4;
/// Columns right of a panel taken together, so that each reflector entry loaded serves all of
/// them (three: a panel's 4 x 3 sums fill 12 of AVX2's 16 registers; four would spill, and two
/// measured 11 % slower at 10^5 rows).
const GROUP: usize = 3;
/// Rows per step of the baseline's inner loops (an AVX2 register holds four doubles).
const LANES: usize = 4;

/// Folds the column-major `m`-row block `a` into `R` (row-major `n x n`): panels of `P`
/// reflectors, each built and applied within its panel one by one, then applied to the columns
/// right of the panel together, `G` at a time, `L` rows per step. `triangular`: the block is
/// upper triangular (another `R`), so column `j` is zero below row `j` and stays so (each
/// reflector is a combination of earlier columns), and a panel's reflectors reach only the rows
/// down to its last column.
#[inline(always)]
fn fold<const L: usize, const P: usize, const G: usize, K: Kernel<L>>(
    kernel: K,
    r: &mut [f64],
    a: &mut [f64],
    n: usize,
    ld: usize,
    m: usize,
    triangular: bool,
) {
    for k0 in (0..n).step_by(P) {
        let nb = P.min(n - k0);
        let mr = if triangular { m.min(k0 + nb) } else { m };
        let tau = reflect_panel::<L, P, K>(kernel, r, a, n, ld, mr, k0, nb);
        if k0 + nb < n {
            let (head, trailing) = a.split_at_mut((k0 + P) * ld);
            let v: [&[f64]; P] = std::array::from_fn(|p| &head[(k0 + p) * ld..(k0 + p) * ld + mr]);
            let panel = Panel {
                k0,
                v,
                tau,
                gram: panel_gram(kernel, &v),
            };
            for (g, cols) in trailing.chunks_mut(G * ld).enumerate() {
                let j0 = k0 + P + g * G;
                if cols.len() == G * ld {
                    panel.apply::<L, G, K>(kernel, r, n, j0, cols, ld, mr);
                } else {
                    for (q, col) in cols.chunks_exact_mut(ld).enumerate() {
                        panel.apply::<L, 1, K>(kernel, r, n, j0 + q, col, ld, mr);
                    }
                }
            }
        }
    }
}

/// Builds the reflectors of panel columns `k0..k0 + nb` one by one, each applied to the panel's
/// later columns at once; returns their `tau` (the block holds their vectors, `R` their rows).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn reflect_panel<const L: usize, const P: usize, K: Kernel<L>>(
    kernel: K,
    r: &mut [f64],
    a: &mut [f64],
    n: usize,
    ld: usize,
    mr: usize,
    k0: usize,
    nb: usize,
) -> [f64; P] {
    let mut tau = [0.0; P];
    for p in 0..nb {
        let k = k0 + p;
        // The reflector zeroes column k of the block against R[k][k]; rows of R other than k
        // are untouched (they are zero in column k already).
        let (head, tail) = a.split_at_mut((k + 1) * ld);
        let ak = &mut head[k * ld..k * ld + mr];
        let s = dot(kernel, ak, ak);
        if s == 0.0 {
            // No reflector (tau 0); a column whose squares underflow is dropped.
            ak.fill(0.0);
            continue;
        }
        let rkk = r[k * n + k];
        let norm = (rkk * rkk + s).sqrt();
        // alpha = -sign(rkk) norm, so that v0 = rkk - alpha never cancels. The reflector is
        // scaled to v0 = 1 (block part a_k / v0, entries at most 1 in size), so that
        // tau = 2 v0^2 / (v0^2 + s) = -v0 / alpha lies in [1, 2] even where the column is
        // rounding residue near underflow (a block of fewer rows than columns).
        let alpha = if rkk >= 0.0 { -norm } else { norm };
        let v0_raw = rkk - alpha;
        if v0_raw.abs() >= 1e-300 {
            let inv = 1.0 / v0_raw;
            ak.iter_mut().for_each(|x| *x *= inv);
        } else {
            ak.iter_mut().for_each(|x| *x /= v0_raw);
        }
        tau[p] = -v0_raw / alpha;
        let ak = &*ak;
        for (jj, aj) in tail.chunks_exact_mut(ld).take(k0 + nb - k - 1).enumerate() {
            let j = k + 1 + jj;
            let aj = &mut aj[..mr];
            let f = tau[p] * (r[k * n + j] + dot(kernel, ak, aj));
            r[k * n + j] -= f;
            for (y, x) in aj.iter_mut().zip(ak) {
                *y -= f * x;
            }
        }
        r[k * n + k] = alpha;
    }
    tau
}

/// The reflectors `H_p = I - tau_p v_p v_p^T` of one panel, as the stacked `[R; block]` sees
/// them: `v_p` is 1 in row `k0 + p` of `R` and `v[p]` in the block (`tau_p = 0`: no reflector).
struct Panel<'a, const P: usize> {
    k0: usize,
    v: [&'a [f64]; P],
    tau: [f64; P],
    /// `v_p . v_q` for `q < p` (block parts only: their `R` parts lie in different rows).
    gram: [[f64; P]; P],
}

impl<const P: usize> Panel<'_, P> {
    /// Applies `H_{P-1} .. H_1 H_0` to the `C` block columns `cols` (each `m` long, of which the
    /// first `mr` are reached) and to their `R` entries, columns `j0..j0 + C`. With
    /// `y_p = tau_p v_p . (column after H_0 .. H_{p-1})`, expanded through the Gram entries, all
    /// dot products come first, then one pass subtracts `sum_p y_p v_p`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn apply<const L: usize, const C: usize, K: Kernel<L>>(
        &self,
        kernel: K,
        r: &mut [f64],
        n: usize,
        j0: usize,
        cols: &mut [f64],
        ld: usize,
        mr: usize,
    ) {
        let mut it = cols.chunks_exact_mut(ld);
        let mut cols: [&mut [f64]; C] = std::array::from_fn(|_| &mut it.next().unwrap()[..mr]);
        let w = panel_dots(kernel, &self.v, &cols);
        let mut y = [[0.0; C]; P];
        for p in 0..P {
            let rp = &mut r[(self.k0 + p) * n + j0..][..C];
            for q in 0..C {
                let mut s = rp[q] + w[p][q];
                for pp in 0..p {
                    s -= self.gram[p][pp] * y[pp][q];
                }
                y[p][q] = self.tau[p] * s;
                rp[q] -= y[p][q];
            }
        }
        panel_update(kernel, &self.v, &y, &mut cols);
    }
}

#[inline(always)]
fn panel_gram<const L: usize, const P: usize, K: Kernel<L>>(
    kernel: K,
    v: &[&[f64]; P],
) -> [[f64; P]; P] {
    let mut g = [[0.0; P]; P];
    for p in 0..P {
        for q in 0..p {
            g[p][q] = dot(kernel, v[p], v[q]);
        }
    }
    g
}

/// `v[p] . c[q]` for every pair, in one pass over the rows (`P * C` independent sums of `L`
/// lanes each, the lanes added pairwise, then the rows past whole steps).
#[inline(always)]
fn panel_dots<const L: usize, const P: usize, const C: usize, K: Kernel<L>>(
    kernel: K,
    v: &[&[f64]; P],
    c: &[&mut [f64]; C],
) -> [[f64; C]; P] {
    let mr = c[0].len();
    let nt = mr / L;
    let vc: [&[[f64; L]]; P] = std::array::from_fn(|p| &v[p].as_chunks().0[..nt]);
    let cc: [&[[f64; L]]; C] = std::array::from_fn(|q| &c[q].as_chunks().0[..nt]);
    let acc = kernel.dots(&vc, &cc);
    let mut out = [[0.0; C]; P];
    for p in 0..P {
        for q in 0..C {
            let tail: f64 = (nt * L..mr).map(|i| v[p][i] * c[q][i]).sum();
            out[p][q] = lane_sum(acc[p][q]) + tail;
        }
    }
    out
}

/// `c[q] -= sum_p y[p][q] v[p]`, in one pass over the rows (each entry's terms in order of `p`).
#[inline(always)]
fn panel_update<const L: usize, const P: usize, const C: usize, K: Kernel<L>>(
    kernel: K,
    v: &[&[f64]; P],
    y: &[[f64; C]; P],
    c: &mut [&mut [f64]; C],
) {
    use crate::model::kinematics::fma;
    let mr = c[0].len();
    let nt = mr / L;
    let vc: [&[[f64; L]]; P] = std::array::from_fn(|p| &v[p].as_chunks().0[..nt]);
    let neg_y: [[f64; C]; P] = y.map(|row| row.map(|x| -x));
    {
        let mut cc: [&mut [[f64; L]]; C] = c.each_mut().map(|col| &mut col.as_chunks_mut().0[..nt]);
        kernel.update(&vc, &neg_y, &mut cc);
    }
    for q in 0..C {
        for i in nt * L..mr {
            for p in 0..P {
                c[q][i] = fma(neg_y[p][q], v[p][i], c[q][i]);
            }
        }
    }
}

/// `x . y`: whole steps of `L` rows in the kernel's interleaved sums, then the rest.
#[inline(always)]
fn dot<const L: usize, K: Kernel<L>>(kernel: K, x: &[f64], y: &[f64]) -> f64 {
    let (xs, xt) = x.as_chunks::<L>();
    let (ys, yt) = y.as_chunks::<L>();
    let tail: f64 = xt.iter().zip(yt).map(|(a, b)| a * b).sum();
    lane_sum(kernel.dot(xs, ys)) + tail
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

    /// Textbook Householder QR of the whole matrix (one reflector at a time, `m >= n`): the
    /// upper `n x n` block of the reduced matrix.
    fn reference_r(a: &DMatrix<f64>) -> DMatrix<f64> {
        let (m, n) = a.shape();
        let mut a = a.clone();
        for k in 0..n {
            let norm = a.view((k, k), (m - k, 1)).norm();
            if norm == 0.0 {
                continue;
            }
            let alpha = if a[(k, k)] >= 0.0 { -norm } else { norm };
            let mut v = a.view((k, k), (m - k, 1)).clone_owned();
            v[0] -= alpha;
            let vv = v.norm_squared();
            for j in k..n {
                let f = 2.0 * v.dot(&a.view((k, j), (m - k, 1))) / vv;
                for i in 0..m - k {
                    a[(k + i, j)] -= f * v[i];
                }
            }
        }
        a.rows(0, n).upper_triangle()
    }

    /// Rows `m x n`: columns scaled over 16 decades, one zero column, a column repeated and one
    /// an exact combination of two others (rank `n - 3`).
    fn hard_matrix(m: usize, n: usize, seed: u64) -> DMatrix<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut a = DMatrix::<f64>::from_fn(m, n, |_, j| {
            rng.random_range(-1.0..1.0) * 10f64.powi((j * 5 % 13) as i32 - 6)
        });
        a.column_mut(2).fill(0.0);
        let repeated = a.column(n - 4).clone_owned();
        a.set_column(5, &repeated);
        let combination = a.column(0) * 3.0 - a.column(n - 1) * 0.25;
        a.set_column(n - 2, &combination);
        a
    }

    /// nalgebra's SVD, capped in iterations (uncapped it may not return on a triangle with a
    /// zero row); the transpose, of the same singular values, where the matrix itself fails.
    fn descending_singular_values(a: &DMatrix<f64>) -> Vec<f64> {
        let svd = |m: DMatrix<f64>| m.try_svd(false, false, f64::EPSILON, 10_000);
        let svd = svd(a.clone()).or_else(|| svd(a.transpose()));
        let svd = svd.unwrap_or_else(|| panic!("SVD of {} x {}", a.nrows(), a.ncols()));
        let mut s: Vec<f64> = svd.singular_values.iter().copied().collect();
        s.sort_by(|x, y| y.total_cmp(x));
        s
    }

    /// Largest `|(A^T A - R^T R)_ij| / (|a_i| |a_j|)`: the column-wise backward error.
    fn gram_error(a: &DMatrix<f64>, r: &DMatrix<f64>) -> f64 {
        let gram = a.transpose() * a;
        let gram_r = r.transpose() * r;
        let norms: Vec<f64> = a.column_iter().map(|c| c.norm()).collect();
        let mut worst = 0.0f64;
        for i in 0..a.ncols() {
            for j in 0..a.ncols() {
                if norms[i] > 0.0 && norms[j] > 0.0 {
                    worst =
                        worst.max((gram[(i, j)] - gram_r[(i, j)]).abs() / (norms[i] * norms[j]));
                }
            }
        }
        worst
    }

    #[test]
    fn blocked_kernel_matches_a_plain_householder_qr_on_hard_columns() {
        // The PUMA's 54 columns and an odd count (a part panel, one column left over in the
        // pairs); uneven blocks (fewer rows than columns, rows not in whole SIMD steps), merged.
        // Both the build's loops and the CPU's widest.
        let cases = [(3001, 54, 1), (1300, 13, 2)];
        for ((m, n, seed), isa) in cases
            .into_iter()
            .flat_map(|case| [(case, Isa::Baseline), (case, Isa::best())])
        {
            let a = hard_matrix(m, n, seed);
            let qr = factor_in_parts(&a, isa);
            assert_eq!(qr.n_rows(), m);
            let r = qr.r();
            let r_ref = reference_r(&a);
            // Column-wise backward error at rounding level, as the plain QR's.
            let (err, err_ref) = (gram_error(&a, &r), gram_error(&a, &r_ref));
            assert!(
                err < 1e-14 && err_ref < 1e-14,
                "{n}: {err:e} (plain {err_ref:e})"
            );
            // Singular values to eps * sigma_max of the SVD of the whole matrix.
            let s_svd = descending_singular_values(&a);
            let s = descending_singular_values(&r);
            let s_ref = descending_singular_values(&r_ref);
            for k in 0..n {
                let (d, d_ref) = ((s[k] - s_svd[k]).abs(), (s_ref[k] - s_svd[k]).abs());
                assert!(d < 1e-14 * s_svd[0], "{n}, {k}: {d:e} (plain {d_ref:e})");
            }
            // Column-scaled (as the identifiability analysis scales): the three exact
            // redundancies at rounding level, every other direction far above.
            let norms: Vec<f64> = a.column_iter().map(|c| c.norm()).collect();
            let scaled = DMatrix::from_fn(n, n, |i, j| {
                if norms[j] > 0.0 {
                    r[(i, j)] / norms[j]
                } else {
                    0.0
                }
            });
            let s_scaled = descending_singular_values(&scaled);
            assert!(s_scaled[n - 4] > 1e-3 * s_scaled[0]);
            assert!(s_scaled[n - 3] < 1e-14 * s_scaled[0]);
            for (j, (norm, column)) in qr.column_norms().iter().zip(a.column_iter()).enumerate() {
                let expected = column.norm();
                assert!(
                    (norm - expected).abs() <= 1e-14 * expected,
                    "{n}, column {j}"
                );
            }
        }
    }

    /// Rows read in place from a padded layout give the bits of the same rows packed.
    #[test]
    fn strided_rows_give_the_bits_of_packed_rows() {
        let (m, n, stride) = (1000, 54, 56);
        let a = hard_matrix(m, n, 9);
        let packed: Vec<f64> = (0..m)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .map(|(i, j)| a[(i, j)])
            .collect();
        let mut padded = vec![7.0; m * stride];
        for i in 0..m {
            padded[i * stride..i * stride + n].copy_from_slice(&packed[i * n..(i + 1) * n]);
        }
        let mut one = StreamedQr::new(n);
        one.add_rows(&packed);
        let mut two = StreamedQr::new(n);
        two.add_strided_rows_using(&padded, stride, &mut Vec::new());
        let bits = |q: &StreamedQr| q.r.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&one), bits(&two));
        assert_eq!(one.n_rows(), two.n_rows());
    }

    #[test]
    fn triangular_merge_equals_folding_the_rows() {
        let n = 54;
        let a = hard_matrix(700, n, 3);
        let rows: Vec<f64> = (0..700)
            .flat_map(|i| a.row(i).iter().copied().collect::<Vec<_>>())
            .collect();
        let mut first = StreamedQr::new(n);
        first.add_rows(&rows[..300 * n]);
        let mut second = StreamedQr::new(n);
        second.add_rows(&rows[300 * n..]);
        let mut merged = first.clone();
        merged.merge(&second);
        let mut folded = first;
        folded.add_rows(&second.r);
        let (rm, rf) = (merged.r(), folded.r());
        let scale = (rf.transpose() * &rf).amax();
        assert!((rm.transpose() * &rm - rf.transpose() * &rf).amax() < 1e-15 * scale);
        assert_eq!(merged.n_rows(), 700);
        assert!(gram_error(&a, &rm) < 1e-14);
    }

    /// Factors `a` as the callers feed it: parts of uneven size (fewer rows than columns, rows
    /// not in whole SIMD steps), each folded fresh, then merged in order.
    fn factor_in_parts(a: &DMatrix<f64>, isa: Isa) -> StreamedQr {
        let (m, n) = a.shape();
        let rows: Vec<f64> = (0..m)
            .flat_map(|i| a.row(i).iter().copied().collect::<Vec<_>>())
            .collect();
        let mut qr = StreamedQr::new(n);
        let cuts = [0, 3, 10, 10 + m / 3, 2 * m / 3 + 1, m];
        for w in cuts.windows(2) {
            let mut part = StreamedQr::new(n);
            part.add_rows_on(&rows[w[0] * n..w[1] * n], n, isa);
            qr.merge_on(&part, isa);
        }
        qr
    }

    /// The AVX-512 loops sum in other orders than the baseline's, so the two `R` differ by
    /// rounding. Rows above the first exact redundancy are unique, and equal to rounding; the
    /// rows from there on are built from rounding residue (any orthogonal mix of them is as
    /// good), so only their Gram matrix is compared, through all of `R^T R`.
    #[test]
    fn avx512_path_gives_the_r_of_the_baseline_path() {
        if !matches!(Isa::best(), Isa::Avx512(_)) {
            eprintln!("skipped: this CPU has no AVX-512F, so there is no AVX-512 path to compare");
            return;
        }
        // The last: fewer rows than columns in every part and in all.
        for (m, n, seed) in [(3001, 54, 1), (1300, 13, 2), (45, 54, 5)] {
            let a = hard_matrix(m, n, seed);
            let (wide, narrow) = (
                factor_in_parts(&a, Isa::best()),
                factor_in_parts(&a, Isa::Baseline),
            );
            assert_eq!(wide.n_rows(), narrow.n_rows());
            let norms: Vec<f64> = a.column_iter().map(|c| c.norm()).collect();
            let redundant = (0..n)
                .find(|&k| norms[k] > 0.0 && narrow.r_entry(k, k).abs() < 1e-8 * norms[k])
                .unwrap_or(n);
            assert!(
                redundant > 6 && redundant < n,
                "{m} x {n}: first redundancy {redundant}"
            );
            for i in 0..redundant {
                for j in i..n {
                    let d = (wide.r_entry(i, j) - narrow.r_entry(i, j)).abs();
                    assert!(d <= 1e-12 * norms[j], "{m} x {n}, ({i}, {j}): {d:e}");
                }
            }
            let (gw, gn) = (
                wide.r().transpose() * wide.r(),
                narrow.r().transpose() * narrow.r(),
            );
            for i in 0..n {
                for j in 0..n {
                    let d = (gw[(i, j)] - gn[(i, j)]).abs();
                    assert!(
                        d <= 1e-12 * norms[i] * norms[j],
                        "{m} x {n}, gram ({i}, {j})"
                    );
                }
            }
        }
    }
}
