//! Identification that no nominal geometry can break (model::chart): third-party URDFs whose
//! links sit at ZYX gimbal lock (UR5, UR10), the Panda, a robot re-expressed exactly, and a link
//! near the lock. Each result is checked against a known truth and, for the UR5, against an
//! independent reference fit written here (Gauss-Newton, central-difference Jacobian, SVD
//! truncation, its own forward kinematics and its own link parameterisation).

mod common;

use common::random_q_inset;
use std::path::PathBuf;

use kincal::cell::simulate::{NoiseModel, ToleranceModel, perturb, random_ballbar_dataset};
use kincal::io::urdf::{ImportOptions, read_urdf};
use kincal::model::kinematics::{Pose, point_world_mm};
use kincal::model::{JointParam, LINK_PARAMS, ParamKind};
use kincal::solve::calibration::{WorkflowOptions, calibrate_with_report};
use kincal::solve::validate::endpoint_position_errors;
use kincal::{
    BallBar, CalibrationOptions, CalibrationSummary, Chain, Dataset, Fixture,
    IdentifiabilityOptions, JointKind, Model, NoiseSigmas, Observation, Problem, Workspace,
    calibrate,
};
use nalgebra::{DMatrix, DVector, Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DEG: f64 = std::f64::consts::PI / 180.0;

fn urdf(file: &str, base: &str, tip: &str) -> Model {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/urdf")
        .join(file);
    read_urdf(&path, &ImportOptions::between(base, tip))
        .unwrap()
        .model
}

fn ur5() -> Model {
    urdf("ur5_robot.urdf", "base_link", "tool0")
}

fn ur10() -> Model {
    urdf("ur10_kinematics.urdf", "base_link", "tool0")
}

/// Three chucks around a UR-sized robot's base and three spheres on its tool (mm).
fn cell() -> Fixture {
    Fixture {
        chucks_mm: vec![
            Vector3::new(350.0, 0.0, 0.0),
            Vector3::new(300.0, 300.0, 50.0),
            Vector3::new(450.0, -200.0, 120.0),
        ],
        spheres_mm: vec![
            Vector3::new(0.0, 0.0, 60.0),
            Vector3::new(70.0, 0.0, 40.0),
            Vector3::new(-35.0, 60.0, 40.0),
        ],
        bars: vec![BallBar {
            name: "bar".into(),
            reference_length_mm: 500.0,
            travel_mm: 2000.0,
        }],
    }
}

const LVDT_MM: f64 = 0.01;

fn sigmas() -> NoiseSigmas {
    NoiseSigmas {
        ballbar_mm: LVDT_MM,
        ..NoiseSigmas::default()
    }
}

fn lvdt_noise() -> NoiseModel {
    NoiseModel {
        lvdt_mm: LVDT_MM,
        ..NoiseModel::none()
    }
}

fn ballbar_data(truth: &Model, n: usize, seed: u64) -> Dataset {
    random_ballbar_dataset(truth, &cell(), 0, n, &lvdt_noise(), seed).unwrap()
}

fn random_configs(model: &Model, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| random_q_inset(model, &mut rng, 0.0))
        .collect()
}

/// What `kincal calibrate` does by default: the identifiability analysis chooses what to hold,
/// then LM from the design values with default options.
struct Fit {
    rank: usize,
    summary: CalibrationSummary,
    calibrated: Model,
    /// RMS end-point error (mm) against the truth at held-out configurations, sphere 1.
    held_out_mm: f64,
    /// RMS predicted end-point uncertainty (mm) at the same configurations.
    predicted_mm: f64,
}

fn fit(nominal: &Model, truth: &Model, data: &Dataset, options: &CalibrationOptions) -> Fit {
    let fixture = cell();
    let problem = Problem::new(nominal, &fixture, data, sigmas());
    let report = calibrate_with_report(
        &problem,
        &WorkflowOptions {
            solver: options.clone(),
            ..WorkflowOptions::default()
        },
    )
    .unwrap();
    let summary = report.summary.clone();
    let calibrated = report.calibrated_model(nominal).unwrap();
    let held = random_configs(nominal, 200, 99);
    let point = fixture.spheres_mm[0];
    let held_out_mm = endpoint_position_errors(truth, &calibrated, &point, &held)
        .unwrap()
        .rms_mm;
    let unc = report.uncertainty.as_ref().unwrap();
    let mut sq = 0.0;
    for q in &held {
        let e = unc
            .expected_position_error_mm(&problem, &summary.params, q, &point)
            .unwrap();
        sq += e * e;
    }
    Fit {
        rank: report.identifiability.as_ref().unwrap().rank,
        summary,
        calibrated,
        held_out_mm,
        predicted_mm: (sq / held.len() as f64).sqrt(),
    }
}

/// The UR5 with its J2 axis tilted 0.05 deg out of perpendicular to J1, on top of ordinary
/// manufacturing errors.
fn tilted_ur5(seed: u64) -> Model {
    let nominal = ur5();
    let mut truth = perturb(&nominal, &ToleranceModel::default(), seed);
    let s = nominal.find_param("L2.x").unwrap();
    let link: [f64; 6] = truth.params()[s..s + 6].try_into().unwrap();
    // The shoulder-lift axis is the shoulder link's y; a turn about its x tilts it towards J1.
    let tilted = kincal::model::chart::step_link(&link, &[0.0, 0.0, 0.0, 0.0, 0.0, 0.05]);
    let mut p = truth.params().to_vec();
    p[s..s + 6].copy_from_slice(&tilted);
    truth.set_params(&p).unwrap();
    truth
}

#[test]
fn third_party_urdfs_identify_every_parameter_end_point_data_can() {
    for (model, want) in [
        (ur5(), 36),
        (ur10(), 36),
        (urdf("panda.urdf", "panda_link0", "panda_hand_tcp"), 41),
    ] {
        // The UR's shoulder is written at the lock, rpy 0 pi/2 0.
        assert_eq!(model.max_identifiable(), want);
        let data = ballbar_data(&model, 60 * model.n_joints(), 3);
        let fixture = cell();
        let problem = Problem::new(&model, &fixture, &data, sigmas());
        let report = kincal::solve::identifiability::analyze(
            &problem,
            model.params(),
            &IdentifiabilityOptions::default(),
        )
        .unwrap();
        assert_eq!(report.rank, want, "{}", model.name());
        assert_eq!(report.fixed.len(), model.n_params() - want);
    }
    let l2 = ur5().link_params(1);
    assert!((l2[4] - 90.0).abs() < 1e-6, "UR5 L2 beta {}", l2[4]);
}

/// Published URDFs whose fixed joints carry a zero `<axis>` (Kinova's Jaco 2, the SO-101; see
/// `tests/urdf.rs`): a perturbed copy of each is calibrated back to the noise floor.
#[test]
fn arms_with_zero_axes_on_fixed_joints_calibrate_to_the_noise_floor() {
    for (model, want, seed) in [
        (urdf("kinova.urdf", "base", "j2s6s200_end_effector"), 36, 11),
        (
            urdf("so101.urdf", "base_link", "gripper_frame_link"),
            31,
            12,
        ),
    ] {
        assert_eq!(model.max_identifiable(), want, "{}", model.name());
        let truth = perturb(&model, &ToleranceModel::default(), seed);
        let data = ballbar_data(&truth, 90 * model.n_joints(), seed);
        let f = fit(&model, &truth, &data, &CalibrationOptions::default());
        let name = model.name();
        assert_eq!(f.rank, want, "{name}");
        assert!(f.summary.usable, "{name}: {}", f.summary.usable_reason);
        assert!(f.held_out_mm < 0.05, "{name}: {} mm", f.held_out_mm);
    }
}

#[test]
fn ur10_calibrations_are_usable_for_every_seed() {
    let nominal = ur10();
    for seed in [7, 8, 9] {
        let truth = perturb(&nominal, &ToleranceModel::default(), seed);
        let data = ballbar_data(&truth, 540, seed);
        let f = fit(&nominal, &truth, &data, &CalibrationOptions::default());
        assert_eq!(f.rank, 36, "seed {seed}");
        assert!(f.summary.usable, "seed {seed}: {}", f.summary.usable_reason);
        assert!(f.held_out_mm < 0.05, "seed {seed}: {} mm", f.held_out_mm);
    }
}

// ---------------------------------------------------------------------------------------------
// The independent reference: its own kinematics (nalgebra isometries), each link as
// `nominal * Trans(t) * Rot(w)` in the link's distal frame, joints `offset + scale * q` (rad).

struct Reference {
    nominal: Vec<Isometry3<f64>>,
    revolute: Vec<bool>,
}

impl Reference {
    fn new(model: &Model) -> Reference {
        let nominal = (0..model.n_links())
            .map(|l| {
                let p = model.link_params(l);
                Isometry3::from_parts(
                    Translation3::new(p[0], p[1], p[2]),
                    UnitQuaternion::from_euler_angles(p[5] * DEG, p[4] * DEG, p[3] * DEG),
                )
            })
            .collect();
        let revolute = model
            .joints()
            .iter()
            .map(|j| j.kind == JointKind::Revolute)
            .collect();
        Reference { nominal, revolute }
    }

    /// Unknowns: 6 per link (t mm, w rad), then offset (rad or mm) and scale per joint.
    fn start(&self, model: &Model) -> Vec<f64> {
        let mut x = vec![0.0; 6 * self.nominal.len()];
        for j in 0..model.n_joints() {
            let offset = model.param(ParamKind::Joint {
                joint: j,
                which: JointParam::Offset,
            });
            x.push(if self.revolute[j] {
                offset * DEG
            } else {
                offset
            });
            x.push(model.param(ParamKind::Joint {
                joint: j,
                which: JointParam::Scale,
            }));
        }
        x
    }

    fn point(&self, x: &[f64], q_deg: &[f64], p: &Vector3<f64>) -> Vector3<f64> {
        let n = self.revolute.len();
        let off = 6 * self.nominal.len();
        let mut t = Isometry3::identity();
        for (l, nom) in self.nominal.iter().enumerate() {
            let e = &x[6 * l..6 * l + 6];
            t = t
                * nom
                * Isometry3::new(Vector3::new(e[0], e[1], e[2]), Vector3::zeros())
                * Isometry3::new(Vector3::zeros(), Vector3::new(e[3], e[4], e[5]));
            if l < n {
                let (offset, scale) = (x[off + 2 * l], x[off + 2 * l + 1]);
                t = if self.revolute[l] {
                    let theta = offset + scale * q_deg[l] * DEG;
                    t * Isometry3::new(Vector3::zeros(), Vector3::z() * theta)
                } else {
                    t * Isometry3::new(Vector3::z() * (offset + scale * q_deg[l]), Vector3::zeros())
                };
            }
        }
        (t * nalgebra::Point3::from(*p)).coords
    }

    fn residuals(&self, x: &[f64], fixture: &Fixture, data: &Dataset) -> DVector<f64> {
        DVector::from_iterator(
            data.len(),
            (0..data.len()).map(|i| match data.reading(i).observation {
                Observation::BallBar {
                    chuck,
                    sphere,
                    length_mm,
                    ..
                } => {
                    let p = self.point(x, data.q(i), &fixture.spheres_mm[sphere]);
                    (length_mm - (p - fixture.chucks_mm[chuck]).norm()) / LVDT_MM
                }
                _ => unreachable!("ball-bar data only"),
            }),
        )
    }

    /// Gauss-Newton with a central-difference Jacobian; each step the minimum-norm solution of
    /// the column-scaled system with singular values below 1e-7 of the largest cut.
    fn fit(&self, model: &Model, fixture: &Fixture, data: &Dataset) -> Vec<f64> {
        let mut x = self.start(model);
        for _ in 0..12 {
            let r = self.residuals(&x, fixture, data);
            let mut jac = DMatrix::zeros(r.len(), x.len());
            for k in 0..x.len() {
                let h = 1e-6 * x[k].abs().max(1.0);
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[k] += h;
                xm[k] -= h;
                let d = (self.residuals(&xm, fixture, data) - self.residuals(&xp, fixture, data))
                    / (2.0 * h);
                jac.set_column(k, &d);
            }
            let norms: Vec<f64> = (0..x.len())
                .map(|k| jac.column(k).norm().max(1e-300))
                .collect();
            for k in 0..x.len() {
                let n = norms[k];
                jac.column_mut(k).scale_mut(1.0 / n);
            }
            let svd = jac.svd(true, true);
            let smax = svd.singular_values.max();
            let step = svd.solve(&r, 1e-7 * smax).unwrap();
            let mut size = 0.0;
            for k in 0..x.len() {
                x[k] += step[k] / norms[k];
                size += step[k] * step[k];
            }
            if size.sqrt() < 1e-10 {
                break;
            }
        }
        x
    }
}

#[test]
fn a_tilted_ur5_shoulder_is_recovered_to_the_noise_floor_as_well_as_an_independent_fit() {
    let nominal = ur5();
    let truth = tilted_ur5(5);
    let data = ballbar_data(&truth, 810, 5);
    let f = fit(&nominal, &truth, &data, &CalibrationOptions::default());
    assert_eq!(f.rank, 36);
    assert!(f.summary.usable, "{}", f.summary.usable_reason);
    assert!(
        f.summary.reduced_chi_square < 1.3,
        "chi2 {}",
        f.summary.reduced_chi_square
    );

    let reference = Reference::new(&nominal);
    let fixture = cell();
    let x = reference.fit(&nominal, &fixture, &data);
    let truth_ref = Reference::new(&truth);
    let x_truth = truth_ref.start(&truth);
    let held = random_configs(&nominal, 200, 99);
    let p = fixture.spheres_mm[0];
    let ref_sq: f64 = held
        .iter()
        .map(|q| (reference.point(&x, q, &p) - truth_ref.point(&x_truth, q, &p)).norm_squared())
        .sum();
    let ref_mm = (ref_sq / held.len() as f64).sqrt();
    let ref_cost = 0.5 * reference.residuals(&x, &fixture, &data).norm_squared();
    eprintln!(
        "kincal: {} iterations, held-out {:.5} mm (predicted {:.5}), cost {:.4}; reference: \
         held-out {ref_mm:.5} mm, cost {ref_cost:.4}",
        f.summary.iterations, f.held_out_mm, f.predicted_mm, f.summary.final_cost
    );
    // The noise floor: the fit's cost is the reference's, its error what its covariance predicts.
    assert!(f.summary.final_cost <= 1.0001 * ref_cost);
    assert!(
        f.held_out_mm <= 1.05 * ref_mm,
        "{} vs {ref_mm}",
        f.held_out_mm
    );
    assert!(f.held_out_mm < 3.0 * f.predicted_mm);
    assert!(f.held_out_mm < 0.03);
    // The FK of the calibrated model equals the reference fit's to well within the noise.
    let chain = Chain::new(&f.calibrated);
    let mut ws = Workspace::new(&chain);
    for q in held.iter().take(20) {
        let a = point_world_mm(&chain, &mut ws, q, &p);
        assert!((a - reference.point(&x, q, &p)).norm() < 0.2 * ref_mm.max(1e-3));
    }
}

// ---------------------------------------------------------------------------------------------
// Exact re-expressions of one robot.

/// A random 6R robot with one link written at the lock (`beta = 90` exactly), and the same robot
/// re-expressed: that link's frame turned 90 deg about its joint's axis and another's by a random
/// angle, both folded into the joint offsets.
fn robot_and_reexpression(seed: u64) -> (Model, Model) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let base = ur5();
    let mut p = base.params().to_vec();
    let stride = LINK_PARAMS + 2;
    for l in 1..base.n_links() {
        for k in 0..3 {
            p[stride * l + k] += rng.random_range(-60.0..60.0);
        }
        for k in 3..6 {
            p[stride * l + k] = rng.random_range(-170.0..170.0);
        }
        p[stride * l + 4] = rng.random_range(-60.0..60.0);
    }
    // L3 at the lock.
    p[stride * 2 + 4] = 90.0;
    let a = base.with_params(&p).unwrap();
    let mut q = p.clone();
    for (link, turn) in [(2usize, 90.0), (4, rng.random_range(-170.0..170.0))] {
        let s = stride * link;
        let l: [f64; 6] = p[s..s + 6].try_into().unwrap();
        let turned = Pose::from_link_params(&l).compose(&Pose {
            rotation: kincal::model::kinematics::rotation_zyx_deg(turn, 0.0, 0.0),
            translation_mm: Vector3::zeros(),
        });
        q[s..s + 6].copy_from_slice(&turned.to_link_params());
        q[s + 6] -= turn;
    }
    let b = base.with_params(&q).unwrap();
    assert!((b.link_params(2)[4] - 90.0).abs() > 1.0);
    (a, b)
}

#[test]
fn an_exact_re_expression_gives_the_same_rank_error_and_predicted_accuracy() {
    let (a, b) = robot_and_reexpression(21);
    let ca = Chain::new(&a);
    let cb = Chain::new(&b);
    let (mut wa, mut wb) = (Workspace::new(&ca), Workspace::new(&cb));
    for q in random_configs(&a, 20, 1) {
        let pa = point_world_mm(&ca, &mut wa, &q, &Vector3::new(10.0, 20.0, 30.0));
        let pb = point_world_mm(&cb, &mut wb, &q, &Vector3::new(10.0, 20.0, 30.0));
        assert!((pa - pb).norm() < 1e-9, "not the same robot");
    }
    let truth = perturb(&a, &ToleranceModel::default(), 4);
    let data = ballbar_data(&truth, 540, 4);
    let tight = CalibrationOptions {
        function_tolerance: 1e-15,
        gradient_tolerance: 1e-15,
        parameter_tolerance: 1e-15,
        ..CalibrationOptions::default()
    };
    let fa = fit(&a, &truth, &data, &tight);
    let fb = fit(&b, &truth, &data, &tight);
    eprintln!(
        "A: rank {} held-out {} predicted {} ({} iterations, {:?}); B: rank {} held-out {} \
         predicted {} ({} iterations, {:?})",
        fa.rank,
        fa.held_out_mm,
        fa.predicted_mm,
        fa.summary.iterations,
        fa.summary.termination,
        fb.rank,
        fb.held_out_mm,
        fb.predicted_mm,
        fb.summary.iterations,
        fb.summary.termination
    );
    assert_eq!(fa.rank, 36);
    assert_eq!(fa.rank, fb.rank);
    assert!(fa.summary.usable && fb.summary.usable);
    let rel = |x: f64, y: f64| (x - y).abs() / x.abs().max(y.abs());
    assert!(rel(fa.held_out_mm, fb.held_out_mm) < 1e-9);
    assert!(rel(fa.predicted_mm, fb.predicted_mm) < 1e-9);
}

#[test]
fn a_link_a_rounding_away_from_the_lock_converges_within_ten_iterations() {
    // A URDF that writes pi/2 as 1.571: beta = 90.0152, which ZYX extraction puts at 89.98479
    // with alpha and gamma turned by 180; set it to the 89.988.
    let mut nominal = ur5();
    let s = nominal.find_param("L2.beta").unwrap();
    let mut p = nominal.params().to_vec();
    p[s] = 89.988;
    nominal.set_params(&p).unwrap();
    for seed in [1, 2] {
        let truth = perturb(&nominal, &ToleranceModel::default(), seed);
        let data = ballbar_data(&truth, 540, seed);
        let f = fit(&nominal, &truth, &data, &CalibrationOptions::default());
        assert_eq!(f.rank, 36);
        assert!(
            f.summary.termination.is_converged(),
            "{:?}",
            f.summary.termination
        );
        assert!(
            f.summary.iterations <= 10,
            "{} iterations",
            f.summary.iterations
        );
        assert!(f.summary.usable, "{}", f.summary.usable_reason);
        assert!(f.held_out_mm < 0.05, "{} mm", f.held_out_mm);
    }
}

// ---------------------------------------------------------------------------------------------
// Sensor frames, poorly determined results, unseen columns.

/// `truth` with its base placed by `world_from_base` in front of L1.
fn placed(truth: &Model, world_from_base: &Pose) -> Model {
    let l1 = Pose::from_link_params(&truth.link_params(0));
    let mut p = truth.params().to_vec();
    p[..6].copy_from_slice(&world_from_base.compose(&l1).to_link_params());
    truth.with_params(&p).unwrap()
}

/// Readings of `truth` at random configurations: sphere positions (`poses == false`, three
/// spheres round-robin) or end-point poses, with Gaussian noise of `sigma_mm` / `sigma_deg`.
fn tracker_data(
    truth: &Model,
    configs: &[Vec<f64>],
    poses: bool,
    sigma_mm: f64,
    sigma_deg: f64,
    seed: u64,
) -> Dataset {
    use kincal::random::standard_normal;
    let fixture = cell();
    let chain = Chain::new(truth);
    let mut ws = Workspace::new(&chain);
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 1000);
    let mut data = Dataset::new(truth.n_joints());
    for (i, q) in configs.iter().enumerate() {
        let pose = kincal::forward_kinematics(&chain, &mut ws, q);
        let mut noise = |s: f64| Vector3::from_fn(|_, _| s * standard_normal(&mut rng));
        let observation = if poses {
            let r = nalgebra::Rotation3::from_scaled_axis(noise(sigma_deg * DEG))
                * nalgebra::Rotation3::from_matrix_unchecked(pose.rotation);
            Observation::Pose {
                position_mm: pose.translation_mm + noise(sigma_mm),
                rotation_vector_deg: r.scaled_axis() / DEG,
            }
        } else {
            let sphere = i % 3;
            Observation::Position {
                sphere,
                position_mm: pose.transform_point(&fixture.spheres_mm[sphere]) + noise(sigma_mm),
            }
        };
        data.push(
            q,
            kincal::Reading {
                pose_id: i as u64,
                observation,
            },
        );
    }
    data
}

#[test]
fn positions_in_a_sensor_frame_turned_120_deg_and_5_m_away_converge_with_defaults() {
    let nominal = ur5();
    let sensor_from_base = Pose {
        rotation: kincal::model::kinematics::rotation_zyx_deg(120.0, 15.0, -10.0),
        translation_mm: Vector3::new(5000.0, -800.0, 300.0),
    };
    let truth = placed(
        &perturb(&nominal, &ToleranceModel::default(), 6),
        &sensor_from_base,
    );
    let data = tracker_data(&truth, &random_configs(&truth, 300, 6), false, 0.01, 0.0, 6);
    let fixture = cell();
    let problem = Problem::new(&nominal, &fixture, &data, NoiseSigmas::default());
    let summary = calibrate(&problem, &CalibrationOptions::default()).unwrap();
    let placement = summary
        .sensor_placement
        .as_ref()
        .expect("a closed-form start");
    eprintln!("{placement:?}\n{}", summary.brief_report());
    assert!(placement.rotation_deg > 100.0 && placement.shift_mm > 4000.0);
    assert!(placement.rms_after_mm < 10.0, "{}", placement.rms_after_mm);
    assert!(
        summary.termination.is_converged(),
        "{:?}",
        summary.termination
    );
    assert!(summary.usable, "{}", summary.usable_reason);
    assert!(summary.iterations <= 10);
    let calibrated = nominal.with_params(&summary.params).unwrap();
    let held = random_configs(&nominal, 100, 98);
    let err = endpoint_position_errors(&truth, &calibrated, &fixture.spheres_mm[0], &held).unwrap();
    assert!(err.rms_mm < 0.02, "{} mm", err.rms_mm);
    // Without the closed-form start the same solve does not get there.
    let plain = calibrate(
        &problem,
        &CalibrationOptions {
            place_sensor_frame: false,
            ..CalibrationOptions::default()
        },
    )
    .unwrap();
    eprintln!("without: {}", plain.brief_report());
    assert!(summary.iterations < plain.iterations);
}

#[test]
fn a_few_camera_poses_of_a_ur10_are_poorly_determined() {
    let nominal = ur10();
    let truth = perturb(&nominal, &ToleranceModel::default(), 3);
    // 23 camera poses (0.5 mm, 0.1 deg) within 20 deg of one configuration, where the camera
    // sees the marker.
    let home = [0.0, -90.0, 90.0, -90.0, 90.0, 0.0];
    let configs: Vec<Vec<f64>> = random_configs(&nominal, 23, 3)
        .iter()
        .map(|q| {
            q.iter()
                .zip(home)
                .map(|(v, h)| h + v / 360.0 * 20.0)
                .collect()
        })
        .collect();
    let data = tracker_data(&truth, &configs, true, 0.5, 0.1, 3);
    let fixture = cell();
    let sigmas = NoiseSigmas {
        pose_position_mm: 0.5,
        pose_orientation_deg: 0.1,
        ..NoiseSigmas::default()
    };
    let problem = Problem::new(&nominal, &fixture, &data, sigmas);
    let report = calibrate_with_report(&problem, &WorkflowOptions::default()).unwrap();
    let summary = &report.summary;
    let e = report.predicted_workspace.as_ref().unwrap();
    eprintln!("{}\n{:?}", summary.usable_reason, &e.contributions_mm[..3]);
    assert!(summary.termination.is_converged());
    assert!(e.rms_mm > 1.0);
    // Where the camera saw it, the robot is well determined; away from there it is not.
    assert!(report.predicted_at_readings.as_ref().unwrap().rms_mm < 1.0);
    assert!(!summary.usable);
    assert!(summary.usable_reason.contains("poorly determined"));
    assert!(summary.usable_reason.contains(&e.contributions_mm[0].0));
    // A generous threshold accepts the same result.
    let loose = calibrate_with_report(
        &problem,
        &WorkflowOptions {
            max_predicted_error_mm: 1e3,
            ..WorkflowOptions::default()
        },
    )
    .unwrap();
    assert!(loose.summary.usable, "{}", loose.summary.usable_reason);
}

#[test]
fn unseen_is_judged_per_unit_not_across_units() {
    let model = ur5();
    let data = ballbar_data(&model, 300, 2);
    let fixture = cell();
    let problem = Problem::new(&model, &fixture, &data, sigmas());
    let opts = IdentifiabilityOptions {
        rank_tolerance: 1e-3,
        ..IdentifiabilityOptions::default()
    };
    let report = kincal::solve::identifiability::analyze(&problem, model.params(), &opts).unwrap();
    let unseen: Vec<&str> = report
        .combinations
        .iter()
        .filter(|c| c.unseen)
        .map(|c| c.fixed.name.as_str())
        .collect();
    assert!(unseen.is_empty(), "{unseen:?}");
}
