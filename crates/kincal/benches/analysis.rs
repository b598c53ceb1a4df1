//! Identifiability analysis and shell planning.
//!
//! `cargo bench -p kincal --bench analysis`.

use std::hint::black_box;

use kincal::cell::plan::{PlanOptions, plan_shells};
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::identifiability::{IdentifiabilityOptions, analyze};
use kincal::{NoiseSigmas, Problem};

mod common;

fn main() {
    divan::main();
}

/// Rank, held-fixed set and combinations of all 54 PUMA parameters from `n` ball-bar readings
/// (streamed QR over blocks of readings; 10^5 shows the streaming at scale).
#[divan::bench(args = [8000, 100_000], sample_count = 10, sample_size = 1)]
fn identifiability(bencher: divan::Bencher, n: usize) {
    let (model, fixture, data) = common::simulated(n);
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let p = problem.initial_params();
    let options = IdentifiabilityOptions::default();
    bencher.bench(|| {
        let a = analyze(&problem, &p, &options).unwrap();
        assert_eq!(a.rank, 36);
        black_box(a)
    });
}

/// The streamed Householder QR alone on `n x 54` rows (the PUMA's column count), as the callers
/// feed it: blocks of `DEFAULT_BLOCK_READINGS` rows, each factored fresh, merged in order.
/// Columns span eight decades, as an unscaled Jacobian's do.
#[divan::bench(args = [8000, 100_000], sample_count = 10, sample_size = 1)]
fn streamed_qr_54(bencher: divan::Bencher, n: usize) {
    use kincal::solve::qr::StreamedQr;
    use kincal::solve::rank::DEFAULT_BLOCK_READINGS;
    use rand::{RngExt, SeedableRng};
    let np = 54;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let rows: Vec<f64> = (0..n * np)
        .map(|i| rng.random_range(-1.0..1.0) * 10f64.powi((i % np) as i32 % 9 - 4))
        .collect();
    bencher.bench(|| {
        let mut qr = StreamedQr::new(np);
        for block in rows.chunks(DEFAULT_BLOCK_READINGS * np) {
            let mut part = StreamedQr::new(np);
            part.add_rows(block);
            qr.merge(&part);
        }
        black_box(qr)
    });
}

/// The paper's 460 mm shells over all nine pairings (7 x 15 grid each, IK, checked moves, vias).
#[divan::bench(sample_count = 10, sample_size = 1)]
fn plan_nine_pairings_460(bencher: divan::Bencher) {
    let model = puma560();
    let fixture = paper_fixture();
    let options = PlanOptions::default();
    bencher.bench(|| black_box(plan_shells(&model, &fixture, &options).unwrap()));
}

/// The candidate pool of pose selection (the 460 mm shells with all 9 wrist postures at each
/// grid point: 5022 readings), its rows and the weight of criterion I over the 610 mm shells.
fn selection_inputs() -> (
    kincal::Model,
    kincal::Fixture,
    kincal::cell::plan::Plan,
    PlanOptions,
    kincal::cell::predict::Region,
) {
    use kincal::cell::predict::{Region, plate_centre_mm};
    let (model, fixture) = (puma560(), paper_fixture());
    let opts = PlanOptions {
        orientations_per_point: 9,
        ..PlanOptions::default()
    };
    let (pool, _) = plan_shells(&model, &fixture, &opts).unwrap();
    let held = PlanOptions {
        bar: 1,
        ..PlanOptions::default()
    };
    let region = Region::from_plan(
        &plan_shells(&model, &fixture, &held).unwrap().0,
        plate_centre_mm(&fixture),
    );
    (model, fixture, pool, opts, region)
}

/// Choosing 120 of the 5022 candidates by the exchange alone (greedy start, exchanges, two
/// random starts), rows prebuilt; single-threaded code.
#[divan::bench(args = ["d", "i"], sample_count = 5, sample_size = 1)]
fn select_120_of_5000(bencher: divan::Bencher, criterion: &str) {
    use kincal::cell::exchange::{self, Criterion, ExchangeOptions};
    use kincal::cell::{predict, select};
    let (model, fixture, pool, _, region) = selection_inputs();
    let data = predict::plan_dataset(&model, &fixture, &pool).unwrap();
    assert_eq!(data.len(), 5022);
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let info = select::information_rows(&problem, vec![0; data.len()]).unwrap();
    let weight = select::region_weight(&problem, &info, &region);
    let opts = ExchangeOptions {
        n: 120,
        criterion: Criterion::parse(criterion).unwrap(),
        ..ExchangeOptions::default()
    };
    bencher.bench(|| black_box(exchange::select(&info.rows, Some(&weight), &opts).unwrap()));
}

/// The whole of `kincal plan --select 120` after the pool is planned: nominal readings, the
/// identifiability analysis, rows, the exchange (criterion I) and the reconnected paths, with
/// the starts' backlash runs (approach 0 deg) or the approach points (1 deg).
#[divan::bench(args = [0.0, 1.0], sample_count = 3, sample_size = 1)]
fn select_plan_120_of_5000(bencher: divan::Bencher, approach_deg: f64) {
    use kincal::cell::select::{SelectOptions, select_plan};
    let (model, fixture, pool, opts, region) = selection_inputs();
    let opts = PlanOptions {
        approach_deg,
        ..opts
    };
    let sel = SelectOptions::default();
    bencher.bench(|| {
        black_box(
            select_plan(
                &model,
                &fixture,
                NoiseSigmas::default(),
                &pool,
                &opts,
                &region,
                &sel,
            )
            .unwrap(),
        )
    });
}
