//! The rank-k kernel of the normal equations: a chunk of Jacobian rows added into the upper
//! triangle of `J^T J` and into `J^T r`, with run-time dispatch to AVX-512 or AVX2/FMA.

/// Width of a padded row: the parameter count rounded up to whole SIMD blocks.
const LANES: usize = 8;

pub(crate) fn padded(np: usize) -> usize {
    np.div_ceil(LANES) * LANES
}

/// Adds a chunk's rows `x` (row-major, `np` per row) and residuals `r` into the row-major upper
/// triangle of `J^T J` (`upper`, padded width `padded(np)`) and into `J^T r`, through a padded
/// copy in `xp` (the kernel test's entry; the solver writes padded rows in place).
#[cfg(test)]
pub(crate) fn add_chunk(
    x: &[f64],
    r: &[f64],
    np: usize,
    xp: &mut Vec<f64>,
    upper: &mut [f64],
    jtr: &mut [f64],
) {
    let w = padded(np);
    let rows = r.len();
    // Copy into zero-padded rows of whole column blocks.
    xp.clear();
    xp.resize(rows * w, 0.0);
    for k in 0..rows {
        xp[k * w..k * w + np].copy_from_slice(&x[k * np..(k + 1) * np]);
    }
    add_padded_chunk(xp, r, w, np, upper, jtr);
}

/// Adds a chunk's rows `xp` (`stride` apart; the first `padded(nk)` entries of each are used,
/// zero past `nk`) and residuals `r` into the row-major upper triangle of `J^T J` (`upper`, width
/// `padded(nk)`) and into `J^T r` (`nk`). Uses AVX-512, else AVX2/FMA, when the CPU has them
/// (checked at run time).
pub(crate) fn add_padded_chunk(
    xp: &[f64],
    r: &[f64],
    stride: usize,
    nk: usize,
    upper: &mut [f64],
    jtr: &mut [f64],
) {
    let w = padded(nk);
    let rows = r.len();
    debug_assert_eq!(xp.len(), rows * stride);
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports the features the function is compiled for.
            unsafe { add_chunk_avx512(xp, rows, stride, w, upper) };
        } else if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports the features the function is compiled for.
            unsafe { add_chunk_fma(xp, rows, stride, w, upper) };
        } else {
            add_chunk_generic::<false>(xp, rows, stride, w, upper);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    add_chunk_generic::<false>(xp, rows, stride, w, upper);
    add_jtr(xp, r, stride, nk, jtr);
}

/// Adds a chunk's rows `xp` (`stride` apart, `nk` entries used) times their residuals `r` into
/// `J^T r`: [`add_padded_chunk`]'s gradient part, in its order.
pub(crate) fn add_jtr(xp: &[f64], r: &[f64], stride: usize, nk: usize, jtr: &mut [f64]) {
    for (k, &rk) in r.iter().enumerate() {
        let row = &xp[k * stride..k * stride + nk];
        for (g, &v) in jtr.iter_mut().zip(row) {
            *g += rk * v;
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn add_chunk_fma(xp: &[f64], rows: usize, stride: usize, w: usize, upper: &mut [f64]) {
    add_chunk_generic::<true>(xp, rows, stride, w, upper);
}

/// One 8-lane register per tile row: half the instructions of the AVX2 path.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn add_chunk_avx512(xp: &[f64], rows: usize, stride: usize, w: usize, upper: &mut [f64]) {
    add_chunk_generic::<true>(xp, rows, stride, w, upper);
}

#[inline(always)]
fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// Rows per cache block of the rank-k update (64 padded rows of 54 parameters fit in L1).
const ROW_BLOCK: usize = 64;
/// Accumulator tile: `TILE_I` rows of `J^T J` by [`LANES`] columns, held in registers.
const TILE_I: usize = 4;

/// The rank-k update on padded rows (`stride` apart, the first `w` entries used),
/// gemm-microkernel style: each 4 x 8 tile of the upper triangle is accumulated in registers
/// over a block of rows, then added once. An entry's sum runs over the rows in the same order
/// whatever its place in the tile grid, so packing columns does not change it.
#[inline(always)]
fn add_chunk_generic<const FMA: bool>(
    xp: &[f64],
    rows: usize,
    stride: usize,
    w: usize,
    upper: &mut [f64],
) {
    let mut k0 = 0;
    while k0 < rows {
        let k1 = (k0 + ROW_BLOCK).min(rows);
        let block = &xp[k0 * stride..k1 * stride];
        for ib in (0..w).step_by(TILE_I) {
            for jb in (ib / LANES * LANES..w).step_by(LANES) {
                let mut acc = [[0.0f64; LANES]; TILE_I];
                for row in block.chunks_exact(stride) {
                    let b: &[f64; LANES] = row[jb..jb + LANES].try_into().expect("whole block");
                    let a: &[f64; TILE_I] = row[ib..ib + TILE_I].try_into().expect("whole tile");
                    for ii in 0..TILE_I {
                        for l in 0..LANES {
                            acc[ii][l] = madd::<FMA>(a[ii], b[l], acc[ii][l]);
                        }
                    }
                }
                for ii in 0..TILE_I {
                    let dst = &mut upper[(ib + ii) * w + jb..(ib + ii) * w + jb + LANES];
                    for l in 0..LANES {
                        dst[l] += acc[ii][l];
                    }
                }
            }
        }
        k0 = k1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rank_k_kernels_agree_with_plain_loops() {
        let np = 13; // padded to 16: two column blocks and padding
        let rows = 70; // more than one row block
        let x: Vec<f64> = (0..rows * np).map(|i| (i as f64 * 0.37).sin()).collect();
        let r: Vec<f64> = (0..rows).map(|i| (i as f64).cos()).collect();
        let w = padded(np);
        let mut xp = Vec::new();
        let (mut upper, mut g) = (vec![0.0; w * w], vec![0.0; np]);
        add_chunk(&x, &r, np, &mut xp, &mut upper, &mut g);
        let mut plain = vec![0.0; w * w];
        add_chunk_generic::<false>(&xp, rows, w, w, &mut plain);
        for i in 0..np {
            for j in i..np {
                let want: f64 = (0..rows).map(|k| x[k * np + i] * x[k * np + j]).sum();
                assert!((upper[i * w + j] - want).abs() < 1e-12 * rows as f64);
                assert!((plain[i * w + j] - want).abs() < 1e-12 * rows as f64);
            }
            let want: f64 = (0..rows).map(|k| x[k * np + i] * r[k]).sum();
            assert!((g[i] - want).abs() < 1e-12 * rows as f64);
        }
    }
}
