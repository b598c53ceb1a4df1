//! Each stage of `kincal calibrate` apart, on the data of `kincal calibrate` in
//! docs/performance.md (the PUMA 560, 8000 or 10^5 ball-bar readings at random configurations,
//! the paper's fixture): the identifiability analysis and its pass, the solve, the uncertainty
//! and the report's figures. Reading the CSV is `io`'s bench.
//!
//! `cargo bench -p kincal --bench stages`

use std::hint::black_box;

use kincal::Problem;
use kincal::solve::calibration::{CalibrationReport, WorkflowOptions, calibrate_with_report};
use kincal::solve::diagnostics::Residuals;
use kincal::solve::endpoint_prediction::{PREDICTION_MAX_CONFIGURATIONS, PredictionSites};
use kincal::solve::systematic::systematic_residuals_from;
use kincal::solve::uncertainty::summary_uncertainty;

mod common;
use common::{sigmas, simulated};

fn main() {
    divan::main();
}

/// The whole library workflow, as `kincal calibrate` runs it after reading.
#[divan::bench(args = [8000, 100_000], sample_count = 10, sample_size = 1)]
fn workflow(bencher: divan::Bencher, n: usize) {
    let (model, fixture, data) = simulated(n);
    let problem = Problem::new(&model, &fixture, &data, sigmas());
    let options = WorkflowOptions::default();
    bencher.bench(|| black_box(calibrate_with_report(&problem, &options).unwrap()));
}

/// The report stage's figures at the solution: one residual pass and its statistics, outliers,
/// groups and point errors, the bar score test, and the predicted error at the readings.
#[divan::bench(args = [8000, 100_000], sample_count = 10, sample_size = 1)]
fn report_figures(bencher: divan::Bencher, n: usize) {
    at_solution(n, |problem, report| {
        let params = &report.summary.params;
        let unc = report.uncertainty.as_ref().unwrap();
        bencher.bench(|| {
            let after = Residuals::at(problem, params);
            black_box((after.statistics(), after.outliers(3.0), after.groups()));
            black_box(systematic_residuals_from(
                &after,
                params,
                Some(unc),
                report
                    .summary
                    .at_solution
                    .as_ref()
                    .and_then(|k| k.bar_jacobian_sums.as_deref()),
            ));
            let sites = PredictionSites::Readings {
                max_configs: PREDICTION_MAX_CONFIGURATIONS,
            };
            black_box(
                unc.predicted_position_errors(problem, params, &sites)
                    .unwrap(),
            )
        });
    });
}

/// The covariance, standard deviations and correlations from the solve's factor.
#[divan::bench(args = [8000], sample_count = 20)]
fn uncertainty(bencher: divan::Bencher, n: usize) {
    let options = WorkflowOptions::default().uncertainty;
    at_solution(n, |problem, report| {
        bencher
            .bench(|| black_box(summary_uncertainty(problem, &report.summary, &options).unwrap()));
    });
}

/// The report's predicted end-point errors: at (up to 2000 of) the readings and at the 400
/// random workspace configurations, from the covariance at the solution.
#[divan::bench(args = [8000], sample_count = 30)]
fn predicted_errors(bencher: divan::Bencher, n: usize) {
    let at_readings = PredictionSites::Readings {
        max_configs: PREDICTION_MAX_CONFIGURATIONS,
    };
    let workspace = PredictionSites::Workspace { n: 400, seed: 7 };
    at_solution(n, |problem, report| {
        let params = &report.summary.params;
        let unc = report.uncertainty.as_ref().unwrap();
        bencher.bench(|| {
            let a = unc.predicted_position_errors(problem, params, &at_readings);
            let b = unc.predicted_position_errors(problem, params, &workspace);
            black_box((a.unwrap(), b.unwrap()))
        });
    });
}

/// The bench's `n`-reading problem calibrated by the workflow: `f` gets it and its report.
fn at_solution(n: usize, f: impl FnOnce(&Problem, &CalibrationReport)) {
    let (model, fixture, data) = simulated(n);
    let problem = Problem::new(&model, &fixture, &data, sigmas());
    let report = calibrate_with_report(&problem, &WorkflowOptions::default()).unwrap();
    f(&problem, &report);
}
