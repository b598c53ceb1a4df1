//! The data the benches share: the problem `kincal benchmark` times (docs/performance.md).

use kincal::cell::simulate::{NoiseModel, perturb, random_ballbar_dataset};
use kincal::measure::measurement::Dataset;
use kincal::model::Model;
use kincal::paper::paper_tolerances;
use kincal::samples::{paper_fixture, puma560};
use kincal::{Fixture, NoiseSigmas};

/// LVDT noise of the simulated readings (mm), and their stated sigma.
pub const NOISE_MM: f64 = 0.02;

/// A PUMA 560 with every parameter perturbed (the paper's tolerances), `n` ball-bar readings at
/// random configurations over the nine pairings, [`NOISE_MM`] of LVDT noise and no other error;
/// the design model is returned as the start.
pub fn simulated(n: usize) -> (Model, Fixture, Dataset) {
    let fixture = paper_fixture();
    let truth = perturb(&puma560(), &paper_tolerances(), 1);
    let noise = NoiseModel {
        lvdt_mm: NOISE_MM,
        ..NoiseModel::none()
    };
    let data = random_ballbar_dataset(&truth, &fixture, 0, n, &noise, 1).unwrap();
    (puma560(), fixture, data)
}

/// The sigmas the simulated readings are weighted by.
#[allow(dead_code)]
pub fn sigmas() -> NoiseSigmas {
    NoiseSigmas {
        ballbar_mm: NOISE_MM,
        ..NoiseSigmas::default()
    }
}
