//! Solver speed: FK + one parameter-Jacobian row, one accumulation pass, full calibrations.
//!
//! `cargo bench -p kincal --bench solver`; set `KINCAL_BENCH_1E6=1` to add N = 10^6.

use std::hint::black_box;

use kincal::kinematics::{Chain, Workspace, forward_kinematics, point_param_row};
use kincal::loss::Loss;
use kincal::measurement::{Dataset, Observation, Reading};
use kincal::model::{Model, Unit};
use kincal::normal::{accumulate, evaluate_cost};
use kincal::samples::{paper_fixture, puma560};
use kincal::solver::{CalibrationOptions, FixedParams, calibrate};
use kincal::{Fixture, NoiseSigmas, Problem};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() {
    divan::main();
}

fn truth(rng: &mut ChaCha8Rng) -> Model {
    let m = puma560();
    let p: Vec<f64> = (0..m.n_params())
        .map(|i| {
            let d = match m.param_unit(i) {
                Unit::Mm => 1.0,
                Unit::Deg => 0.1,
                Unit::Unitless => 1e-3,
            };
            m.params()[i] + rng.random_range(-d..d)
        })
        .collect();
    m.with_params(&p).unwrap()
}

/// N noisy (0.01 mm) ball-bar readings from a perturbed PUMA over all nine pairings.
fn simulated(n: usize) -> (Model, Fixture, Dataset) {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let truth = truth(&mut rng);
    let fixture = paper_fixture();
    let chain = Chain::new(&truth);
    let mut ws = Workspace::new(&chain);
    let mut data = Dataset::new(6);
    for i in 0..n {
        let q: Vec<f64> = truth
            .joints()
            .iter()
            .map(|j| rng.random_range(j.lower..j.upper))
            .collect();
        let (chuck, sphere) = (i % 3, (i / 3) % 3);
        let p =
            forward_kinematics(&chain, &mut ws, &q).transform_point(&fixture.spheres_mm[sphere]);
        let noise = 0.01 * (rng.random_range(-1.0..1.0f64) + rng.random_range(-1.0..1.0f64));
        data.push(
            &q,
            Reading {
                pose_id: i as u64,
                observation: Observation::BallBar {
                    chuck,
                    sphere,
                    bar: 0,
                    length_mm: (p - fixture.chucks_mm[chuck]).norm() + noise,
                },
            },
        );
    }
    (puma560(), fixture, data)
}

#[divan::bench]
fn fk_and_parameter_row(bencher: divan::Bencher) {
    let model = puma560();
    let chain = Chain::new(&model);
    let mut ws = Workspace::new(&chain);
    let mut row = vec![0.0; model.n_params()];
    let q = [20.0, -40.0, 30.0, 15.0, 40.0, -60.0];
    let s = paper_fixture().spheres_mm[0];
    let dir = nalgebra::Vector3::new(0.6, 0.0, 0.8);
    bencher.bench_local(|| {
        let pose = forward_kinematics(&chain, &mut ws, black_box(&q));
        let p = pose.transform_point(&s);
        point_param_row(&chain, &ws, &p, &dir, &mut row);
        black_box(&row);
    });
}

#[divan::bench(args = [8000])]
fn accumulation_pass(bencher: divan::Bencher, n: usize) {
    let (model, fixture, data) = simulated(n);
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let p = problem.initial_params();
    bencher.bench(|| black_box(accumulate(&problem, &p, &Loss::Squared)));
}

#[divan::bench(args = [8000])]
fn cost_pass(bencher: divan::Bencher, n: usize) {
    let (model, fixture, data) = simulated(n);
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let p = problem.initial_params();
    bencher.bench(|| black_box(evaluate_cost(&problem, &p, &Loss::Squared)));
}

fn sizes() -> Vec<usize> {
    let mut v = vec![800, 8000, 100_000];
    if std::env::var_os("KINCAL_BENCH_1E6").is_some() {
        v.push(1_000_000);
    }
    v
}

fn bench_calibration(bencher: divan::Bencher, n: usize, threads: Option<usize>) {
    let (model, fixture, data) = simulated(n);
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let options = CalibrationOptions {
        fixed: FixedParams::None,
        threads,
        ..CalibrationOptions::default()
    };
    bencher.bench(|| {
        let s = calibrate(&problem, &options).unwrap();
        assert!(s.termination.is_converged());
        black_box(s)
    });
}

/// All 54 parameters free, from design values, on the global pool (2 threads here).
#[divan::bench(args = sizes(), sample_count = 10, sample_size = 1)]
fn calibration(bencher: divan::Bencher, n: usize) {
    bench_calibration(bencher, n, None);
}

/// The same on one thread, for the parallel speed-up.
#[divan::bench(args = [8000, 100_000], sample_count = 10, sample_size = 1)]
fn calibration_one_thread(bencher: divan::Bencher, n: usize) {
    bench_calibration(bencher, n, Some(1));
}
