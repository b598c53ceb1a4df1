//! A closed-form start for an unknown sensor frame.
//!
//! A laser tracker or a camera reports positions and poses in its own frame, which can stand
//! anywhere and turned any way about the robot; from design values LM then starts metres and
//! half a turn away, outside the region where its linear model holds. Before LM, the rigid motion
//! that best maps the nominal model's predicted points onto the measured ones is found in closed
//! form ([`crate::model::align::rigid_fit`], Kabsch) and composed in front of the first
//! link `L1` (the world-from-base placement). Pose readings give three points each (the end-point
//! origin and two points 100 mm along its x and y axes), so that orientations count too.

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use crate::measure::measurement::Observation;
use crate::measure::problem::Problem;
use crate::model::LINK_PARAMS;
use crate::model::align::rigid_fit;
use crate::model::kinematics::{DEG, Pose, Workspace, forward_kinematics, rotation_vector};

/// Lever (mm) of the points a pose reading adds along its end-point x and y axes.
const POSE_LEVER_MM: f64 = 100.0;

/// The closed-form placement of the sensor frame, as applied to the start of a solve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SensorPlacement {
    /// Points used (one per position reading, three per pose reading).
    pub n_points: usize,
    /// Angle (deg) and length (mm, of the translation) of the correction composed in front of L1.
    pub rotation_deg: f64,
    pub shift_mm: f64,
    /// RMS distance (mm) of the predicted points from the measured ones, before and after.
    pub rms_before_mm: f64,
    pub rms_after_mm: f64,
    /// L1 (x, y, z mm, alpha, beta, gamma deg) after the correction.
    pub l1_after: [f64; 6],
}

impl SensorPlacement {
    /// One line for reports.
    pub fn describe(&self) -> String {
        format!(
            "placed in closed form (Kabsch) from {} points: L1 turned {:.3} deg and shifted {:.1} \
             mm; point RMS {:.3} -> {:.3} mm",
            self.n_points, self.rotation_deg, self.shift_mm, self.rms_before_mm, self.rms_after_mm
        )
    }
}

/// Predicted and measured world points of `problem`'s position and pose readings at `params`.
fn point_pairs(problem: &Problem, params: &[f64]) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    let chain = problem.chain(params);
    let mut ws = Workspace::new(&chain);
    let (mut predicted, mut measured) = (Vec::new(), Vec::new());
    for (i, reading) in problem.data.readings().iter().enumerate() {
        match reading.observation {
            Observation::Position {
                sphere,
                position_mm,
            } => {
                let pose = forward_kinematics(&chain, &mut ws, problem.data.q(i));
                predicted.push(pose.transform_point(&problem.fixture.spheres_mm[sphere]));
                measured.push(position_mm);
            }
            Observation::Pose {
                position_mm,
                rotation_vector_deg,
            } => {
                let pose = forward_kinematics(&chain, &mut ws, problem.data.q(i));
                let r = nalgebra::Rotation3::from_scaled_axis(rotation_vector_deg * DEG);
                let m = Pose {
                    rotation: *r.matrix(),
                    translation_mm: position_mm,
                };
                for lever in [Vector3::zeros(), Vector3::x(), Vector3::y()] {
                    let l = lever * POSE_LEVER_MM;
                    predicted.push(pose.transform_point(&l));
                    measured.push(m.transform_point(&l));
                }
            }
            Observation::BallBar { .. }
            | Observation::Socket { .. }
            | Observation::Distance { .. }
            | Observation::Prior { .. } => {}
        }
    }
    (predicted, measured)
}

fn rms(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> f64 {
    (a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).norm_squared())
        .sum::<f64>()
        / a.len() as f64)
        .sqrt()
}

/// The sensor placement for a solve starting at `params`, or `None` when it does not apply: the
/// data hold ball-bar readings (their chucks fix the world frame), fewer than three points, or
/// points that do not span a plane; or it would not bring the points closer. `params` are the
/// problem's unknowns; the returned placement's `l1_after` replaces their first six.
pub fn sensor_placement(problem: &Problem, params: &[f64]) -> Option<SensorPlacement> {
    let data = problem.data;
    // Stations carry their own frames and start (solve::start).
    if problem.stations.is_some()
        || data
            .readings()
            .iter()
            .any(|r| matches!(r.observation, Observation::BallBar { .. }))
    {
        return None;
    }
    let (predicted, measured) = point_pairs(problem, params);
    if predicted.len() < 3 || !spans_a_plane(&predicted) || !spans_a_plane(&measured) {
        return None;
    }
    let correction = rigid_fit(&predicted, &measured)?;
    let rms_before_mm = rms(&predicted, &measured);
    let moved: Vec<Vector3<f64>> = predicted
        .iter()
        .map(|p| correction.transform_point(p))
        .collect();
    let rms_after_mm = rms(&moved, &measured);
    if rms_after_mm.is_nan() || rms_after_mm >= rms_before_mm {
        return None;
    }
    let l1: [f64; 6] = params[..LINK_PARAMS].try_into().expect("six L1 parameters");
    let placed = correction.compose(&Pose::from_link_params(&l1));
    let mut l1_after = placed.to_link_params();
    let (alpha, beta, gamma) = crate::model::chart::zyx_near(&placed.rotation, l1[3]);
    l1_after[3..].copy_from_slice(&[alpha, beta, gamma]);
    Some(SensorPlacement {
        n_points: predicted.len(),
        rotation_deg: rotation_vector(&correction.rotation).norm() / DEG,
        shift_mm: correction.translation_mm.norm(),
        rms_before_mm,
        rms_after_mm,
        l1_after,
    })
}

/// Whether points are far from collinear: the second largest spread is above 1e-6 of the largest.
fn spans_a_plane(points: &[Vector3<f64>]) -> bool {
    let n = points.len() as f64;
    let c = points.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        cov += (p - c) * (p - c).transpose();
    }
    let mut e: Vec<f64> = cov.symmetric_eigenvalues().iter().copied().collect();
    e.sort_by(|a, b| b.total_cmp(a));
    e[0] > 0.0 && e[1] > 1e-12 * e[0]
}
