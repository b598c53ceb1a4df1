//! Solver speed: FK + one parameter-Jacobian row, one accumulation pass, full calibrations.
//!
//! `cargo bench -p kincal --bench solver`; set `KINCAL_BENCH_1E6=1` to add N = 10^6. The data
//! are those of `kincal benchmark` (docs/performance.md).

use std::hint::black_box;

use kincal::Problem;
use kincal::model::FreeSet;
use kincal::model::kinematics::{Chain, Workspace, forward_kinematics, point_param_row};
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::lm::{CalibrationOptions, calibrate};
use kincal::solve::loss::Loss;
use kincal::solve::normal::{accumulate, evaluate_cost};

mod common;
use common::{sigmas, simulated};

fn main() {
    divan::main();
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
    let problem = Problem::new(&model, &fixture, &data, sigmas());
    let p = problem.initial_params();
    bencher.bench(|| black_box(accumulate(&problem, &p, &Loss::Squared)));
}

#[divan::bench(args = [8000])]
fn cost_pass(bencher: divan::Bencher, n: usize) {
    let (model, fixture, data) = simulated(n);
    let problem = Problem::new(&model, &fixture, &data, sigmas());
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
    let problem = Problem::new(&model, &fixture, &data, sigmas());
    let options = CalibrationOptions {
        free: Some(FreeSet::all_free(problem.n_params())),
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

/// The same on one thread, for the parallel speed-up (compare with `calibration_two_threads`).
#[divan::bench(args = [8000, 100_000], sample_count = 10, sample_size = 1)]
fn calibration_one_thread(bencher: divan::Bencher, n: usize) {
    bench_calibration(bencher, n, Some(1));
}

/// Two threads explicitly (the global pool may have another size on another machine).
#[divan::bench(args = [8000, 100_000], sample_count = 10, sample_size = 1)]
fn calibration_two_threads(bencher: divan::Bencher, n: usize) {
    bench_calibration(bencher, n, Some(2));
}

/// The whole workflow (`calibrate_with_report`: the solve, residual statistics, uncertainty,
/// outliers) with every parameter free: the library's side of `bench/python_calibrate.py`, which
/// makes the same data in Python and passes them in as numpy arrays.
#[divan::bench(args = [100_000], sample_count = 5, sample_size = 1)]
fn workflow_all_free(bencher: divan::Bencher, n: usize) {
    use kincal::solve::calibration::{HeldChoice, WorkflowOptions, calibrate_with_report};
    let (model, fixture, data) = simulated(n);
    let problem = Problem::new(&model, &fixture, &data, sigmas());
    let options = WorkflowOptions {
        choice: HeldChoice::AllFree,
        ..WorkflowOptions::default()
    };
    bencher.bench(|| black_box(calibrate_with_report(&problem, &options).unwrap()));
}
