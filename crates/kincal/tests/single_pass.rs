//! The calibration workflow evaluates the data once at the design values (the identifiability
//! factor and the solve's first normal equations) and takes the ranks and the covariance at the
//! solution from the solver's last pass: checked here against the same figures computed each by
//! its own pass.

use kincal::cell::simulate::{NoiseModel, perturb, random_ballbar_dataset};
use kincal::paper::paper_tolerances;
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::calibration::{HeldChoice, WorkflowOptions, calibrate_with_report};
use kincal::solve::identifiability::{IdentifiabilityOptions, analyze};
use kincal::solve::lm::{CalibrationOptions, calibrate};
use kincal::solve::loss::Loss;
use kincal::solve::normal::accumulate;
use kincal::solve::uncertainty::{
    UncertaintyOptions, estimate_uncertainty, uncertainty_from_normal,
};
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
        // Every stage's wall time is charged once: they add up to the total.
        let t = report.stage_times_s;
        let stages = [t.identifiability_s, t.solve_s, t.uncertainty_s, t.report_s];
        assert!(stages.iter().all(|&s| s >= 0.0), "{t:?}");
        let sum: f64 = stages.iter().sum();
        assert!(
            sum <= t.total_s && sum >= 0.95 * t.total_s - 1e-4,
            "{sum} against {t:?}"
        );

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
        // ... and the covariance by a factor pass of its own. The free columns are well
        // conditioned here, so the solve built no factor at its end: the figures come from
        // the normal equations of its last pass.
        assert!(fast.factor.is_none(), "no factor at the solution");
        let jtj = fast
            .normal_at_solution
            .as_ref()
            .expect("J^T J at the solution");
        let own = accumulate(&problem, &fast.params, &loss);
        for (a, b) in jtj.iter().zip(own.jtj.iter()) {
            assert_eq!(a.to_bits(), b.to_bits(), "J^T J at the solution");
        }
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
        // And against the textbook formula: s^2 times the inverse of the free J^T J.
        let free_idx = fast.free.free_indices();
        let nf = free_idx.len();
        let sub = nalgebra::DMatrix::from_fn(nf, nf, |i, k| own.jtj[(free_idx[i], free_idx[k])]);
        let inverse = sub.try_inverse().expect("free J^T J invertible");
        let s2 = 2.0 * fast.final_cost / (fast.n_residuals - nf) as f64;
        for i in 0..nf {
            for k in 0..nf {
                let want = s2 * inverse[(i, k)];
                let got = fast_unc.covariance[(i, k)];
                assert!(
                    (got - want).abs() <= 1e-8 * scale,
                    "covariance ({i}, {k}): {got} against the inverse's {want}"
                );
            }
        }
    }
}

/// With every unknown free the free `J^T J` is singular (the model's redundancies): the normal
/// equations do not decide the figures, which come from a factor, as from a pass of their own.
#[test]
fn a_singular_free_set_takes_its_figures_from_a_factor() {
    let (model, fixture) = (puma560(), paper_fixture());
    let truth = perturb(&model, &paper_tolerances(), 3);
    let data = random_ballbar_dataset(&truth, &fixture, 1, 600, &NoiseModel::default(), 8).unwrap();
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let options = WorkflowOptions {
        choice: HeldChoice::AllFree,
        ..WorkflowOptions::default()
    };
    let report = calibrate_with_report(&problem, &options).unwrap();
    let fast = &report.summary;
    let jtj = fast
        .normal_at_solution
        .as_ref()
        .expect("J^T J at the solution");
    let opts = UncertaintyOptions::default();
    let from_normal = uncertainty_from_normal(
        &problem,
        &fast.params,
        &fast.free,
        jtj,
        fast.final_cost,
        &opts,
    );
    assert_eq!(from_normal, Ok(None), "a singular J^T J decides nothing");
    let own =
        estimate_uncertainty(&problem, &fast.params, &fast.free, &Loss::Squared, &opts).unwrap();
    let unc = report.uncertainty.as_ref().unwrap();
    assert_eq!((unc.rank, unc.undetermined.len()), (36, 18));
    assert_eq!(unc.rank, own.rank);
    let scale = own.covariance.amax();
    for (a, b) in unc.covariance.iter().zip(own.covariance.iter()) {
        assert!((a - b).abs() <= 1e-9 * scale, "covariance {a} against {b}");
    }
}
