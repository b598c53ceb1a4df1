//! The selector's small dense systems: the blocks of a candidate's rows (a few rows) and of a
//! swap (two candidates), factored and traced without allocation.

/// Candidate rows a swap's small system holds at most: two candidates of up to 8 rows.
pub(super) const SWAP_MAX: usize = 16;

/// `log det`, `tr(A^-1 B)` and friends of the small `k x k` blocks, by Cholesky.
pub(super) fn small_cholesky(a: &mut [f64], k: usize) -> Option<f64> {
    let mut logdet = 0.0;
    for j in 0..k {
        let mut d = a[j * k + j];
        for t in 0..j {
            d -= a[j * k + t] * a[j * k + t];
        }
        // NaN fails too.
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        let l = d.sqrt();
        a[j * k + j] = l;
        logdet += 2.0 * l.ln();
        for i in j + 1..k {
            let mut v = a[i * k + j];
            for t in 0..j {
                v -= a[i * k + t] * a[j * k + t];
            }
            a[i * k + j] = v / l;
        }
    }
    Some(logdet)
}

/// `tr(L L^T)^-1 B` for the factor in `l` (lower triangle) and symmetric `b`.
pub(super) fn small_trace_solve(l: &[f64], b: &[f64], k: usize) -> f64 {
    // Solve L Y = B, then tr(L^-T Y) = tr(L^-1 ... ): tr(C^-1 B) = sum of |L^-1 b_col|^2-like
    // terms; with k <= 6 the plain way is clearest: X = C^-1 B column by column.
    let mut tr = 0.0;
    let mut y = [0.0; 8];
    for c in 0..k {
        for i in 0..k {
            let mut v = b[i * k + c];
            for t in 0..i {
                v -= l[i * k + t] * y[t];
            }
            y[i] = v / l[i * k + i];
        }
        for i in (0..k).rev() {
            let mut v = y[i];
            for t in i + 1..k {
                v -= l[t * k + i] * y[t];
            }
            y[i] = v / l[i * k + i];
        }
        tr += y[c];
    }
    tr
}

/// Four partial sums, so that the compiler can vectorise (a single sum's order forbids it).
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for t in 0..4 {
            acc[t] += x[t] * y[t];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// `(tr(S^-1 H), det S)` of the small `n x n` matrices in `s` (overwritten) and `h`, by
/// Gaussian elimination with partial pivoting (`S` of a swap is indefinite); `None` when `S`
/// is singular or not finite.
pub(super) fn small_lu_trace(s: &mut [f64], h: &[f64], n: usize) -> Option<(f64, f64)> {
    let mut x = [0.0; SWAP_MAX * SWAP_MAX];
    x[..n * n].copy_from_slice(&h[..n * n]);
    let mut det = 1.0;
    for col in 0..n {
        let piv =
            (col..n).max_by(|&a, &b| s[a * n + col].abs().total_cmp(&s[b * n + col].abs()))?;
        let pv = s[piv * n + col];
        if !(pv.abs() > 0.0 && pv.is_finite()) {
            return None;
        }
        if piv != col {
            for t in 0..n {
                s.swap(piv * n + t, col * n + t);
                x.swap(piv * n + t, col * n + t);
            }
            det = -det;
        }
        det *= pv;
        for r in col + 1..n {
            let f = s[r * n + col] / pv;
            if f != 0.0 {
                for t in col..n {
                    s[r * n + t] -= f * s[col * n + t];
                }
                for t in 0..n {
                    x[r * n + t] -= f * x[col * n + t];
                }
            }
        }
    }
    // Back substitution, only the diagonal of S^-1 H is needed but every row feeds it.
    for r in (0..n).rev() {
        for t in 0..n {
            let mut v = x[r * n + t];
            for u in r + 1..n {
                v -= s[r * n + u] * x[u * n + t];
            }
            x[r * n + t] = v / s[r * n + r];
        }
    }
    let tr: f64 = (0..n).map(|r| x[r * n + r]).sum();
    (tr.is_finite() && det.is_finite()).then_some((tr, det))
}
