//! Helpers the library's integration tests share: seeded random joint readings and noise, and
//! the model a solve's unknowns describe, an independent URDF forward kinematics ([`urdf_fk`]).
//! Each test file uses a part.
#![allow(dead_code)]

pub mod urdf_fk;

use kincal::cell::exchange::CandidateRows;
use kincal::model::Model;
use kincal::model::kinematics::{Chain, Pose, Workspace, forward_kinematics, rotation_vector};
use kincal::random::{rng_from_seed, standard_normal};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Joint readings (the actuated joints') drawn uniformly within the model's limits (deg, mm for
/// prismatic joints).
pub fn random_q(model: &Model, rng: &mut ChaCha8Rng) -> Vec<f64> {
    model
        .reading_joints()
        .map(|j| rng.random_range(j.lower..j.upper))
        .collect()
}

/// Joint readings drawn uniformly within the finite limits (continuous joints clipped to a
/// turn each way, [`kincal::model::Joint::finite_limits`]) less `margin` at each end, ends
/// included.
pub fn random_q_inset(model: &Model, rng: &mut ChaCha8Rng, margin: f64) -> Vec<f64> {
    model
        .reading_joints()
        .map(|j| {
            let (lo, hi) = j.finite_limits();
            rng.random_range(lo + margin..=hi - margin)
        })
        .collect()
}

/// Joint readings drawn uniformly within the model's limits clipped to `+-limit` (deg): clear
/// of the wrap-around at 180 deg.
pub fn random_q_within(model: &Model, rng: &mut ChaCha8Rng, limit: f64) -> Vec<f64> {
    model
        .reading_joints()
        .map(|j| rng.random_range(j.lower.max(-limit)..j.upper.min(limit)))
        .collect()
}

/// `n` configurations of [`random_q`].
pub fn random_configs(model: &Model, rng: &mut ChaCha8Rng, n: usize) -> Vec<Vec<f64>> {
    (0..n).map(|_| random_q(model, rng)).collect()
}

/// A standard normal sample (Box-Muller).
pub fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The model the robot part of a solve's unknowns `params` describes (bar offsets dropped).
pub fn estimate(design: &Model, params: &[f64]) -> Model {
    design.with_params(&params[..design.n_params()]).unwrap()
}

/// The end-point pose of `model` at readings `q` (a chain built for the one call).
pub fn fk(model: &Model, q: &[f64]) -> Pose {
    let chain = Chain::new(model);
    let mut ws = Workspace::new(&chain);
    forward_kinematics(&chain, &mut ws, q)
}

/// How far apart two poses are: position (mm) and turn (rad).
pub fn pose_gap(a: &Pose, b: &Pose) -> (f64, f64) {
    (
        (a.translation_mm - b.translation_mm).norm(),
        rotation_vector(&(a.rotation.transpose() * b.rotation)).norm(),
    )
}

/// `n` candidate readings of one row each, `p` standard normal entries a row, one group.
pub fn random_rows(n: usize, p: usize, seed: u64) -> CandidateRows {
    let mut rng = rng_from_seed(seed);
    CandidateRows {
        dim: p,
        rows: (0..n * p).map(|_| standard_normal(&mut rng)).collect(),
        starts: (0..=n).collect(),
        groups: vec![0; n],
    }
}
