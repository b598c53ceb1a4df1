//! A redundant arm through the cell: the published Franka Panda URDF (7 joints) placed 500 mm
//! behind chuck 1 of the paper fixture. Its IK reaches random targets, its shells are planned
//! and checked independently of the planner, and readings simulated along the plan calibrate
//! it back to the noise floor.

mod common;

use std::path::PathBuf;

use kincal::cell::ik::{IkOptions, IkTarget, OrientationGoal, solve_ik};
use kincal::cell::plan::{PlanError, PlanOptions, plan_shells};
use kincal::cell::simulate::{NoiseModel, ToleranceModel, perturb, simulate};
use kincal::io::urdf::{ImportOptions, read_urdf};
use kincal::model::Model;
use kincal::model::kinematics::{Chain, Workspace, forward_kinematics};
use kincal::samples::paper_fixture;
use kincal::solve::calibration::{WorkflowOptions, calibrate_with_report};
use kincal::solve::validate::endpoint_position_errors;
use kincal::{NoiseSigmas, Problem};
use nalgebra::{Matrix3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn urdf(file: &str, base: &str, tip: &str) -> Model {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/urdf")
        .join(file);
    let mut o = ImportOptions::between(base, tip);
    o.root_in_world = [-500.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    read_urdf(&path, &o).unwrap().model
}

fn panda() -> Model {
    urdf("panda.urdf", "panda_link0", "panda_hand_tcp")
}

/// Random poses the arm takes (inside its limits, 5 deg in), solved from a seed 10 deg or less
/// from the pose's readings (as the planner seeds each point from the one before) and from a
/// random seed with restarts; each solution checked on the forward kinematics. Of 200 such
/// poses, all were found from the near seeds alone and 198 from random ones (with up to 8
/// restarts; 194 before the IK held joints at their limits).
#[test]
fn seven_joint_ik_reaches_random_poses_within_the_limits() {
    let model = panda();
    assert_eq!(model.n_readings(), 7);
    let chain = Chain::new(&model);
    let mut ws = Workspace::new(&chain);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let point = Vector3::new(10.0, -20.0, 30.0);
    let (mut near_found, mut random_found) = (0, 0);
    let trials = 100;
    for trial in 0..trials {
        let q = common::random_q_inset(&model, &mut rng, 5.0);
        let pose = forward_kinematics(&chain, &mut ws, &q);
        let target = IkTarget {
            point_endpoint_mm: point,
            target_world_mm: pose.transform_point(&point),
            orientation: OrientationGoal::Rotation {
                world_from_endpoint: pose.rotation,
                tolerance_deg: 1e-6,
            },
        };
        let random_seed = common::random_q_inset(&model, &mut rng, 5.0);
        let near: Vec<f64> = q
            .iter()
            .map(|v| v + rng.random_range(-10.0..10.0))
            .collect();
        let only_near = IkOptions {
            random_restarts: 0,
            ..IkOptions::default()
        };
        let attempts = [
            (&near, only_near, &mut near_found),
            (&random_seed, IkOptions::default(), &mut random_found),
        ];
        for (seed, opts, found) in attempts {
            let Ok(sol) = solve_ik(&model, &chain, &mut ws, &target, &[seed], &opts) else {
                continue;
            };
            *found += 1;
            assert!(model.within_limits(&sol.q), "trial {trial}: {:?}", sol.q);
            // Checked on the forward kinematics, not on the solver's own figures.
            let reached = forward_kinematics(&chain, &mut ws, &sol.q);
            let dp = (reached.transform_point(&point) - target.target_world_mm).norm();
            let dr = (reached.rotation.transpose() * pose.rotation - Matrix3::identity()).norm();
            assert!(dp < 1e-6 && dr < 1e-7, "trial {trial}: {dp} mm, {dr}");
        }
    }
    assert!(near_found >= 99, "{near_found} of {trials} from near seeds");
    assert!(
        random_found >= 96,
        "{random_found} of {trials} from random seeds"
    );
}

#[test]
fn a_seven_joint_arm_plans_its_shells_and_calibrates_to_the_noise_floor() {
    let (nominal, fixture) = (panda(), paper_fixture());
    let (plan, report) = plan_shells(&nominal, &fixture, &PlanOptions::default()).unwrap();
    // 552 data points (447 before the IK held joints at their limits), 13 to 89 a pairing.
    assert!(report.planned >= 500, "{} data points", report.planned);
    assert_eq!(report.pairings.len(), 9);
    for r in &report.pairings {
        let pairing = (r.chuck, r.sphere);
        assert!(r.planned >= 10, "pairing {pairing:?}: {} points", r.planned);
        // The redundant arm's margin is sqrt(det(J J^T)), not negative.
        assert!(r.min_manipulability >= PlanOptions::default().min_manipulability);
    }
    let worst = common::check_plan(&nominal, &fixture, &plan, 0);
    let room = 0.5 * fixture.bars[0].travel_mm - PlanOptions::default().travel_margin_mm;
    assert!(
        worst <= room + 1e-9,
        "the bar strays {worst} mm from its shell"
    );

    let truth = perturb(&nominal, &ToleranceModel::default(), 21);
    let noise = NoiseModel {
        lvdt_mm: 0.01,
        ..NoiseModel::none()
    };
    let run = simulate(&truth, &fixture, &plan, &noise, 22).unwrap();
    let sigmas = NoiseSigmas {
        ballbar_mm: 0.01,
        ..NoiseSigmas::default()
    };
    let problem = Problem::new(&nominal, &fixture, &run.data, sigmas);
    let report = calibrate_with_report(&problem, &WorkflowOptions::default()).unwrap();
    assert_eq!(report.summary.rank, 41);
    assert!(report.summary.usable, "{}", report.summary.usable_reason);
    let calibrated = report.calibrated_model(&nominal).unwrap();

    // Held out: random configurations inside the limits.
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let held: Vec<Vec<f64>> = (0..300)
        .map(|_| common::random_q_inset(&nominal, &mut rng, 5.0))
        .collect();
    let sphere = fixture.spheres_mm[0];
    let error = |m: &Model| {
        endpoint_position_errors(&truth, m, &sphere, &held)
            .unwrap()
            .rms_mm
    };
    let (before, after) = (error(&nominal), error(&calibrated));
    assert!(after < 0.1, "held-out RMS {after} mm");
    assert!(
        after < before / 20.0,
        "after {after} mm, before {before} mm"
    );
}

#[test]
fn shell_planning_refuses_an_arm_of_fewer_than_six_joints() {
    let so101 = urdf("so101.urdf", "base_link", "gripper_frame_link");
    let e = plan_shells(&so101, &paper_fixture(), &PlanOptions::default()).unwrap_err();
    assert!(matches!(e, PlanError::InvalidOptions(_)), "{e:?}");
    assert!(
        e.to_string()
            .contains("shell planning needs an arm of 6 to 8 joints, the model has 5"),
        "{e}"
    );
}
