//! Rigid alignment of two point sets (Kabsch's method): the rotation and translation that best
//! map one set onto the other in the least-squares sense, and what is left after it.

use nalgebra::{Matrix3, Vector3};

use crate::model::kinematics::Pose;

/// The rigid motion `t_from_p` minimising `sum |t_from_p * p_i - t_i|^2` (Kabsch, with the
/// reflection case folded out). `None` for fewer than one pair or sets of different lengths.
pub fn rigid_fit(p: &[Vector3<f64>], t: &[Vector3<f64>]) -> Option<Pose> {
    if p.is_empty() || p.len() != t.len() {
        return None;
    }
    let n = p.len() as f64;
    let pc = p.iter().fold(Vector3::zeros(), |a, v| a + v) / n;
    let tc = t.iter().fold(Vector3::zeros(), |a, v| a + v) / n;
    let h = p.iter().zip(t).fold(Matrix3::zeros(), |h, (a, b)| {
        h + (a - pc) * (b - tc).transpose()
    });
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let d = (v_t.transpose() * u.transpose()).determinant().signum();
    let rotation =
        v_t.transpose() * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    Some(Pose {
        rotation,
        translation_mm: tc - rotation * pc,
    })
}

/// RMS distance (mm) between `p` and `t` after the best rigid motion of `p` onto `t`; 0 for
/// empty or mismatched sets.
pub fn aligned_rms_mm(p: &[Vector3<f64>], t: &[Vector3<f64>]) -> f64 {
    let Some(fit) = rigid_fit(p, t) else {
        return 0.0;
    };
    let sum: f64 = p
        .iter()
        .zip(t)
        .map(|(a, b)| (fit.transform_point(a) - b).norm_squared())
        .sum();
    (sum / p.len() as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::rotation_zyx_deg;

    #[test]
    fn recovers_a_known_motion_exactly() {
        let r = rotation_zyx_deg(124.0, -30.0, 10.0);
        let shift = Vector3::new(5000.0, -20.0, 300.0);
        let p: Vec<Vector3<f64>> = (0..20)
            .map(|k| {
                let k = k as f64;
                Vector3::new(k.sin() * 400.0, (2.0 * k).cos() * 300.0, k * 17.0)
            })
            .collect();
        let t: Vec<Vector3<f64>> = p.iter().map(|v| r * v + shift).collect();
        let fit = rigid_fit(&p, &t).unwrap();
        assert!((fit.rotation - r).norm() < 1e-12);
        assert!((fit.translation_mm - shift).norm() < 1e-9);
        assert!(aligned_rms_mm(&p, &t) < 1e-9);
        // A mirror image cannot be reached by a rotation: something is left.
        let mirrored: Vec<Vector3<f64>> = t.iter().map(|v| Vector3::new(-v.x, v.y, v.z)).collect();
        assert!(aligned_rms_mm(&p, &mirrored) > 1.0);
    }
}
