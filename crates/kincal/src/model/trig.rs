//! Sine and cosine of angles in degrees, exact at quarter turns, and a fused multiply-add:
//! the forward kinematics' scalar kernels.

/// Degrees to radians.
pub const DEG: f64 = std::f64::consts::PI / 180.0;

/// `(sin, cos)` of an angle in degrees, to within about an ulp of the exact values.
///
/// Faster than `(x * DEG).sin_cos()` (the forward kinematics' hot spot) and more exact: the
/// argument is reduced to [-45, 45] deg by an exact subtraction of a multiple of 90 deg before
/// the conversion to radians, so `sin_cos_deg(90.0) == (1.0, 0.0)`. The kernels are fdlibm's
/// (musl's branch-free form), valid on [-pi/4, pi/4]. Non-finite input gives NaN.
#[inline]
pub fn sin_cos_deg(x_deg: f64) -> (f64, f64) {
    let k = quarter_turns(x_deg);
    let (sin, cos) = sin_cos_kernels(reduced_rad(x_deg, k));
    to_quadrant(k, sin, cos)
}

/// The arithmetic of the sine and cosine kernels: one value, or several lanes at once.
pub(crate) trait KernelArith:
    Copy + std::ops::Add<Output = Self> + std::ops::Sub<Output = Self> + std::ops::Mul<Output = Self>
{
    fn splat(v: f64) -> Self;
    /// `a * b + c`, fused as [`fma`] is.
    fn fma(a: Self, b: Self, c: Self) -> Self;
}

impl KernelArith for f64 {
    #[inline(always)]
    fn splat(v: f64) -> f64 {
        v
    }
    #[inline(always)]
    fn fma(a: f64, b: f64, c: f64) -> f64 {
        fma(a, b, c)
    }
}

/// The nearest whole number of quarter turns in `x_deg`.
#[inline(always)]
pub(crate) fn quarter_turns(x_deg: f64) -> f64 {
    (x_deg * (1.0 / 90.0)).round_ties_even()
}

/// `x_deg - 90 k` in radians. Exact before the conversion: both terms are multiples of ulp(x)
/// and the difference is smaller than |x|.
#[inline(always)]
pub(crate) fn reduced_rad<T: KernelArith>(x_deg: T, k: T) -> T {
    (x_deg - T::splat(90.0) * k) * T::splat(DEG)
}

/// fdlibm's sine and cosine kernels on [-pi/4, pi/4] (radians).
#[inline(always)]
pub(crate) fn sin_cos_kernels<T: KernelArith>(x: T) -> (T, T) {
    let c = T::splat;
    let fma = T::fma;
    const S1: f64 = -1.666_666_666_666_663_2e-1;
    const S2: f64 = 8.333_333_333_322_49e-3;
    const S3: f64 = -1.984_126_982_985_795e-4;
    const S4: f64 = 2.755_731_370_707_006_8e-6;
    const S5: f64 = -2.505_076_025_340_686_3e-8;
    const S6: f64 = 1.589_690_995_211_55e-10;
    const C1: f64 = 4.166_666_666_666_66e-2;
    const C2: f64 = -1.388_888_888_887_411e-3;
    const C3: f64 = 2.480_158_728_947_673e-5;
    const C4: f64 = -2.755_731_435_139_066_3e-7;
    const C5: f64 = 2.087_572_321_298_175e-9;
    const C6: f64 = -1.135_964_755_778_819_5e-11;
    let z = x * x;
    let w = z * z;
    let r = fma(z, fma(z, c(S4), c(S3)), c(S2)) + z * w * fma(z, c(S6), c(S5));
    let sin = fma(z * x, fma(z, r, c(S1)), x);
    let r = z * fma(z, fma(z, c(C3), c(C2)), c(C1)) + w * w * fma(z, fma(z, c(C6), c(C5)), c(C4));
    let hz = c(0.5) * z;
    let one_minus_hz = c(1.0) - hz;
    let cos = one_minus_hz + (((c(1.0) - one_minus_hz) - hz) + z * r);
    (sin, cos)
}

/// `(sin, cos)` of `x + k` quarter turns from those of `x`.
///
/// Without branches (random angles would mispredict a jump table): odd quarter turns swap sin
/// and cos; sin is negative in quadrants 2 and 3, cos in 1 and 2. A NaN k casts to 0 and the NaN
/// passes through the polynomials.
#[inline(always)]
pub(crate) fn to_quadrant(k: f64, sin: f64, cos: f64) -> (f64, f64) {
    let quadrant = k as i64 as u64;
    let odd = quadrant & 1 == 1;
    let (s, c) = (if odd { cos } else { sin }, if odd { sin } else { cos });
    let sin_sign = ((quadrant >> 1) & 1) << 63;
    let cos_sign = ((quadrant.wrapping_add(1) >> 1) & 1) << 63;
    (
        f64::from_bits(s.to_bits() ^ sin_sign),
        f64::from_bits(c.to_bits() ^ cos_sign),
    )
}

/// `a * b + c`, fused when the target has FMA (a software `mul_add` would be slow).
#[inline(always)]
pub(crate) fn fma(a: f64, b: f64, c: f64) -> f64 {
    if cfg!(target_feature = "fma") {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn sin_cos_deg_matches_libm() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..100_000 {
            let x: f64 = rng.random_range(-1000.0..1000.0);
            let (s, c) = sin_cos_deg(x);
            // Reference on an argument reduced to [-180, 180] deg, where libm's own error and
            // that of the conversion to radians stay below 4e-16.
            let (rs, rc) = ((x - 360.0 * (x / 360.0).round()) * DEG).sin_cos();
            assert!(
                (s - rs).abs() < 1e-15 && (c - rc).abs() < 1e-15,
                "{x}: {s} {c}"
            );
        }
        for k in -8i32..=8 {
            // Exact at whole quarter turns (libm in radians is not).
            let (s, c) = sin_cos_deg(90.0 * f64::from(k));
            let want = [(0.0, 1.0), (1.0, 0.0), (0.0, -1.0), (-1.0, 0.0)][k.rem_euclid(4) as usize];
            assert!(s == want.0 && c == want.1, "{k}: {s} {c}");
        }
        let tiny = 1e-9;
        assert!((sin_cos_deg(tiny).0 / (tiny * DEG) - 1.0).abs() < 1e-15);
        assert!((sin_cos_deg(30.0).0 - 0.5).abs() < 1e-16);
        assert!(sin_cos_deg(f64::NAN).0.is_nan() && sin_cos_deg(f64::INFINITY).1.is_nan());
    }
}
