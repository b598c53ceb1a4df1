//! Real data: a Franka Panda with the MUKCa socket tool (tests/data/mukca, MIT licence, see
//! its README). Nominal figures against the data set's own reference values, calibration on one
//! placement predicting the others, and calibration on several placements.

use std::path::{Path, PathBuf};

use kincal::io::mukca::{MukcaImport, MukcaOptions, import_mukca};
use kincal::io::urdf::{ImportOptions, read_urdf};
use kincal::measure::stations::Stations;
use kincal::model::kinematics::{Chain, Workspace, forward_kinematics};
use kincal::solve::calibration::{WorkflowOptions, calibrate_with_report};
use kincal::solve::sockets::{StationSocketFigures, fit_stations, socket_figures};
use kincal::solve::start::closed_form_starts;
use kincal::{Dataset, Model, Problem};
use nalgebra::Vector3;

const PLACEMENTS: [&str; 3] = ["back-high", "front", "right"];

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mukca")
}

/// The nominal model of `urdf` (in the data folder) up to the ball.
fn nominal(urdf: &str) -> Model {
    let options = ImportOptions {
        tip_link: Some("ball_link".into()),
        ..ImportOptions::default()
    };
    read_urdf(&dir().join(urdf), &options).unwrap().model
}

fn panda() -> Model {
    nominal("panda.urdf")
}

/// `placements` of the robot folder `robot` (`panda_1`, `panda_1_with_sensor`).
fn import_in(robot: &str, placements: &[&str]) -> MukcaImport {
    let folders: Vec<PathBuf> = placements
        .iter()
        .map(|p| dir().join(robot).join(p))
        .collect();
    import_mukca(&folders, 7, &MukcaOptions::default()).unwrap()
}

fn import(placements: &[&str]) -> MukcaImport {
    import_in("panda_1", placements)
}

/// Calibrates `nominal` on `placements` with the workflow's defaults; returns the model.
fn calibrate_on(nominal: &Model, placements: &[&str]) -> Model {
    calibrate_in("panda_1", nominal, placements)
}

fn calibrate_in(robot: &str, nominal: &Model, placements: &[&str]) -> Model {
    let imp = import_in(robot, placements);
    let fixture = &imp.fixture.fixture;
    let mut stations = imp
        .fixture
        .stations
        .for_data(&imp.data, fixture.chucks_mm.len(), fixture.spheres_mm.len())
        .unwrap();
    closed_form_starts(nominal, fixture, &imp.data, &mut stations);
    let problem = Problem {
        stations: Some(&stations),
        ..Problem::new(nominal, fixture, &imp.data, imp.fixture.sigmas)
    };
    // The CLI's iteration limit for socket data: one placement leaves a long, flat valley.
    let mut wo = WorkflowOptions::default();
    wo.solver.max_iterations = 1000;
    let report = calibrate_with_report(&problem, &wo).unwrap();
    assert!(
        report.summary.usable,
        "{placements:?}: {}",
        report.summary.usable_reason
    );
    // The sockets' place is unknown: the base-frame prediction is a caveat, not the verdict.
    let ws = report.predicted_workspace.as_ref().unwrap();
    assert_eq!(
        ws.rms_mm > wo.max_predicted_error_mm,
        report
            .summary
            .usable_reason
            .contains("caveat: the world frame is not seen"),
        "{placements:?}: {}",
        report.summary.usable_reason
    );
    let ident = report.identifiability.as_ref().unwrap();
    let gauge = ident
        .gauge
        .as_ref()
        .expect("every socket unknown: the world is not seen");
    assert_eq!(gauge.fixed.len(), 6);
    assert!(gauge.fixed.iter().all(|n| n.starts_with("L1.")));
    report.calibrated_model(nominal).unwrap()
}

fn figures(model: &Model, placement: &str) -> StationSocketFigures {
    figures_in("panda_1", model, placement)
}

fn figures_in(robot: &str, model: &Model, placement: &str) -> StationSocketFigures {
    let imp = import_in(robot, &[placement]);
    let mut f = socket_figures(model, &imp.fixture.fixture, &imp.data);
    assert_eq!(f.len(), 1);
    f.remove(0)
}

/// The consistency computed here, apart from the library: FK of the ball, means, RMS.
fn reference_consistency(model: &Model, data: &Dataset) -> f64 {
    let chain = Chain::new(model);
    let mut ws = Workspace::new(&chain);
    let mut by_socket: [Vec<Vector3<f64>>; 2] = Default::default();
    for i in 0..data.len() {
        if let kincal::Observation::Socket { socket, .. } = data.reading(i).observation {
            by_socket[socket].push(forward_kinematics(&chain, &mut ws, data.q(i)).translation_mm);
        }
    }
    let mut sq = 0.0;
    let mut n = 0;
    for list in &by_socket {
        let m: Vector3<f64> = list.iter().sum::<Vector3<f64>>() / list.len() as f64;
        sq += list.iter().map(|p| (p - m).norm_squared()).sum::<f64>();
        n += list.len();
    }
    (sq / n as f64).sqrt()
}

#[test]
fn nominal_figures_match_the_data_sets_reference_values() {
    let nominal = panda();
    // The data set's README: nominal panda.urdf, all rows.
    let want = [(8.160, 3.306), (10.784, 2.156), (8.990, 2.209)];
    for (p, (consistency, distance)) in PLACEMENTS.iter().zip(want) {
        let f = figures(&nominal, p);
        assert!((f.consistency_mm - consistency).abs() < 1e-3, "{p}: {f:?}");
        assert!(
            (f.distance_error_mm.unwrap() - distance).abs() < 1e-3,
            "{p}: {f:?}"
        );
        let imp = import(&[p]);
        assert!((reference_consistency(&nominal, &imp.data) - f.consistency_mm).abs() < 1e-9);
        assert_eq!(f.sockets.len(), 2);
    }
}

#[test]
fn one_placement_predicts_the_others_and_all_placements_do_better() {
    let nominal = panda();
    let one = calibrate_on(&nominal, &["front"]);
    let all = calibrate_on(&nominal, &PLACEMENTS);
    for p in PLACEMENTS {
        let (n, o, a) = (figures(&nominal, p), figures(&one, p), figures(&all, p));
        eprintln!(
            "{p:<10} consistency / distance error (mm): nominal {:.3} / {:.3}, trained on front \
             {:.3} / {:.3}, trained on all three {:.3} / {:.3}",
            n.consistency_mm,
            n.distance_error_mm.unwrap(),
            o.consistency_mm,
            o.distance_error_mm.unwrap(),
            a.consistency_mm,
            a.distance_error_mm.unwrap()
        );
        // Held out or not, calibration must beat the nominal model clearly.
        assert!(o.consistency_mm < 0.3 * n.consistency_mm, "{p}: {o:?}");
        assert!(a.consistency_mm < 0.3 * n.consistency_mm, "{p}: {a:?}");
        assert!(a.distance_error_mm.unwrap() < 0.5 * n.distance_error_mm.unwrap());
        if p != "front" {
            assert!(a.consistency_mm < o.consistency_mm, "{p}: {a:?} vs {o:?}");
        }
    }
}

#[test]
fn held_out_placements_refit_only_their_sockets() {
    let nominal = panda();
    let one = calibrate_on(&nominal, &["front"]);
    let imp = import(&["right"]);
    let fixture = &imp.fixture.fixture;
    let mut stations: Stations = imp.fixture.stations.for_data(&imp.data, 0, 1).unwrap();
    closed_form_starts(&one, fixture, &imp.data, &mut stations);
    let problem = Problem {
        stations: Some(&stations),
        ..Problem::new(&one, fixture, &imp.data, imp.fixture.sigmas)
    };
    let fit = fit_stations(&problem).unwrap();
    // The robot did not move.
    let np = one.n_params();
    assert_eq!(&fit.params[..np], one.params());
    assert_eq!(fit.n_free, 6);
    // Socket estimates: the means of the seated positions, pulled towards 50 mm apart.
    let f = figures(&one, "right");
    let c0 = problem.first_station_column();
    let s0 = Vector3::new(fit.params[c0], fit.params[c0 + 1], fit.params[c0 + 2]);
    let s1 = Vector3::new(fit.params[c0 + 3], fit.params[c0 + 4], fit.params[c0 + 5]);
    let d = (s0 - s1).norm();
    let m = f.distance_mm.unwrap();
    assert!(
        (d - 50.0).abs() <= (m - 50.0).abs() + 1e-9,
        "{d} vs means {m}"
    );
}

/// The same robot with a force sensor between flange and hand (`panda_plus_bota.urdf`):
/// the data set's nominal figures, and one placement predicting the other.
#[test]
fn the_panda_with_a_sensor_calibrated_on_one_placement_predicts_the_other() {
    let robot = "panda_1_with_sensor";
    let nominal = nominal("panda_plus_bota.urdf");
    // The data set's README: nominal panda_plus_bota.urdf, all rows.
    for (p, (consistency, distance)) in [("front", (10.424, 1.199)), ("left", (11.284, 2.253))] {
        let f = figures_in(robot, &nominal, p);
        assert!((f.consistency_mm - consistency).abs() < 1e-3, "{p}: {f:?}");
        assert!(
            (f.distance_error_mm.unwrap() - distance).abs() < 1e-3,
            "{p}: {f:?}"
        );
        let imp = import_in(robot, &[p]);
        assert!((reference_consistency(&nominal, &imp.data) - f.consistency_mm).abs() < 1e-9);
    }
    let front = calibrate_in(robot, &nominal, &["front"]);
    for p in ["front", "left"] {
        let (n, c) = (figures_in(robot, &nominal, p), figures_in(robot, &front, p));
        eprintln!(
            "{p:<6} consistency / distance error (mm): nominal {:.3} / {:.3}, trained on front \
             {:.3} / {:.3}",
            n.consistency_mm,
            n.distance_error_mm.unwrap(),
            c.consistency_mm,
            c.distance_error_mm.unwrap()
        );
        assert!(c.consistency_mm < 0.3 * n.consistency_mm, "{p}: {c:?}");
        assert!(
            c.distance_error_mm.unwrap() < 0.5 * n.distance_error_mm.unwrap(),
            "{p}: {c:?}"
        );
    }
}
