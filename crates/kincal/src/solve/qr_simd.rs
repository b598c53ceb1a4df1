//! The two inner loops of the streamed QR's panels (`solve::qr`), on whole steps of `L` rows:
//! AVX-512 (8 lanes, chosen at run time where the CPU has it), AVX2/FMA (4 lanes, where the build
//! targets them) and plain loops (other targets, and the tests' reference). The compiler does not
//! keep the `P x C` sums of plain loops in registers. Each version gives the bits of the plain
//! loops of its width (each lane one fused chain, the terms in the same order). Also the
//! transpose of a block of rows into the columns the panels run on, plain and on AVX-512.

/// `P` reflectors against `C` columns, `L` rows per step.
pub(super) trait Kernel<const L: usize>: Copy {
    /// Lane sums of `v[p] . c[q]` (every slice the same length).
    fn dots<const P: usize, const C: usize>(
        self,
        v: &[&[[f64; L]]; P],
        c: &[&[[f64; L]]; C],
    ) -> [[[f64; L]; C]; P];

    /// `c[q] += sum_p neg_y[p][q] v[p]`, the terms in order of `p`.
    fn update<const P: usize, const C: usize>(
        self,
        v: &[&[[f64; L]]; P],
        neg_y: &[[f64; C]; P],
        c: &mut [&mut [[f64; L]]; C],
    );

    /// Lane sums of `x . y` (the same length), steps `t` taken into [`CHAINS`] sums by `t %
    /// CHAINS`, which are added pairwise (one sum would wait on the latency of every addition).
    fn dot(self, x: &[[f64; L]], y: &[[f64; L]]) -> [f64; L];
}

/// Independent sums of a single dot product.
pub(super) const CHAINS: usize = 4;

/// The sum of `L` lanes, halves added pairwise (`(0 + 2) + (1 + 3)` for four).
#[inline(always)]
pub(super) fn lane_sum<const L: usize>(mut a: [f64; L]) -> f64 {
    let mut w = L;
    while w > 1 {
        w /= 2;
        for i in 0..w {
            a[i] += a[i + w];
        }
    }
    a[0]
}

/// Plain loops of any width.
#[derive(Clone, Copy)]
#[cfg_attr(
    all(
        target_arch = "x86_64",
        target_feature = "avx2",
        target_feature = "fma"
    ),
    allow(dead_code)
)]
pub(super) struct Portable;

impl<const L: usize> Kernel<L> for Portable {
    #[inline(always)]
    fn dots<const P: usize, const C: usize>(
        self,
        v: &[&[[f64; L]]; P],
        c: &[&[[f64; L]]; C],
    ) -> [[[f64; L]; C]; P] {
        use crate::model::kinematics::fma;
        let mut acc = [[[0.0; L]; C]; P];
        for t in 0..c[0].len() {
            for p in 0..P {
                for q in 0..C {
                    for l in 0..L {
                        acc[p][q][l] = fma(v[p][t][l], c[q][t][l], acc[p][q][l]);
                    }
                }
            }
        }
        acc
    }

    #[inline(always)]
    fn update<const P: usize, const C: usize>(
        self,
        v: &[&[[f64; L]]; P],
        neg_y: &[[f64; C]; P],
        c: &mut [&mut [[f64; L]]; C],
    ) {
        use crate::model::kinematics::fma;
        for t in 0..v[0].len() {
            for q in 0..C {
                for p in 0..P {
                    for l in 0..L {
                        c[q][t][l] = fma(neg_y[p][q], v[p][t][l], c[q][t][l]);
                    }
                }
            }
        }
    }

    #[inline(always)]
    fn dot(self, x: &[[f64; L]], y: &[[f64; L]]) -> [f64; L] {
        use crate::model::kinematics::fma;
        let mut acc = [[0.0; L]; CHAINS];
        for (t, (a, b)) in x.iter().zip(y).enumerate() {
            for l in 0..L {
                acc[t % CHAINS][l] = fma(a[l], b[l], acc[t % CHAINS][l]);
            }
        }
        std::array::from_fn(|l| (acc[0][l] + acc[1][l]) + (acc[2][l] + acc[3][l]))
    }
}

#[cfg(not(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
)))]
pub(super) use Portable as Baseline;
/// `rows` (row-major, `n` entries each) into `block` column-major (columns `ld` apart), a tile
/// of rows at a time so that each column receives a whole cache line (row by row, every write is
/// a cache and TLB miss); the tile's rows are fixed in number, so that the compiler unrolls them.
pub(super) fn transpose(rows: &[f64], n: usize, stride: usize, ld: usize, block: &mut [f64]) {
    const TILE: usize = 8;
    let mut tiles = rows.chunks_exact(TILE * stride);
    for (t, tile) in tiles.by_ref().enumerate() {
        let i0 = t * TILE;
        let src: [&[f64]; TILE] = std::array::from_fn(|r| &tile[r * stride..r * stride + n]);
        for (j, col) in block.chunks_exact_mut(ld).take(n).enumerate() {
            let dst: &mut [f64; TILE] = (&mut col[i0..i0 + TILE]).try_into().expect("tile");
            for r in 0..TILE {
                dst[r] = src[r][j];
            }
        }
    }
    let i0 = rows.len() / stride / TILE * TILE;
    for (i, row) in tiles.remainder().chunks_exact(stride).enumerate() {
        for (j, &x) in row[..n].iter().enumerate() {
            block[j * ld + i0 + i] = x;
        }
    }
}

/// [`transpose`] by tiles of 8 rows x `W` columns in registers: `tile(src, dst)` moves one, `src`
/// being the text of its 8 rows from its first column (rows `stride` apart) and `dst` the block
/// from its first column at its first row (columns `ld` apart). The columns and rows past whole
/// tiles one by one.
#[inline(always)]
pub(super) fn transpose_by_tiles<const W: usize>(
    rows: &[f64],
    n: usize,
    stride: usize,
    ld: usize,
    block: &mut [f64],
    mut tile: impl FnMut(&[f64], &mut [f64]),
) {
    let whole = rows.len() / stride / 8 * 8;
    for i0 in (0..whole).step_by(8) {
        let src = &rows[i0 * stride..(i0 + 8) * stride];
        let mut j0 = 0;
        while j0 + W <= n {
            tile(&src[j0..], &mut block[j0 * ld + i0..]);
            j0 += W;
        }
        for j in j0..n {
            for i in 0..8 {
                block[j * ld + i0 + i] = src[i * stride + j];
            }
        }
    }
    transpose(&rows[whole * stride..], n, stride, ld, &mut block[whole..]);
}

/// The build's own vector loops: AVX2/FMA where it targets them, plain loops elsewhere.
#[cfg(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
))]
pub(super) use avx2::Avx2 as Baseline;

/// The build's own transpose into a block: in AVX2 registers where it targets them.
#[cfg(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
))]
pub(super) use avx2::transpose as baseline_transpose;
#[cfg(not(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
)))]
pub(super) use transpose as baseline_transpose;

#[cfg(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
))]
pub(super) mod avx2 {
    use super::{CHAINS, Kernel};
    use std::arch::x86_64::{
        __m256d, _mm256_fmadd_pd, _mm256_loadu_pd, _mm256_permute2f128_pd, _mm256_set1_pd,
        _mm256_storeu_pd, _mm256_unpackhi_pd, _mm256_unpacklo_pd,
    };

    /// Four lanes; the build enables AVX2 and FMA.
    #[derive(Clone, Copy)]
    pub(in crate::solve) struct Avx2;

    #[inline(always)]
    fn load(x: &[f64; 4]) -> __m256d {
        // SAFETY: reads four f64 from a four-f64 array; the build enables AVX.
        unsafe { _mm256_loadu_pd(x.as_ptr()) }
    }

    #[inline(always)]
    fn store(x: &mut [f64; 4], value: __m256d) {
        // SAFETY: writes four f64 into a four-f64 array; the build enables AVX.
        unsafe { _mm256_storeu_pd(x.as_mut_ptr(), value) }
    }

    /// `a * b + c`, one rounding per lane.
    #[inline(always)]
    fn fmadd(a: __m256d, b: __m256d, c: __m256d) -> __m256d {
        // SAFETY: the build enables FMA.
        unsafe { _mm256_fmadd_pd(a, b, c) }
    }

    #[inline(always)]
    fn splat(x: f64) -> __m256d {
        // SAFETY: the build enables AVX.
        unsafe { _mm256_set1_pd(x) }
    }

    /// [`super::transpose`] on tiles of 8 rows x 4 columns, each loaded as eight row pieces and
    /// stored as four column pieces of 8 (a whole cache line each).
    pub(in crate::solve) fn transpose(
        rows: &[f64],
        n: usize,
        stride: usize,
        ld: usize,
        block: &mut [f64],
    ) {
        super::transpose_by_tiles::<4>(rows, n, stride, ld, block, |src, dst| {
            let r: [__m256d; 8] =
                std::array::from_fn(|i| load(src[i * stride..][..4].try_into().expect("four")));
            let (top, bottom) = (transpose4(&r[..4]), transpose4(&r[4..]));
            for j in 0..4 {
                let (a, b) = dst[j * ld..][..8].split_at_mut(4);
                store(a.try_into().expect("four"), top[j]);
                store(b.try_into().expect("four"), bottom[j]);
            }
        });
    }

    /// Four rows (entries `j`) to four columns (entries `i`): pairs of rows interleaved, then
    /// 128-bit halves gathered.
    #[inline(always)]
    fn transpose4(r: &[__m256d]) -> [__m256d; 4] {
        // SAFETY: the build enables AVX.
        unsafe {
            // Rows 0, 1 at columns 0 and 2 / 1 and 3; rows 2, 3 likewise.
            let (a, b) = (
                _mm256_unpacklo_pd(r[0], r[1]),
                _mm256_unpackhi_pd(r[0], r[1]),
            );
            let (c, d) = (
                _mm256_unpacklo_pd(r[2], r[3]),
                _mm256_unpackhi_pd(r[2], r[3]),
            );
            [
                _mm256_permute2f128_pd::<0x20>(a, c),
                _mm256_permute2f128_pd::<0x20>(b, d),
                _mm256_permute2f128_pd::<0x31>(a, c),
                _mm256_permute2f128_pd::<0x31>(b, d),
            ]
        }
    }

    impl Kernel<4> for Avx2 {
        #[inline(always)]
        fn dots<const P: usize, const C: usize>(
            self,
            v: &[&[[f64; 4]]; P],
            c: &[&[[f64; 4]]; C],
        ) -> [[[f64; 4]; C]; P] {
            let nt = c[0].len();
            let mut acc = [[splat(0.0); C]; P];
            for t in 0..nt {
                let x: [__m256d; C] = std::array::from_fn(|q| load(&c[q][t]));
                for p in 0..P {
                    let u = load(&v[p][t]);
                    for q in 0..C {
                        acc[p][q] = fmadd(u, x[q], acc[p][q]);
                    }
                }
            }
            let mut out = [[[0.0; 4]; C]; P];
            for p in 0..P {
                for q in 0..C {
                    store(&mut out[p][q], acc[p][q]);
                }
            }
            out
        }

        #[inline(always)]
        fn update<const P: usize, const C: usize>(
            self,
            v: &[&[[f64; 4]]; P],
            neg_y: &[[f64; C]; P],
            c: &mut [&mut [[f64; 4]]; C],
        ) {
            let nt = v[0].len();
            let y: [[__m256d; C]; P] = neg_y.map(|row| row.map(splat));
            for t in 0..nt {
                let u: [__m256d; P] = std::array::from_fn(|p| load(&v[p][t]));
                for q in 0..C {
                    let mut x = load(&c[q][t]);
                    for p in 0..P {
                        x = fmadd(y[p][q], u[p], x);
                    }
                    store(&mut c[q][t], x);
                }
            }
        }

        #[inline(always)]
        fn dot(self, x: &[[f64; 4]], y: &[[f64; 4]]) -> [f64; 4] {
            let mut acc = [splat(0.0); CHAINS];
            let (xs, xt) = x.as_chunks::<CHAINS>();
            let (ys, yt) = y.as_chunks::<CHAINS>();
            for (a, b) in xs.iter().zip(ys) {
                for j in 0..CHAINS {
                    acc[j] = fmadd(load(&a[j]), load(&b[j]), acc[j]);
                }
            }
            for (j, (a, b)) in xt.iter().zip(yt).enumerate() {
                acc[j] = fmadd(load(a), load(b), acc[j]);
            }
            let mut out = [[0.0; 4]; CHAINS];
            for j in 0..CHAINS {
                store(&mut out[j], acc[j]);
            }
            std::array::from_fn(|l| (out[0][l] + out[1][l]) + (out[2][l] + out[3][l]))
        }
    }
}

#[cfg(target_arch = "x86_64")]
pub(super) mod avx512 {
    use super::{CHAINS, Kernel};
    use std::arch::x86_64::{
        __m512d, _mm512_fmadd_pd, _mm512_loadu_pd, _mm512_set1_pd, _mm512_shuffle_f64x2,
        _mm512_storeu_pd, _mm512_unpackhi_pd, _mm512_unpacklo_pd,
    };

    /// Eight lanes. A value proves that the CPU has AVX-512F, AVX2 and FMA: only
    /// [`Avx512::new`] makes one.
    #[derive(Clone, Copy)]
    pub(in crate::solve) struct Avx512(());

    impl Avx512 {
        /// The kernel, where the CPU has AVX-512F, AVX2 and FMA (checked at run time).
        pub(in crate::solve) fn new() -> Option<Avx512> {
            let has = std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx2")
                && std::is_x86_feature_detected!("fma");
            has.then_some(Avx512(()))
        }
    }

    // The helpers take the kernel so that they run only where the CPU has AVX-512F; they are
    // inlined into `fold_avx512`, compiled for it.
    #[inline(always)]
    fn load(_: Avx512, x: &[f64; 8]) -> __m512d {
        // SAFETY: reads eight f64 from an eight-f64 array; the CPU has AVX-512F.
        unsafe { _mm512_loadu_pd(x.as_ptr()) }
    }

    #[inline(always)]
    fn store(_: Avx512, x: &mut [f64; 8], value: __m512d) {
        // SAFETY: writes eight f64 into an eight-f64 array; the CPU has AVX-512F.
        unsafe { _mm512_storeu_pd(x.as_mut_ptr(), value) }
    }

    /// `a * b + c`, one rounding per lane.
    #[inline(always)]
    fn fmadd(_: Avx512, a: __m512d, b: __m512d, c: __m512d) -> __m512d {
        // SAFETY: the CPU has AVX-512F.
        unsafe { _mm512_fmadd_pd(a, b, c) }
    }

    #[inline(always)]
    fn splat(_: Avx512, x: f64) -> __m512d {
        // SAFETY: the CPU has AVX-512F.
        unsafe { _mm512_set1_pd(x) }
    }

    impl Kernel<8> for Avx512 {
        #[inline(always)]
        fn dots<const P: usize, const C: usize>(
            self,
            v: &[&[[f64; 8]]; P],
            c: &[&[[f64; 8]]; C],
        ) -> [[[f64; 8]; C]; P] {
            let k = self;
            let nt = c[0].len();
            let mut acc = [[splat(k, 0.0); C]; P];
            for t in 0..nt {
                let x: [__m512d; C] = std::array::from_fn(|q| load(k, &c[q][t]));
                for p in 0..P {
                    let u = load(k, &v[p][t]);
                    for q in 0..C {
                        acc[p][q] = fmadd(k, u, x[q], acc[p][q]);
                    }
                }
            }
            let mut out = [[[0.0; 8]; C]; P];
            for p in 0..P {
                for q in 0..C {
                    store(k, &mut out[p][q], acc[p][q]);
                }
            }
            out
        }

        #[inline(always)]
        fn update<const P: usize, const C: usize>(
            self,
            v: &[&[[f64; 8]]; P],
            neg_y: &[[f64; C]; P],
            c: &mut [&mut [[f64; 8]]; C],
        ) {
            let k = self;
            let nt = v[0].len();
            let y: [[__m512d; C]; P] = neg_y.map(|row| row.map(|x| splat(k, x)));
            for t in 0..nt {
                let u: [__m512d; P] = std::array::from_fn(|p| load(k, &v[p][t]));
                for q in 0..C {
                    let mut x = load(k, &c[q][t]);
                    for p in 0..P {
                        x = fmadd(k, y[p][q], u[p], x);
                    }
                    store(k, &mut c[q][t], x);
                }
            }
        }

        #[inline(always)]
        fn dot(self, x: &[[f64; 8]], y: &[[f64; 8]]) -> [f64; 8] {
            let k = self;
            let mut acc = [splat(k, 0.0); CHAINS];
            let (xs, xt) = x.as_chunks::<CHAINS>();
            let (ys, yt) = y.as_chunks::<CHAINS>();
            for (a, b) in xs.iter().zip(ys) {
                for j in 0..CHAINS {
                    acc[j] = fmadd(k, load(k, &a[j]), load(k, &b[j]), acc[j]);
                }
            }
            for (j, (a, b)) in xt.iter().zip(yt).enumerate() {
                acc[j] = fmadd(k, load(k, a), load(k, b), acc[j]);
            }
            let mut out = [[0.0; 8]; CHAINS];
            for j in 0..CHAINS {
                store(k, &mut out[j], acc[j]);
            }
            std::array::from_fn(|l| (out[0][l] + out[1][l]) + (out[2][l] + out[3][l]))
        }
    }

    /// [`super::transpose`] on 8 x 8 tiles, each loaded as eight rows and stored as eight columns
    /// (whole cache lines both ways).
    #[target_feature(enable = "avx512f")]
    pub(in crate::solve) fn transpose(
        k: Avx512,
        rows: &[f64],
        n: usize,
        stride: usize,
        ld: usize,
        block: &mut [f64],
    ) {
        super::transpose_by_tiles::<8>(rows, n, stride, ld, block, |src, dst| {
            let r: [__m512d; 8] =
                std::array::from_fn(|i| load(k, src[i * stride..][..8].try_into().expect("eight")));
            for (j, c) in transpose8(r).into_iter().enumerate() {
                store(k, (&mut dst[j * ld..][..8]).try_into().expect("eight"), c);
            }
        });
    }

    /// Rows `r[i]` (entries `j`) to columns (entries `i`): pairs of rows interleaved, then
    /// 128-bit lanes gathered twice.
    #[target_feature(enable = "avx512f")]
    fn transpose8(r: [__m512d; 8]) -> [__m512d; 8] {
        // t[2p]: rows 2p, 2p+1 at even columns; t[2p + 1]: at odd columns.
        let t: [__m512d; 8] = std::array::from_fn(|i| {
            let (a, b) = (r[i / 2 * 2], r[i / 2 * 2 + 1]);
            if i % 2 == 0 {
                _mm512_unpacklo_pd(a, b)
            } else {
                _mm512_unpackhi_pd(a, b)
            }
        });
        // u[4h + 2e + s]: rows 4h..4h+4 at columns e + 2s + 4x (x = 0, 1; 0x88 takes lanes
        // 0 and 2 of each, 0xdd lanes 1 and 3).
        let u: [__m512d; 8] = std::array::from_fn(|i| {
            let (h, e, s) = (i / 4, i / 2 % 2, i % 2);
            let (a, b) = (t[4 * h + e], t[4 * h + 2 + e]);
            if s == 0 {
                _mm512_shuffle_f64x2::<0x88>(a, b)
            } else {
                _mm512_shuffle_f64x2::<0xdd>(a, b)
            }
        });
        // Column j = e + 2s + 4x from u[2e + s] (rows 0..4) and u[4 + 2e + s] (rows 4..8).
        std::array::from_fn(|j| {
            let (e, s, x) = (j % 2, j / 2 % 2, j / 4);
            let (a, b) = (u[2 * e + s], u[4 + 2 * e + s]);
            if x == 0 {
                _mm512_shuffle_f64x2::<0x88>(a, b)
            } else {
                _mm512_shuffle_f64x2::<0xdd>(a, b)
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A kernel against the plain loops of its width, bit for bit, for one and two columns.
    #[cfg(target_feature = "fma")]
    #[inline(always)]
    fn check_bits<const L: usize>(kernel: impl Kernel<L>) {
        use rand::{RngExt, SeedableRng};
        use rand_chacha::ChaCha8Rng;
        const P: usize = 4;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut draw = |len: usize| -> Vec<[f64; L]> {
            (0..len)
                .map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0)))
                .collect()
        };
        let v: Vec<Vec<[f64; L]>> = (0..P).map(|_| draw(37)).collect();
        let v: [&[[f64; L]]; P] = std::array::from_fn(|p| &v[p][..]);
        let (c0, c1) = (draw(37), draw(37));
        assert_eq!(
            kernel.dots(&v, &[&c0[..], &c1[..]]),
            Portable.dots(&v, &[&c0[..], &c1[..]])
        );
        assert_eq!(kernel.dots(&v, &[&c1[..]]), Portable.dots(&v, &[&c1[..]]));
        let neg_y = [[0.5, -2.0], [1.5, 3.0], [-0.25, 7.0], [1e-3, -1e3]];
        let (mut s0, mut s1, mut p0, mut p1) = (c0.clone(), c1.clone(), c0, c1);
        kernel.update(&v, &neg_y, &mut [&mut s0[..], &mut s1[..]]);
        Portable.update(&v, &neg_y, &mut [&mut p0[..], &mut p1[..]]);
        assert_eq!((s0, s1), (p0, p1));
        // Whole and part rounds of the interleaved sums.
        for len in [37, 36, 3] {
            assert_eq!(
                kernel.dot(&v[0][..len], &v[1][..len]),
                Portable.dot(&v[0][..len], &v[1][..len])
            );
        }
    }

    #[cfg(all(
        target_arch = "x86_64",
        target_feature = "avx2",
        target_feature = "fma"
    ))]
    #[test]
    fn avx2_loops_give_the_bits_of_the_plain_loops() {
        check_bits(avx2::Avx2);
    }

    // The plain loops fuse only where the build has FMA (a build without it rounds twice).
    #[cfg(all(target_arch = "x86_64", target_feature = "fma"))]
    #[test]
    fn avx512_loops_give_the_bits_of_the_plain_loops() {
        let Some(kernel) = avx512::Avx512::new() else {
            eprintln!("skipped: this CPU has no AVX-512F");
            return;
        };
        // SAFETY: the CPU has the features the function is compiled for.
        unsafe { check_avx512(kernel) };
    }

    #[cfg(all(target_arch = "x86_64", target_feature = "fma"))]
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn check_avx512(kernel: avx512::Avx512) {
        check_bits(kernel);
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx512_transpose_equals_the_plain_one() {
        let Some(kernel) = avx512::Avx512::new() else {
            eprintln!("skipped: this CPU has no AVX-512F");
            return;
        };
        // Whole tiles and part ones in both directions; columns `ld` apart with padding.
        for (m, n) in [(37usize, 54), (16, 13), (5, 8), (3, 3)] {
            let rows: Vec<f64> = (0..m * n).map(|x| x as f64).collect();
            let ld = m.next_multiple_of(8) + 8;
            let (mut wide, mut plain) = (vec![-1.0; n * ld], vec![-1.0; n * ld]);
            // SAFETY: the kernel exists only where the CPU has AVX-512F.
            unsafe { avx512::transpose(kernel, &rows, n, n, ld, &mut wide) };
            transpose(&rows, n, n, ld, &mut plain);
            assert_eq!(wide, plain, "{m} x {n}");
            for i in 0..m {
                for j in 0..n {
                    assert_eq!(plain[j * ld + i], rows[i * n + j]);
                }
            }
        }
    }

    /// The build's transpose against the plain one, whole tiles and part ones both ways.
    #[test]
    fn baseline_transpose_equals_the_plain_one() {
        for (m, n) in [(37usize, 54), (16, 13), (5, 8), (3, 3), (9, 4)] {
            let rows: Vec<f64> = (0..m * n).map(|x| x as f64).collect();
            let ld = m.next_multiple_of(8) + 8;
            let (mut fast, mut plain) = (vec![-1.0; n * ld], vec![-1.0; n * ld]);
            baseline_transpose(&rows, n, n, ld, &mut fast);
            transpose(&rows, n, n, ld, &mut plain);
            assert_eq!(fast, plain, "{m} x {n}");
        }
    }

    #[test]
    fn lane_sums_pair_halves() {
        assert_eq!(lane_sum([1.0, 2.0, 4.0, 8.0]), (1.0 + 4.0) + (2.0 + 8.0));
        let a = [1e16, 1.0, -1e16, 1.0, 3.0, 1.0, 5.0, 1.0];
        assert_eq!(
            lane_sum(a),
            ((1e16 + 3.0) + (-1e16 + 5.0)) + ((1.0 + 1.0) + (1.0 + 1.0))
        );
    }
}
