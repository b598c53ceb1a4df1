//! The unidirectional approach: an approached plan run with backlash reads as the robot with
//! every joint offset shifted by it (lengths from a forward kinematics written here), its
//! approach points inside the limits and the bar's travel, the files keep them, and its
//! calibration centred on the backlash leaves no backlash error.

use std::path::Path;
use std::sync::OnceLock;

use kincal::cell::plan::*;
use kincal::cell::predict::{Region, plate_centre_mm};
use kincal::cell::select::{self, SelectOptions, SelectSize, select_plan};
use kincal::cell::simulate::{NoiseModel, perturb, simulate};
use kincal::io::plan_csv::{read_plan_csv, write_plan_csv};
use kincal::io::urscript::{self, UrScriptOptions};
use kincal::measure::measurement::Observation;
use kincal::model::JointKind;
use kincal::paper::paper_tolerances;
use kincal::samples::{paper_fixture, puma560};
use kincal::*;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

const APPROACH_DEG: f64 = 1.0;

/// A small grid on every pairing, planned with the approach.
fn small() -> &'static (Plan, PlanReport, PlanOptions) {
    static PLAN: OnceLock<(Plan, PlanReport, PlanOptions)> = OnceLock::new();
    PLAN.get_or_init(|| {
        let opts = PlanOptions {
            latitudes_deg: linspace(15.0, 65.0, 4),
            longitudes_deg: linspace(130.0, 230.0, 6),
            approach_deg: APPROACH_DEG,
            ..PlanOptions::default()
        };
        let (plan, report) = plan_shells(&puma560(), &paper_fixture(), &opts).unwrap();
        (plan, report, opts)
    })
}

/// World position (mm) of `point` on the end-point frame: each link `Trans(x, y, z) Rz(alpha)
/// Ry(beta) Rx(gamma)`, each revolute joint `Rz(offset + scale q)` (the model's layout: 6 link
/// values then offset and scale, per joint; the last link has no joint).
fn own_fk(params: &[f64], q: &[f64], point: &Vector3<f64>) -> Vector3<f64> {
    let n = q.len();
    let mut world = Isometry3::identity();
    for l in 0..=n {
        let p = &params[8 * l..8 * l + 6];
        world *= Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_euler_angles(
                p[5].to_radians(),
                p[4].to_radians(),
                p[3].to_radians(),
            ),
        );
        if l < n {
            let theta = params[8 * l + 6] + params[8 * l + 7] * q[l];
            world *= UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta.to_radians());
        }
    }
    (world * Point3::from(*point)).coords
}

/// Every data point's last move turns every joint positively; the report counts the same.
fn assert_approached(plan: &Plan, report: &ApproachReport) {
    let mut approached = 0;
    for (i, p) in plan.points.iter().enumerate() {
        if p.kind == PointKind::Data
            && i > 0
            && plan.points[i - 1].q.iter().zip(&p.q).all(|(a, b)| b > a)
        {
            approached += 1;
        }
    }
    assert_eq!(approached, report.approached);
    assert_eq!(approached + report.unapproached, plan.n_data());
}

#[test]
fn approached_plan_reads_as_the_robot_with_offsets_shifted_by_the_backlash() {
    let (model, fixture) = (puma560(), paper_fixture());
    let (plan, report, opts) = small();
    assert_eq!(report.approach.unapproached, 0, "{:?}", report.approach);
    assert_approached(plan, &report.approach);
    let truth = perturb(&model, &paper_tolerances(), 3);
    let b = 0.01;
    let backlash = NoiseModel {
        backlash_deg: b,
        ..NoiseModel::none()
    };
    // The links lag their encoders by b: every offset lowered by scale * b.
    let mut shifted = truth.params().to_vec();
    for j in 0..model.n_joints() {
        assert_eq!(model.joints()[j].kind, JointKind::Revolute);
        shifted[8 * j + 6] -= shifted[8 * j + 7] * b;
    }
    let worst = |plan: &Plan| {
        let run = simulate(&truth, &fixture, plan, &backlash, 7).unwrap();
        assert_eq!(run.data.len(), plan.n_data());
        (0..run.data.len())
            .map(|i| {
                let r = run.data.reading(i);
                let Observation::BallBar {
                    chuck,
                    sphere,
                    length_mm,
                    ..
                } = r.observation
                else {
                    unreachable!()
                };
                let q = &plan.points[r.pose_id as usize].q;
                assert_eq!(run.data.q(i), q.as_slice(), "no noise: logged = commanded");
                let want = (own_fk(&shifted, q, &fixture.spheres_mm[sphere])
                    - fixture.chucks_mm[chuck])
                    .norm();
                (length_mm - want).abs()
            })
            .fold(0.0, f64::max)
    };
    assert!(worst(plan) < 1e-9, "{}", worst(plan));
    // Without the approach the backlash's sign follows the path: not an offset.
    let plain = PlanOptions {
        approach_deg: 0.0,
        ..opts.clone()
    };
    let (unapproached, _) = plan_shells(&model, &fixture, &plain).unwrap();
    assert!(worst(&unapproached) > 1e-4, "{}", worst(&unapproached));
}

#[test]
fn approach_points_keep_the_limits_and_the_bar_in_travel() {
    let (model, fixture) = (puma560(), paper_fixture());
    let (plan, report, opts) = small();
    let params = model.params();
    let bar = &fixture.bars[opts.bar];
    let (lo, hi) = (
        bar.min_length_mm() + opts.travel_margin_mm,
        bar.max_length_mm() - opts.travel_margin_mm,
    );
    assert_eq!(report.approach.approached, plan.n_data());
    for (i, p) in plan.points.iter().enumerate() {
        for (v, j) in p.q.iter().zip(model.joints()) {
            assert!(
                *v >= j.lower + 0.5 * opts.joint_limit_margin - 1e-9
                    && *v <= j.upper - 0.5 * opts.joint_limit_margin + 1e-9,
                "point {i}: {v} outside joint {} [{}, {}]",
                j.name,
                j.lower,
                j.upper
            );
        }
        // Every move within a pairing, the approach's among them: the bar stays in travel.
        let Some(next) = plan.points.get(i + 1) else {
            continue;
        };
        if (next.chuck, next.sphere) != (p.chuck, p.sphere) {
            continue;
        }
        let (chuck, sphere) = (fixture.chucks_mm[p.chuck], fixture.spheres_mm[p.sphere]);
        for s in 0..=20 {
            let t = s as f64 / 20.0;
            let q: Vec<f64> =
                p.q.iter()
                    .zip(&next.q)
                    .map(|(a, b)| a + (b - a) * t)
                    .collect();
            let length = (own_fk(params, &q, &sphere) - chuck).norm();
            assert!(
                (lo - 1e-6..=hi + 1e-6).contains(&length),
                "move {i}: bar at {length} mm"
            );
        }
    }
    assert_eq!(report.approach.via_points, plan.n_via() - report.via_points);
}

#[test]
fn plan_files_keep_the_approach_points() {
    let (model, fixture) = (puma560(), paper_fixture());
    let (plan, _, _) = small();
    let mut csv = Vec::new();
    write_plan_csv(plan, &model, &mut csv).unwrap();
    let back = read_plan_csv(csv.as_slice(), "plan.csv", &model, &fixture).unwrap();
    assert_eq!(back.points.len(), plan.points.len());
    for (a, b) in back.points.iter().zip(&plan.points) {
        assert_eq!((a.kind, &a.q), (b.kind, &b.q));
    }
    let text =
        urscript::write_urscript(plan, &model, &fixture, &UrScriptOptions::default()).unwrap();
    let moves = urscript::parse_urscript_moves(&text, Path::new("plan.script")).unwrap();
    assert_eq!(moves.len(), plan.points.len());
    for (m, p) in moves.iter().zip(&plan.points) {
        assert_eq!((m.kind, &m.q_deg), (p.kind, &p.q));
    }
}

#[test]
fn bad_approach_angles_are_refused() {
    let (model, fixture) = (puma560(), paper_fixture());
    for a in [-1.0, f64::NAN, f64::INFINITY, 1e3] {
        let opts = PlanOptions {
            approach_deg: a,
            ..PlanOptions::default()
        };
        let e = plan_shells(&model, &fixture, &opts).unwrap_err();
        assert!(e.to_string().contains("approach_deg"), "{e}");
    }
}

/// The backlash alone on the nominal robot: an approached plan's calibration, centred on the
/// backlash, is the robot itself; not centred, it is off by the shifted offsets. A selection
/// from an approached pool is approached too.
#[test]
fn centred_calibration_of_an_approached_plan_has_no_backlash_error() {
    let (model, fixture) = (puma560(), paper_fixture());
    let (plan, _, opts) = small();
    let region = Region::random(&model, &fixture, 60, 20.0, plate_centre_mm(&fixture), 3);
    let sigmas = NoiseSigmas::default();
    let b = 0.01;
    let error = |centred| {
        select::backlash_error_mm(&model, &fixture, sigmas, plan, &region, b, centred)
            .unwrap()
            .unwrap()
    };
    assert!(error(true) < 1e-4, "{}", error(true));
    assert!(error(false) > 0.05, "{}", error(false));
    let pool = PlanOptions {
        orientations_per_point: 3,
        approach_deg: 0.0,
        ..opts.clone()
    };
    let (candidates, _) = plan_shells(&model, &fixture, &pool).unwrap();
    let sel = SelectOptions {
        size: SelectSize::Readings(30),
        restarts: 2,
        backlash_deg: b,
        ..SelectOptions::default()
    };
    let approached = PlanOptions {
        approach_deg: APPROACH_DEG,
        ..pool
    };
    let (chosen, report) = select_plan(
        &model,
        &fixture,
        sigmas,
        &candidates,
        &approached,
        &region,
        &sel,
    )
    .unwrap();
    assert_eq!(chosen.n_data(), 30);
    assert_approached(&chosen, &report.reconnect.approach);
    let want = select::backlash_error_mm(&model, &fixture, sigmas, &chosen, &region, b, true)
        .unwrap()
        .unwrap();
    assert!((report.backlash_error_mm - want).abs() < 1e-12);
}
