//! Stations and fixture points as unknowns: exact derivatives, unknown chucks of a ball-bar
//! fixture, several tracker set-ups with unknown frames, the closed-form start and the gauge.

mod common;

use common::random_q_within;
use kincal::cell::simulate::perturb;
use kincal::measure::stations::{Socket, Station, Stations, rotation_from_vector_deg};
use kincal::model::kinematics::{Chain, DEG, Pose, Workspace, forward_kinematics, rotation_vector};
use kincal::paper::paper_tolerances;
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::calibration::{WorkflowOptions, calibrate_with_report};
use kincal::solve::gauge::world_gauge;
use kincal::solve::start::{closed_form_starts, kabsch};
use kincal::solve::validate::endpoint_position_errors;
use kincal::{Dataset, Model, NoiseSigmas, Observation, Problem, Reading};
use nalgebra::{Matrix3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller, written here so the test does not lean on the library's sampler.
    let (u, v): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random_range(0.0..1.0));
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

fn station(name: &str, frame: Pose, unknown: bool) -> Station {
    Station {
        name: name.into(),
        world_from_station: frame,
        unknown,
    }
}

fn frame(t: [f64; 3], w_deg: [f64; 3]) -> Pose {
    Pose {
        rotation: rotation_from_vector_deg(&Vector3::from(w_deg)),
        translation_mm: Vector3::from(t),
    }
}

#[test]
fn station_jacobians_match_central_differences_in_the_local_chart() {
    let model = puma560();
    let fixture = paper_fixture();
    let sockets = vec![
        Socket {
            station: 1,
            id: 0,
            position_mm: Vector3::new(300.0, 100.0, 50.0),
            unknown: true,
        },
        Socket {
            station: 1,
            id: 1,
            position_mm: Vector3::new(340.0, 120.0, 40.0),
            unknown: true,
        },
    ];
    let stations = Stations::new(
        vec![
            station("world", Pose::identity(), false),
            station(
                "t2",
                frame([100.0, 50.0, -30.0], [10.0, -20.0, 170.0]),
                true,
            ),
        ],
        sockets,
        vec![true, false, true],
        vec![false, true, false],
    )
    .unwrap();
    let mut data = Dataset::new(6);
    let q = [20.0, -40.0, 30.0, 15.0, 40.0, -60.0];
    let obs = [
        Observation::BallBar {
            chuck: 0,
            sphere: 1,
            bar: 1,
            length_mm: 600.0,
        },
        Observation::Position {
            sphere: 1,
            position_mm: Vector3::new(100.0, -200.0, 300.0),
        },
        Observation::Socket {
            sphere: 1,
            socket: 1,
        },
        Observation::Distance {
            a: 0,
            b: 1,
            length_mm: 50.0,
            sigma_mm: 0.1,
        },
    ];
    for o in obs {
        // The world station has no sockets: only ball-bar and position rows there.
        if matches!(
            o,
            Observation::BallBar { .. } | Observation::Position { .. }
        ) {
            let r = Reading {
                pose_id: 0,
                observation: o,
            };
            data.push_at_station(&q, r, "world");
        }
        let r = Reading {
            pose_id: 1,
            observation: o,
        };
        data.push_at_station(&q, r, "t2");
    }
    let problem0 = Problem {
        identify_bar_offsets: true,
        stations: Some(&stations),
        ..Problem::new(&model, &fixture, &data, NoiseSigmas::default())
    };
    let unknowns = problem0.unknowns();
    let chuck = unknowns.find("chuck1.x_mm").unwrap();
    data.push_at_station(
        &q,
        Reading {
            pose_id: 2,
            observation: Observation::Prior {
                unknown: chuck,
                value: 0.3,
                sigma: 0.05,
            },
        },
        "world",
    );
    let problem = Problem {
        identify_bar_offsets: true,
        stations: Some(&stations),
        ..Problem::new(&model, &fixture, &data, NoiseSigmas::default())
    };
    let mut p = problem.initial_params();
    p[model.n_params() + 1] = 0.2; // a bar offset
    problem.check(&p).unwrap();
    let np = problem.n_params();
    let eval = |params: &[f64], jac: bool| {
        let chain = problem.chain(params);
        let mut ws = Workspace::new(&chain);
        let mut r = Vec::new();
        let mut j = Vec::new();
        problem.evaluate_rows(
            &chain,
            &mut ws,
            params,
            0..data.len(),
            &mut r,
            jac.then_some(&mut j),
        );
        (r, j)
    };
    let (r0, jac) = eval(&p, true);
    assert_eq!(r0.len(), data.n_residuals());
    assert_eq!(jac.len(), r0.len() * np);
    let mut checked_station_cols = 0;
    for col in 0..np {
        let h = 1e-5 * p[col].abs().max(1.0);
        let shifted = |d: f64| {
            let mut t = p.clone();
            t[col] += d;
            problem.retract(&p, &mut t);
            eval(&t, false).0
        };
        let (rp, rm) = (shifted(h), shifted(-h));
        for row in 0..r0.len() {
            let numeric = -(rp[row] - rm[row]) / (2.0 * h);
            let analytic = jac[row * np + col];
            let scale = jac[row * np..(row + 1) * np]
                .iter()
                .fold(1.0f64, |m, v| m.max(v.abs()));
            assert!(
                (analytic - numeric).abs() / scale < 1e-6,
                "row {row} {}: {analytic} vs {numeric}",
                problem.param_name(col)
            );
        }
        if col >= problem.first_station_column() {
            checked_station_cols += 1;
        }
    }
    // 6 frame + 2 chucks + 1 sphere + 2 sockets.
    assert_eq!(checked_station_cols, 6 + 6 + 3 + 6);
}

#[test]
fn kabsch_recovers_a_known_rigid_motion() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let truth = frame([10.0, -400.0, 25.0], [40.0, -100.0, 60.0]);
    let from: Vec<Vector3<f64>> = (0..20)
        .map(|_| Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * 300.0)
        .collect();
    let to: Vec<Vector3<f64>> = from.iter().map(|p| truth.transform_point(p)).collect();
    let got = kabsch(&from, &to).unwrap();
    assert!((got.rotation - truth.rotation).norm() < 1e-12);
    assert!((got.translation_mm - truth.translation_mm).norm() < 1e-9);
    // Collinear points leave the rotation about their line free.
    let line: Vec<Vector3<f64>> = (0..5).map(|k| Vector3::x() * k as f64).collect();
    assert!(kabsch(&line, &line).is_none());
}

/// Ball-bar readings of `truth` on a fixture with chucks `chucks`, at random configurations,
/// round-robin over the chuck/sphere pairings, with 0.02 mm of length noise.
fn ballbar_data(truth: &Model, chucks: &[Vector3<f64>], n: usize, seed: u64) -> Dataset {
    let fixture = paper_fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let chain = Chain::new(truth);
    let mut ws = Workspace::new(&chain);
    let mut data = Dataset::new(6);
    for i in 0..n {
        let q = random_q_within(truth, &mut rng, 170.0);
        let (chuck, sphere) = (i % 3, (i / 3) % 3);
        let p =
            forward_kinematics(&chain, &mut ws, &q).transform_point(&fixture.spheres_mm[sphere]);
        let length_mm = (p - chucks[chuck]).norm() + 0.02 * gauss(&mut rng);
        data.push(
            &q,
            Reading {
                pose_id: i as u64,
                observation: Observation::BallBar {
                    chuck,
                    sphere,
                    bar: 0,
                    length_mm,
                },
            },
        );
    }
    data
}

fn held_out_rms(a: &Model, b: &Model, seed: u64) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let qs: Vec<Vec<f64>> = (0..300)
        .map(|_| random_q_within(a, &mut rng, 170.0))
        .collect();
    endpoint_position_errors(a, b, &paper_fixture().spheres_mm[0], &qs)
        .unwrap()
        .rms_mm
}

#[test]
fn unknown_chucks_are_recovered_and_beat_known_but_wrong_chucks() {
    let nominal = puma560();
    let truth = perturb(&nominal, &paper_tolerances(), 11);
    let fixture = paper_fixture();
    // The true chucks are 0.5 mm from nominal in the coordinates the convention leaves free
    // (any triangle can be placed so that the six held coordinates take their nominal values,
    // so this is no loss of generality: it only picks the world frame).
    let mut true_chucks = fixture.chucks_mm.clone();
    true_chucks[1].x += 0.5;
    true_chucks[2].x -= 0.5 / 2f64.sqrt();
    true_chucks[2].y += 0.5 / 2f64.sqrt();
    let data = ballbar_data(&truth, &true_chucks, 900, 12);
    let sigmas = NoiseSigmas {
        ballbar_mm: 0.02,
        ..NoiseSigmas::default()
    };
    let options = WorkflowOptions::default();

    // Chucks unknown.
    let stations = Stations::new(
        vec![station("world", Pose::identity(), false)],
        vec![],
        vec![true; 3],
        vec![],
    )
    .unwrap();
    let problem = Problem {
        stations: Some(&stations),
        ..Problem::new(&nominal, &fixture, &data, sigmas)
    };
    let gauge = world_gauge(&problem).expect("every chuck unknown: the world is not seen");
    assert_eq!(gauge.dimension, 6);
    assert_eq!(
        gauge.fixed,
        [
            "chuck1.x_mm",
            "chuck1.y_mm",
            "chuck1.z_mm",
            "chuck2.y_mm",
            "chuck2.z_mm",
            "chuck3.z_mm"
        ]
    );
    let report = calibrate_with_report(&problem, &options).unwrap();
    assert!(report.summary.usable, "{}", report.summary.usable_reason);
    let ident = report.identifiability.as_ref().unwrap();
    assert!(ident.gauge.is_some());
    // 36 robot directions (ball-bar data) + 9 chuck coordinates - 6 of the world frame.
    assert_eq!(ident.rank, 39);
    let calibrated = report.calibrated_model(&nominal).unwrap();
    let p = &report.summary.params;
    let c0 = problem.first_station_column();
    for (k, c) in true_chucks.iter().enumerate() {
        let got = Vector3::new(p[c0 + 3 * k], p[c0 + 3 * k + 1], p[c0 + 3 * k + 2]);
        assert!(
            (got - c).norm() < 0.03,
            "chuck {}: {got:?} vs truth {c:?}",
            k + 1
        );
    }
    let unknown_err = held_out_rms(&truth, &calibrated, 13);

    // Chucks known and right: the noise floor.
    let plain = Problem::new(&nominal, &fixture, &data, sigmas);
    let right_fixture = kincal::Fixture {
        chucks_mm: true_chucks.clone(),
        ..fixture.clone()
    };
    let right = Problem::new(&nominal, &right_fixture, &data, sigmas);
    let floor = calibrate_with_report(&right, &options).unwrap();
    let floor_err = held_out_rms(&truth, &floor.calibrated_model(&nominal).unwrap(), 13);

    // Chucks known but wrong (nominal).
    let wrong = calibrate_with_report(&plain, &options).unwrap();
    let wrong_err = held_out_rms(&truth, &wrong.calibrated_model(&nominal).unwrap(), 13);
    let before = held_out_rms(&truth, &nominal, 13);
    eprintln!(
        "held-out end-point RMS: nominal {before:.3} mm, chucks known-but-wrong {wrong_err:.3} mm, \
         chucks unknown {unknown_err:.3} mm, chucks known and right {floor_err:.3} mm"
    );
    assert!(
        unknown_err < 1.5 * floor_err + 0.01,
        "{unknown_err} vs floor {floor_err}"
    );
    assert!(
        wrong_err > 3.0 * unknown_err,
        "{wrong_err} vs {unknown_err}"
    );
}

/// Position readings (station frames, 0.01 mm noise) of `truth` at random configurations,
/// reading `i` at station `i % frames.len()`.
fn tracker_data(truth: &Model, frames: &[Pose], n: usize, seed: u64) -> Dataset {
    let fixture = paper_fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let chain = Chain::new(truth);
    let mut ws = Workspace::new(&chain);
    let mut data = Dataset::new(6);
    for i in 0..n {
        let q = random_q_within(truth, &mut rng, 170.0);
        let p = forward_kinematics(&chain, &mut ws, &q).transform_point(&fixture.spheres_mm[0]);
        let s = i % frames.len();
        let noise = Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * 0.01;
        let position_mm = frames[s].inverse().transform_point(&p) + noise;
        data.push_at_station(
            &q,
            Reading {
                pose_id: i as u64,
                observation: Observation::Position {
                    sphere: 0,
                    position_mm,
                },
            },
            &format!("t{}", s + 1),
        );
    }
    data
}

/// Calibrates from tracker data with every station frame unknown (started in closed form);
/// returns the held-out end-point RMS against the truth expressed in the held first station's
/// frame, and the largest station frame error (mm over the points of the work space).
fn tracker_case(truth: &Model, frames: &[Pose]) -> (f64, f64) {
    let nominal = puma560();
    let fixture = paper_fixture();
    let data = tracker_data(truth, frames, 1200, 21);
    let mut stations = Stations::new(
        (0..frames.len())
            .map(|s| station(&format!("t{}", s + 1), Pose::identity(), true))
            .collect(),
        vec![],
        vec![],
        vec![],
    )
    .unwrap();
    closed_form_starts(&nominal, &fixture, &data, &mut stations);
    // The start is near the truth already (the nominal robot is within a few mm).
    for (s, f) in frames.iter().enumerate() {
        let start = &stations.stations()[s].world_from_station;
        assert!((start.translation_mm - f.translation_mm).norm() < 20.0);
        assert!((start.rotation - f.rotation).norm() < 0.02);
    }
    let problem = Problem {
        stations: Some(&stations),
        ..Problem::new(&nominal, &fixture, &data, NoiseSigmas::default())
    };
    let gauge = world_gauge(&problem).unwrap();
    assert_eq!(gauge.fixed[0], "station.t1.x_mm");
    let report = calibrate_with_report(&problem, &WorkflowOptions::default()).unwrap();
    assert!(report.summary.usable, "{}", report.summary.usable_reason);
    let calibrated = report.calibrated_model(&nominal).unwrap();
    // The world of the solution is the held start of station 1, F: its points are F T1^-1
    // of the truth's.
    let held = stations.stations()[0].world_from_station;
    let to_solution = held.compose(&frames[0].inverse());
    let chain_t = Chain::new(truth);
    let chain_c = Chain::new(&calibrated);
    let (mut wt, mut wc) = (Workspace::new(&chain_t), Workspace::new(&chain_c));
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let e = fixture.spheres_mm[0];
    let mut sum = 0.0;
    let n = 300;
    for _ in 0..n {
        let q = random_q_within(truth, &mut rng, 170.0);
        let pt = to_solution
            .transform_point(&forward_kinematics(&chain_t, &mut wt, &q).transform_point(&e));
        let pc = forward_kinematics(&chain_c, &mut wc, &q).transform_point(&e);
        sum += (pt - pc).norm_squared();
    }
    // Station frames: the solution's against the truth's in the solution's world.
    let state = problem.cell_state(&report.summary.params).unwrap();
    let mut frame_err: f64 = 0.0;
    for (s, f) in frames.iter().enumerate() {
        let want = to_solution.compose(f);
        let got = state.world_from_station[s];
        for corner in [
            Vector3::new(500.0, 0.0, 0.0),
            Vector3::new(0.0, 500.0, 300.0),
        ] {
            frame_err = frame_err
                .max((want.transform_point(&corner) - got.transform_point(&corner)).norm());
        }
    }
    ((sum / n as f64).sqrt(), frame_err)
}

#[test]
fn three_unknown_tracker_stations_predict_as_well_as_one() {
    let truth = perturb(&puma560(), &paper_tolerances(), 31);
    let frames = [
        frame([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
        frame([1500.0, -300.0, 100.0], [3.0, -2.0, 120.0]),
        frame([-200.0, 1800.0, -50.0], [-1.0, 4.0, -150.0]),
    ];
    let (three, frame_err) = tracker_case(&truth, &frames);
    let (one, _) = tracker_case(&truth, &frames[..1]);
    eprintln!(
        "held-out end-point RMS, 1200 positions: one station {one:.4} mm, three unknown stations \
         {three:.4} mm; station frames within {frame_err:.4} mm"
    );
    // Both at the noise floor (0.01 mm per axis); the world of the three-station solve is
    // station 1's frame, which only a third of the readings see, hence a little above.
    assert!(one < 0.005 && three < 0.005, "{one} {three}");
    assert!(three < 1.6 * one && one < 1.6 * three, "{three} vs {one}");
    assert!(frame_err < 0.05, "{frame_err}");
}

#[test]
fn known_frames_and_points_leave_no_gauge() {
    let model = puma560();
    let fixture = paper_fixture();
    let data = ballbar_data(&model, &fixture.chucks_mm, 30, 1);
    let stations = Stations::new(
        vec![station("world", Pose::identity(), false)],
        vec![],
        vec![false, true, true],
        vec![],
    )
    .unwrap();
    let problem = Problem {
        stations: Some(&stations),
        ..Problem::new(&model, &fixture, &data, NoiseSigmas::default())
    };
    assert!(world_gauge(&problem).is_none());
    // An unused rotation check of the helper: a rotation vector's matrix is orthonormal.
    let r = rotation_from_vector_deg(&Vector3::new(30.0, 40.0, 50.0));
    assert!((r * r.transpose() - Matrix3::identity()).norm() < 1e-12);
    assert!((rotation_vector(&r) / DEG - Vector3::new(30.0, 40.0, 50.0)).norm() < 1e-9);
}
