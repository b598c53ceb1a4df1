//! Issue 7: bad experiments, bad readings, far starts, and a deterministic pipeline. Simulated
//! PUMA 560 ball-bar data with a known truth.

mod common;

use common::{estimate, gaussian, random_configs, random_q};
use kincal::cell::plan::{PlanOptions, linspace, plan_shells};
use kincal::cell::simulate::{NoiseModel, ToleranceModel, perturb, simulate};
use kincal::measure::measurement::{Dataset, Observation, Reading};
use kincal::measure::problem::ProblemError;
use kincal::model::FreeSet;
use kincal::model::kinematics::{Chain, Workspace, point_world_mm};
use kincal::model::{Model, Unit};
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::diagnostics::outlier_report;
use kincal::solve::experiment::ExperimentIssue;
use kincal::solve::identifiability::{
    Identifiability, IdentifiabilityError, IdentifiabilityOptions, analyze,
};
use kincal::solve::lm::{CalibrationOptions, CalibrationSummary, SolveError, calibrate};
use kincal::solve::loss::Loss;
use kincal::solve::rank::scaled_factor;
use kincal::solve::validate::endpoint_position_errors;
use kincal::{Fixture, NoiseSigmas, Problem};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

const NOISE_MM: f64 = 0.01;

fn sigmas() -> NoiseSigmas {
    NoiseSigmas {
        ballbar_mm: NOISE_MM,
        ..NoiseSigmas::default()
    }
}

/// Ball-bar readings of `truth` at `configs`, pairing `k` of the list for reading `k` (cycled),
/// with Gaussian length noise of `NOISE_MM`.
fn ballbar_data(
    truth: &Model,
    fixture: &Fixture,
    configs: &[Vec<f64>],
    pairings: &[(usize, usize)],
    rng: &mut ChaCha8Rng,
) -> Dataset {
    let chain = Chain::new(truth);
    let mut ws = Workspace::new(&chain);
    let mut data = Dataset::new(truth.n_joints());
    for (i, q) in configs.iter().enumerate() {
        let (chuck, sphere) = pairings[i % pairings.len()];
        let p = point_world_mm(&chain, &mut ws, q, &fixture.spheres_mm[sphere]);
        let length_mm = (p - fixture.chucks_mm[chuck]).norm() + NOISE_MM * gaussian(rng);
        data.push(
            q,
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

fn nine_pairings() -> Vec<(usize, usize)> {
    (0..9).map(|k| (k / 3, k % 3)).collect()
}

/// The true robot: the PUMA with manufacturing errors (seeded).
fn truth(seed: u64) -> Model {
    perturb(&puma560(), &ToleranceModel::default(), seed)
}

/// Every number in the JSON of `value` must be finite; serde_json writes NaN and infinities as
/// `null`, so a `null` outside the `Option` fields named in `may_be_null` is a non-finite float.
fn assert_all_finite(value: &impl Serialize, may_be_null: &[&str], what: &str) {
    fn walk(v: &serde_json::Value, key: &str, allowed: &[&str], path: &str, what: &str) {
        match v {
            serde_json::Value::Null => {
                assert!(allowed.contains(&key), "{what}: null (NaN?) at {path}")
            }
            serde_json::Value::Number(n) => {
                assert!(
                    n.as_f64().is_some_and(f64::is_finite),
                    "{what}: {path} = {n}"
                )
            }
            serde_json::Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    walk(x, key, allowed, &format!("{path}[{i}]"), what);
                }
            }
            serde_json::Value::Object(o) => {
                for (k, x) in o {
                    walk(x, k, allowed, &format!("{path}.{k}"), what);
                }
            }
            _ => {}
        }
    }
    let json = serde_json::to_value(value).expect("a summary serialises");
    walk(&json, "", may_be_null, "$", what);
}

fn check_summary_finite(s: &CalibrationSummary, what: &str) {
    assert_all_finite(s, &["sensor_placement"], what);
    let text = s.full_report();
    assert!(
        !text.contains("NaN") && !text.contains("inf"),
        "{what}: {text}"
    );
}

fn check_report_finite(r: &Identifiability, what: &str) {
    assert_all_finite(r, &["rank_gap", "condition_number"], what);
}

/// Component of the solver's move `params - start`, in column-scaled units (each unknown scaled
/// by its Jacobian column norm at the start), along the null space of the start's scaled
/// Jacobian, relative to the whole move. Zero when LM keeps the undetermined directions at their
/// start values.
fn null_space_drift(problem: &Problem, start: &[f64], params: &[f64]) -> (f64, f64, usize) {
    let opts = IdentifiabilityOptions::default();
    let factor = scaled_factor(problem, start, &Loss::Squared, &opts.rank_options()).unwrap();
    let svd = factor.r_scaled.clone().svd(false, true);
    let vt = svd.v_t.unwrap();
    let smax = svd.singular_values.max();
    let y: Vec<f64> = (0..start.len())
        .map(|j| (params[j] - start[j]) * factor.column_norms[j])
        .collect();
    let y = nalgebra::DVector::from_vec(y);
    let mut along = 0.0;
    let mut null_dim = 0;
    for k in 0..svd.singular_values.len() {
        if svd.singular_values[k] <= 1e-9 * smax {
            null_dim += 1;
            along += vt.row(k).transpose().dot(&y).powi(2);
        }
    }
    (along.sqrt(), y.norm(), null_dim)
}

/// Runs the analysis and two solves (all 54 free; the analysis's held-fixed set) on a bad
/// experiment and checks what every case must satisfy: the notes name the issue, no NaN
/// anywhere, the verdict is not usable, the held parameters stay put, and with all free the move
/// has no component along the undetermined directions.
fn bad_experiment(
    name: &str,
    fixture: &Fixture,
    data: &Dataset,
    note: &str,
    issue: impl Fn(&ExperimentIssue) -> bool,
) -> Identifiability {
    let design = puma560();
    let problem = Problem::new(&design, fixture, data, sigmas());
    let start = problem.initial_params();
    let report = analyze(&problem, &start, &IdentifiabilityOptions::default()).unwrap();
    eprintln!(
        "{name}: rank {} (experiment bound {}), notes {:#?}",
        report.rank, report.experiment_max_identifiable, report.notes
    );
    check_report_finite(&report, name);
    assert!(
        report.notes.iter().any(|n| n.contains(note)),
        "{name}: no note with {note:?}: {:#?}",
        report.notes
    );
    assert!(
        report.experiment.iter().any(issue),
        "{name}: {:?}",
        report.experiment
    );
    assert!(report.rank < design.max_identifiable(), "{name}");
    assert!(
        report.rank <= report.experiment_max_identifiable,
        "{name}: rank {} above the bound {}",
        report.rank,
        report.experiment_max_identifiable
    );

    // The analysis's held set: those parameters stay at their start exactly; a held link
    // rotation (a chart coordinate, model::chart) sees only the second-order turn of composing
    // steps about the link's other axes.
    let held: Vec<usize> = report.fixed.iter().map(|p| p.index).collect();
    let options = CalibrationOptions {
        free: Some(FreeSet::all_free_except(problem.n_params(), &held.clone())),
        ..CalibrationOptions::default()
    };
    let summary = calibrate(&problem, &options).unwrap();
    eprintln!("{name}, held set: {}", summary.brief_report());
    check_summary_finite(&summary, name);
    assert!(!summary.usable, "{name}: {}", summary.full_report());
    for &j in &held {
        if j >= design.n_params() || !kincal::model::chart::is_rotation(&design, j) {
            assert_eq!(
                summary.params[j],
                start[j],
                "{name}: {}",
                problem.param_name(j)
            );
            continue;
        }
        let (along, turn) =
            kincal::model::chart::coordinate_change(&design, &start, &summary.params, j);
        assert!(
            along.abs() <= 1e-2 * turn + 1e-12,
            "{name}: {} turned {along} of {turn} deg",
            problem.param_name(j)
        );
    }

    // All free: the solve does not drift along what the data cannot see.
    let options = CalibrationOptions {
        free: Some(FreeSet::all_free(problem.n_params())),
        ..CalibrationOptions::default()
    };
    match calibrate(&problem, &options) {
        Ok(summary) => {
            eprintln!("{name}, all free: {}", summary.brief_report());
            check_summary_finite(&summary, name);
            assert!(!summary.usable, "{name}: {}", summary.full_report());
            assert!(summary.usable_reason.contains("determine only"), "{name}");
            assert_eq!(summary.rank_all_unknowns, report.rank, "{name}");
            let (drift, moved, null_dim) = null_space_drift(&problem, &start, &summary.params);
            eprintln!("{name}: null space {null_dim}, drift {drift:.3e} of a move {moved:.3e}");
            assert_eq!(null_dim, 54 - report.rank, "{name}");
            // Each LM step is orthogonal to the null space where it starts; the null space turns
            // with the parameters, so what remains is second order in the move (measured 4e-5
            // to 6e-4 of it on these cases).
            assert!(
                drift <= 2e-3 * moved.max(1.0),
                "{name}: drift {drift:.3e} along the undetermined directions (move {moved:.3e})"
            );
        }
        Err(e) => {
            let text = e.to_string();
            eprintln!("{name}, all free: error {text}");
            assert!(
                matches!(e, SolveError::TooFewResiduals { .. }),
                "{name}: {e:?}"
            );
        }
    }
    report
}

/// `n` configurations of the PUMA 560 within its limits.
fn random_puma_configs(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vec<f64>> {
    random_configs(&puma560(), rng, n)
}

#[test]
fn collinear_chucks_lose_the_rotation_about_their_line() {
    let mut fixture = paper_fixture();
    fixture.chucks_mm = vec![
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(120.0, 60.0, 0.0),
        Vector3::new(240.0, 120.0, 0.0),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let data = ballbar_data(
        &truth(1),
        &fixture,
        &random_puma_configs(&mut rng, 300),
        &nine_pairings(),
        &mut rng,
    );
    let r = bad_experiment(
        "collinear chucks",
        &fixture,
        &data,
        "chucks are collinear",
        |i| matches!(i, ExperimentIssue::CollinearChucks { lost: 1, .. }),
    );
    assert_eq!(r.rank, 35);
    assert_eq!(r.experiment_max_identifiable, 35);
}

#[test]
fn collinear_spheres_lose_the_rotation_about_their_line() {
    let mut fixture = paper_fixture();
    fixture.spheres_mm = vec![
        Vector3::new(-40.0, 10.0, 25.0),
        Vector3::new(0.0, 10.0, 25.0),
        Vector3::new(40.0, 10.0, 25.0),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let data = ballbar_data(
        &truth(2),
        &fixture,
        &random_puma_configs(&mut rng, 300),
        &nine_pairings(),
        &mut rng,
    );
    let r = bad_experiment(
        "collinear spheres",
        &fixture,
        &data,
        "spheres are collinear",
        |i| matches!(i, ExperimentIssue::CollinearSpheres { lost: 1, .. }),
    );
    assert_eq!(r.rank, 35);
}

#[test]
fn one_pairing_identifies_table_one_s_thirty() {
    let fixture = paper_fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let data = ballbar_data(
        &truth(3),
        &fixture,
        &random_puma_configs(&mut rng, 300),
        &[(0, 0)],
        &mut rng,
    );
    let r = bad_experiment(
        "one pairing",
        &fixture,
        &data,
        "only one pairing (chuck 1, sphere 1)",
        |i| {
            matches!(
                i,
                ExperimentIssue::OnePairing {
                    chuck: 1,
                    sphere: 1
                }
            )
        },
    );
    assert_eq!(r.rank, 30);
    assert_eq!(r.experiment_max_identifiable, 30);
}

#[test]
fn all_readings_at_one_configuration_identify_almost_nothing() {
    let fixture = paper_fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let q = random_q(&puma560(), &mut rng);
    let configs = vec![q; 90];
    let data = ballbar_data(&truth(4), &fixture, &configs, &nine_pairings(), &mut rng);
    let r = bad_experiment(
        "one configuration",
        &fixture,
        &data,
        "all readings (90) at one configuration",
        |i| matches!(i, ExperimentIssue::OneConfiguration { readings: 90 }),
    );
    // Nine distinct lengths at most.
    assert!(r.rank <= 9, "{}", r.rank);
}

#[test]
fn a_joint_that_never_moves_leaves_its_scale_unidentified() {
    let fixture = paper_fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut configs = random_puma_configs(&mut rng, 300);
    for q in &mut configs {
        q[2] = 10.0;
    }
    let data = ballbar_data(&truth(5), &fixture, &configs, &nine_pairings(), &mut rng);
    let r = bad_experiment(
        "joint 3 still",
        &fixture,
        &data,
        "joint 3 never moved (q3 constant at 10 deg): its scale is not identifiable",
        |i| matches!(i, ExperimentIssue::JointNeverMoved { joint: 3, .. }),
    );
    // A frozen revolute joint takes its five parameters with it.
    assert_eq!(r.rank, 31);
    assert_eq!(r.experiment_max_identifiable, 31);
    let scale = r
        .combinations
        .iter()
        .find(|c| c.fixed.name == "J3.scale")
        .expect("J3.scale is held");
    // A unit of scale turns joint 3 by q3 = 10 deg: the held scale is a 10 deg rotation about
    // joint 3's axis, which the free link angle before it carries.
    assert!(
        (scale.terms[0].coefficient.abs() - 10.0).abs() < 1e-3,
        "{}",
        scale.text
    );

    // Joint 6 still at 0 deg: its scale's column is zero, so the solve never touches it.
    let mut configs = random_puma_configs(&mut rng, 300);
    for q in &mut configs {
        q[5] = 0.0;
    }
    let data = ballbar_data(&truth(5), &fixture, &configs, &nine_pairings(), &mut rng);
    let r = bad_experiment(
        "joint 6 still",
        &fixture,
        &data,
        "joint 6 never moved (q6 constant at 0 deg)",
        |i| matches!(i, ExperimentIssue::JointNeverMoved { joint: 6, .. }),
    );
    let scale = r
        .combinations
        .iter()
        .find(|c| c.fixed.name == "J6.scale")
        .unwrap();
    assert!(scale.unseen, "{}", scale.text);
    let design = puma560();
    let problem = Problem::new(&design, &fixture, &data, sigmas());
    let options = CalibrationOptions {
        free: Some(FreeSet::all_free(problem.n_params())),
        ..CalibrationOptions::default()
    };
    let s = calibrate(&problem, &options).unwrap();
    let j = design.find_param("J6.scale").unwrap();
    assert_eq!(s.params[j], design.params()[j], "{}", s.brief_report());
}

#[test]
fn fewer_readings_than_parameters_is_an_error_or_not_usable() {
    let fixture = paper_fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let data = ballbar_data(
        &truth(6),
        &fixture,
        &random_puma_configs(&mut rng, 20),
        &nine_pairings(),
        &mut rng,
    );
    let r = bad_experiment(
        "20 readings",
        &fixture,
        &data,
        "fewer residuals (20) than parameters (54)",
        |i| {
            matches!(
                i,
                ExperimentIssue::FewerResidualsThanParams {
                    residuals: 20,
                    params: 54,
                    identifiable: 36
                }
            )
        },
    );
    assert_eq!(r.rank, 20);
    // The held-set solve has no degree of freedom left.
    let design = puma560();
    let problem = Problem::new(&design, &fixture, &data, sigmas());
    let options = CalibrationOptions {
        free: Some(r.free_set()),
        ..CalibrationOptions::default()
    };
    let s = calibrate(&problem, &options).unwrap();
    assert_eq!(s.degrees_of_freedom, 0);
    assert_eq!(s.reduced_chi_square, 0.0);
    assert!(
        !s.usable && s.usable_reason.contains("degrees of freedom"),
        "{}",
        s.usable_reason
    );
}

#[test]
fn an_empty_data_set_gives_clean_errors() {
    let (design, fixture) = (puma560(), paper_fixture());
    let data = Dataset::new(6);
    let problem = Problem::new(&design, &fixture, &data, sigmas());
    let e = analyze(
        &problem,
        &problem.initial_params(),
        &IdentifiabilityOptions::default(),
    )
    .unwrap_err();
    assert_eq!(e, IdentifiabilityError::Problem(ProblemError::NoReadings));
    assert!(e.to_string().contains("empty data set"), "{e}");
    for free in [Some(FreeSet::all_free(problem.n_params())), None] {
        let options = CalibrationOptions {
            free,
            ..CalibrationOptions::default()
        };
        let e = calibrate(&problem, &options).unwrap_err();
        assert_eq!(e, SolveError::NoData);
        assert_eq!(e.to_string(), "the data set has no readings");
    }
}

#[test]
fn all_zero_length_bars_are_named_and_never_usable() {
    let fixture = paper_fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let good = ballbar_data(
        &truth(7),
        &fixture,
        &random_puma_configs(&mut rng, 200),
        &nine_pairings(),
        &mut rng,
    );
    let zero = good.filter(|_, _| true);
    let mut data = Dataset::new(6);
    for i in 0..zero.len() {
        let mut reading = *zero.reading(i);
        if let Observation::BallBar { length_mm, .. } = &mut reading.observation {
            *length_mm = 0.0;
        }
        data.push(zero.q(i), reading);
    }
    let design = puma560();
    let problem = Problem::new(&design, &fixture, &data, sigmas());
    let report = analyze(
        &problem,
        &problem.initial_params(),
        &IdentifiabilityOptions::default(),
    )
    .unwrap();
    check_report_finite(&report, "zero lengths");
    eprintln!("zero lengths: {:#?}", report.notes);
    assert!(
        report.notes.iter().any(
            |n| n.contains("200 of 200 ball-bar lengths are zero or negative")
                && n.contains("reading 1: 0 mm")
        ),
        "{:#?}",
        report.notes
    );
    for fixed in [
        Some(FreeSet::all_free(problem.n_params())),
        Some(report.free_set()),
    ] {
        for loss in [Loss::Squared, Loss::Cauchy { scale: 3.0 }] {
            let options = CalibrationOptions {
                free: fixed.clone(),
                loss,
                ..CalibrationOptions::default()
            };
            let s = calibrate(&problem, &options).unwrap();
            eprintln!("zero lengths {loss:?}: {}", s.brief_report());
            check_summary_finite(&s, "zero lengths");
            assert!(!s.usable, "{}", s.full_report());
        }
    }
}

/// Worst end-point error (mm) of `estimate` against `truth` at the three spheres on 200 fresh
/// random configurations.
fn held_out_mm(truth: &Model, estimate: &Model, fixture: &Fixture, seed: u64) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let q: Vec<Vec<f64>> = (0..200).map(|_| random_q(truth, &mut rng)).collect();
    fixture
        .spheres_mm
        .iter()
        .map(|s| {
            endpoint_position_errors(truth, estimate, s, &q)
                .unwrap()
                .max_mm
        })
        .fold(0.0, f64::max)
}

/// Worst end-point error (mm) at the three spheres on the data's configurations, each joint
/// moved by up to 5 deg: held out, but inside the region the plan covers.
fn near_data_mm(truth: &Model, estimate: &Model, fixture: &Fixture, data: &Dataset) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let q: Vec<Vec<f64>> = (0..data.len())
        .map(|i| {
            data.q(i)
                .iter()
                .map(|v| v + rng.random_range(-5.0..5.0))
                .collect()
        })
        .collect();
    fixture
        .spheres_mm
        .iter()
        .map(|s| {
            endpoint_position_errors(truth, estimate, s, &q)
                .unwrap()
                .max_mm
        })
        .fold(0.0, f64::max)
}

/// A small planned experiment: 4 x 6 grid on the 460 mm shells of all nine pairings, run on
/// `truth` with LVDT noise only.
fn planned_data(truth: &Model, seed: u64) -> Dataset {
    let (design, fixture) = (puma560(), paper_fixture());
    let opts = PlanOptions {
        latitudes_deg: linspace(15.0, 65.0, 4),
        longitudes_deg: linspace(130.0, 230.0, 6),
        ..PlanOptions::default()
    };
    let (plan, _) = plan_shells(&design, &fixture, &opts).unwrap();
    let noise = NoiseModel {
        lvdt_mm: NOISE_MM,
        ..NoiseModel::none()
    };
    simulate(truth, &fixture, &plan, &noise, seed).unwrap().data
}

#[test]
fn planned_shells_with_bumped_bars_robust_losses_hold_and_name_them() {
    let (design, fixture) = (puma560(), paper_fixture());
    let truth = truth(8);
    let clean = planned_data(&truth, 9);
    assert!(clean.len() > 150, "{}", clean.len());
    // 2% of the readings (at least four) bumped by 1 to 5 mm, either sign.
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let n_bumped = (clean.len() / 50).max(4);
    let mut bumped: Vec<(usize, f64)> = Vec::new();
    while bumped.len() < n_bumped {
        let i = rng.random_range(0..clean.len());
        if bumped.iter().all(|&(j, _)| j != i) {
            let size: f64 = rng.random_range(1.0..5.0);
            bumped.push((
                i,
                if rng.random_range(0.0..1.0) < 0.5 {
                    size
                } else {
                    -size
                },
            ));
        }
    }
    let mut dirty = Dataset::new(6);
    for i in 0..clean.len() {
        let mut reading = *clean.reading(i);
        if let Some(&(_, d)) = bumped.iter().find(|&&(j, _)| j == i)
            && let Observation::BallBar { length_mm, .. } = &mut reading.observation
        {
            *length_mm += d;
        }
        dirty.push(clean.q(i), reading);
    }
    let clean_problem = Problem::new(&design, &fixture, &clean, sigmas());
    let report = analyze(
        &clean_problem,
        &clean_problem.initial_params(),
        &IdentifiabilityOptions::default(),
    )
    .unwrap();
    assert_eq!(report.rank, 36, "{:?}", report.notes);
    let fixed = Some(report.free_set());
    let run = |data: &Dataset, loss: Loss| {
        let problem = Problem::new(&design, &fixture, data, sigmas());
        let options = CalibrationOptions {
            loss,
            free: fixed.clone(),
            ..CalibrationOptions::default()
        };
        let s = calibrate(&problem, &options).unwrap();
        check_summary_finite(&s, "outliers");
        assert!(s.termination.is_converged(), "{}", s.brief_report());
        (
            near_data_mm(&truth, &estimate(&design, &s.params), &fixture, &clean),
            s,
        )
    };
    let (reference, s) = run(&clean, Loss::Squared);
    assert!(s.usable, "{}", s.brief_report());
    let (plain, s) = run(&dirty, Loss::Squared);
    assert!(
        !s.usable,
        "bumped bars must show in the chi-square: {}",
        s.brief_report()
    );
    let (huber, _) = run(&dirty, Loss::Huber { scale: 3.0 });
    let (cauchy, cauchy_summary) = run(&dirty, Loss::Cauchy { scale: 3.0 });
    eprintln!(
        "planned shells, {} readings, {n_bumped} bumped; held-out mm near the plan: clean {reference:.4}, \
         LS {plain:.4}, Huber {huber:.4}, Cauchy {cauchy:.4}",
        clean.len()
    );
    assert!(
        huber < 1.5 * reference,
        "Huber {huber} vs clean {reference}"
    );
    assert!(
        cauchy < 1.5 * reference,
        "Cauchy {cauchy} vs clean {reference}"
    );
    assert!(
        plain > 2.0 * reference,
        "least squares should degrade: {plain} vs {reference}"
    );

    // The outlier report at the robust estimate names exactly the bumped readings, with sizes.
    let problem = Problem::new(&design, &fixture, &dirty, sigmas());
    let outliers = outlier_report(&problem, &cauchy_summary.params, 10.0);
    let mut found: Vec<u64> = outliers.iter().map(|o| o.pose_id).collect();
    let mut want: Vec<u64> = bumped
        .iter()
        .map(|&(i, _)| dirty.reading(i).pose_id)
        .collect();
    found.sort_unstable();
    want.sort_unstable();
    assert_eq!(found, want);
    for o in &outliers {
        let &(_, d) = bumped.iter().find(|&&(i, _)| i == o.index).unwrap();
        assert!(
            (o.size_mm - d.abs()).abs() < 0.1,
            "pose {}: reported {:.3} mm, bumped {d:.3} mm",
            o.pose_id,
            o.size_mm
        );
    }
}

/// `model` with every length moved by up to `mm`, every angle (and offset) by up to `deg`, every
/// scale by up to `scale`, uniformly.
fn moved(model: &Model, rng: &mut ChaCha8Rng, mm: f64, deg: f64, scale: f64) -> Model {
    let p: Vec<f64> = (0..model.n_params())
        .map(|i| {
            let d = match model.param_unit(i) {
                Unit::Mm => mm,
                Unit::Deg => deg,
                Unit::Unitless => scale,
            };
            model.params()[i] + rng.random_range(-d..d)
        })
        .collect();
    model.with_params(&p).unwrap()
}

#[test]
fn far_starts_converge_or_say_not_usable() {
    let fixture = paper_fixture();
    let truth = truth(12);
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let data = ballbar_data(
        &truth,
        &fixture,
        &random_puma_configs(&mut rng, 400),
        &nine_pairings(),
        &mut rng,
    );
    // The reference: the solve from the design values.
    let design = puma560();
    let good = calibrate(
        &Problem::new(&design, &fixture, &data, sigmas()),
        &CalibrationOptions::default(),
    )
    .unwrap();
    assert!(good.usable, "{}", good.brief_report());
    let reference = held_out_mm(&truth, &estimate(&design, &good.params), &fixture, 14);
    let mut verdicts = Vec::new();
    for seed in 0..3 {
        let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
        let start = moved(&truth, &mut rng, 10.0, 2.0, 1e-3);
        let problem = Problem::new(&start, &fixture, &data, sigmas());
        let s = calibrate(&problem, &CalibrationOptions::default()).unwrap();
        check_summary_finite(&s, "far start");
        let err = held_out_mm(&truth, &estimate(&start, &s.params), &fixture, 14);
        verdicts.push((s.usable, s.iterations, err));
        if s.usable {
            assert!(s.reduced_chi_square < 1.5, "{}", s.brief_report());
            assert!(
                err < 1.2 * reference + 1e-3,
                "usable but {err} mm off the truth (design start: {reference} mm): {}",
                s.brief_report()
            );
        } else {
            assert!(
                !s.termination.is_converged() || s.reduced_chi_square > 4.0,
                "{}",
                s.full_report()
            );
        }
    }
    eprintln!(
        "10 mm / 2 deg starts (usable, iterations, held-out mm): {verdicts:?}; design start \
         {reference:.4} mm"
    );
    assert!(verdicts.iter().any(|v| v.0), "no far start converged");

    // Starts far outside any basin: whatever LM reaches, a usable verdict must mean the truth.
    let mut not_usable = Vec::new();
    for (k, (mm, deg)) in [(100.0, 20.0), (300.0, 60.0), (1000.0, 120.0)]
        .into_iter()
        .enumerate()
    {
        let mut rng = ChaCha8Rng::seed_from_u64(200 + k as u64);
        let start = moved(&truth, &mut rng, mm, deg, 1e-2);
        let problem = Problem::new(&start, &fixture, &data, sigmas());
        let options = CalibrationOptions {
            max_iterations: 30,
            ..CalibrationOptions::default()
        };
        let s = calibrate(&problem, &options).unwrap();
        eprintln!("{mm} mm / {deg} deg start: {}", s.brief_report());
        check_summary_finite(&s, "very far start");
        let err = held_out_mm(&truth, &estimate(&start, &s.params), &fixture, 14);
        if s.usable {
            assert!(
                err < 1.2 * reference + 1e-3,
                "{mm} mm / {deg} deg: {err} mm off the truth, yet usable: {}",
                s.full_report()
            );
        } else {
            assert!(
                s.usable_reason.contains("did not converge")
                    || s.usable_reason.contains("residuals far above the noise"),
                "{}",
                s.usable_reason
            );
            // "Not usable" is right: the estimate is well off the truth.
            assert!(err > 5.0 * reference, "{err} mm vs {reference} mm");
            not_usable.push((mm, deg, s.usable_reason.clone()));
        }
    }
    eprintln!("not usable: {not_usable:?}");
    assert!(!not_usable.is_empty(), "every very far start converged");
}

#[test]
fn plan_simulate_calibrate_is_bit_identical_for_a_seed_and_any_thread_count() {
    let run = |seed: u64, threads: usize| {
        let truth = truth(seed);
        let data = planned_data(&truth, seed + 1);
        let (design, fixture) = (puma560(), paper_fixture());
        let problem = Problem::new(&design, &fixture, &data, sigmas());
        let options = CalibrationOptions {
            threads: Some(threads),
            free: Some(FreeSet::all_free(problem.n_params())),
            ..CalibrationOptions::default()
        };
        calibrate(&problem, &options).unwrap()
    };
    let a = run(15, 1);
    let b = run(15, 1);
    let c = run(15, 2);
    assert!(a.termination.is_converged(), "{}", a.brief_report());
    let bits = |s: &CalibrationSummary| s.params.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(bits(&a), bits(&c));
    assert_eq!(a, c);
    // A different seed is a different truth and different data.
    let d = run(16, 2);
    assert_ne!(bits(&a), bits(&d));
}

/// A joint commanded constant whose readings only jitter (0.14 deg of encoder noise) is named:
/// its spread is judged against what excitation looks like, not against exact constancy.
#[test]
fn a_joint_that_only_jitters_is_named() {
    let fixture = paper_fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut configs = random_puma_configs(&mut rng, 300);
    for q in &mut configs {
        // Uniform jitter of +-0.25 deg (standard deviation 0.14 deg).
        q[5] = 30.0 + rng.random_range(-0.25..0.25);
    }
    let data = ballbar_data(&truth(7), &fixture, &configs, &nine_pairings(), &mut rng);
    let design = puma560();
    let problem = Problem::new(&design, &fixture, &data, sigmas());
    let report = analyze(
        &problem,
        &problem.initial_params(),
        &IdentifiabilityOptions::default(),
    )
    .unwrap();
    let spread = configs
        .iter()
        .map(|q| q[5])
        .fold(f64::NEG_INFINITY, f64::max)
        - configs.iter().map(|q| q[5]).fold(f64::INFINITY, f64::min);
    assert!(
        report.experiment.iter().any(|i| matches!(
            i,
            ExperimentIssue::JointBarelyMoved { joint: 6, range, .. } if (range - spread).abs() < 1e-12
        )),
        "{:?}",
        report.experiment
    );
    assert!(
        report
            .notes
            .iter()
            .any(|n| n.contains("joint 6 barely moved")),
        "{:#?}",
        report.notes
    );
    // Joints that move over their range are not named.
    assert!(
        !report
            .experiment
            .iter()
            .any(|i| matches!(i, ExperimentIssue::JointBarelyMoved { joint, .. } if *joint != 6)),
        "{:?}",
        report.experiment
    );
}

/// A reading naming a chuck the fixture lacks is an error of the whole workflow, for every
/// loss (the single pass at the design values must not evaluate it first).
#[test]
fn the_workflow_refuses_a_chuck_the_fixture_lacks_for_every_loss() {
    use kincal::solve::calibration::{WorkflowOptions, calibrate_with_report};
    let model = puma560();
    let fixture = paper_fixture();
    let mut data = Dataset::new(6);
    for i in 0..4 {
        data.push(
            &[0.0; 6],
            Reading {
                pose_id: i,
                observation: Observation::BallBar {
                    chuck: 6,
                    sphere: 0,
                    bar: 0,
                    length_mm: 460.0,
                },
            },
        );
    }
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    for loss in [Loss::Squared, Loss::Huber { scale: 3.0 }] {
        let mut options = WorkflowOptions::default();
        options.solver.loss = loss;
        let e = calibrate_with_report(&problem, &options)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("reading 1: chuck 7 does not exist (the fixture has 3)"),
            "{e}"
        );
    }
}
