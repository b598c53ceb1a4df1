//! Validation: residual statistics of a model on a data set in physical units, before/after
//! comparisons, and the held-out end-point position error between two models.

use nalgebra::Vector3;
use serde::Serialize;

use crate::measure::fixture::Fixture;
use crate::measure::measurement::{Dataset, Observation};
use crate::measure::problem::Problem;
use crate::model::Model;
use crate::model::kinematics::{Chain, Workspace, point_world_mm};
use crate::solve::diagnostics::{
    PointErrorStats, ResidualStats, point_error_statistics, residual_statistics,
};
use crate::solve::endpoint_prediction::DataAccuracy;
use crate::solve::uncertainty::Uncertainty;

/// Residual statistics of the same data before and after calibration.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    pub n_readings: usize,
    /// Per scalar residual (a position reading counts three).
    pub before: Vec<ResidualStats>,
    pub after: Vec<ResidualStats>,
    /// Per measured point in 3-D (a position reading counts one distance).
    pub point_before: Vec<PointErrorStats>,
    pub point_after: Vec<PointErrorStats>,
}

/// Compares unknowns `before` and `after` on `problem`'s data.
pub fn compare(problem: &Problem, before: &[f64], after: &[f64]) -> Comparison {
    Comparison {
        n_readings: problem.data.len(),
        before: residual_statistics(problem, before),
        after: residual_statistics(problem, after),
        point_before: point_error_statistics(problem, before),
        point_after: point_error_statistics(problem, after),
    }
}

/// A calibration checked on readings it was not fitted to.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HeldOut {
    pub comparison: Comparison,
    /// The fit's predicted end-point accuracy at the held-out configurations.
    pub predicted_accuracy: Option<DataAccuracy>,
}

/// Validation on held-out data: `problem` holds the held-out readings (same model and set-up as
/// the fit), `before` the start values and `after` the calibrated unknowns; `uncertainty` is the
/// fit's (its covariance is propagated to the held-out configurations).
pub fn held_out(
    problem: &Problem,
    before: &[f64],
    after: &[f64],
    uncertainty: Option<&Uncertainty>,
) -> HeldOut {
    HeldOut {
        comparison: compare(problem, before, after),
        predicted_accuracy: uncertainty.and_then(|u| DataAccuracy::of(u, problem, after).ok()),
    }
}

/// The end-point position error between two models over a list of configurations.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EndpointErrors {
    /// Distance (mm) between the two models' world positions of the point, per configuration.
    pub distances_mm: Vec<f64>,
    pub rms_mm: f64,
    pub max_mm: f64,
}

/// Why two models cannot be compared.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ValidateError {
    #[error("the models have {a} and {b} joints")]
    JointCount { a: usize, b: usize },
    #[error("configuration {index} has {got} joint readings, the models have {expected}")]
    ConfigLength {
        index: usize,
        got: usize,
        expected: usize,
    },
    #[error("no configurations given")]
    NoConfigurations,
}

/// Held-out end-point error: for each configuration `q` of `q_list` (joint readings), the
/// distance (mm) between `model_a`'s and `model_b`'s world positions of `point_in_endpoint_mm`.
pub fn endpoint_position_errors(
    model_a: &Model,
    model_b: &Model,
    point_in_endpoint_mm: &Vector3<f64>,
    q_list: &[Vec<f64>],
) -> Result<EndpointErrors, ValidateError> {
    let n = model_a.n_readings();
    if model_b.n_readings() != n {
        return Err(ValidateError::JointCount {
            a: n,
            b: model_b.n_readings(),
        });
    }
    if q_list.is_empty() {
        return Err(ValidateError::NoConfigurations);
    }
    let (ca, cb) = (Chain::new(model_a), Chain::new(model_b));
    let (mut wa, mut wb) = (Workspace::new(&ca), Workspace::new(&cb));
    let mut distances_mm = Vec::with_capacity(q_list.len());
    for (index, q) in q_list.iter().enumerate() {
        if q.len() != n {
            return Err(ValidateError::ConfigLength {
                index,
                got: q.len(),
                expected: n,
            });
        }
        let pa = point_world_mm(&ca, &mut wa, q, point_in_endpoint_mm);
        let pb = point_world_mm(&cb, &mut wb, q, point_in_endpoint_mm);
        distances_mm.push((pa - pb).norm());
    }
    Ok(EndpointErrors::of(distances_mm))
}

impl EndpointErrors {
    /// The distances (mm) with their RMS and largest value.
    fn of(distances_mm: Vec<f64>) -> Self {
        let rms_mm =
            (distances_mm.iter().map(|d| d * d).sum::<f64>() / distances_mm.len() as f64).sqrt();
        let max_mm = distances_mm.iter().fold(0.0f64, |m, &d| m.max(d));
        EndpointErrors {
            distances_mm,
            rms_mm,
            max_mm,
        }
    }
}

/// End-point position error of `model` against `truth` over several points on the end-point
/// (each sphere of a fixture, say) at every configuration of `q_list`: one distance (mm) per
/// point and configuration.
pub fn endpoint_errors_over_points(
    truth: &Model,
    model: &Model,
    points_in_endpoint_mm: &[Vector3<f64>],
    q_list: &[Vec<f64>],
) -> Result<EndpointErrors, ValidateError> {
    let mut distances_mm = Vec::with_capacity(points_in_endpoint_mm.len() * q_list.len());
    for point in points_in_endpoint_mm {
        distances_mm.extend(endpoint_position_errors(truth, model, point, q_list)?.distances_mm);
    }
    if distances_mm.is_empty() {
        return Err(ValidateError::NoConfigurations);
    }
    Ok(EndpointErrors::of(distances_mm))
}

/// A calibration against the true robot (a simulation's truth) on held-out configurations.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TruthComparison {
    pub configurations: usize,
    /// RMS distance (mm) of the point's world position, calibrated against true.
    pub position_rms_mm: f64,
    /// The same with the design model.
    pub position_rms_before_mm: f64,
    /// The same after the best rigid alignment of the calibrated positions onto the true ones.
    pub position_rms_aligned_mm: f64,
    /// RMS (mm) of the ball-bar lengths the calibrated model predicts against `held`'s.
    pub distance_rms_mm: f64,
}

/// `design` and `calibrated` against `truth` at the configurations of `held` (ball-bar readings
/// on `fixture`), at `point_in_endpoint_mm`.
pub fn compare_with_truth(
    truth: &Model,
    design: &Model,
    calibrated: &Model,
    fixture: &Fixture,
    held: &Dataset,
    point_in_endpoint_mm: &Vector3<f64>,
) -> Result<TruthComparison, ValidateError> {
    let held_q: Vec<Vec<f64>> = (0..held.len()).map(|i| held.q(i).to_vec()).collect();
    let after = endpoint_position_errors(truth, calibrated, point_in_endpoint_mm, &held_q)?;
    let points = |m: &Model| -> Vec<Vector3<f64>> {
        let chain = Chain::new(m);
        let mut ws = Workspace::new(&chain);
        held_q
            .iter()
            .map(|q| point_world_mm(&chain, &mut ws, q, point_in_endpoint_mm))
            .collect()
    };
    let aligned = crate::model::align::aligned_rms_mm(&points(calibrated), &points(truth));
    let before = endpoint_position_errors(truth, design, point_in_endpoint_mm, &held_q)?;
    Ok(TruthComparison {
        configurations: held_q.len(),
        position_rms_mm: after.rms_mm,
        position_rms_before_mm: before.rms_mm,
        position_rms_aligned_mm: aligned,
        distance_rms_mm: ballbar_length_rms_mm(calibrated, fixture, held),
    })
}

/// RMS (mm) of the ball-bar lengths `model` predicts on `fixture` against the lengths `data`
/// holds (other readings are skipped; 0 without ball-bar readings).
pub fn ballbar_length_rms_mm(model: &Model, fixture: &Fixture, data: &Dataset) -> f64 {
    let chain = Chain::new(model);
    let mut ws = Workspace::new(&chain);
    let (mut sum, mut n) = (0.0, 0usize);
    for i in 0..data.len() {
        let Observation::BallBar {
            chuck,
            sphere,
            length_mm,
            ..
        } = data.reading(i).observation
        else {
            continue;
        };
        let p = point_world_mm(&chain, &mut ws, data.q(i), &fixture.spheres_mm[sphere]);
        let e = (p - fixture.chucks_mm[chuck]).norm() - length_mm;
        sum += e * e;
        n += 1;
    }
    (sum / n.max(1) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::puma560;
    use crate::solve::diagnostics::ResidualKind;

    #[test]
    fn percentiles_and_rms_of_known_values() {
        let v: Vec<f64> = (1..=100)
            .map(|k| if k % 2 == 0 { k as f64 } else { -(k as f64) })
            .collect();
        let s = ResidualStats::from_values(ResidualKind::BallBar, v);
        assert_eq!(s.count, 100);
        assert_eq!(s.p50_abs, 50.0);
        assert_eq!(s.p90_abs, 90.0);
        assert_eq!(s.p99_abs, 99.0);
        assert_eq!(s.max_abs, 100.0);
        assert!((s.mean - 0.5).abs() < 1e-12);
        let rms = ((1..=100).map(|k| (k * k) as f64).sum::<f64>() / 100.0).sqrt();
        assert!((s.rms - rms).abs() < 1e-12);
    }

    #[test]
    fn endpoint_errors_see_a_base_shift() {
        let a = puma560();
        let mut p = a.params().to_vec();
        p[0] += 0.3; // L1.x
        p[1] -= 0.4; // L1.y
        let b = a.with_params(&p).unwrap();
        let q = vec![vec![0.0; 6], vec![10.0, 20.0, -30.0, 40.0, 50.0, 60.0]];
        let e = endpoint_position_errors(&a, &b, &Vector3::new(0.0, 0.0, 10.0), &q).unwrap();
        assert!(e.distances_mm.iter().all(|d| (d - 0.5).abs() < 1e-9));
        assert!((e.rms_mm - 0.5).abs() < 1e-9 && (e.max_mm - 0.5).abs() < 1e-9);
        assert!(endpoint_position_errors(&a, &b, &Vector3::zeros(), &[vec![0.0; 5]]).is_err());
        assert!(endpoint_position_errors(&a, &b, &Vector3::zeros(), &[]).is_err());
    }
}
