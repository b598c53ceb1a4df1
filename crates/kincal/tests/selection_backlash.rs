//! The selection's backlash term: every start's design in loss order, the backlash error of a
//! plan against the offsets a one-way approach shifts, and the selection that weighs it.

mod common;
use common::random_rows;
use kincal::cell::exchange::{self, Criterion, ExchangeOptions};
use kincal::cell::plan::*;
use kincal::cell::predict::{Region, plate_centre_mm};
use kincal::cell::select::{self, SelectOptions, SelectSize, select_plan};
use kincal::model::{JointParam, ParamKind, param_index};
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::validate::endpoint_position_errors;
use kincal::*;
use nalgebra::DMatrix;

/// `select_starts` gives every start once, best loss first (computed here by explicit inverses
/// and determinants), and `select` is its first.
#[test]
fn select_starts_orders_every_start_by_its_loss() {
    let (n, p) = (40, 4);
    let w = DMatrix::from_fn(p, p, |i, j| if i == j { 1.0 + i as f64 } else { 0.2 });
    for seed in 1..=3 {
        let c = random_rows(n, p, 10 + seed);
        for crit in [Criterion::D, Criterion::I] {
            let opts = ExchangeOptions {
                n: 8,
                criterion: crit,
                restarts: 5,
                seed,
                ..ExchangeOptions::default()
            };
            let starts = exchange::select_starts(&c, Some(&w), &opts).unwrap();
            let mut ids: Vec<usize> = starts.iter().map(|s| s.start).collect();
            ids.sort_unstable();
            assert_eq!(ids, (0..=5).collect::<Vec<_>>());
            let loss = |s: &[usize]| -> f64 {
                let mut m = DMatrix::<f64>::identity(p, p) * opts.ridge;
                for &i in s {
                    let x = nalgebra::DVector::from_column_slice(&c.rows[i * p..(i + 1) * p]);
                    m += &x * x.transpose();
                }
                match crit {
                    Criterion::D => -m.determinant().ln(),
                    _ => (&w * m.try_inverse().unwrap()).trace(),
                }
            };
            for pair in starts.windows(2) {
                let (a, b) = (loss(&pair[0].selected), loss(&pair[1].selected));
                assert!(a <= b + 1e-9 * b.abs().max(1.0), "{crit:?}: {a} then {b}");
            }
            assert_eq!(
                exchange::select(&c, Some(&w), &opts).unwrap(),
                starts[0].clone()
            );
        }
    }
}

/// A small plan whose every data point is approached with every joint rising (a via point 2
/// deg below it first): the backlash is then the same at every reading, the links at `q - b`,
/// which is the nominal robot with every joint offset lowered by `b`. Its backlash error is the
/// end-point error of that robot, and none without backlash.
#[test]
fn backlash_error_of_a_one_way_approach_is_that_of_shifted_offsets() {
    let (model, fixture) = (puma560(), paper_fixture());
    let opts = PlanOptions {
        latitudes_deg: linspace(15.0, 65.0, 4),
        longitudes_deg: linspace(130.0, 230.0, 6),
        ..PlanOptions::default()
    };
    let (grid, _) = plan_shells(&model, &fixture, &opts).unwrap();
    let mut one_way = Plan::default();
    for p in grid.points.iter().filter(|p| p.kind == PointKind::Data) {
        let mut below = p.clone();
        below.kind = PointKind::Via;
        below.q.iter_mut().for_each(|q| *q -= 2.0);
        one_way.points.push(below);
        one_way.points.push(p.clone());
    }
    let region = Region::random(&model, &fixture, 80, 20.0, plate_centre_mm(&fixture), 3);
    let sigmas = NoiseSigmas::default();
    let error = |b: f64| {
        select::backlash_error_mm(&model, &fixture, sigmas, &one_way, &region, b, false)
            .unwrap()
            .unwrap()
    };
    assert!(error(0.0) < 1e-7, "{}", error(0.0));
    let b = 0.01;
    let mut params = model.params().to_vec();
    for joint in 0..model.n_joints() {
        params[param_index(ParamKind::Joint {
            joint,
            which: JointParam::Offset,
        })] -= b;
    }
    let shifted = model.with_params(&params).unwrap();
    let want = endpoint_position_errors(
        &model,
        &shifted,
        &region.point_in_endpoint_mm,
        &region.configurations,
    )
    .unwrap()
    .rms_mm;
    let got = error(b);
    assert!(want > 0.05, "{want}");
    assert!((got - want).abs() < 0.02 * want, "{got} vs {want}");
}

/// With backlash the selection keeps the design of least predicted mean squared error plus the
/// square of its backlash error: no worse by that sum than the design of best criterion, and
/// its report says its own plan's backlash error.
#[test]
fn selection_with_backlash_weighs_each_designs_backlash_error() {
    let (model, fixture) = (puma560(), paper_fixture());
    let opts = PlanOptions {
        latitudes_deg: linspace(15.0, 65.0, 4),
        longitudes_deg: linspace(130.0, 230.0, 6),
        orientations_per_point: 3,
        ..PlanOptions::default()
    };
    let (candidates, _) = plan_shells(&model, &fixture, &opts).unwrap();
    let region = Region::random(&model, &fixture, 80, 20.0, plate_centre_mm(&fixture), 5);
    let sigmas = NoiseSigmas::default();
    let sel = SelectOptions {
        size: SelectSize::Readings(30),
        restarts: 4,
        ..SelectOptions::default()
    };
    assert_eq!(sel.backlash_deg, select::DEFAULT_BACKLASH_DEG);
    let run = |sel: &SelectOptions| {
        select_plan(&model, &fixture, sigmas, &candidates, &opts, &region, sel).unwrap()
    };
    let (plan, weighed) = run(&sel);
    let (plain_plan, plain) = run(&SelectOptions {
        backlash_deg: 0.0,
        ..sel.clone()
    });
    assert_eq!(plain.backlash_error_mm, 0.0);
    let error = |plan: &Plan| {
        select::backlash_error_mm(
            &model,
            &fixture,
            sigmas,
            plan,
            &region,
            sel.backlash_deg,
            false,
        )
        .unwrap()
        .unwrap()
    };
    assert!((weighed.backlash_error_mm - error(&plan)).abs() < 1e-12);
    assert!(weighed.backlash_error_mm > 0.0);
    let total = |rms: f64, e: f64| rms * rms + e * e;
    assert!(
        total(weighed.predicted_rms_mm, weighed.backlash_error_mm)
            <= total(plain.predicted_rms_mm, error(&plain_plan)) + 1e-12,
        "{weighed:?} against {plain:?}"
    );
}
