//! Identification, uncertainty and validation on simulated PUMA 560 ball-bar data with a known
//! truth.

mod common;

use common::{estimate, gaussian, random_configs};
use kincal::measure::measurement::{Dataset, Observation, Reading};
use kincal::model::FreeSet;
use kincal::model::kinematics::{Chain, Workspace, point_world_mm};
use kincal::model::{Model, Unit};
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::diagnostics::ResidualKind;
use kincal::solve::lm::{CalibrationOptions, SolveError, calibrate};
use kincal::solve::loss::Loss;
use kincal::solve::normal::accumulate;
use kincal::solve::validate::endpoint_position_errors;
use kincal::{Fixture, NoiseSigmas, Problem};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The PUMA with every parameter moved: lengths by up to `mm`, angles by up to `deg`, scales by
/// up to `scale`.
fn perturbed(model: &Model, rng: &mut ChaCha8Rng, mm: f64, deg: f64, scale: f64) -> Model {
    let p: Vec<f64> = (0..model.n_params())
        .map(|i| {
            let v = model.params()[i];
            let d = match model.param_unit(i) {
                Unit::Mm => mm,
                Unit::Deg => deg,
                Unit::Unitless => scale,
            };
            v + rng.random_range(-d..d)
        })
        .collect();
    model.with_params(&p).unwrap()
}

/// Ball-bar readings from `truth` at random configurations, cycling through all nine
/// chuck/sphere pairings; Gaussian length noise of `noise_mm` (Box-Muller, seeded).
fn simulate(
    truth: &Model,
    fixture: &Fixture,
    rng: &mut ChaCha8Rng,
    n: usize,
    noise_mm: f64,
) -> Dataset {
    let chain = Chain::new(truth);
    let mut ws = Workspace::new(&chain);
    let mut data = Dataset::new(truth.n_joints());
    for (i, q) in random_configs(truth, rng, n).into_iter().enumerate() {
        let (chuck, sphere) = (i % 3, (i / 3) % 3);
        let p = point_world_mm(&chain, &mut ws, &q, &fixture.spheres_mm[sphere]);
        let length = (p - fixture.chucks_mm[chuck]).norm() + noise_mm * gaussian(rng);
        data.push(
            &q,
            Reading {
                pose_id: i as u64,
                observation: Observation::BallBar {
                    chuck,
                    sphere,
                    bar: 0,
                    length_mm: length,
                },
            },
        );
    }
    data
}

/// The worst held-out end-point error (mm) at the three sphere points on fresh configurations.
fn held_out_error(truth: &Model, estimate: &Model, fixture: &Fixture, seed: u64) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let q = random_configs(truth, &mut rng, 200);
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

/// A set of fixed parameters that leaves the rest independent: greedy Gram-Schmidt on the
/// unit-normalised Jacobian columns, taken in the order of `preference` (first = most wanted
/// free). Columns that add less than 1e-6 of a new direction are fixed.
fn greedy_fixed_set(problem: &Problem, preference: &[usize]) -> Vec<usize> {
    let ne = accumulate(problem, &problem.initial_params(), &Loss::Squared);
    let d: Vec<f64> = (0..ne.jtj.nrows()).map(|j| ne.jtj[(j, j)].sqrt()).collect();
    let gram = |a: usize, b: usize| ne.jtj[(a, b)] / (d[a] * d[b]);
    let mut kept: Vec<usize> = Vec::new();
    let mut fixed = Vec::new();
    for &j in preference {
        // Squared distance of column j from the span of the kept ones:
        // g_jj - g_kj^T G_kk^-1 g_kj.
        let k = kept.len();
        let g_kk = nalgebra::DMatrix::from_fn(k, k, |a, b| gram(kept[a], kept[b]));
        let g_kj = nalgebra::DVector::from_fn(k, |a, _| gram(kept[a], j));
        let along = if k == 0 {
            0.0
        } else {
            g_kj.dot(
                &g_kk
                    .cholesky()
                    .expect("kept columns are independent")
                    .solve(&g_kj),
            )
        };
        if gram(j, j) - along > 1e-10 {
            kept.push(j);
        } else {
            fixed.push(j);
        }
    }
    fixed
}

struct Setup {
    fixture: Fixture,
    design: Model,
    truth: Model,
}

fn setup(seed: u64) -> Setup {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let design = puma560();
    let truth = perturbed(&design, &mut rng, 1.0, 0.1, 1e-3);
    Setup {
        fixture: paper_fixture(),
        design,
        truth,
    }
}

/// Table II's 18 fixed parameters are not stated for link 1; this takes the preference order
/// "everything else first, then Table II's fixed rows, then link 1 and J1", so that the greedy
/// choice fixes Table II's rows where they are redundant.
fn paper_like_preference(model: &Model) -> Vec<usize> {
    let table_fixed = [
        "L2.alpha",
        "J2.offset",
        "L3.z",
        "L3.alpha",
        "J3.offset",
        "L4.z",
        "L4.alpha",
        "J4.offset",
        "L5.z",
        "L5.alpha",
        "J5.offset",
        "L6.z",
        "L6.alpha",
        "L7.z",
        "L7.alpha",
    ]
    .map(|n| model.find_param(n).unwrap());
    let link1: Vec<usize> = (0..8).collect();
    let mut order: Vec<usize> = (0..model.n_params())
        .filter(|i| !table_fixed.contains(i) && !link1.contains(i))
        .collect();
    order.extend(table_fixed);
    order.extend(link1);
    order
}

#[test]
fn noise_free_calibration_recovers_the_truth_singular_and_regular() {
    let s = setup(1);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let data = simulate(&s.truth, &s.fixture, &mut rng, 450, 0.0);
    let sigmas = NoiseSigmas::default();
    let problem = Problem::new(&s.design, &s.fixture, &data, sigmas);
    let before = held_out_error(&s.truth, &s.design, &s.fixture, 77);
    assert!(before > 1.0, "the perturbation must matter: {before} mm");

    // All 54 free: J^T J has rank 36.
    let options = CalibrationOptions {
        free: Some(FreeSet::all_free(problem.n_params())),
        ..CalibrationOptions::default()
    };
    let all_free = calibrate(&problem, &options).unwrap();
    eprintln!("{}", all_free.full_report());
    assert!(
        all_free.termination.is_converged(),
        "{}",
        all_free.brief_report()
    );
    assert_eq!(all_free.rank, 36, "{}", all_free.brief_report());
    assert!(all_free.iterations <= 10, "{}", all_free.brief_report());
    let err = held_out_error(
        &s.truth,
        &estimate(&s.design, &all_free.params),
        &s.fixture,
        77,
    );
    assert!(err < 1e-6, "all free: held-out error {err} mm");

    // 18 fixed by the greedy independent-column choice.
    let fixed = greedy_fixed_set(&problem, &paper_like_preference(&s.design));
    assert_eq!(
        fixed.len(),
        18,
        "{:?}",
        fixed
            .iter()
            .map(|&i| s.design.param_name(i))
            .collect::<Vec<_>>()
    );
    let options = CalibrationOptions {
        free: Some(FreeSet::all_free_except(problem.n_params(), &fixed)),
        ..CalibrationOptions::default()
    };
    let regular = calibrate(&problem, &options).unwrap();
    eprintln!("{}", regular.full_report());
    assert!(
        regular.termination.is_converged(),
        "{}",
        regular.brief_report()
    );
    assert_eq!(regular.rank, 36);
    assert!(regular.iterations <= 10, "{}", regular.brief_report());
    let err = held_out_error(
        &s.truth,
        &estimate(&s.design, &regular.params),
        &s.fixture,
        77,
    );
    assert!(err < 1e-6, "18 fixed: held-out error {err} mm");
}

fn regular_fixed(problem: &Problem) -> Vec<usize> {
    greedy_fixed_set(problem, &paper_like_preference(problem.model))
}

fn ballbar_rms(summary: &kincal::CalibrationSummary) -> f64 {
    summary
        .residuals
        .iter()
        .find(|s| s.kind == ResidualKind::BallBar)
        .unwrap()
        .rms
}

#[test]
fn noisy_calibration_fits_to_the_noise_and_is_usable() {
    let s = setup(3);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let noise = 0.01;
    let data = simulate(&s.truth, &s.fixture, &mut rng, 800, noise);
    let sigmas = NoiseSigmas {
        ballbar_mm: noise,
        ..NoiseSigmas::default()
    };
    let problem = Problem::new(&s.design, &s.fixture, &data, sigmas);
    for free in [
        FreeSet::all_free(problem.n_params()),
        FreeSet::all_free_except(problem.n_params(), &regular_fixed(&problem)),
    ] {
        let options = CalibrationOptions {
            free: Some(free),
            ..CalibrationOptions::default()
        };
        let summary = calibrate(&problem, &options).unwrap();
        assert!(summary.usable, "{}", summary.full_report());
        assert!(summary.iterations <= 10, "{}", summary.brief_report());
        let rms = ballbar_rms(&summary);
        // The fit absorbs 36 of 800 degrees of freedom.
        let expected = noise * ((800.0 - 36.0) / 800.0f64).sqrt();
        assert!(
            (rms / expected - 1.0).abs() < 0.1,
            "RMS {rms} mm vs noise {expected} mm"
        );
        assert!((summary.reduced_chi_square - 1.0).abs() < 0.2);
        let err = held_out_error(
            &s.truth,
            &estimate(&s.design, &summary.params),
            &s.fixture,
            5,
        );
        assert!(err < 0.1, "held-out error {err} mm");
    }
}

#[test]
fn bad_start_converges_to_the_truth_or_says_not_usable() {
    let noise = 0.01;
    let sigmas = NoiseSigmas {
        ballbar_mm: noise,
        ..NoiseSigmas::default()
    };
    let mut outcomes = Vec::new();
    for seed in 0..4 {
        let s = setup(10 + seed);
        let mut rng = ChaCha8Rng::seed_from_u64(20 + seed);
        let data = simulate(&s.truth, &s.fixture, &mut rng, 500, noise);
        let start = perturbed(&s.truth, &mut rng, 10.0, 2.0, 1e-3);
        let problem = Problem::new(&start, &s.fixture, &data, sigmas);
        let summary = calibrate(&problem, &CalibrationOptions::default()).unwrap();
        let err = held_out_error(
            &s.truth,
            &estimate(&s.design, &summary.params),
            &s.fixture,
            6,
        );
        let rms = ballbar_rms(&summary);
        if summary.usable {
            // The same minimum as a start from design values: the end-points agree.
            let good = Problem::new(&s.design, &s.fixture, &data, sigmas);
            let good = calibrate(&good, &CalibrationOptions::default()).unwrap();
            let apart = held_out_error(
                &estimate(&s.design, &good.params),
                &estimate(&s.design, &summary.params),
                &s.fixture,
                6,
            );
            assert!(
                apart < 1e-3,
                "usable but {apart} mm from the design-start solution"
            );
            assert!(
                rms < 2.0 * noise,
                "usable with RMS {rms}: {}",
                summary.full_report()
            );
            assert!(
                err < 0.1,
                "usable but {err} mm off the truth: {}",
                summary.brief_report()
            );
        } else {
            assert!(
                !summary.termination.is_converged() || summary.reduced_chi_square > 4.0,
                "{}",
                summary.brief_report()
            );
        }
        outcomes.push((summary.usable, rms, err));
    }
    eprintln!("bad starts (usable, RMS mm, held-out mm): {outcomes:?}");

    // A stopped solve far from the minimum is never usable.
    let s = setup(30);
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let data = simulate(&s.truth, &s.fixture, &mut rng, 500, noise);
    let start = perturbed(&s.truth, &mut rng, 10.0, 2.0, 1e-3);
    let problem = Problem::new(&start, &s.fixture, &data, sigmas);
    let options = CalibrationOptions {
        max_iterations: 1,
        ..CalibrationOptions::default()
    };
    let summary = calibrate(&problem, &options).unwrap();
    assert_eq!(
        summary.termination,
        kincal::solve::lm::Termination::MaxIterations
    );
    assert!(!summary.usable, "{}", summary.brief_report());
    assert!(ballbar_rms(&summary) > 10.0 * noise);
    // Data far noisier than the stated sigma: converged, but the verdict says no.
    let noisy = simulate(&s.truth, &s.fixture, &mut rng, 500, 10.0 * noise);
    let problem = Problem::new(&s.design, &s.fixture, &noisy, sigmas);
    let summary = calibrate(&problem, &CalibrationOptions::default()).unwrap();
    assert!(summary.termination.is_converged());
    assert!(
        !summary.usable && summary.reduced_chi_square > 50.0,
        "{}",
        summary.brief_report()
    );
}

/// 2% of the readings get a gross error of 1 to 5 mm (either sign).
fn with_outliers(data: &Dataset, rng: &mut ChaCha8Rng) -> Dataset {
    let mut out = Dataset::new(data.n_joints());
    for i in 0..data.len() {
        let mut reading = *data.reading(i);
        if rng.random_range(0.0..1.0) < 0.02
            && let Observation::BallBar { length_mm, .. } = &mut reading.observation
        {
            let size = rng.random_range(1.0..5.0);
            *length_mm += if rng.random_range(0.0..1.0) < 0.5 {
                size
            } else {
                -size
            };
        }
        out.push(data.q(i), reading);
    }
    out
}

#[test]
fn robust_losses_resist_gross_outliers() {
    let s = setup(5);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let noise = 0.01;
    let clean = simulate(&s.truth, &s.fixture, &mut rng, 1000, noise);
    let dirty = with_outliers(&clean, &mut rng);
    let sigmas = NoiseSigmas {
        ballbar_mm: noise,
        ..NoiseSigmas::default()
    };
    let clean_problem = Problem::new(&s.design, &s.fixture, &clean, sigmas);
    let fixed = Some(FreeSet::all_free_except(
        clean_problem.n_params(),
        &regular_fixed(&clean_problem),
    ));
    let run = |data: &Dataset, loss: Loss| {
        let problem = Problem::new(&s.design, &s.fixture, data, sigmas);
        let options = CalibrationOptions {
            loss,
            free: fixed.clone(),
            ..CalibrationOptions::default()
        };
        let summary = calibrate(&problem, &options).unwrap();
        assert!(
            summary.termination.is_converged(),
            "{}",
            summary.brief_report()
        );
        held_out_error(
            &s.truth,
            &estimate(&s.design, &summary.params),
            &s.fixture,
            8,
        )
    };
    let reference = run(&clean, Loss::Squared);
    let plain = run(&dirty, Loss::Squared);
    let huber = run(&dirty, Loss::Huber { scale: 3.0 });
    let cauchy = run(&dirty, Loss::Cauchy { scale: 3.0 });
    eprintln!("held-out mm: clean {reference}, LS {plain}, Huber {huber}, Cauchy {cauchy}");
    assert!(
        huber < 1.5 * reference,
        "Huber {huber} vs clean {reference}"
    );
    assert!(
        cauchy < 1.5 * reference,
        "Cauchy {cauchy} vs clean {reference}"
    );
    assert!(
        plain > 3.0 * reference,
        "least squares should degrade: {plain} vs {reference}"
    );

    // The outlier report finds the corrupted readings.
    let problem = Problem::new(&s.design, &s.fixture, &dirty, sigmas);
    let truth_params = s.truth.params().to_vec();
    let outliers = kincal::solve::diagnostics::outlier_report(&problem, &truth_params, 10.0);
    let corrupted = (0..dirty.len())
        .filter(|&i| dirty.reading(i) != clean.reading(i))
        .count();
    assert!(corrupted >= 10, "{corrupted}");
    assert_eq!(outliers.len(), corrupted);
    assert!(
        outliers
            .iter()
            .all(|o| o.size_mm >= 0.95 && o.size_mm <= 5.05)
    );
    assert!(
        outliers
            .iter()
            .all(|o| dirty.reading(o.index) != clean.reading(o.index))
    );
    assert_eq!(
        outliers[0].pose_id,
        dirty.reading(outliers[0].index).pose_id
    );
}

#[test]
fn summary_does_not_depend_on_the_thread_count() {
    let s = setup(7);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    // Several parallel tasks' worth of readings.
    let data = simulate(&s.truth, &s.fixture, &mut rng, 5000, 0.01);
    let sigmas = NoiseSigmas::default();
    let problem = Problem::new(&s.design, &s.fixture, &data, sigmas);
    let run = |threads| {
        let options = CalibrationOptions {
            threads: Some(threads),
            free: Some(FreeSet::all_free(problem.n_params())),
            ..CalibrationOptions::default()
        };
        calibrate(&problem, &options).unwrap()
    };
    let (one, two) = (run(1), run(2));
    assert!(one.termination.is_converged());
    assert_eq!(one, two);
}

#[test]
fn bad_input_gives_errors_not_panics() {
    let s = setup(9);
    let sigmas = NoiseSigmas::default();
    let empty = Dataset::new(6);
    let problem = Problem::new(&s.design, &s.fixture, &empty, sigmas);
    let options = CalibrationOptions::default();
    assert_eq!(calibrate(&problem, &options), Err(SolveError::NoData));

    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let few = simulate(&s.truth, &s.fixture, &mut rng, 20, 0.0);
    let problem = Problem::new(&s.design, &s.fixture, &few, sigmas);
    assert_eq!(
        calibrate(&problem, &options),
        Err(SolveError::TooFewResiduals {
            residuals: 20,
            free: 54
        })
    );

    let mut data = simulate(&s.truth, &s.fixture, &mut rng, 100, 0.0);
    let mut bad = Dataset::new(6);
    for i in 0..data.len() {
        let mut reading = *data.reading(i);
        if i == 42
            && let Observation::BallBar { length_mm, .. } = &mut reading.observation
        {
            *length_mm = f64::NAN;
        }
        bad.push(data.q(i), reading);
    }
    std::mem::swap(&mut data, &mut bad);
    let problem = Problem::new(&s.design, &s.fixture, &data, sigmas);
    assert_eq!(
        calibrate(&problem, &options),
        Err(SolveError::NonFiniteResidual {
            reading: kincal::measure::measurement::ReadingRef {
                number: 43,
                line: None
            },
            pose_id: 42
        })
    );
    // Made in memory, the reading is named by its 1-based number, said as such.
    let err = calibrate(&problem, &options).unwrap_err().to_string();
    assert!(err.starts_with("reading 43 (pose 42)"), "{err}");

    let problem = Problem::new(&s.design, &s.fixture, &bad, sigmas);
    let unknown = problem
        .unknowns()
        .fixing(&problem.declared_free(), "fix", &["L9.x".to_string()])
        .unwrap_err();
    assert_eq!(unknown.name, "L9.x");
    let wrong = CalibrationOptions {
        free: Some(FreeSet::all_free(problem.n_params() + 1)),
        ..CalibrationOptions::default()
    };
    assert!(matches!(
        calibrate(&problem, &wrong),
        Err(SolveError::FreeSetLength { .. })
    ));
    let wrong = CalibrationOptions {
        lambda_decrease: 2.0,
        ..CalibrationOptions::default()
    };
    assert!(matches!(
        calibrate(&problem, &wrong),
        Err(SolveError::InvalidOption {
            field: "lambda_decrease",
            ..
        })
    ));
    let wrong = CalibrationOptions {
        loss: Loss::Huber { scale: 0.0 },
        ..CalibrationOptions::default()
    };
    assert!(matches!(
        calibrate(&problem, &wrong),
        Err(SolveError::Loss(_))
    ));
}

#[test]
fn reported_standard_deviations_match_the_monte_carlo_spread() {
    use kincal::solve::uncertainty::{UncertaintyOptions, summary_uncertainty};
    let s = setup(11);
    let noise = 0.01;
    let sigmas = NoiseSigmas {
        ballbar_mm: noise,
        ..NoiseSigmas::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let base = simulate(&s.truth, &s.fixture, &mut rng, 400, 0.0);
    let fixed = regular_fixed(&Problem::new(&s.design, &s.fixture, &base, sigmas));
    let q_check = vec![30.0, 60.0, -40.0, 20.0, 45.0, 10.0];
    let point = s.fixture.spheres_mm[0];
    let runs = 200;
    let mut estimates: Vec<Vec<f64>> = Vec::new();
    let mut positions: Vec<Vector3<f64>> = Vec::new();
    let mut reported: Vec<Vec<f64>> = Vec::new();
    let mut reported_pos_var = 0.0;
    let mut free_idx = Vec::new();
    for _ in 0..runs {
        // The same configurations, fresh length noise.
        let mut data = Dataset::new(6);
        for i in 0..base.len() {
            let mut reading = *base.reading(i);
            if let Observation::BallBar { length_mm, .. } = &mut reading.observation {
                *length_mm += noise * gaussian(&mut rng);
            }
            data.push(base.q(i), reading);
        }
        let problem = Problem::new(&s.design, &s.fixture, &data, sigmas);
        let options = CalibrationOptions {
            free: Some(FreeSet::all_free_except(problem.n_params(), &fixed.clone())),
            ..CalibrationOptions::default()
        };
        let summary = calibrate(&problem, &options).unwrap();
        assert!(summary.usable, "{}", summary.brief_report());
        let u = summary_uncertainty(&problem, &summary, &UncertaintyOptions::default()).unwrap();
        assert_eq!(u.rank, 36);
        assert!(u.undetermined.is_empty());
        free_idx = u.free.free_indices();
        reported.push(u.params.iter().map(|p| p.std_dev.unwrap()).collect());
        reported_pos_var += u
            .position_covariance_mm2(&problem, &summary.params, &q_check, &point)
            .unwrap()
            .trace();
        let est = estimate(&s.design, &summary.params);
        let chain = Chain::new(&est);
        let mut ws = Workspace::new(&chain);
        positions.push(point_world_mm(&chain, &mut ws, &q_check, &point));
        estimates.push(free_idx.iter().map(|&j| summary.params[j]).collect());
    }
    let n = runs as f64;
    for (k, &j) in free_idx.iter().enumerate() {
        let mean = estimates.iter().map(|e| e[k]).sum::<f64>() / n;
        let spread =
            (estimates.iter().map(|e| (e[k] - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let claimed = reported.iter().map(|r| r[k]).sum::<f64>() / n;
        let ratio = claimed / spread;
        assert!(
            (0.8..1.2).contains(&ratio),
            "{}: reported {claimed:.3e}, spread {spread:.3e}",
            s.design.param_name(j)
        );
    }
    let mean = positions.iter().sum::<Vector3<f64>>() / n;
    let spread_var = positions
        .iter()
        .map(|p| (p - mean).norm_squared())
        .sum::<f64>()
        / (n - 1.0);
    let ratio = (reported_pos_var / n / spread_var).sqrt();
    assert!(
        (0.8..1.2).contains(&ratio),
        "position error: reported/spread {ratio}"
    );
}

#[test]
fn singular_uncertainty_reports_the_undetermined_directions() {
    use kincal::solve::uncertainty::{UncertaintyOptions, summary_uncertainty};
    let s = setup(13);
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let data = simulate(&s.truth, &s.fixture, &mut rng, 400, 0.01);
    let sigmas = NoiseSigmas {
        ballbar_mm: 0.01,
        ..NoiseSigmas::default()
    };
    let problem = Problem::new(&s.design, &s.fixture, &data, sigmas);
    let options = CalibrationOptions {
        free: Some(FreeSet::all_free(problem.n_params())),
        ..CalibrationOptions::default()
    };
    let summary = calibrate(&problem, &options).unwrap();
    let u = summary_uncertainty(&problem, &summary, &UncertaintyOptions::default()).unwrap();
    assert_eq!(u.rank, 36);
    assert_eq!(u.undetermined.len(), 18);
    assert_eq!(u.degrees_of_freedom, 400 - 36);
    assert!(
        (u.residual_sigma - 1.0).abs() < 0.15,
        "{}",
        u.residual_sigma
    );
    // Undetermined parameters get no number, and every std dev given is finite and small.
    assert!(u.params.iter().any(|p| p.std_dev.is_none()));
    for p in u.params.iter().filter_map(|p| p.std_dev) {
        assert!(p.is_finite() && p < 10.0, "{p}");
    }
    // The sphere positions are determined all the same.
    let e = u
        .expected_position_error_mm(
            &problem,
            &summary.params,
            &[10.0, 50.0, -30.0, 0.0, 30.0, 0.0],
            &s.fixture.spheres_mm[1],
        )
        .unwrap();
    assert!(e > 0.0 && e < 0.05, "{e}");
}

#[test]
fn readings_that_do_not_fit_the_set_up_are_errors_not_panics() {
    // A library user can build a data set by hand; an id outside the fixture must not index
    // out of bounds inside the solver.
    let design = puma560();
    let fixture = paper_fixture();
    let mut data = Dataset::new(6);
    for i in 0..60 {
        let q = [i as f64, -30.0, 40.0, 10.0, 20.0, 30.0];
        data.push(
            &q,
            Reading {
                pose_id: i,
                observation: Observation::BallBar {
                    chuck: if i == 17 { 5 } else { 0 },
                    sphere: 0,
                    bar: 0,
                    length_mm: 460.0,
                },
            },
        );
    }
    let problem = Problem::new(&design, &fixture, &data, NoiseSigmas::default());
    let options = CalibrationOptions {
        free: Some(FreeSet::all_free(problem.n_params())),
        ..CalibrationOptions::default()
    };
    let err = calibrate(&problem, &options).unwrap_err();
    assert!(matches!(err, SolveError::Problem(_)), "{err:?}");
    let text = err.to_string();
    // The 18th reading, said as such (it was made in memory).
    assert!(
        text.contains("reading 18") && text.contains("chuck"),
        "{text}"
    );
}

/// The solver accumulates only the free columns while it steps (the kernel's free block is bit
/// for bit the full one's, see `solve::normal`'s tests); what it reports must be what a full
/// accumulation at its result gives: the final cost, the reduced chi-square, and the rank over
/// every unknown, recounted here from a full pass by the test's own eigenvalue count.
#[test]
fn skipping_held_columns_changes_no_reported_figure() {
    let s = setup(8);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let data = simulate(&s.truth, &s.fixture, &mut rng, 3000, 0.01);
    let sigmas = NoiseSigmas {
        ballbar_mm: 0.01,
        ..NoiseSigmas::default()
    };
    let problem = Problem::new(&s.design, &s.fixture, &data, sigmas);
    let np = problem.n_params();
    let options = CalibrationOptions {
        free: Some(FreeSet::all_free_except(np, &regular_fixed(&problem))),
        ..CalibrationOptions::default()
    };
    let summary = calibrate(&problem, &options).unwrap();
    assert!(summary.usable, "{}", summary.full_report());
    assert_eq!(summary.n_free, 36);
    let full = accumulate(&problem, &summary.params, &Loss::Squared);
    assert_eq!(summary.final_cost.to_bits(), full.cost.to_bits());
    let dof = summary.n_residuals - summary.rank;
    assert_eq!(summary.reduced_chi_square, 2.0 * full.cost / dof as f64);
    // Singular values of the unit-column J over every unknown, from J^T J (resolvable to about
    // 1e-7 of the largest; the 36 identifiable ones are far above, the 18 redundancies below).
    let d: Vec<f64> = (0..np).map(|j| full.jtj[(j, j)].sqrt()).collect();
    let scaled = nalgebra::DMatrix::from_fn(np, np, |a, b| full.jtj[(a, b)] / (d[a] * d[b]));
    let eig = scaled.symmetric_eigenvalues();
    let max = eig.max();
    let rank = eig.iter().filter(|&&v| v > 1e-12 * max).count();
    assert_eq!(rank, 36);
    assert_eq!(summary.rank_all_unknowns, rank);
    assert_eq!(summary.rank, summary.n_free);
}

/// With 30% gross outliers a robust fit recovers the parameters; its verdict is judged on the
/// inliers (the down-weighted readings would put the chi-square in the hundreds) and counts the
/// readings it set aside, which are the corrupted ones.
#[test]
fn a_robust_fit_is_judged_on_its_inliers() {
    let s = setup(5);
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let noise = 0.01;
    let clean = simulate(&s.truth, &s.fixture, &mut rng, 1000, noise);
    let mut dirty = Dataset::new(clean.n_joints());
    let mut corrupted = 0;
    for i in 0..clean.len() {
        let mut reading = *clean.reading(i);
        if rng.random_range(0.0..1.0) < 0.3
            && let Observation::BallBar { length_mm, .. } = &mut reading.observation
        {
            *length_mm +=
                rng.random_range(1.0..5.0) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            corrupted += 1;
        }
        dirty.push(clean.q(i), reading);
    }
    let sigmas = NoiseSigmas {
        ballbar_mm: noise,
        ..NoiseSigmas::default()
    };
    let problem = Problem::new(&s.design, &s.fixture, &dirty, sigmas);
    let free = Some(FreeSet::all_free_except(
        problem.n_params(),
        &regular_fixed(&problem),
    ));
    // Plain least squares on the same data: not usable, and far off.
    let plain = calibrate(
        &problem,
        &CalibrationOptions {
            free: free.clone(),
            ..CalibrationOptions::default()
        },
    )
    .unwrap();
    assert!(!plain.usable && plain.inlier.is_none());
    let plain_error = held_out_error(&s.truth, &estimate(&s.design, &plain.params), &s.fixture, 8);
    for loss in [Loss::Huber { scale: 3.0 }, Loss::Cauchy { scale: 3.0 }] {
        let options = CalibrationOptions {
            loss,
            free: free.clone(),
            ..CalibrationOptions::default()
        };
        let summary = calibrate(&problem, &options).unwrap();
        assert!(summary.usable, "{loss:?}: {}", summary.usable_reason);
        let fit = summary.inlier.expect("a robust loss reports its inliers");
        // The corrupted readings (1 to 5 mm at a sigma of 0.01 mm) and about 0.3% of the clean
        // ones (beyond 3 sigma) are down-weighted.
        let clean_tail = (clean.len() - corrupted) as f64 * 0.0027;
        let extra = fit.downweighted as f64 - corrupted as f64;
        assert!(
            (0.0..=4.0 * clean_tail + 3.0).contains(&extra),
            "{loss:?}: {} down-weighted, {corrupted} corrupted",
            fit.downweighted
        );
        assert_eq!(fit.inliers + fit.downweighted, dirty.len());
        assert!((0.8..1.2).contains(&fit.reduced_chi_square), "{fit:?}");
        assert!(
            summary.reduced_chi_square > 10.0,
            "the robust cost counts the outliers"
        );
        assert!(
            summary.usable_reason.contains("down-weighted"),
            "{}",
            summary.usable_reason
        );
        let error = held_out_error(
            &s.truth,
            &estimate(&s.design, &summary.params),
            &s.fixture,
            8,
        );
        assert!(
            error < plain_error / 3.0,
            "{loss:?}: held-out {error} mm, LS {plain_error} mm"
        );
    }
}

/// The bar offset test at the solution, from the Jacobian sums a factor pass keeps (as the
/// solve's last pass does) and from a pass of its own (`systematic_residuals`): the same
/// figures, and the workflow's; a bar read 0.3 mm long shows against the other.
#[test]
fn the_bar_test_from_the_solve_pass_equals_its_own_pass() {
    use kincal::cell::simulate::{NoiseModel, random_ballbar_dataset};
    use kincal::solve::calibration::{WorkflowOptions, calibrate_with_report};
    use kincal::solve::diagnostics::Residuals;
    use kincal::solve::normal::accumulate_with_factor;
    use kincal::solve::systematic::{systematic_residuals, systematic_residuals_from};
    let fixture = paper_fixture();
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let truth = perturbed(&puma560(), &mut rng, 0.5, 0.05, 2e-4);
    let noise = NoiseModel {
        lvdt_mm: 0.02,
        ..NoiseModel::none()
    };
    let mut data = Dataset::new(6);
    for (bar, seed, bias_mm) in [(0, 1, 0.0), (1, 2, 0.3)] {
        let part = random_ballbar_dataset(&truth, &fixture, bar, 3000, &noise, seed).unwrap();
        for i in 0..part.len() {
            let mut reading = *part.reading(i);
            if let Observation::BallBar { length_mm, .. } = &mut reading.observation {
                *length_mm += bias_mm;
            }
            data.push(part.q(i), reading);
        }
    }
    let model = puma560();
    let sigmas = NoiseSigmas {
        ballbar_mm: 0.02,
        ..NoiseSigmas::default()
    };
    let problem = Problem::new(&model, &fixture, &data, sigmas);
    let report = calibrate_with_report(&problem, &WorkflowOptions::default()).unwrap();
    let params = &report.summary.params;
    let unc = report.uncertainty.as_ref();
    // A factor pass at the solution, as the solve's last one is when it guesses it.
    let (ne, factor) =
        accumulate_with_factor(&problem, params, &Loss::Squared, &Default::default());
    assert!(factor.is_some());
    let rows = ne.kept.expect("kept with the factor");
    let sums = rows.bar_jacobian_sums.expect("the bars' sums");
    assert_eq!(sums.len(), fixture.bars.len() * problem.n_params());
    let kept = systematic_residuals_from(
        &Residuals::from_weighted(&problem, rows.weighted_residuals),
        params,
        unc,
        Some(&sums),
    );
    let own = systematic_residuals(&problem, params, unc);
    assert_eq!(own.bars.len(), 2);
    for (a, b) in own
        .bars
        .iter()
        .zip(kept.bars.iter().chain(&report.systematic.bars))
    {
        assert_eq!(a.readings, b.readings);
        let (oa, ob) = (a.offset_mm.unwrap(), b.offset_mm.unwrap());
        assert!((oa - ob).abs() <= 1e-9 * oa.abs().max(1e-3), "{oa} vs {ob}");
        let (za, zb) = (a.z.unwrap(), b.z.unwrap());
        assert!((za - zb).abs() <= 1e-9 * za.abs().max(1.0), "{za} vs {zb}");
        assert_eq!(a.significant, b.significant);
    }
    // Each bar tested alone against a fit that split the 0.3 mm between them: the long bar
    // (bar610) wants a negative offset, the other a positive one, both far beyond their sigma.
    let offset = |i: usize| own.bars[i].offset_mm.unwrap();
    assert!(offset(1) < 0.0 && offset(0) > 0.0, "{:?}", own.bars);
    assert!(own.bars.iter().all(|b| b.significant), "{:?}", own.bars);
}
