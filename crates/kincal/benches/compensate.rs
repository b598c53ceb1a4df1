//! Compensation of a robot program: 10^4 joint targets and 10^4 pose targets (with joint hints)
//! on a perturbed PUMA 560 (issue: 10^4 targets well under a second).

use divan::{Bencher, black_box};
use kincal::cell::compensate::{
    CompensateOptions, PoseTarget, compensate_joint_targets, compensate_pose_targets,
};
use kincal::cell::simulate::{ToleranceModel, perturb};
use kincal::model::kinematics::{Chain, Workspace, forward_kinematics};
use kincal::samples::puma560;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() {
    divan::main();
}

const N: usize = 10_000;

/// Configurations 10 deg inside the limits.
fn targets() -> Vec<Vec<f64>> {
    let model = puma560();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    (0..N)
        .map(|_| {
            model
                .joints()
                .iter()
                .map(|j| {
                    let (lo, hi) = j.finite_limits();
                    rng.random_range(lo + 10.0..=hi - 10.0)
                })
                .collect()
        })
        .collect()
}

#[divan::bench(sample_count = 10)]
fn joint_targets_10k(b: Bencher) {
    let nominal = puma560();
    let calibrated = perturb(&nominal, &ToleranceModel::default(), 2);
    let q = targets();
    let opts = CompensateOptions::default();
    b.bench_local(|| compensate_joint_targets(&calibrated, &nominal, black_box(&q), &opts));
}

#[divan::bench(sample_count = 10)]
fn pose_targets_10k(b: Bencher) {
    let nominal = puma560();
    let calibrated = perturb(&nominal, &ToleranceModel::default(), 2);
    let chain = Chain::new(&nominal);
    let mut ws = Workspace::new(&chain);
    let poses: Vec<PoseTarget> = targets()
        .into_iter()
        .map(|q| PoseTarget {
            pose: forward_kinematics(&chain, &mut ws, &q).to_link_params(),
            joint_hint: Some(q),
        })
        .collect();
    let opts = CompensateOptions::default();
    b.bench_local(|| compensate_pose_targets(&calibrated, &nominal, black_box(&poses), &opts));
}
