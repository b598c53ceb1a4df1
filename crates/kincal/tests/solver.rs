//! Identification, uncertainty and validation on simulated PUMA 560 ball-bar data with a known
//! truth.

use kincal::kinematics::{Chain, Workspace, point_world_mm};
use kincal::loss::Loss;
use kincal::measurement::{Dataset, Observation, Reading};
use kincal::model::{Model, Unit};
use kincal::normal::accumulate;
use kincal::samples::{paper_fixture, puma560};
use kincal::solver::{CalibrationOptions, FixedParams, SolveError, calibrate};
use kincal::validate::{ResidualKind, endpoint_position_errors};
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

fn random_configs(model: &Model, rng: &mut ChaCha8Rng, n: usize) -> Vec<Vec<f64>> {
    (0..n)
        .map(|_| {
            model
                .joints()
                .iter()
                .map(|j| rng.random_range(j.lower..j.upper))
                .collect()
        })
        .collect()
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

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The worst held-out end-point error (mm) at the three sphere points on fresh configurations.
fn held_out_error(truth: &Model, estimate: &Model, fixture: &Fixture, seed: u64) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let q = random_configs(truth, &mut rng, 200);
    fixture
        .spheres_mm
        .iter()
        .map(|s| endpoint_position_errors(truth, estimate, s, &q).unwrap().max_mm)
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
            g_kj.dot(&g_kk.cholesky().expect("kept columns are independent").solve(&g_kj))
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

fn estimate(design: &Model, params: &[f64]) -> Model {
    design.with_params(&params[..design.n_params()]).unwrap()
}

/// Table II's 18 fixed parameters are not stated for link 1; this takes the preference order
/// "everything else first, then Table II's fixed rows, then link 1 and J1", so that the greedy
/// choice fixes Table II's rows where they are redundant.
fn paper_like_preference(model: &Model) -> Vec<usize> {
    let table_fixed = [
        "L2.alpha", "J2.offset", "L3.z", "L3.alpha", "J3.offset", "L4.z", "L4.alpha",
        "J4.offset", "L5.z", "L5.alpha", "J5.offset", "L6.z", "L6.alpha", "L7.z", "L7.alpha",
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
        fixed: FixedParams::None,
        ..CalibrationOptions::default()
    };
    let all_free = calibrate(&problem, &options).unwrap();
    eprintln!("{}", all_free.full_report());
    assert!(all_free.termination.is_converged(), "{}", all_free.brief_report());
    assert_eq!(all_free.rank, 36, "{}", all_free.brief_report());
    assert!(all_free.iterations <= 10, "{}", all_free.brief_report());
    let err = held_out_error(&s.truth, &estimate(&s.design, &all_free.params), &s.fixture, 77);
    assert!(err < 1e-6, "all free: held-out error {err} mm");

    // 18 fixed by the greedy independent-column choice.
    let fixed = greedy_fixed_set(&problem, &paper_like_preference(&s.design));
    assert_eq!(fixed.len(), 18, "{:?}", fixed.iter().map(|&i| s.design.param_name(i)).collect::<Vec<_>>());
    let options = CalibrationOptions {
        fixed: FixedParams::Indices(fixed),
        ..CalibrationOptions::default()
    };
    let regular = calibrate(&problem, &options).unwrap();
    eprintln!("{}", regular.full_report());
    assert!(regular.termination.is_converged(), "{}", regular.brief_report());
    assert_eq!(regular.rank, 36);
    assert!(regular.iterations <= 10, "{}", regular.brief_report());
    let err = held_out_error(&s.truth, &estimate(&s.design, &regular.params), &s.fixture, 77);
    assert!(err < 1e-6, "18 fixed: held-out error {err} mm");
}
