//! How accurate a plan will make the robot, before the robot moves: the observability indices of
//! the plan's identification Jacobian and the end-point position error its parameter covariance
//! predicts over a workspace region.
//!
//! The plan's readings are taken at their nominal values (no reading is needed: only the
//! configurations, the kinds and the sigmas enter). The identifiability analysis gives the free
//! set and the singular values; the covariance of the free parameters is `(J^T J)^-1` at the
//! stated sigmas ([`uncertainty::predicted_uncertainty`]), propagated to the world position of a
//! point on the end-point at every configuration of the region. Held-fixed parameters only
//! duplicate free ones on end-point data, so the free covariance carries the whole end-point
//! error to first order. What the sigmas leave out (backlash, compliance, a wrong model) is not
//! in the figure.

use nalgebra::Vector3;
use rand::RngExt;
use serde::Serialize;

use crate::cell::plan::interference::table_height_mm;
use crate::cell::plan::{Plan, PointKind};
use crate::cell::simulate::{self, NoiseModel};
use crate::measure::fixture::Fixture;
use crate::measure::measurement::Dataset;
use crate::measure::problem::Problem;
use crate::model::Model;
use crate::model::kinematics::{Chain, Workspace, point_world_mm};
use crate::random::rng_from_seed;
use crate::solve::endpoint_prediction::{PredictedAccuracy, PredictionSites};
use crate::solve::identifiability::{self, IdentifiabilityOptions};
use crate::solve::uncertainty::{self, UncertaintyOptions};

/// Where the accuracy matters: configurations (joint readings) and a point on the end-point.
#[derive(Clone, Debug, PartialEq)]
pub struct Region {
    pub configurations: Vec<Vec<f64>>,
    /// The point whose world position the error is of (end-point frame, mm).
    pub point_in_endpoint_mm: Vector3<f64>,
}

/// The centre of the fixture's spheres: the point a tool on the sphere plate would be.
pub fn plate_centre_mm(fixture: &Fixture) -> Vector3<f64> {
    let n = fixture.spheres_mm.len().max(1) as f64;
    fixture
        .spheres_mm
        .iter()
        .fold(Vector3::zeros(), |a, s| a + s)
        / n
}

impl Region {
    /// The data points of a plan.
    pub fn from_plan(plan: &Plan, point_in_endpoint_mm: Vector3<f64>) -> Region {
        Region {
            configurations: plan
                .points
                .iter()
                .filter(|p| p.kind == PointKind::Data)
                .map(|p| p.q.clone())
                .collect(),
            point_in_endpoint_mm,
        }
    }

    /// `n` configurations drawn uniformly within the joint limits (seeded) whose point lies at
    /// least `min_height_mm` above the lowest chuck (the table).
    pub fn random(
        model: &Model,
        fixture: &Fixture,
        n: usize,
        min_height_mm: f64,
        point_in_endpoint_mm: Vector3<f64>,
        seed: u64,
    ) -> Region {
        let table_z = table_height_mm(fixture);
        let chain = Chain::new(model);
        let mut ws = Workspace::new(&chain);
        let mut rng = rng_from_seed(seed);
        let mut configurations = Vec::with_capacity(n);
        let mut tries = 0;
        while configurations.len() < n && tries < 1000 * n.max(1) {
            tries += 1;
            let q: Vec<f64> = model
                .reading_joints()
                .map(|j| {
                    let (lo, hi) = j.finite_limits();
                    rng.random_range(lo..=hi)
                })
                .collect();
            let p = point_world_mm(&chain, &mut ws, &q, &point_in_endpoint_mm);
            if p.z - table_z >= min_height_mm {
                configurations.push(q);
            }
        }
        Region {
            configurations,
            point_in_endpoint_mm,
        }
    }
}

/// Why a prediction cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum PredictError {
    #[error("the plan has no data points")]
    NoData,
    #[error("the region has no configurations")]
    EmptyRegion,
    #[error("simulating the plan's nominal readings: {0}")]
    Simulate(#[from] simulate::SimulateError),
    #[error("identifiability: {0}")]
    Identifiability(#[from] identifiability::IdentifiabilityError),
    #[error("uncertainty: {0}")]
    Uncertainty(#[from] uncertainty::UncertaintyError),
}

/// The plan's readings at their nominal values: the ball-bar lengths the nominal robot would
/// read at the data points (none out of travel on a checked plan).
pub fn plan_dataset(
    model: &Model,
    fixture: &Fixture,
    plan: &Plan,
) -> Result<Dataset, PredictError> {
    let run = simulate::simulate(model, fixture, plan, &NoiseModel::none(), 0)?;
    if run.data.is_empty() {
        return Err(PredictError::NoData);
    }
    Ok(run.data)
}

/// Observability indices of the column-scaled identification Jacobian (each column divided by
/// its norm, as in the identifiability analysis), over its identified singular values
/// `s_1 >= ... >= s_L` (Sun and Hollerbach's numbering).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Observability {
    /// `L`: the identified parameters (numerical rank).
    pub identified: usize,
    /// The `L` singular values, descending.
    pub singular_values: Vec<f64>,
    /// O1, D-optimality: the geometric mean `(s_1 ... s_L)^(1/L)`.
    pub o1_geometric_mean: f64,
    /// O3: the smallest, `s_L`.
    pub o3_smallest: f64,
    /// O4, noise amplification: `s_L^2 / s_1`.
    pub o4_noise_amplification: f64,
    /// O5: `1 / (1/s_1 + ... + 1/s_L)` (A-optimality's).
    pub o5_harmonic: f64,
    /// `s_1 / s_L`.
    pub condition_number: f64,
}

impl Observability {
    /// The indices of the first `identified` of `singular_values` (descending).
    pub fn from_singular_values(singular_values: &[f64], identified: usize) -> Observability {
        let s: Vec<f64> = singular_values[..identified.min(singular_values.len())].to_vec();
        let l = s.len();
        if l == 0 {
            return Observability {
                identified: 0,
                singular_values: s,
                o1_geometric_mean: 0.0,
                o3_smallest: 0.0,
                o4_noise_amplification: 0.0,
                o5_harmonic: 0.0,
                condition_number: f64::INFINITY,
            };
        }
        let (first, last) = (s[0], s[l - 1]);
        Observability {
            identified: l,
            o1_geometric_mean: (s.iter().map(|v| v.ln()).sum::<f64>() / l as f64).exp(),
            o3_smallest: last,
            o4_noise_amplification: last * last / first,
            o5_harmonic: 1.0 / s.iter().map(|v| 1.0 / v).sum::<f64>(),
            condition_number: first / last,
            singular_values: s,
        }
    }
}

/// The predicted 1-sigma end-point position error at one configuration of the region.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PredictedPoint {
    /// World position of the point on the nominal robot (mm).
    pub position_mm: [f64; 3],
    /// `sqrt(trace)` of the position covariance (mm).
    pub sigma_mm: f64,
}

/// The predicted accuracy of a plan over a region.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Prediction {
    pub readings: usize,
    pub observability: Observability,
    /// Free parameters (the identifiability analysis' choice).
    pub free: usize,
    /// Directions of the free set the plan does not determine (0 for a usable plan; the
    /// predicted error leaves them out).
    pub undetermined: usize,
    /// RMS, 95th percentile and largest of the predicted 1-sigma error over the region (mm).
    pub rms_mm: f64,
    pub p95_mm: f64,
    pub max_mm: f64,
    pub points: Vec<PredictedPoint>,
}

/// Predicts the accuracy the readings of `problem` (any kinds; their values do not enter) give
/// over `region`, at the model's values.
pub fn predict(problem: &Problem, region: &Region) -> Result<Prediction, PredictError> {
    if problem.data.is_empty() {
        return Err(PredictError::NoData);
    }
    if region.configurations.is_empty() {
        return Err(PredictError::EmptyRegion);
    }
    let params = problem.initial_params();
    let ident = identifiability::analyze(problem, &params, &IdentifiabilityOptions::default())?;
    let observability = Observability::from_singular_values(&ident.singular_values, ident.rank);
    let free = ident.free_set();
    let unc = uncertainty::predicted_uncertainty(
        problem,
        &params,
        &free,
        &UncertaintyOptions::default(),
    )?;
    let sites = PredictionSites::Configurations {
        q_list: &region.configurations,
        point_in_endpoint_mm: region.point_in_endpoint_mm,
    };
    let errors = unc.predicted_position_errors(problem, &params, &sites)?;
    let accuracy = PredictedAccuracy::from(&errors);
    let points = errors
        .sites
        .iter()
        .map(|s| PredictedPoint {
            position_mm: s.point_world_mm,
            sigma_mm: s.error_mm(),
        })
        .collect();
    Ok(Prediction {
        readings: problem.data.len(),
        observability,
        free: ident.free.len(),
        undetermined: unc.undetermined.len(),
        rms_mm: accuracy.rms_mm,
        p95_mm: accuracy.p95_mm,
        max_mm: accuracy.max_mm,
        points,
    })
}
