//! The calibration workflow evaluates the data once at the design values (the identifiability
//! factor and the solve's first normal equations) and takes the ranks and the covariance at the
//! solution from the solver's last pass: checked here against the same figures computed each by
//! its own pass.

use kincal::cell::simulate::{NoiseModel, perturb, random_ballbar_dataset};
use kincal::paper::paper_tolerances;
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::calibration::{WorkflowOptions, calibrate_with_report};
use kincal::solve::identifiability::{IdentifiabilityOptions, analyze};
use kincal::solve::lm::{CalibrationOptions, calibrate};
use kincal::solve::loss::Loss;
use kincal::solve::rank::{RankOptions, scaled_factor};
use kincal::solve::uncertainty::{UncertaintyOptions, estimate_uncertainty};
use kincal::{NoiseSigmas, Problem};

fn assert_close(a: f64, b: f64, what: &str) {
    let scale = a.abs().max(b.abs());
    assert!(
        (a - b).abs() <= 1e-9 * scale,
        "{what}: {a} against {b} (separate)"
    );
}

#[test]
fn one_pass_workflow_equals_the_separate_computations() {
    let (model, fixture) = (puma560(), paper_fixture());
    let truth = perturb(&model, &paper_tolerances(), 3);
    let data =
        random_ballbar_dataset(&truth, &fixture, 1, 3000, &NoiseModel::default(), 8).unwrap();
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    for loss in [Loss::Squared, Loss::Huber { scale: 3.0 }] {
        let options = WorkflowOptions {
            solver: CalibrationOptions {
                loss,
                ..CalibrationOptions::default()
            },
            ..WorkflowOptions::default()
        };
        let report = calibrate_with_report(&problem, &options).unwrap();

        // Separately: the analysis at the design values by its own pass, ...
        let initial = problem.initial_params();
        let ident = analyze(&problem, &initial, &IdentifiabilityOptions::default()).unwrap();
        assert_eq!(report.identifiability.as_ref(), Some(&ident));
        assert_eq!(ident.rank, 36);
        // ... the solve from its own first pass, ...
        let solver = CalibrationOptions {
            free: Some(ident.free_set()),
            ..options.solver.clone()
        };
        let summary = calibrate(&problem, &solver).unwrap();
        let fast = &report.summary;
        for (a, b) in fast.params.iter().zip(&summary.params) {
            assert_close(*a, *b, "parameter");
        }
        assert_close(fast.final_cost, summary.final_cost, "final cost");
        assert_eq!(
            (fast.rank, fast.rank_start, fast.rank_all_unknowns),
            (summary.rank, summary.rank_start, summary.rank_all_unknowns)
        );
        assert_eq!(fast.iterations, summary.iterations);
        // ... the factor at the solution and the covariance by a pass of their own.
        let factor = fast
            .factor
            .as_ref()
            .expect("the last pass built the factor");
        let own = scaled_factor(&problem, &fast.params, &loss, &RankOptions::default()).unwrap();
        assert_eq!(factor, &own);
        let unc = estimate_uncertainty(
            &problem,
            &fast.params,
            &fast.free,
            &loss,
            &UncertaintyOptions::default(),
        )
        .unwrap();
        let fast_unc = report.uncertainty.as_ref().unwrap();
        assert_eq!(fast_unc.rank, unc.rank);
        assert_close(
            fast_unc.residual_sigma,
            unc.residual_sigma,
            "residual sigma",
        );
        let scale = unc.covariance.amax();
        assert!(scale > 0.0);
        for (a, b) in fast_unc.covariance.iter().zip(unc.covariance.iter()) {
            assert!((a - b).abs() <= 1e-9 * scale, "covariance {a} against {b}");
        }
        for (a, b) in fast_unc.params.iter().zip(&unc.params) {
            match (a.std_dev, b.std_dev) {
                (Some(x), Some(y)) => assert_close(x, y, &a.name),
                (x, y) => assert_eq!(x, y, "{}", a.name),
            }
        }
    }
}
