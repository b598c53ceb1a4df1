//! Forward kinematics and parameter Jacobians per configuration (issue: FK of one point under
//! 0.5 us, FK plus its full parameter Jacobian under 1.5 us).

use divan::{Bencher, black_box};
use kincal::model::kinematics::{
    Chain, DEG, Workspace, forward_kinematics, point_param_jacobian, point_param_row, sin_cos_deg,
};
use kincal::model::lanes::{
    F4, LANES, LaneFrames, add3, dot3, forward_kinematics_lanes, point_param_rows_lanes,
    rotate_point,
};
use kincal::samples::{paper_fixture, puma560};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() {
    divan::main();
}

fn configurations(n: usize) -> Vec<[f64; 6]> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    (0..n)
        .map(|_| std::array::from_fn(|_| rng.random_range(-150.0..150.0)))
        .collect()
}

const N: usize = 1024;

/// World position of one sphere: FK of one point.
#[divan::bench]
fn fk_point(b: Bencher) {
    let model = puma560();
    let chain = Chain::new(&model);
    let mut ws = Workspace::new(&chain);
    let qs = configurations(N);
    let sphere = paper_fixture().spheres_mm[0];
    b.counter(divan::counter::ItemsCount::new(N))
        .bench_local(|| {
            let mut acc = Vector3::zeros();
            for q in &qs {
                acc += forward_kinematics(&chain, &mut ws, black_box(q)).transform_point(&sphere);
            }
            acc
        });
}

/// FK of one point plus its full 3 x 54 parameter Jacobian.
#[divan::bench]
fn fk_point_and_full_jacobian(b: Bencher) {
    let model = puma560();
    let chain = Chain::new(&model);
    let mut ws = Workspace::new(&chain);
    let qs = configurations(N);
    let sphere = paper_fixture().spheres_mm[0];
    let (mut jx, mut jy, mut jz) = (vec![0.0; 54], vec![0.0; 54], vec![0.0; 54]);
    b.counter(divan::counter::ItemsCount::new(N))
        .bench_local(|| {
            let mut acc = 0.0;
            for q in &qs {
                let p = forward_kinematics(&chain, &mut ws, black_box(q)).transform_point(&sphere);
                point_param_jacobian(&chain, &ws, &p, [&mut jx, &mut jy, &mut jz]);
                acc += jx[20] + jy[30] + jz[40];
            }
            acc
        });
}

/// FK of one point plus the ball-bar row (the Jacobian projected on the bar direction).
#[divan::bench]
fn fk_point_and_ballbar_row(b: Bencher) {
    let model = puma560();
    let chain = Chain::new(&model);
    let mut ws = Workspace::new(&chain);
    let qs = configurations(N);
    let sphere = paper_fixture().spheres_mm[0];
    let mut row = vec![0.0; 54];
    b.counter(divan::counter::ItemsCount::new(N))
        .bench_local(|| {
            let mut acc = 0.0;
            for q in &qs {
                let p = forward_kinematics(&chain, &mut ws, black_box(q)).transform_point(&sphere);
                let u = p.normalize();
                point_param_row(&chain, &ws, &p, &u, &mut row);
                acc += row[20];
            }
            acc
        });
}

/// The same, four readings at a time ([`kincal::model::lanes`]).
#[divan::bench]
fn fk_point_and_ballbar_row_lanes(b: Bencher) {
    let model = puma560();
    let chain = Chain::new(&model);
    let mut frames = LaneFrames::new(&chain);
    let qs = configurations(N);
    let s = paper_fixture().spheres_mm[0];
    let sphere = [F4::splat(s.x), F4::splat(s.y), F4::splat(s.z)];
    let mut rows = vec![0.0; LANES * 54];
    b.counter(divan::counter::ItemsCount::new(N))
        .bench_local(|| {
            let mut acc = 0.0;
            for q in qs.chunks_exact(LANES) {
                forward_kinematics_lanes(&chain, &mut frames, std::array::from_fn(|k| &q[k][..]));
                let p = add3(
                    &rotate_point(&frames.rotation, &sphere),
                    &frames.translation_mm,
                );
                let norm = dot3(&p, &p).sqrt();
                let u = p.map(|c| c / norm);
                point_param_rows_lanes(&chain, &frames, &p, &u, &mut rows, 54);
                acc += rows[20] + rows[54 + 20];
            }
            acc
        });
}

/// Building the link cache: once per parameter update.
#[divan::bench]
fn chain_from_params(b: Bencher) {
    let model = puma560();
    b.bench_local(|| Chain::with_params(&model, black_box(model.params())));
}

/// The joint sine and cosine: kincal's degree-reduced kernel against libm in radians.
#[divan::bench(args = ["kincal", "libm"])]
fn sin_cos(b: Bencher, which: &str) {
    let angles: Vec<f64> = configurations(N / 6).into_iter().flatten().collect();
    b.counter(divan::counter::ItemsCount::new(angles.len()))
        .bench_local(|| {
            let mut acc = 0.0;
            for &a in black_box(&angles) {
                let (s, c) = if which == "kincal" {
                    sin_cos_deg(a)
                } else {
                    (a * DEG).sin_cos()
                };
                acc += s * c;
            }
            acc
        });
}
