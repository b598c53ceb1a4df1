//! The information bound on criterion I (`cell::exchange_bound`) against brute force and a pool
//! whose optimum is known in closed form, and the noise-weighted rows of the selection
//! (`select::noise_weighted`) against a finite-difference derivative written here.

mod common;
use common::random_rows;
use kincal::cell::exchange::CandidateRows;
use kincal::cell::exchange_bound::approximate_i_bound;
use kincal::cell::plan::{PlanOptions, linspace, plan_shells};
use kincal::cell::predict;
use kincal::cell::select;
use kincal::model::kinematics::{Chain, Workspace, point_world_mm};
use kincal::samples::{paper_fixture, puma560};
use kincal::{NoiseSigmas, Observation, Problem};
use nalgebra::DMatrix;

/// `tr(W M^-1)` of every `k`-subset, the smallest, by explicit inverse.
fn brute_force_i(c: &CandidateRows, w: &DMatrix<f64>, k: usize) -> f64 {
    let n = c.len();
    let mut best = f64::INFINITY;
    for mask in 0u32..(1 << n) {
        if mask.count_ones() as usize != k {
            continue;
        }
        let s: Vec<usize> = (0..n).filter(|i| mask & (1 << i) != 0).collect();
        let x = DMatrix::from_fn(s.len(), c.dim, |r, j| c.rows[s[r] * c.dim + j]);
        if let Some(inv) = (x.transpose() * x).try_inverse() {
            best = best.min((w * inv).trace());
        }
    }
    best
}

#[test]
fn the_bound_is_below_every_exact_design_and_tight_where_the_optimum_is_known() {
    // Orthonormal candidates e_1..e_p and a diagonal W: phi(w) = sum W_ii / w_i, least at
    // w_i proportional to sqrt(W_ii) (Lagrange), phi* = (sum sqrt(W_ii))^2.
    let p = 5;
    let c = CandidateRows {
        dim: p,
        rows: DMatrix::<f64>::identity(p, p).as_slice().to_vec(),
        starts: (0..=p).collect(),
        groups: vec![0; p],
    };
    let w = DMatrix::from_diagonal(&nalgebra::DVector::from_fn(p, |i, _| 1.0 + i as f64));
    let b = approximate_i_bound(&c, &w, 1e-9, 10_000).unwrap();
    let want = (0..p).map(|i| w[(i, i)].sqrt()).sum::<f64>().powi(2);
    assert!(
        (b.lower_bound - want).abs() < 1e-6 * want,
        "{b:?} vs {want}"
    );
    assert!(b.lower_bound <= b.phi + 1e-9);

    let wr = DMatrix::from_fn(4, 4, |i, j| if i == j { 1.0 + i as f64 } else { 0.2 });
    for seed in 1..=4 {
        let c = random_rows(12, 4, seed);
        let b = approximate_i_bound(&c, &wr, 1e-4, 20_000).unwrap();
        assert!(b.lower_bound <= b.phi);
        assert!((b.phi - b.lower_bound) <= 1e-4 * b.phi, "{b:?}");
        for k in [4, 6, 9] {
            let exact = brute_force_i(&c, &wr, k);
            assert!(
                b.lower_bound / k as f64 <= exact * (1.0 + 1e-9),
                "seed {seed}, k {k}: bound {} above the optimum {exact}",
                b.lower_bound / k as f64
            );
        }
    }
}

#[test]
fn noise_weighted_rows_carry_each_readings_joint_sensitivity() {
    let (model, fixture) = (puma560(), paper_fixture());
    let opts = PlanOptions {
        latitudes_deg: linspace(20.0, 60.0, 3),
        longitudes_deg: linspace(140.0, 220.0, 3),
        ..PlanOptions::default()
    };
    let (plan, _) = plan_shells(&model, &fixture, &opts).unwrap();
    let data = predict::plan_dataset(&model, &fixture, &plan).unwrap();
    let sigmas = NoiseSigmas {
        ballbar_mm: 0.05,
        ..NoiseSigmas::default()
    };
    let problem = Problem::new(&model, &fixture, &data, sigmas);
    let info = select::information_rows(&problem, vec![0; data.len()]).unwrap();
    assert_eq!(select::noise_weighted(&problem, &info, 0.0), info);
    let joint_noise_deg = 0.03;
    let weighted = select::noise_weighted(&problem, &info, joint_noise_deg);
    let chain = Chain::new(&model);
    let mut ws = Workspace::new(&chain);
    let p = info.rows.dim;
    for (i, reading) in data.readings().iter().enumerate() {
        let Observation::BallBar { chuck, sphere, .. } = reading.observation else {
            panic!("ball-bar readings only");
        };
        // |dL/dq| by central differences of the bar length, mm per deg.
        let length = |q: &[f64], ws: &mut Workspace| {
            (point_world_mm(&chain, ws, q, &fixture.spheres_mm[sphere]) - fixture.chucks_mm[chuck])
                .norm()
        };
        let h = 1e-4;
        let g2: f64 = (0..6)
            .map(|j| {
                let (mut a, mut b) = (data.q(i).to_vec(), data.q(i).to_vec());
                a[j] += h;
                b[j] -= h;
                ((length(&a, &mut ws) - length(&b, &mut ws)) / (2.0 * h)).powi(2)
            })
            .sum();
        let want = (1.0 + (joint_noise_deg / 0.05).powi(2) * g2).sqrt();
        for c in 0..p {
            let (x, y) = (info.rows.rows[i * p + c], weighted.rows.rows[i * p + c]);
            if x.abs() > 1e-9 {
                assert!(
                    (x / y - want).abs() < 1e-5 * want,
                    "reading {i}: {} vs {want}",
                    x / y
                );
            }
        }
    }
}
