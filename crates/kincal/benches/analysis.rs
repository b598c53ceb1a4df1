//! Identifiability analysis and shell planning.
//!
//! `cargo bench -p kincal --bench analysis`.

use std::hint::black_box;

use kincal::cell::plan::{PlanOptions, plan_shells};
use kincal::cell::simulate::{NoiseModel, perturb, random_ballbar_dataset};
use kincal::paper::paper_tolerances;
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::identifiability::{IdentifiabilityOptions, analyze};
use kincal::{NoiseSigmas, Problem};

fn main() {
    divan::main();
}

/// Rank, held-fixed set and combinations of all 54 PUMA parameters from `n` ball-bar readings
/// (streamed QR over blocks of readings; 10^5 shows the streaming at scale).
#[divan::bench(args = [8000, 100_000], sample_count = 10, sample_size = 1)]
fn identifiability(bencher: divan::Bencher, n: usize) {
    let fixture = paper_fixture();
    let truth = perturb(&puma560(), &paper_tolerances(), 1);
    let noise = NoiseModel {
        lvdt_mm: 0.02,
        ..NoiseModel::none()
    };
    let data = random_ballbar_dataset(&truth, &fixture, 0, n, &noise, 1).unwrap();
    let model = puma560();
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let p = problem.initial_params();
    let options = IdentifiabilityOptions::default();
    bencher.bench(|| {
        let a = analyze(&problem, &p, &options).unwrap();
        assert_eq!(a.rank, 36);
        black_box(a)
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
