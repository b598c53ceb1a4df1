//! Compensation on a simulated robot: with the truth as the calibrated model the compensated
//! targets reach the intended poses exactly; with a model calibrated from noisy ball-bar data the
//! true error of the compensated targets falls to the calibration's own end-point error.

mod common;

use common::{fk, random_q_inset};
use kincal::cell::compensate::{
    CompensateOptions, CompensatedRow, PoseTarget, RowStatus, compensate_joint_targets,
    compensate_pose_targets,
};
use kincal::cell::plan::{PlanOptions, PointKind, plan_shells};
use kincal::cell::simulate::{ToleranceModel, perturb, simulate};
use kincal::model::kinematics::{Chain, Pose, Workspace, forward_kinematics, joint_jacobian};
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::calibration::{WorkflowOptions, calibrate_with_report};
use kincal::{Model, NoiseSigmas, Problem};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Configurations well inside the limits (a margin of 10 deg), away from the limits where a
/// compensation may need a joint beyond one.
fn inner_configurations(model: &Model, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| random_q_inset(model, &mut rng, 10.0))
        .collect()
}

/// [`common::pose_gap`] with the turn in degrees.
fn pose_gap(a: &Pose, b: &Pose) -> (f64, f64) {
    let (mm, rad) = common::pose_gap(a, b);
    (mm, rad.to_degrees())
}

/// Away from singular configurations (the wrist's at q5 = 0, the elbow's near q3 = 90 deg),
/// where a full pose has a unique nearby solution: the joint Jacobian's singular values within a
/// factor 20 of one another (orientation rows weighted 300 mm/rad). Near a singularity a few mm
/// of error can need a large joint motion, and IK may stall (a row reported as failed).
fn well_conditioned(model: &Model, q: &[f64]) -> bool {
    let chain = Chain::new(model);
    let mut ws = Workspace::new(&chain);
    let p = forward_kinematics(&chain, &mut ws, q).translation_mm;
    let cols = joint_jacobian(&chain, &ws, &p);
    let j = nalgebra::DMatrix::from_fn(6, cols.len(), |r, c| {
        cols[c][r] * if r < 3 { 1.0 } else { 300.0 }
    });
    let sv = j.singular_values();
    sv.min() > 0.05 * sv.max()
}

/// Row `row` of joint target `q` reaches the nominal pose at `q` on `truth` (within 1e-6 mm and
/// deg), inside the limits, on the same branch: a small correction, not another solution.
fn assert_reached_nearby(truth: &Model, nominal: &Model, row: &CompensatedRow, q: &[f64]) {
    let (dp, dr) = pose_gap(&fk(truth, &row.output), &fk(nominal, q));
    assert!(
        dp < 1e-6 && dr < 1e-6,
        "row {}: {dp:e} mm, {dr:e} deg",
        row.row
    );
    assert!(truth.within_limits(&row.output));
    let change = row
        .output
        .iter()
        .zip(q)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(change < 10.0, "row {}: joints moved {change} deg", row.row);
}

#[test]
fn truth_as_calibrated_reaches_the_intended_poses() {
    let nominal = puma560();
    let truth = perturb(&nominal, &ToleranceModel::default(), 5);
    let targets: Vec<Vec<f64>> = inner_configurations(&nominal, 400, 6)
        .into_iter()
        .filter(|q| well_conditioned(&nominal, q))
        .collect();
    let rows = compensate_joint_targets(&truth, &nominal, &targets, &CompensateOptions::default())
        .unwrap();
    assert_eq!(rows.len(), targets.len());
    let mut before_max = 0.0f64;
    for (row, q) in rows.iter().zip(&targets) {
        assert_eq!(
            row.status,
            RowStatus::Ok,
            "row {}: {}",
            row.row,
            row.message
        );
        assert_reached_nearby(&truth, &nominal, row, q);
        before_max = before_max.max(pose_gap(&fk(&truth, q), &fk(&nominal, q)).0);
    }
    assert!(
        before_max > 1.0,
        "the perturbation should matter: {before_max} mm"
    );

    // Pose targets: the joints found reach X on the truth, and X' is their nominal pose.
    let poses: Vec<PoseTarget> = targets
        .iter()
        .map(|q| PoseTarget {
            pose: fk(&nominal, q).to_link_params(),
            joint_hint: Some(q.clone()),
        })
        .collect();
    let rows =
        compensate_pose_targets(&truth, &nominal, &poses, &CompensateOptions::default()).unwrap();
    for (row, t) in rows.iter().zip(&poses) {
        assert_eq!(
            row.status,
            RowStatus::Ok,
            "row {}: {}",
            row.row,
            row.message
        );
        let x = Pose::from_link_params(&t.pose);
        let (dp, dr) = pose_gap(&fk(&truth, &row.joints), &x);
        assert!(
            dp < 1e-6 && dr < 1e-6,
            "row {}: {dp:e} mm, {dr:e} deg",
            row.row
        );
        let sent = Pose::from_link_params(&row.output.clone().try_into().unwrap());
        let (dp, dr) = pose_gap(&fk(&nominal, &row.joints), &sent);
        assert!(
            dp < 1e-9 && dr < 1e-9,
            "row {}: X' is not nominal_FK",
            row.row
        );
    }
}

#[test]
fn pose_targets_without_hints_and_failures_are_reported_by_row() {
    let nominal = puma560();
    let truth = perturb(&nominal, &ToleranceModel::default(), 7);
    let q = inner_configurations(&nominal, 1, 8).remove(0);
    let reachable = fk(&nominal, &q).to_link_params();
    let mut far = reachable;
    far[0] += 5000.0;
    let targets = vec![
        PoseTarget {
            pose: reachable,
            joint_hint: None,
        },
        PoseTarget {
            pose: far,
            joint_hint: None,
        },
        PoseTarget {
            pose: reachable,
            joint_hint: Some(vec![0.0; 5]),
        },
    ];
    let rows =
        compensate_pose_targets(&truth, &nominal, &targets, &CompensateOptions::default()).unwrap();
    assert_eq!(rows[0].status, RowStatus::Ok, "{}", rows[0].message);
    let x = Pose::from_link_params(&reachable);
    assert!(pose_gap(&fk(&truth, &rows[0].joints), &x).0 < 1e-6);
    assert!(
        matches!(
            rows[1].status,
            RowStatus::Unreachable | RowStatus::Limit | RowStatus::Singular
        ),
        "{:?}",
        rows[1]
    );
    assert!(rows[1].output.is_empty() && rows[1].position_residual_mm > 1000.0);
    assert_eq!((rows[2].row, rows[2].status), (3, RowStatus::Invalid));

    // Joint targets outside the limits, and not finite.
    let mut outside = q.clone();
    outside[1] = nominal.joints()[1].upper + 1.0;
    let rows = compensate_joint_targets(
        &truth,
        &nominal,
        &[q.clone(), outside, vec![f64::NAN; 6]],
        &CompensateOptions::default(),
    )
    .unwrap();
    let status: Vec<RowStatus> = rows.iter().map(|r| r.status).collect();
    assert_eq!(
        status,
        [RowStatus::Ok, RowStatus::Limit, RowStatus::Invalid]
    );
    assert!(
        rows[1].message.contains("outside its limits"),
        "{}",
        rows[1].message
    );
    assert!(compensate_joint_targets(&truth, &truth, &[q], &CompensateOptions::default()).is_ok());
}

#[test]
fn compensation_with_a_calibrated_model_leaves_the_calibration_error() {
    let (nominal, fixture) = (puma560(), paper_fixture());
    // The demo's robot: the paper's manufacturing tolerances.
    let truth = perturb(&nominal, &kincal::paper::paper_tolerances(), 1);
    let plan = |bar| {
        plan_shells(
            &nominal,
            &fixture,
            &PlanOptions {
                bar,
                ..PlanOptions::default()
            },
        )
        .unwrap()
        .0
    };
    let run = simulate(&truth, &fixture, &plan(0), &kincal::paper::paper_noise(), 4).unwrap();
    let sigmas = NoiseSigmas {
        ballbar_mm: 0.05,
        ..NoiseSigmas::default()
    };
    let problem = Problem::new(&nominal, &fixture, &run.data, sigmas);
    let report = calibrate_with_report(&problem, &WorkflowOptions::default()).unwrap();
    assert!(report.summary.usable, "{}", report.summary.usable_reason);
    let calibrated = report.calibrated_model(&nominal).unwrap();

    // The program: the other shell's data poses, which the fit never saw. The point that
    // matters is the sphere plate's centre, which ball-bar data locate.
    let targets: Vec<Vec<f64>> = plan(1)
        .points
        .iter()
        .filter(|p| p.kind == PointKind::Data)
        .map(|p| p.q.clone())
        .collect();
    let plate = fixture
        .spheres_mm
        .iter()
        .fold(Vector3::zeros(), |a, s| a + s)
        / fixture.spheres_mm.len() as f64;
    let rows = compensate_joint_targets(
        &calibrated,
        &nominal,
        &targets,
        &CompensateOptions::default(),
    )
    .unwrap();
    let point = |m: &Model, q: &[f64]| fk(m, q).transform_point(&plate);
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let (mut before, mut after, mut calibration) = (Vec::new(), Vec::new(), Vec::new());
    for (row, q) in rows.iter().zip(&targets) {
        if row.status != RowStatus::Ok {
            continue;
        }
        let intended = point(&nominal, q);
        before.push((point(&truth, q) - intended).norm());
        after.push((point(&truth, &row.output) - intended).norm());
        calibration.push((point(&truth, q) - point(&calibrated, q)).norm());
    }
    assert!(
        before.len() * 10 >= targets.len() * 9,
        "{} of {}",
        before.len(),
        targets.len()
    );
    let (b, a, c) = (rms(&before), rms(&after), rms(&calibration));
    println!(
        "true end-point error over {} held-out targets: uncompensated {b:.3} mm, compensated \
         {a:.3} mm; the calibrated model's own error {c:.3} mm",
        before.len()
    );
    assert!(b > 3.0, "uncompensated error {b} mm");
    assert!(a < b / 10.0, "compensated {a} mm vs {b} mm");
    assert!(
        (a - c).abs() < 0.25 * c,
        "compensated {a} mm vs calibration error {c} mm"
    );
}

#[test]
fn targets_files_name_the_line_and_column_of_bad_input() {
    use kincal::io::targets_csv::{Targets, compensated_csv, parse_targets};
    let model = puma560();
    let path = std::path::Path::new("targets.csv");
    let err = |text: &str| parse_targets(text, path, &model).unwrap_err().to_string();
    let e = err("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n1,2,3,4,5,6\n1,x,3,4,5,6\n");
    assert!(
        e.contains("targets.csv:3") && e.contains("column q2_deg"),
        "{e}"
    );
    let e = err("q1_deg,q2_mm,q3_deg,q4_deg,q5_deg,q6_deg\n1,2,3,4,5,6\n");
    assert!(e.contains("targets.csv:1") && e.contains("q2_mm"), "{e}");
    let e = err("x_mm,y_mm,z_mm,alpha_deg,beta_deg\n1,2,3,4,5\n");
    assert!(e.contains("gamma_deg is missing"), "{e}");
    let e = err("a,b\n1,2\n");
    assert!(e.contains("no target columns"), "{e}");
    let e = err("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n");
    assert!(e.contains("no targets"), "{e}");

    // A pose file with hints: blank hints are no hint; the output keeps rows and columns.
    let text = "id,x_mm,y_mm,z_mm,alpha_deg,beta_deg,gamma_deg,q1,q2,q3,q4,q5,q6\n\
                a,1,2,3,4,5,6,,,,,,\nb,1,2,3,4,5,6,1,2,3,4,5,6\n";
    let file = parse_targets(text, path, &model).unwrap();
    let Targets::Poses(p) = &file.targets else {
        panic!("a pose file")
    };
    assert_eq!(p[0].joint_hint, None);
    assert_eq!(
        p[1].joint_hint.as_deref(),
        Some(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0][..])
    );
    let rows = compensate_pose_targets(&model, &model, p, &CompensateOptions::default()).unwrap();
    let out = compensated_csv(&file, &rows).unwrap();
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 3);
    assert!(lines[0].ends_with(",status,position_residual_mm,orientation_residual_deg,message"));
    assert!(lines[1].starts_with("a,") && lines[2].starts_with("b,"));
}

/// A nominal model whose base sits elsewhere (here 500 mm along x, as a URDF robot's calibrated
/// model keeps a fixture's placement in its first link) is refused before any row: each
/// "compensated" target would move the robot by that much.
#[test]
fn models_in_different_base_frames_are_refused() {
    use kincal::cell::compensate::CompensateError;
    let nominal = puma560();
    let mut moved = nominal.clone();
    let mut p = moved.params().to_vec();
    p[0] += 500.0;
    moved.set_params(&p).unwrap();
    let targets = inner_configurations(&nominal, 5, 9);
    let e = compensate_joint_targets(&moved, &nominal, &targets, &CompensateOptions::default())
        .unwrap_err();
    let CompensateError::ModelsApart { gap_mm, .. } = &e else {
        panic!("{e:?}");
    };
    assert!((gap_mm - 500.0).abs() < 1e-9, "{gap_mm} mm");
    assert!(
        e.to_string()
            .contains("not the same robot in the same base frame")
    );
    let poses: Vec<PoseTarget> = targets
        .iter()
        .map(|q| PoseTarget {
            pose: fk(&nominal, q).to_link_params(),
            joint_hint: None,
        })
        .collect();
    assert!(matches!(
        compensate_pose_targets(&moved, &nominal, &poses, &CompensateOptions::default()),
        Err(CompensateError::ModelsApart { .. })
    ));
    // A calibration-sized difference passes: every parameter perturbed, twice the default.
    let tol = ToleranceModel {
        length_mm: 2.0 * ToleranceModel::default().length_mm,
        angle_deg: 2.0 * ToleranceModel::default().angle_deg,
        ..ToleranceModel::default()
    };
    let truth = perturb(&nominal, &tol, 10);
    assert!(
        compensate_joint_targets(&truth, &nominal, &targets, &CompensateOptions::default()).is_ok()
    );
}

/// A 7-joint arm (the published Panda URDF) compensated for a perturbed copy of itself: every
/// well-conditioned target reached on the truth's forward kinematics, by a small joint change
/// (of all 100 targets, the median change 0.45 deg, one near a singularity 13 deg).
#[test]
fn a_seven_joint_program_is_compensated() {
    let path =
        std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/urdf/panda.urdf");
    let options = kincal::io::urdf::ImportOptions::between("panda_link0", "panda_hand_tcp");
    let nominal = kincal::io::urdf::read_urdf(&path, &options).unwrap().model;
    assert_eq!(nominal.n_readings(), 7);
    let truth = perturb(&nominal, &ToleranceModel::default(), 11);
    let targets: Vec<Vec<f64>> = inner_configurations(&nominal, 100, 12)
        .into_iter()
        .filter(|q| well_conditioned(&nominal, q))
        .collect();
    assert!(targets.len() > 50);
    let rows = compensate_joint_targets(&truth, &nominal, &targets, &CompensateOptions::default())
        .unwrap();
    let ok = rows.iter().filter(|r| r.status == RowStatus::Ok).count();
    for (row, q) in rows.iter().zip(&targets) {
        if row.status != RowStatus::Ok {
            continue;
        }
        assert_reached_nearby(&truth, &nominal, row, q);
    }
    assert_eq!(ok, targets.len());
}
