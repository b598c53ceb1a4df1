//! Beyond the ball-bar: calibration from laser-tracker positions, from full poses, and from a
//! mix of all three kinds, each recovering a simulated truth.

mod common;

use common::random_q_within;
use kincal::cell::simulate::{ToleranceModel, perturb};
use kincal::model::kinematics::{Chain, DEG, Workspace, forward_kinematics, rotation_vector};
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::identifiability::{self, IdentifiabilityOptions};
use kincal::solve::lm::{CalibrationOptions, calibrate};
use kincal::{Dataset, Fixture, Model, NoiseSigmas, Observation, Problem, Reading};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Noise-free readings of `truth`: reading `i` is of kind `kinds[i % kinds.len()]`.
fn readings(truth: &Model, fixture: &Fixture, kinds: &[&str], n: usize, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let chain = Chain::new(truth);
    let mut ws = Workspace::new(&chain);
    let mut data = Dataset::new(truth.n_joints());
    for i in 0..n {
        let q = random_q_within(truth, &mut rng, 170.0);
        let pose = forward_kinematics(&chain, &mut ws, &q);
        let (chuck, sphere) = (i % 3, (i / 3) % 3);
        let observation = match kinds[i % kinds.len()] {
            "ballbar" => Observation::BallBar {
                chuck,
                sphere,
                bar: 0,
                length_mm: (pose.transform_point(&fixture.spheres_mm[sphere])
                    - fixture.chucks_mm[chuck])
                    .norm(),
            },
            "position" => Observation::Position {
                sphere: 0,
                position_mm: pose.transform_point(&fixture.spheres_mm[0]),
            },
            _ => Observation::Pose {
                position_mm: pose.translation_mm,
                rotation_vector_deg: rotation_vector(&pose.rotation) / DEG,
            },
        };
        data.push(
            &q,
            Reading {
                pose_id: i as u64,
                observation,
            },
        );
    }
    data
}

/// Calibrates `design` on `data` holding the identifiability analysis's choice; returns the
/// calibrated model and the rank.
fn fit(design: &Model, fixture: &Fixture, data: &Dataset) -> (Model, usize) {
    let problem = Problem::new(design, fixture, data, NoiseSigmas::default());
    let ident = identifiability::analyze(
        &problem,
        &problem.initial_params(),
        &IdentifiabilityOptions::default(),
    )
    .unwrap();
    let options = CalibrationOptions {
        free: Some(ident.free_set()),
        ..CalibrationOptions::default()
    };
    let summary = calibrate(&problem, &options).unwrap();
    assert!(summary.usable, "{}", summary.usable_reason);
    assert!(
        summary.iterations <= 10,
        "{} iterations",
        summary.iterations
    );
    (design.with_params(&summary.params).unwrap(), ident.rank)
}

/// Largest held-out error of a point (mm) and of the end-point orientation (deg).
fn held_out(truth: &Model, fitted: &Model, point: &nalgebra::Vector3<f64>) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let (ct, cf) = (Chain::new(truth), Chain::new(fitted));
    let (mut wt, mut wf) = (Workspace::new(&ct), Workspace::new(&cf));
    let (mut pos, mut ori) = (0.0f64, 0.0f64);
    for _ in 0..200 {
        let q = random_q_within(truth, &mut rng, 170.0);
        let (pt, pf) = (
            forward_kinematics(&ct, &mut wt, &q),
            forward_kinematics(&cf, &mut wf, &q),
        );
        pos = pos.max((pt.transform_point(point) - pf.transform_point(point)).norm());
        ori = ori.max(rotation_vector(&(pt.rotation * pf.rotation.transpose())).norm() / DEG);
    }
    (pos, ori)
}

fn setup() -> (Model, Model, Fixture) {
    let design = puma560();
    let truth = perturb(&design, &ToleranceModel::default(), 21);
    (design, truth, paper_fixture())
}

#[test]
fn laser_tracker_positions_identify_33_and_recover_the_point() {
    let (design, truth, fixture) = setup();
    let data = readings(&truth, &fixture, &["position"], 300, 1);
    let (fitted, rank) = fit(&design, &fixture, &data);
    assert_eq!(rank, 33);
    // The measured point is recovered exactly; the orientation is not (3 parameters escape).
    let (pos, ori) = held_out(&truth, &fitted, &fixture.spheres_mm[0]);
    assert!(pos < 1e-6, "held-out position error {pos} mm");
    assert!(
        ori > 1e-4,
        "orientation should be unidentified, error {ori} deg"
    );
}

#[test]
fn full_poses_identify_36_and_recover_position_and_orientation() {
    let (design, truth, fixture) = setup();
    let data = readings(&truth, &fixture, &["pose"], 200, 2);
    let (fitted, rank) = fit(&design, &fixture, &data);
    assert_eq!(rank, 36);
    let (pos, ori) = held_out(&truth, &fitted, &nalgebra::Vector3::new(30.0, -40.0, 100.0));
    assert!(pos < 1e-6, "held-out position error {pos} mm");
    assert!(ori < 1e-8, "held-out orientation error {ori} deg");
}

#[test]
fn mixed_kinds_in_one_data_set_calibrate_together() {
    let (design, truth, fixture) = setup();
    let data = readings(
        &truth,
        &fixture,
        &["ballbar", "position", "ballbar", "pose"],
        400,
        3,
    );
    let (fitted, rank) = fit(&design, &fixture, &data);
    assert_eq!(rank, 36);
    let (pos, ori) = held_out(&truth, &fitted, &fixture.spheres_mm[1]);
    assert!(
        pos < 1e-6 && ori < 1e-8,
        "held-out errors {pos} mm, {ori} deg"
    );
    // The design model is far off, so the test can fail.
    let (pos0, _) = held_out(&truth, &design, &fixture.spheres_mm[1]);
    assert!(pos0 > 0.1, "{pos0}");
}
