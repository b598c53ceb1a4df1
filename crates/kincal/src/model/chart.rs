//! The coordinates the identification works in: a local chart of each link that no nominal
//! geometry can make singular.
//!
//! A model stores a link as `Trans(x, y, z) Rz(alpha) Ry(beta) Rx(gamma)` (the paper's and the
//! URDF's form), but ZYX Euler angles lose a direction at `beta = +-90 deg`, where alpha and gamma
//! turn about the same axis, and real URDFs sit exactly there (a UR's shoulder is `rpy 0 pi/2 0`).
//! So the solver, the identifiability analysis and the covariance never differentiate with respect
//! to the Euler angles. They use, for each link, the small rotation
//!
//! `link = Trans(x + dx, y + dy, z + dz) Rz(alpha) Exp(rx, ry, rz) Ry(beta) Rx(gamma)`
//!
//! about three orthonormal axes at the link's distal origin: `rz` about the proximal z (the
//! previous joint's axis, the axis alpha turns about), `ry` about the proximal y turned by alpha
//! (the axis beta turns about) and `rx` about the proximal x turned by alpha (the axis gamma turns
//! about when beta is 0). The translation keeps the model's `x, y, z`, which are already linear.
//! After each accepted step the chart is re-centred on the new link (Ceres' manifolds and
//! Pinocchio's `integrate` work the same way), so the coordinates are always small and their
//! derivatives are three orthonormal rotations whatever the link's angles are.
//!
//! The chart was chosen over re-expressing links away from the lock because that needs a joint to
//! fold the turn into (the tool link `L(n+1)` has none), and it would not protect an estimate that
//! wanders towards the lock during the solve. Chart coordinates keep the Euler angles' slots in
//! the flat layout (`rz` in alpha's, `ry` in beta's, `rx` in gamma's): at `beta = 0` (every link of
//! the PUMA 560) their derivatives are exactly the Euler angles', so the analysis, the held-fixed
//! choice and paper.md's Table II are unchanged there. Model files and reports keep the angles.
//!
//! Unknown names: `L3.rz`, `L3.ry`, `L3.rx` (deg). `L3.alpha`, `L3.beta`, `L3.gamma` are accepted
//! for them wherever a name is read (exact for alpha and beta, and for gamma at `beta = 0`).

use nalgebra::{Matrix3, Vector3};

use crate::model::kinematics::{DEG, rot_z, zyx_deg_from_rotation};
use crate::model::{JOINT_PARAMS, LINK_PARAMS, LinkParam, Model, ParamKind};

/// Names of the chart's rotation coordinates in the slots of alpha, beta and gamma.
const ROTATION_NAMES: [&str; 3] = ["rz", "ry", "rx"];

/// The chart's rotation axes in the link's proximal frame, in the slots of alpha, beta, gamma:
/// `z`, `Rz(alpha) y`, `Rz(alpha) x` (defined beside the kernels that differentiate along them).
pub use crate::model::kinematics::chart_rotation_axes as rotation_axes;

/// Rotation matrix of a rotation vector (radians), Rodrigues' formula.
pub fn exp_rotation(v: &Vector3<f64>) -> Matrix3<f64> {
    nalgebra::Rotation3::new(*v).into_inner()
}

/// The link parameters (x, y, z mm, alpha, beta, gamma deg) after a chart step `step`
/// (dx, dy, dz mm, then rz, ry, rx deg in the slots of alpha, beta, gamma). A step that does not
/// turn the link leaves its angles untouched, bit for bit.
pub fn step_link(link: &[f64; 6], step: &[f64; 6]) -> [f64; 6] {
    let mut out = *link;
    for k in 0..3 {
        out[k] += step[k];
    }
    if step[3..].iter().all(|&v| v == 0.0) {
        return out;
    }
    let axes = rotation_axes(link[3]);
    let phi = (axes[0] * step[3] + axes[1] * step[4] + axes[2] * step[5]) * DEG;
    // Rz(a) Exp(R^T phi) Ry Rx = Exp(phi) Rz(a) Ry Rx with phi in the proximal frame.
    let r =
        exp_rotation(&phi) * crate::model::kinematics::rotation_zyx_deg(link[3], link[4], link[5]);
    let (alpha, beta, gamma) = zyx_near(&r, link[3]);
    out[3] = alpha;
    out[4] = beta;
    out[5] = gamma;
    out
}

/// ZYX angles of `r` that, at exact gimbal lock (where only alpha - gamma or alpha + gamma is
/// determined), keep alpha at `alpha_hint_deg`, so that a link written at the lock keeps its
/// alpha through a solve. Away from the lock the angles are unique and the hint is unused.
pub fn zyx_near(r: &Matrix3<f64>, alpha_hint_deg: f64) -> (f64, f64, f64) {
    let horizontal = r[(0, 0)].hypot(r[(1, 0)]);
    // A few ulps from the lock the split of alpha and gamma is noise: keep the hint.
    if horizontal > 4.0 * f64::EPSILON {
        return zyx_deg_from_rotation(r);
    }
    // Rz(-hint) r = Ry(+-90) Rx(gamma), whose second row is (0, cos gamma, -sin gamma).
    let n = rot_z(-alpha_hint_deg * DEG) * r;
    let beta = (-n[(2, 0)]).atan2(n[(0, 0)].hypot(n[(1, 0)]));
    let gamma = (-n[(1, 2)]).atan2(n[(1, 1)]);
    (alpha_hint_deg, beta / DEG, gamma / DEG)
}

/// Applies a step in chart coordinates to the flat unknowns `params` (model parameters, then
/// any extra unknowns such as bar offsets, which add). `step` has one entry per unknown.
pub fn retract(model: &Model, params: &mut [f64], step: &[f64]) {
    assert_eq!(params.len(), step.len(), "step length");
    let stride = LINK_PARAMS + JOINT_PARAMS;
    let np = model.n_params();
    for l in 0..model.n_links() {
        let s = stride * l;
        let link: [f64; 6] = params[s..s + 6].try_into().expect("six link parameters");
        let d: [f64; 6] = step[s..s + 6].try_into().expect("six link steps");
        params[s..s + 6].copy_from_slice(&step_link(&link, &d));
        if l < model.n_joints() {
            for k in 6..8 {
                params[s + k] += step[s + k];
            }
        }
    }
    for (p, d) in params[np..].iter_mut().zip(&step[np..]) {
        *p += d;
    }
}

/// How far `end` is from `start` along unknown `i` (flat model parameters): the difference of
/// the values, or for a link rotation the component (deg) of the link's turn from `start` to
/// `end`, `log(R_end R_start^T)`, along the chart axis of `i` at `start`. Also the whole turn
/// (deg) of that link, zero for other unknowns.
pub fn coordinate_change(model: &Model, start: &[f64], end: &[f64], i: usize) -> (f64, f64) {
    let ParamKind::Link { link, which } = model.kind(i) else {
        return (end[i] - start[i], 0.0);
    };
    let k = which as usize;
    if k < 3 {
        return (end[i] - start[i], 0.0);
    }
    let s = (LINK_PARAMS + JOINT_PARAMS) * link;
    let rotation =
        |p: &[f64]| crate::model::kinematics::rotation_zyx_deg(p[s + 3], p[s + 4], p[s + 5]);
    let turn =
        crate::model::kinematics::rotation_vector(&(rotation(end) * rotation(start).transpose()))
            / DEG;
    (rotation_axes(start[s + 3])[k - 3].dot(&turn), turn.norm())
}

/// Whether flat parameter `i` is a link rotation (its chart coordinate is not the model's value).
pub fn is_rotation(model: &Model, i: usize) -> bool {
    matches!(model.kind(i), ParamKind::Link { which, .. } if (which as usize) >= 3)
}

/// The unknown's name for flat parameter `i`: `L3.rz`, `L3.ry`, `L3.rx` for link rotations, the
/// model's name (`L3.x`, `J2.offset`) for the rest.
pub fn unknown_name(model: &Model, i: usize) -> String {
    match model.kind(i) {
        ParamKind::Link { link, which } if (which as usize) >= 3 => {
            format!("L{}.{}", link + 1, ROTATION_NAMES[which as usize - 3])
        }
        _ => model.param_name(i),
    }
}

/// Flat index of the unknown named `name`: a chart name (`L3.rz`) or any model name (`L3.alpha`
/// is the same unknown as `L3.rz`, `L3.beta` as `L3.ry`, `L3.gamma` as `L3.rx`).
pub fn find_unknown(model: &Model, name: &str) -> Option<usize> {
    if let Ok(i) = model.find_param(name) {
        return Some(i);
    }
    let (head, field) = name.split_once('.')?;
    let k = ROTATION_NAMES.iter().position(|&r| r == field)?;
    let euler = LinkParam::ALL[3 + k].name();
    model.find_param(&format!("{head}.{euler}")).ok()
}

/// The unknown's own name for `name`: `L3.alpha`, `L3.beta`, `L3.gamma` become `L3.rz`,
/// `L3.ry`, `L3.rx`; every other name is returned as it is.
pub fn canonical_name(name: &str) -> String {
    if let Some((head, field)) = name.split_once('.')
        && head.starts_with('L')
        && let Some(k) = ["alpha", "beta", "gamma"].iter().position(|&e| e == field)
    {
        return format!("{head}.{}", ROTATION_NAMES[k]);
    }
    name.to_string()
}

/// What a link rotation unknown turns about, in words: "rotation of L3 about J2's axis".
pub fn describe(model: &Model, i: usize) -> Option<String> {
    let ParamKind::Link { link, which } = model.kind(i) else {
        return None;
    };
    let name = format!("L{}", link + 1);
    let before = if link == 0 {
        "the world z axis".to_string()
    } else {
        format!("J{}'s axis", link)
    };
    Some(match which {
        LinkParam::Alpha => format!("rotation of {name} about {before}"),
        LinkParam::Beta => format!("rotation of {name} about the axis beta turns about"),
        LinkParam::Gamma => format!("rotation of {name} about the axis across those two"),
        LinkParam::Z => format!("shift of {name} along {before}"),
        _ => return None,
    })
}

/// Maps a chart covariance block of one link's rotation (3 x 3, slots rz, ry, rx, deg^2) to the
/// Euler angles' (alpha, beta, gamma): `d gamma = rx / cos beta`, `d beta = ry`,
/// `d alpha = rz + rx tan beta`. Infinite at the lock, where the angles are not determined.
pub fn euler_covariance(beta_deg: f64, chart: &Matrix3<f64>) -> Matrix3<f64> {
    let (s, c) = crate::model::kinematics::sin_cos_deg(beta_deg);
    if c == 0.0 {
        return Matrix3::from_element(f64::INFINITY);
    }
    let e = Matrix3::new(1.0, 0.0, s / c, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0 / c);
    e * chart * e.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::rotation_zyx_deg;
    use crate::samples::puma560;

    #[test]
    fn steps_turn_about_the_named_axes() {
        for link in [
            [1.0, 2.0, 3.0, 30.0, 20.0, -40.0],
            [0.0, 0.0, 0.0, 0.0, 90.0, -90.0],
            [0.0, 0.0, 0.0, 12.0, -89.988, 5.0],
        ] {
            let r0 = rotation_zyx_deg(link[3], link[4], link[5]);
            let axes = rotation_axes(link[3]);
            for k in 0..3 {
                let mut step = [0.0; 6];
                step[3 + k] = 1e-3;
                let p = step_link(&link, &step);
                let r = rotation_zyx_deg(p[3], p[4], p[5]);
                let want = exp_rotation(&(axes[k] * 1e-3 * DEG)) * r0;
                assert!(
                    (r - want).norm() < 1e-12,
                    "{link:?} {k}: {}",
                    (r - want).norm()
                );
            }
        }
    }

    #[test]
    fn euler_steps_match_the_chart_away_from_the_lock() {
        let link = [0.0, 0.0, 0.0, 25.0, 35.0, -60.0];
        let h = 1e-6;
        let chart = Matrix3::identity() * (h * h);
        let euler = euler_covariance(link[4], &chart);
        // d gamma = rx / cos beta: a chart step of h in rx moves gamma by h / cos(35).
        let mut step = [0.0; 6];
        step[5] = h;
        let p = step_link(&link, &step);
        let dg = p[5] - link[5];
        assert!((dg / h - 1.0 / (35.0 * DEG).cos()).abs() < 1e-5, "{dg}");
        assert!((euler[(2, 2)].sqrt() / h - 1.0 / (35.0 * DEG).cos()).abs() < 1e-9);
    }

    #[test]
    fn names_and_aliases() {
        let m = puma560();
        assert_eq!(unknown_name(&m, 3), "L1.rz");
        assert_eq!(unknown_name(&m, 5), "L1.rx");
        assert_eq!(find_unknown(&m, "L2.ry"), m.find_param("L2.beta").ok());
        assert_eq!(find_unknown(&m, "L2.gamma"), m.find_param("L2.gamma").ok());
        assert_eq!(find_unknown(&m, "L9.rz"), None);
        assert_eq!(
            describe(&m, m.find_param("L3.alpha").unwrap()).unwrap(),
            "rotation of L3 about J2's axis"
        );
    }

    #[test]
    fn a_link_at_the_lock_keeps_its_alpha() {
        let link = [0.0, 0.0, 0.0, 0.0, 90.0, -90.0];
        let mut step = [0.0; 6];
        step[3] = 0.5; // about z only: stays at the lock.
        let p = step_link(&link, &step);
        let r = rotation_zyx_deg(p[3], p[4], p[5]);
        let want = exp_rotation(&(Vector3::z() * 0.5 * DEG)) * rotation_zyx_deg(0.0, 90.0, -90.0);
        assert!((r - want).norm() < 1e-12);
    }
}
