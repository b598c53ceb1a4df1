//! Seeded randomness helpers. Every random choice in kincal takes a seed and uses ChaCha8.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The generator kincal uses everywhere: ChaCha8 from a 64-bit seed.
pub fn rng_from_seed(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A standard normal draw (Box-Muller; one uniform pair per draw keeps streams simple to
/// reproduce).
pub fn standard_normal(rng: &mut impl RngExt) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
