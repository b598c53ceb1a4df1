//! The calibration cell: shell plans, the simulated robot and a calibration that recovers it.

mod common;

use std::sync::OnceLock;

use kincal::cell::plan::*;
use kincal::cell::simulate::*;
use kincal::io::plan_csv::{read_plan_csv, write_plan_csv};
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::{identifiability, uncertainty, validate};
use kincal::*;

/// The default plans on both bars, computed once for all tests.
fn plans() -> &'static [(Plan, PlanReport); 2] {
    static PLANS: OnceLock<[(Plan, PlanReport); 2]> = OnceLock::new();
    PLANS.get_or_init(|| {
        let (model, fixture) = (puma560(), paper_fixture());
        [0, 1].map(|bar| {
            plan_shells(
                &model,
                &fixture,
                &PlanOptions {
                    bar,
                    ..PlanOptions::default()
                },
            )
            .expect("the default plan is valid")
        })
    })
}

#[test]
fn nine_pairings_on_460_mm_shells_give_about_800_points_in_travel_along_every_move() {
    let (plan, report) = &plans()[0];
    assert_eq!(report.pairings.len(), 9);
    assert_eq!(plan.n_data(), report.planned);
    assert!(
        (780..=1000).contains(&plan.n_data()),
        "{} data points",
        plan.n_data()
    );
    // Every pairing contributes, every grid point is accounted for.
    for p in &report.pairings {
        assert!(
            p.planned >= 60,
            "pairing {}-{}: {}",
            p.chuck,
            p.sphere,
            p.planned
        );
        assert_eq!(p.planned + p.rejected.total(), p.grid_points);
        assert!(p.min_manipulability >= PlanOptions::default().min_manipulability);
    }
    let worst = common::check_plan(&puma560(), &paper_fixture(), plan, 0);
    assert!(worst <= 37.5 - PlanOptions::default().travel_margin_mm + 1e-9);
}

#[test]
fn the_610_mm_shells_are_mostly_reachable_and_in_travel() {
    let (plan, report) = &plans()[1];
    assert!(plan.n_data() >= 650, "{} data points", plan.n_data());
    assert_eq!(report.shell_radius_mm, 610.0);
    common::check_plan(&puma560(), &paper_fixture(), plan, 1);
}

#[test]
fn wrist_orientations_vary_along_a_shell() {
    // The plate normal's angle to the bar takes several values: the data excite the wrist.
    let (plan, _) = &plans()[0];
    let (model, fixture) = (puma560(), paper_fixture());
    let chain = Chain::new(&model);
    let mut ws = Workspace::new(&chain);
    let mut tilts: Vec<i64> = plan
        .points
        .iter()
        .filter(|p| p.kind == PointKind::Data)
        .map(|p| {
            let pose = forward_kinematics(&chain, &mut ws, &p.q);
            let s = pose.transform_point(&fixture.spheres_mm[p.sphere]);
            let bar = (fixture.chucks_mm[p.chuck] - s).normalize();
            let normal = pose.rotation * nalgebra::Vector3::z();
            let angle = bar.dot(&normal).clamp(-1.0, 1.0).acos().to_degrees();
            assert!(angle <= 60.0 + 1e-6, "bar leans {angle} deg from the plate");
            (angle / 5.0).round() as i64
        })
        .collect();
    tilts.sort();
    tilts.dedup();
    assert!(tilts.len() >= 5, "tilt classes {tilts:?}");
}

#[test]
fn plans_round_trip_through_csv_and_bad_files_name_line_and_column() {
    let (plan, _) = &plans()[0];
    let (model, fixture) = (puma560(), paper_fixture());
    let mut bytes = Vec::new();
    write_plan_csv(plan, &model, &mut bytes).unwrap();
    let text = String::from_utf8(bytes).unwrap();
    assert!(text.starts_with(
        "index,kind,chuck,sphere,bar,shell_radius_mm,latitude_deg,longitude_deg,q1_deg,"
    ));
    let back = read_plan_csv(text.as_bytes(), "plan.csv", &model, &fixture).unwrap();
    assert_eq!(&back, plan);

    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[3] = lines[3]
        .replacen(",data,", ",dta,", 1)
        .replacen(",via,", ",vua,", 1);
    let err = read_plan_csv(lines.join("\n").as_bytes(), "plan.csv", &model, &fixture)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("plan.csv:4") && err.contains("column kind"),
        "{err}"
    );

    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut fields: Vec<&str> = lines[5].split(',').collect();
    fields[9] = "abc";
    lines[5] = fields.join(",");
    let err = read_plan_csv(lines.join("\n").as_bytes(), "plan.csv", &model, &fixture)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("plan.csv:6") && err.contains("q2_deg"),
        "{err}"
    );

    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut fields: Vec<&str> = lines[2].split(',').collect();
    fields[2] = "4";
    lines[2] = fields.join(",");
    let err = read_plan_csv(lines.join("\n").as_bytes(), "plan.csv", &model, &fixture)
        .unwrap_err()
        .to_string();
    assert!(err.contains("plan.csv:3") && err.contains("chuck"), "{err}");

    let err = read_plan_csv("index,kind\n".as_bytes(), "p.csv", &model, &fixture).unwrap_err();
    assert!(err.to_string().contains("p.csv:1"), "{err}");
}

#[test]
fn bad_plan_options_are_errors() {
    let (model, fixture) = (puma560(), paper_fixture());
    let bad = [
        PlanOptions {
            bar: 5,
            ..PlanOptions::default()
        },
        PlanOptions {
            latitudes_deg: vec![95.0],
            ..PlanOptions::default()
        },
        PlanOptions {
            travel_margin_mm: 40.0,
            ..PlanOptions::default()
        },
        PlanOptions {
            pairings: vec![Pairing {
                chuck: 3,
                sphere: 0,
            }],
            ..PlanOptions::default()
        },
    ];
    for opts in bad {
        assert!(matches!(
            plan_shells(&model, &fixture, &opts),
            Err(PlanError::InvalidOptions(_))
        ));
    }
}

#[test]
fn same_seed_same_data_different_seed_different_truth() {
    let (plan, _) = &plans()[0];
    let (nominal, fixture) = (puma560(), paper_fixture());
    let tol = ToleranceModel::default();
    let noise = NoiseModel {
        compliance_deg_per_nmm: Some(1e-6),
        ..NoiseModel::default()
    };
    let t1 = perturb(&nominal, &tol, 7);
    assert_eq!(t1, perturb(&nominal, &tol, 7));
    let t2 = perturb(&nominal, &tol, 8);
    // Every parameter differs from the nominal and between seeds.
    for i in 0..nominal.n_params() {
        assert_ne!(
            t1.params()[i],
            nominal.params()[i],
            "{}",
            nominal.param_name(i)
        );
        assert_ne!(t1.params()[i], t2.params()[i], "{}", nominal.param_name(i));
    }
    let a = simulate(&t1, &fixture, plan, &noise, 3).unwrap();
    let b = simulate(&t1, &fixture, plan, &noise, 3).unwrap();
    assert_eq!(a, b);
    let bits = |d: &Dataset| -> Vec<u64> {
        (0..d.len())
            .flat_map(|i| {
                let l = match d.reading(i).observation {
                    Observation::BallBar { length_mm, .. } => length_mm,
                    _ => unreachable!(),
                };
                d.q(i)
                    .iter()
                    .map(|v| v.to_bits())
                    .chain([l.to_bits()])
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    assert_eq!(bits(&a.data), bits(&b.data));
    let c = simulate(&t1, &fixture, plan, &noise, 4).unwrap();
    assert_ne!(bits(&a.data), bits(&c.data));
    // The readings are in the bar's travel; the logged joints differ from the commanded ones.
    assert_eq!(a.data.len() + a.out_of_travel.len(), plan.n_data());
    assert!(a.data.len() > 700);
    assert_eq!(a.data.extra_names[3], "q1_cmd_deg");
    let cmd = a.data.extra_f64("q2_cmd_deg").unwrap();
    assert!((0..a.data.len()).any(|i| cmd[i].unwrap() != a.data.q(i)[1]));

    let r1 = random_ballbar_dataset(&t1, &fixture, 0, 500, &noise, 9).unwrap();
    assert_eq!(
        r1,
        random_ballbar_dataset(&t1, &fixture, 0, 500, &noise, 9).unwrap()
    );
    assert_eq!(r1.len(), 500);
    assert!(matches!(
        r1.reading(4).observation,
        Observation::BallBar {
            chuck: 1,
            sphere: 1,
            ..
        }
    ));
}

#[test]
fn calibration_recovers_the_truth_within_the_noise() {
    let (nominal, fixture) = (puma560(), paper_fixture());
    let truth = perturb(&nominal, &ToleranceModel::default(), 11);
    let sigma_mm = 0.01;
    let noise = NoiseModel {
        lvdt_mm: sigma_mm,
        ..NoiseModel::none()
    };
    let run = simulate(&truth, &fixture, &plans()[0].0, &noise, 12).unwrap();
    let sigmas = NoiseSigmas {
        ballbar_mm: sigma_mm,
        ..NoiseSigmas::default()
    };
    let problem = Problem::new(&nominal, &fixture, &run.data, sigmas);
    let ident = identifiability::analyze(
        &problem,
        &problem.initial_params(),
        &IdentifiabilityOptions::default(),
    )
    .unwrap();
    assert_eq!(ident.fixed.len(), 18);
    let options = CalibrationOptions {
        free: Some(ident.free_set()),
        ..CalibrationOptions::default()
    };
    let summary = calibrate(&problem, &options).unwrap();
    assert!(summary.usable, "{}", summary.usable_reason);
    let rms_mm = summary.residuals[0].rms;
    assert!(
        (0.9 * sigma_mm..1.1 * sigma_mm).contains(&rms_mm),
        "fit RMS {rms_mm} mm for noise {sigma_mm} mm"
    );
    let unc = uncertainty::summary_uncertainty(
        &problem,
        &summary,
        &uncertainty::UncertaintyOptions::default(),
    )
    .unwrap();

    // Held out: the sphere positions at the 610 mm shell's configurations.
    let calibrated = nominal.with_params(&summary.params).unwrap();
    let held_out: Vec<&PlanPoint> = plans()[1]
        .0
        .points
        .iter()
        .filter(|p| p.kind == PointKind::Data)
        .collect();
    let (mut before, mut after, mut predicted) = (0.0, 0.0, 0.0);
    for point in &held_out {
        let s = fixture.spheres_mm[point.sphere];
        let q = std::slice::from_ref(&point.q);
        let e = |m: &Model| {
            validate::endpoint_position_errors(&truth, m, &s, q)
                .unwrap()
                .rms_mm
        };
        before += e(&nominal).powi(2);
        after += e(&calibrated).powi(2);
        predicted += unc
            .expected_position_error_mm(&problem, &summary.params, &point.q, &s)
            .unwrap()
            .powi(2);
    }
    let n = held_out.len() as f64;
    let (before, after, predicted) = (
        (before / n).sqrt(),
        (after / n).sqrt(),
        (predicted / n).sqrt(),
    );
    assert!(
        after < 3.0 * predicted && after > predicted / 3.0,
        "held-out position RMS {after} mm vs predicted {predicted} mm"
    );
    assert!(
        after < before / 50.0,
        "after {after} mm, before {before} mm"
    );
}

#[test]
fn planned_readings_keep_clear_of_the_joint_limits() {
    // Repeatability and backlash must not carry a real joint past its limit: every planned
    // reading keeps the default 1 deg margin.
    let model = puma560();
    let margin = PlanOptions::default().joint_limit_margin;
    assert_eq!(margin, 1.0);
    for (plan, _) in plans() {
        for p in &plan.points {
            for (j, &q) in model.joints().iter().zip(&p.q) {
                assert!(
                    q >= j.lower + margin - 1e-9 && q <= j.upper - margin + 1e-9,
                    "{} at {q} deg, limits [{}, {}]",
                    j.name,
                    j.lower,
                    j.upper
                );
            }
        }
    }
}
