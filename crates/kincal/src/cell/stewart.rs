//! From ball-bar accuracy to Cartesian accuracy: the Stewart-platform view of the fixtures
//! (paper.md, "Results and Discussion").
//!
//! Imagine the chuck triangle as a Stewart platform's base and the sphere plate as its top, joined
//! by six ball-bars (each sphere to its two nearest chucks), the plate parallel to and centred over
//! the base, every leg of the same length. The platform's 6 x 6 Jacobian maps small pose changes to
//! leg length changes; with independent leg errors of RMS `s`, the plate position error has
//! covariance `s^2 (J^T J)^-1` (position block), and its RMS is `factor * s`.

use nalgebra::{Matrix3, SMatrix, Vector3};
use serde::Serialize;

use crate::model::kinematics::rot_z;

/// The nominal platform configuration and the error factors it gives.
#[derive(Clone, Debug, Serialize)]
pub struct StewartAnalysis {
    /// Leg length (mm) of the nominal configuration.
    pub leg_length_mm: f64,
    /// Height (mm) of the plate's sphere centres above the chuck plane.
    pub height_mm: f64,
    /// Plate rotation (deg) about the vertical relative to the fixture frame.
    pub plate_rotation_deg: f64,
    /// The six legs as (chuck, sphere), 0-based.
    pub legs: Vec<(usize, usize)>,
    /// RMS 3-D position error of the plate centre per unit RMS leg error (the paper's "about 4").
    pub position_factor: f64,
    /// Standard deviation of x, y, z of the plate centre per unit leg error.
    pub position_factor_xyz: [f64; 3],
    /// RMS orientation error (deg) per mm of RMS leg error.
    pub orientation_deg_per_mm: f64,
}

/// Why the analysis cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StewartError {
    #[error("the Stewart-platform analysis needs exactly 3 chucks and 3 spheres (got {0} and {1})")]
    Count(usize, usize),
    #[error(
        "the legs cannot reach: leg length {leg_mm} mm is shorter than the horizontal offset {offset_mm} mm"
    )]
    TooShort { leg_mm: f64, offset_mm: f64 },
    #[error("the platform Jacobian is singular (collinear chucks or spheres?)")]
    Singular,
}

/// Analyses the platform made of `chucks_mm` (world, in the table plane) and `spheres_mm`
/// (end-point frame; only their layout matters) with legs of `leg_length_mm`.
pub fn analyze(
    chucks_mm: &[Vector3<f64>],
    spheres_mm: &[Vector3<f64>],
    leg_length_mm: f64,
) -> Result<StewartAnalysis, StewartError> {
    if chucks_mm.len() != 3 || spheres_mm.len() != 3 {
        return Err(StewartError::Count(chucks_mm.len(), spheres_mm.len()));
    }
    let centroid = |p: &[Vector3<f64>]| (p[0] + p[1] + p[2]) / 3.0;
    let base_c = centroid(chucks_mm);
    let plate_c = centroid(spheres_mm);
    let base: Vec<Vector3<f64>> = chucks_mm.iter().map(|c| c - base_c).collect();
    // The plate lies flat: drop its points' height relative to its own plane.
    let plate_local: Vec<Vector3<f64>> = spheres_mm
        .iter()
        .map(|s| {
            let d = s - plate_c;
            Vector3::new(d.x, d.y, 0.0)
        })
        .collect();

    // Choose the plate rotation (0.1 deg grid) that makes the six leg footprints most equal:
    // for equilateral triangles this is the symmetric octahedral layout.
    let legs_for = |rot: &Matrix3<f64>| -> (Vec<(usize, usize)>, Vec<f64>) {
        let mut legs = Vec::with_capacity(6);
        let mut offsets = Vec::with_capacity(6);
        for (j, p) in plate_local.iter().enumerate() {
            let p = rot * p;
            let mut d: Vec<(f64, usize)> = base
                .iter()
                .enumerate()
                .map(|(i, b)| ((p - b).xy().norm(), i))
                .collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0));
            for &(dist, i) in &d[..2] {
                legs.push((i, j));
                offsets.push(dist);
            }
        }
        (legs, offsets)
    };
    let spread = |o: &[f64]| {
        let (lo, hi) = o
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        hi - lo
    };
    let (mut best_deg, mut best_spread) = (0.0, f64::INFINITY);
    for k in 0..3600 {
        let deg = k as f64 * 0.1;
        let (legs, offsets) = legs_for(&rot_z(deg.to_radians()));
        // Every chuck must carry two legs for the platform to be a proper 3-3 platform.
        let mut per_chuck = [0; 3];
        legs.iter().for_each(|&(i, _)| per_chuck[i] += 1);
        if per_chuck != [2, 2, 2] {
            continue;
        }
        let s = spread(&offsets);
        if s < best_spread - 1e-12 {
            best_spread = s;
            best_deg = deg;
        }
    }
    let rot = rot_z(f64::to_radians(best_deg));
    let (legs, offsets) = legs_for(&rot);
    let offset = offsets.iter().sum::<f64>() / 6.0;
    if leg_length_mm <= offset {
        return Err(StewartError::TooShort {
            leg_mm: leg_length_mm,
            offset_mm: offset,
        });
    }
    let height = (leg_length_mm * leg_length_mm - offset * offset).sqrt();

    // Rows: d(leg)/d(plate translation, plate rotation vector) = [u, r x u].
    let mut jac = SMatrix::<f64, 6, 6>::zeros();
    for (row, &(i, j)) in legs.iter().enumerate() {
        let r = rot * plate_local[j];
        let top = r + Vector3::new(0.0, 0.0, height);
        let u = (top - base[i]).normalize();
        let m = r.cross(&u);
        for k in 0..3 {
            jac[(row, k)] = u[k];
            jac[(row, 3 + k)] = m[k];
        }
    }
    let cov = (jac.transpose() * jac)
        .try_inverse()
        .ok_or(StewartError::Singular)?;
    let xyz = [cov[(0, 0)].sqrt(), cov[(1, 1)].sqrt(), cov[(2, 2)].sqrt()];
    let ori = (cov[(3, 3)] + cov[(4, 4)] + cov[(5, 5)]).sqrt();
    Ok(StewartAnalysis {
        leg_length_mm,
        height_mm: height,
        plate_rotation_deg: best_deg,
        legs,
        position_factor: (cov[(0, 0)] + cov[(1, 1)] + cov[(2, 2)]).sqrt(),
        position_factor_xyz: xyz,
        orientation_deg_per_mm: ori.to_degrees(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::paper_fixture;

    #[test]
    fn paper_fixture_gives_about_four() {
        // paper.md: "roughly four times the ball-bar error, or 0.34 mm" for 0.084 mm legs.
        let f = paper_fixture();
        let a = analyze(&f.chucks_mm, &f.spheres_mm, 460.0).unwrap();
        assert!(
            a.position_factor > 3.0 && a.position_factor < 5.0,
            "{}",
            a.position_factor
        );
        // Every leg has the nominal length.
        assert_eq!(a.legs.len(), 6);
        // The vertical is far better determined than the horizontal (tall, narrow platform).
        assert!(a.position_factor_xyz[2] < a.position_factor_xyz[0]);
    }

    #[test]
    fn factor_matches_a_monte_carlo_of_leg_errors() {
        // Independent check: perturb leg lengths, solve the linearised platform, measure RMS.
        use crate::random::standard_normal as normal;
        use rand::SeedableRng;
        use rand_chacha::ChaCha8Rng;
        let f = paper_fixture();
        let a = analyze(&f.chucks_mm, &f.spheres_mm, 460.0).unwrap();
        // Rebuild the Jacobian from the reported layout by finite differences of leg lengths.
        let base_c = (f.chucks_mm[0] + f.chucks_mm[1] + f.chucks_mm[2]) / 3.0;
        let plate_c = (f.spheres_mm[0] + f.spheres_mm[1] + f.spheres_mm[2]) / 3.0;
        let rot = rot_z(a.plate_rotation_deg.to_radians());
        let lengths = |dp: Vector3<f64>, dr: Vector3<f64>| -> Vec<f64> {
            let r = nalgebra::Rotation3::from_scaled_axis(dr);
            a.legs
                .iter()
                .map(|&(i, j)| {
                    let mut local = f.spheres_mm[j] - plate_c;
                    local.z = 0.0;
                    let top = r * (rot * local) + Vector3::new(0.0, 0.0, a.height_mm) + dp;
                    (top - (f.chucks_mm[i] - base_c)).norm()
                })
                .collect()
        };
        let l0 = lengths(Vector3::zeros(), Vector3::zeros());
        assert!(l0.iter().all(|l| (l - 460.0).abs() < 1e-6), "{l0:?}");
        let h = 1e-6;
        let mut jac = SMatrix::<f64, 6, 6>::zeros();
        for k in 0..6 {
            let mut dp = Vector3::zeros();
            let mut dr = Vector3::zeros();
            if k < 3 {
                dp[k] = h
            } else {
                dr[k - 3] = h
            }
            let l = lengths(dp, dr);
            for row in 0..6 {
                jac[(row, k)] = (l[row] - l0[row]) / h;
            }
        }
        let inv = jac.try_inverse().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let trials = 20000;
        let mut sum = 0.0;
        for _ in 0..trials {
            let e = nalgebra::SVector::<f64, 6>::from_fn(|_, _| normal(&mut rng));
            let x = inv * e;
            sum += x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
        }
        let rms = (sum / trials as f64).sqrt();
        assert!(
            (rms / a.position_factor - 1.0).abs() < 0.03,
            "Monte Carlo {rms} vs analysis {}",
            a.position_factor
        );
    }
}
