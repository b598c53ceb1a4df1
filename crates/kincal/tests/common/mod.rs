//! Helpers the library's integration tests share: seeded random joint readings and noise, and
//! the model a solve's unknowns describe, an independent URDF forward kinematics ([`urdf_fk`]).
//! Each test file uses a part.
#![allow(dead_code)]

pub mod urdf_fk;

use kincal::cell::exchange::CandidateRows;
use kincal::cell::plan::{Plan, PointKind};
use kincal::measure::fixture::Fixture;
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

/// Checks every point and every move of `plan` (for `model` in `fixture`) independently of the
/// planner: limits, the data points on the shell at their latitude (above the chuck's plane)
/// and longitude (about world z from +x), and the bar's length inside its travel on 0.25-deg
/// samples of each straight joint move between consecutive points of one pairing. Returns the
/// largest length deviation from the shell along the moves (mm).
pub fn check_plan(model: &Model, fixture: &Fixture, plan: &Plan, bar: usize) -> f64 {
    let chain = Chain::new(model);
    let mut ws = Workspace::new(&chain);
    let b = &fixture.bars[bar];
    let length = |ws: &mut Workspace, q: &[f64], c: usize, s: usize| {
        let p = forward_kinematics(&chain, ws, q).transform_point(&fixture.spheres_mm[s]);
        (p - fixture.chucks_mm[c]).norm()
    };
    let mut worst: f64 = 0.0;
    for (i, p) in plan.points.iter().enumerate() {
        assert!(
            model.within_limits(&p.q),
            "point {i} outside limits: {:?}",
            p.q
        );
        assert_eq!(p.bar, bar);
        if p.kind == PointKind::Data {
            let (lat, lon) = (p.latitude_deg.to_radians(), p.longitude_deg.to_radians());
            let on_shell = fixture.chucks_mm[p.chuck]
                + b.reference_length_mm
                    * nalgebra::Vector3::new(
                        lat.cos() * lon.cos(),
                        lat.cos() * lon.sin(),
                        lat.sin(),
                    );
            let sphere = forward_kinematics(&chain, &mut ws, &p.q)
                .transform_point(&fixture.spheres_mm[p.sphere]);
            let gap = (sphere - on_shell).norm();
            assert!(gap < 1e-6, "point {i}: {gap} mm from its shell point");
        }
        let Some(prev) = i.checked_sub(1).map(|k| &plan.points[k]) else {
            continue;
        };
        if (prev.chuck, prev.sphere) != (p.chuck, p.sphere) {
            continue; // The bar is moved to the next pairing by hand.
        }
        let step = prev
            .q
            .iter()
            .zip(&p.q)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let n = (step / 0.25).ceil().max(1.0) as usize;
        for s in 0..=n {
            let t = s as f64 / n as f64;
            let q: Vec<f64> = prev
                .q
                .iter()
                .zip(&p.q)
                .map(|(a, b)| a + (b - a) * t)
                .collect();
            let l = length(&mut ws, &q, p.chuck, p.sphere);
            assert!(
                b.in_travel(l),
                "move {}->{i} at t = {t}: bar length {l} mm outside travel",
                i - 1
            );
            worst = worst.max((l - b.reference_length_mm).abs());
        }
    }
    worst
}
