//! Identifiability: the paper's counts (Table I, position-only data), the held-fixed choice, the
//! streamed R factor against a full SVD, and bad input.

mod common;

use common::random_q;
use kincal::measure::problem::ProblemError;
use kincal::measure::residual::predict;
use kincal::model::kinematics::{Chain, Workspace};
use kincal::model::{Joint, JointKind, Model, param_count};
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::identifiability::{
    IdentifiabilityError, IdentifiabilityOptions, analyze, count_identified, pairing_table,
};
use kincal::solve::loss::Loss;
use kincal::solve::rank;
use kincal::{Dataset, Fixture, NoiseSigmas, Observation, Problem, Reading};
use nalgebra::{DMatrix, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Readings per ball-bar pairing (or per position / pose data set).
const PER_PAIRING: usize = 150;

/// Appends `n` readings of `template` (its measured values replaced by the model's prediction)
/// at random configurations.
fn simulate(
    model: &Model,
    fixture: &Fixture,
    template: Observation,
    n: usize,
    rng: &mut ChaCha8Rng,
    data: &mut Dataset,
) {
    let chain = Chain::new(model);
    let mut ws = Workspace::new(&chain);
    let mut out = [0.0; 6];
    for _ in 0..n {
        let q = random_q(model, rng);
        predict(&chain, &mut ws, fixture, &q, &template, &mut out);
        let observation = match template {
            Observation::BallBar {
                chuck, sphere, bar, ..
            } => Observation::BallBar {
                chuck,
                sphere,
                bar,
                length_mm: out[0],
            },
            Observation::Position { sphere, .. } => Observation::Position {
                sphere,
                position_mm: Vector3::new(out[0], out[1], out[2]),
            },
            Observation::Pose { .. } => Observation::Pose {
                position_mm: Vector3::new(out[0], out[1], out[2]),
                rotation_vector_deg: Vector3::new(out[3], out[4], out[5]),
            },
            other => other,
        };
        let pose_id = data.len() as u64;
        data.push(
            &q,
            Reading {
                pose_id,
                observation,
            },
        );
    }
}

fn ballbar(chuck: usize, sphere: usize) -> Observation {
    Observation::BallBar {
        chuck,
        sphere,
        bar: 0,
        length_mm: 0.0,
    }
}

/// Ball-bar data for the given (chuck, sphere) pairings.
fn pairing_data(
    model: &Model,
    fixture: &Fixture,
    pairings: &[(usize, usize)],
    seed: u64,
) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data = Dataset::new(model.n_joints());
    for &(c, s) in pairings {
        simulate(
            model,
            fixture,
            ballbar(c, s),
            PER_PAIRING,
            &mut rng,
            &mut data,
        );
    }
    data
}

fn all_pairings() -> Vec<(usize, usize)> {
    (0..3).flat_map(|c| (0..3).map(move |s| (c, s))).collect()
}

fn rank_of(model: &Model, fixture: &Fixture, data: &Dataset) -> usize {
    let problem = Problem::new(model, fixture, data, NoiseSigmas::default());
    count_identified(&problem, model.params(), &IdentifiabilityOptions::default()).unwrap()
}

#[test]
fn all_nine_pairings_identify_the_36_of_equation_one() {
    let (model, fixture) = (puma560(), paper_fixture());
    let data = pairing_data(&model, &fixture, &all_pairings(), 1);
    assert_eq!(rank_of(&model, &fixture, &data), 36);
    assert_eq!(model.max_identifiable(), 36);
}

#[test]
fn table_one_counts_by_chucks_and_spheres() {
    let (model, fixture) = (puma560(), paper_fixture());
    let data = pairing_data(&model, &fixture, &all_pairings(), 2);
    let table = pairing_table(&model, &fixture, &data, &IdentifiabilityOptions::default()).unwrap();
    assert_eq!(
        table.counts,
        vec![vec![30, 32, 33], vec![32, 34, 35], vec![33, 35, 36]]
    );
    assert_eq!(table.readings[0][0], PER_PAIRING);
    assert_eq!(table.readings[2][2], 9 * PER_PAIRING);
}

#[test]
fn any_six_pairings_suffice_when_every_chuck_and_sphere_is_used() {
    let (model, fixture) = (puma560(), paper_fixture());
    let pairings = all_pairings();
    // One pool of readings per pairing; each subset takes its pairings' readings.
    let pool = pairing_data(&model, &fixture, &pairings, 3);
    let (mut covering, mut missing) = (0, 0);
    for mask in 0u32..(1 << 9) {
        if mask.count_ones() != 6 {
            continue;
        }
        let chosen: Vec<(usize, usize)> = (0..9)
            .filter(|k| mask & (1 << k) != 0)
            .map(|k| pairings[k])
            .collect();
        let every_chuck = (0..3).all(|c| chosen.iter().any(|p| p.0 == c));
        let every_sphere = (0..3).all(|s| chosen.iter().any(|p| p.1 == s));
        let subset = pool.filter(|_, r| match r.observation {
            Observation::BallBar { chuck, sphere, .. } => chosen.contains(&(chuck, sphere)),
            _ => false,
        });
        let rank = rank_of(&model, &fixture, &subset);
        if every_chuck && every_sphere {
            covering += 1;
            assert_eq!(rank, 36, "pairings {chosen:?}");
        } else {
            missing += 1;
            assert!(
                rank < 36,
                "pairings {chosen:?} leave out a chuck or sphere: {rank}"
            );
        }
    }
    // 84 subsets of six; those without some chuck or some sphere: two full rows or columns
    // missing is impossible with six of nine, so exactly one row or one column is empty.
    assert_eq!(covering + missing, 84);
    assert_eq!(missing, 6);
}

fn position_rank(fixture: &Fixture, seed: u64) -> usize {
    let model = puma560();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data = Dataset::new(6);
    let template = Observation::Position {
        sphere: 0,
        position_mm: Vector3::zeros(),
    };
    simulate(
        &model,
        fixture,
        template,
        3 * PER_PAIRING,
        &mut rng,
        &mut data,
    );
    rank_of(&model, fixture, &data)
}

#[test]
fn position_of_an_off_axis_sphere_identifies_33() {
    assert_eq!(position_rank(&paper_fixture(), 4), 33);
}

/// paper.md says 32 ("joint 6's offset is lost" on top of the 33); the exact first-order count
/// is 30, confirmed by a central-difference Jacobian. A point on joint 6's axis does not move
/// with q6 at all, so J6.scale is lost as well as the rotation about axis 6 (J6.offset, L6.beta,
/// L7.alpha, all zero columns), and a tilt of axis 6 about the wrist centre (L6.x, L6.gamma) can
/// no longer be told from a shift of the wrist (L5.beta, L5.y), while the point's offset from the
/// axis (L7.x, L7.y) becomes identifiable: 33 - 3 = 30. The same holds for ball-bar lengths of
/// that sphere from the three chucks.
#[test]
fn position_of_a_point_on_joint_six_axis_identifies_30_not_the_papers_32() {
    let mut fixture = paper_fixture();
    fixture.spheres_mm = vec![Vector3::new(0.0, 0.0, 40.0)];
    assert_eq!(position_rank(&fixture, 5), 30);
    let model = puma560();
    let data = pairing_data(&model, &fixture, &[(0, 0), (1, 0), (2, 0)], 5);
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let report = analyze(&problem, model.params(), &IdentifiabilityOptions::default()).unwrap();
    assert_eq!(report.rank, 30);
    let mut unseen: Vec<&str> = report
        .combinations
        .iter()
        .filter(|c| c.unseen)
        .map(|c| c.fixed.name.as_str())
        .collect();
    unseen.sort();
    assert_eq!(unseen, ["J6.offset", "J6.scale", "L6.ry", "L7.rz"]);
    // Off the axis, the same three chucks see 33 (Table I, one sphere, three chucks).
    let fixture = paper_fixture();
    let data = pairing_data(&model, &fixture, &[(0, 0), (1, 0), (2, 0)], 5);
    assert_eq!(rank_of(&model, &fixture, &data), 33);
}

#[test]
fn full_pose_data_identify_36() {
    let (model, fixture) = (puma560(), paper_fixture());
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut data = Dataset::new(6);
    let template = Observation::Pose {
        position_mm: Vector3::zeros(),
        rotation_vector_deg: Vector3::zeros(),
    };
    simulate(&model, &fixture, template, PER_PAIRING, &mut rng, &mut data);
    assert_eq!(rank_of(&model, &fixture, &data), 36);
}

#[test]
fn nine_pairings_hold_fixed_table_two_eighteen_and_free_the_rest_with_full_rank() {
    let (model, fixture) = (puma560(), paper_fixture());
    let data = pairing_data(&model, &fixture, &all_pairings(), 7);
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let opts = IdentifiabilityOptions::default();
    let report = analyze(&problem, model.params(), &opts).unwrap();
    assert_eq!(report.rank, 36);
    assert_eq!(report.max_identifiable, 36);
    assert_eq!(report.fixed.len(), 18);
    assert_eq!(report.free.len(), 36);
    // The 36 kept columns have full rank, far above the tolerance.
    assert!(
        report.free_min_singular_value > 1e4 * opts.rank_tolerance,
        "smallest free singular value {}",
        report.free_min_singular_value
    );
    assert!(report.condition_number.unwrap().is_finite());
    // The redundancies sit at rounding level, far below the tolerance, and the gap is wide.
    let s = &report.singular_values;
    assert!(s[36] < 1e-12 * s[0], "37th singular value {}", s[36] / s[0]);
    assert!(report.rank_gap.unwrap() > 1e6);
    // Table II's held-fixed set: J_i.offset, L(i+1).z, L(i+1).alpha for every joint (alpha's
    // unknown is the chart's rz, the rotation about joint i's axis).
    let mut table_two: Vec<String> = (1..=6)
        .flat_map(|i| {
            [
                format!("J{i}.offset"),
                format!("L{}.z", i + 1),
                format!("L{}.rz", i + 1),
            ]
        })
        .collect();
    table_two.sort();
    let mut fixed: Vec<String> = report.fixed.iter().map(|p| p.name.clone()).collect();
    fixed.sort();
    assert_eq!(fixed, table_two);
    assert!(report.notes.is_empty(), "{:?}", report.notes);
    // Serialises without NaN.
    let json = serde_json::to_string(&report).unwrap();
    assert!(!json.contains("NaN") && json.contains("\"rank\":36"));
}

/// Predictions of every reading at `params`.
fn predictions(problem: &Problem, params: &[f64]) -> Vec<f64> {
    let chain = problem.chain(params);
    let mut ws = Workspace::new(&chain);
    let mut r = Vec::new();
    problem.evaluate_rows(&chain, &mut ws, params, 0..problem.data.len(), &mut r, None);
    r
}

#[test]
fn held_parameters_are_indistinguishable_from_their_combinations() {
    let (model, fixture) = (puma560(), paper_fixture());
    let data = pairing_data(&model, &fixture, &all_pairings(), 8);
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let report = analyze(&problem, model.params(), &IdentifiabilityOptions::default()).unwrap();
    let p0 = model.params().to_vec();
    let base = predictions(&problem, &p0);
    let delta = 1e-3;
    for c in &report.combinations {
        assert!(c.residual < 1e-9, "{}: residual {}", c.text, c.residual);
        assert!(!c.terms.is_empty(), "{}", c.text);
        // Moving the held parameter alone changes the predictions ...
        let mut alone = p0.clone();
        alone[c.fixed.index] += delta;
        let moved = predictions(&problem, &alone);
        let change: f64 = moved.iter().zip(&base).map(|(a, b)| (a - b).powi(2)).sum();
        // ... and moving it with the compensating free change cancels that to first order (the
        // rest is second order in delta, about delta times smaller).
        let mut both = alone;
        for t in &c.terms {
            both[t.param.index] -= t.coefficient * delta;
        }
        let moved = predictions(&problem, &both);
        let left: f64 = moved.iter().zip(&base).map(|(a, b)| (a - b).powi(2)).sum();
        assert!(
            left.sqrt() < 1e-2 * change.sqrt(),
            "{}: {} left of {}",
            c.text,
            left.sqrt(),
            change.sqrt()
        );
    }
    // A joint offset about a vertical first axis with no L1 rotation is the base's yaw.
    let j1 = report
        .combinations
        .iter()
        .find(|c| c.fixed.name == "J1.offset")
        .unwrap();
    assert_eq!(j1.terms[0].param.name, "L1.rz");
    assert!((j1.terms[0].coefficient - 1.0).abs() < 1e-9, "{}", j1.text);
    assert!(
        j1.text.starts_with("J1.offset ~ 1.000 L1.rz"),
        "{}",
        j1.text
    );
}

#[test]
fn streamed_r_factor_has_the_singular_values_of_the_full_jacobian() {
    let (model, fixture) = (puma560(), paper_fixture());
    let data = pairing_data(&model, &fixture, &all_pairings(), 9);
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let params = model.params().to_vec();
    // The full weighted Jacobian, column-scaled to unit norm.
    let chain = problem.chain(&params);
    let mut ws = Workspace::new(&chain);
    let (mut r, mut rows) = (Vec::new(), Vec::new());
    problem.evaluate_rows(
        &chain,
        &mut ws,
        &params,
        0..data.len(),
        &mut r,
        Some(&mut rows),
    );
    let np = problem.n_params();
    let mut j = DMatrix::from_row_slice(r.len(), np, &rows);
    for k in 0..np {
        let n = j.column(k).norm();
        j.column_mut(k).scale_mut(1.0 / n);
    }
    let mut full: Vec<f64> = j.singular_values().iter().copied().collect();
    full.sort_by(|a, b| b.total_cmp(a));
    // Small odd blocks, so that many merges happen.
    let opts = IdentifiabilityOptions {
        block_readings: 37,
        ..IdentifiabilityOptions::default()
    };
    let factor =
        rank::scaled_factor(&problem, &params, &Loss::Squared, &opts.rank_options()).unwrap();
    assert_eq!(factor.n_rows, data.len());
    let mut streamed: Vec<f64> = factor.r_scaled.singular_values().iter().copied().collect();
    streamed.sort_by(|a, b| b.total_cmp(a));
    for k in 0..np {
        let (a, b) = (full[k], streamed[k]);
        if a > 1e-6 * full[0] {
            assert!((a - b).abs() < 1e-10 * a, "sigma {k}: {a} vs {b}");
        } else {
            // The redundant directions: both at rounding level.
            assert!(
                a < 1e-12 * full[0] && b < 1e-12 * full[0],
                "sigma {k}: {a} vs {b}"
            );
        }
    }
    // The same answer whatever the block size.
    let other = rank::scaled_factor(
        &problem,
        &params,
        &Loss::Squared,
        &IdentifiabilityOptions::default().rank_options(),
    )
    .unwrap();
    let mut s2: Vec<f64> = other.r_scaled.singular_values().iter().copied().collect();
    s2.sort_by(|a, b| b.total_cmp(a));
    for k in 0..36 {
        assert!((s2[k] - streamed[k]).abs() < 1e-12 * streamed[0]);
    }
}

/// A random 4-joint chain R, R, P, R with generic link geometry.
fn random_rrpr(rng: &mut ChaCha8Rng) -> Model {
    let kinds = [
        JointKind::Revolute,
        JointKind::Revolute,
        JointKind::Prismatic,
        JointKind::Revolute,
    ];
    let joints = kinds
        .iter()
        .enumerate()
        .map(|(i, &kind)| {
            let (lower, upper) = match kind {
                JointKind::Revolute => (-170.0, 170.0),
                JointKind::Prismatic => (0.0, 300.0),
            };
            Joint {
                name: format!("J{}", i + 1),
                kind,
                lower,
                upper,
            }
        })
        .collect();
    let mut params = Vec::with_capacity(param_count(4));
    for l in 0..5 {
        for _ in 0..3 {
            params.push(rng.random_range(-300.0..300.0));
        }
        for _ in 0..3 {
            params.push(rng.random_range(-180.0..180.0));
        }
        if l < 4 {
            params.push(rng.random_range(-10.0..10.0));
            params.push(rng.random_range(0.9..1.1));
        }
    }
    Model::try_new("rrpr", joints, params).unwrap()
}

#[test]
fn a_chain_with_a_prismatic_joint_reaches_five_nr_plus_three_np_plus_six_with_pose_data() {
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let model = random_rrpr(&mut rng);
    assert_eq!(model.max_identifiable(), 5 * 3 + 3 + 6);
    let fixture = paper_fixture();
    let mut data = Dataset::new(4);
    let template = Observation::Pose {
        position_mm: Vector3::zeros(),
        rotation_vector_deg: Vector3::zeros(),
    };
    simulate(&model, &fixture, template, PER_PAIRING, &mut rng, &mut data);
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let opts = IdentifiabilityOptions::default();
    let report = analyze(&problem, model.params(), &opts).unwrap();
    assert_eq!(report.rank, 24);
    assert_eq!(report.max_identifiable, 24);
    assert_eq!(report.free.len(), 24);
    assert_eq!(report.fixed.len(), param_count(4) - 24);
    assert!(report.free_min_singular_value > 1e4 * opts.rank_tolerance);
    assert!(report.notes.is_empty(), "{:?}", report.notes);
}

#[test]
fn user_overrides_force_parameters_fixed_or_free() {
    let (model, fixture) = (puma560(), paper_fixture());
    let data = pairing_data(&model, &fixture, &all_pairings(), 11);
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();

    // Forcing a joint offset free moves the hold to its duplicate.
    let opts = IdentifiabilityOptions {
        force_free: names(&["J1.offset"]),
        ..IdentifiabilityOptions::default()
    };
    let report = analyze(&problem, model.params(), &opts).unwrap();
    assert!(report.free.iter().any(|p| p.name == "J1.offset"));
    assert!(report.fixed.iter().any(|p| p.name == "L1.rz"));
    assert_eq!(report.free.len(), 36);

    // Forcing two duplicates free is singular, and the error says what it duplicates.
    let opts = IdentifiabilityOptions {
        force_free: names(&["L1.alpha", "J1.offset"]),
        ..IdentifiabilityOptions::default()
    };
    match analyze(&problem, model.params(), &opts) {
        Err(IdentifiabilityError::ForcedFreeSingular { name, combination }) => {
            assert_eq!(name, "J1.offset");
            assert!(combination.contains("L1.rz"), "{combination}");
        }
        other => panic!("expected a singular forced-free set, got {other:?}"),
    }

    // Forcing an identifiable parameter fixed costs a direction, and the report says so.
    let opts = IdentifiabilityOptions {
        force_fixed: names(&["L1.x"]),
        ..IdentifiabilityOptions::default()
    };
    let report = analyze(&problem, model.params(), &opts).unwrap();
    assert_eq!(report.rank, 36);
    assert_eq!(report.free.len(), 35);
    assert!(report.fixed.iter().any(|p| p.name == "L1.x"));
    assert!(
        report.notes.iter().any(|n| n.contains("L1.x")),
        "{:?}",
        report.notes
    );

    // Unknown names and contradictions are errors.
    let opts = IdentifiabilityOptions {
        force_fixed: names(&["L9.x"]),
        ..IdentifiabilityOptions::default()
    };
    assert!(matches!(
        analyze(&problem, model.params(), &opts),
        Err(IdentifiabilityError::UnknownParam { .. })
    ));
    let opts = IdentifiabilityOptions {
        force_fixed: names(&["L2.x"]),
        force_free: names(&["L2.x"]),
        ..IdentifiabilityOptions::default()
    };
    assert!(matches!(
        analyze(&problem, model.params(), &opts),
        Err(IdentifiabilityError::ForcedBoth(_))
    ));
}

#[test]
fn bar_offsets_add_one_identifiable_parameter_per_bar_used() {
    let (model, fixture) = (puma560(), paper_fixture());
    let data = pairing_data(&model, &fixture, &all_pairings(), 12);
    let mut problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    problem.identify_bar_offsets = true;
    let report = analyze(
        &problem,
        &problem.initial_params(),
        &IdentifiabilityOptions::default(),
    )
    .unwrap();
    // One bar in use (bar460): 36 + 1; the unused bar610's offset is unseen and held.
    assert_eq!(report.max_identifiable, 37);
    assert_eq!(report.rank, 37);
    assert!(report.free.iter().any(|p| p.name == "bar460.offset"));
    let unused = report
        .combinations
        .iter()
        .find(|c| c.fixed.name == "bar610.offset")
        .unwrap();
    assert!(unused.unseen, "{}", unused.text);
}

#[test]
fn bad_input_gives_errors_that_name_the_problem() {
    let (model, fixture) = (puma560(), paper_fixture());
    let opts = IdentifiabilityOptions::default();
    let empty = Dataset::new(6);
    let problem = Problem::new(&model, &fixture, &empty, NoiseSigmas::default());
    assert_eq!(
        count_identified(&problem, model.params(), &opts),
        Err(IdentifiabilityError::Problem(ProblemError::NoReadings))
    );

    let mut data = pairing_data(&model, &fixture, &[(0, 0)], 13);
    let mut q = data.q(0).to_vec();
    q[2] = f64::NAN;
    data.push(&q, *data.reading(0));
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    match analyze(&problem, model.params(), &opts) {
        Err(IdentifiabilityError::Problem(ProblemError::NonFiniteJacobian { reading, .. })) => {
            assert_eq!((reading.number, reading.line), (PER_PAIRING + 1, None))
        }
        other => panic!("expected a non-finite Jacobian error, got {other:?}"),
    }

    let mut data = pairing_data(&model, &fixture, &[(0, 0)], 14);
    let q = data.q(0).to_vec();
    data.push(
        &q,
        Reading {
            pose_id: 0,
            observation: ballbar(0, 7),
        },
    );
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    assert!(matches!(
        analyze(&problem, model.params(), &opts),
        Err(IdentifiabilityError::Problem(ProblemError::BadIndex {
            field: "sphere",
            index: 7,
            ..
        }))
    ));

    let data = pairing_data(&model, &fixture, &[(0, 0)], 15);
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let mut params = model.params().to_vec();
    params[0] = f64::INFINITY;
    assert!(matches!(
        analyze(&problem, &params, &opts),
        Err(IdentifiabilityError::Problem(ProblemError::Model(_)))
    ));
    assert!(matches!(
        analyze(&problem, &params[..10], &opts),
        Err(IdentifiabilityError::Problem(
            ProblemError::ParamCount { .. }
        ))
    ));
    let sigmas = NoiseSigmas {
        ballbar_mm: 0.0,
        ..NoiseSigmas::default()
    };
    let problem = Problem::new(&model, &fixture, &data, sigmas);
    assert!(matches!(
        analyze(&problem, model.params(), &opts),
        Err(IdentifiabilityError::Problem(ProblemError::BadSigma { .. }))
    ));
    let bad = IdentifiabilityOptions {
        rank_tolerance: 0.0,
        ..IdentifiabilityOptions::default()
    };
    assert!(bad.validate().is_err());
}

#[test]
fn a_single_configuration_identifies_little_and_the_report_says_so() {
    let (model, fixture) = (puma560(), paper_fixture());
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let mut data = Dataset::new(6);
    simulate(&model, &fixture, ballbar(0, 0), 1, &mut rng, &mut data);
    // The same configuration over and over: one independent row.
    let q = data.q(0).to_vec();
    let r = *data.reading(0);
    for _ in 0..50 {
        data.push(&q, r);
    }
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let report = analyze(&problem, model.params(), &IdentifiabilityOptions::default()).unwrap();
    assert_eq!(report.rank, 1);
    assert_eq!(report.free.len(), 1);
    assert!(report.singular_values.iter().all(|s| s.is_finite()));
    assert!(
        report.notes.iter().any(|n| n.contains("below")),
        "{:?}",
        report.notes
    );
}

#[test]
fn the_factor_does_not_depend_on_the_thread_count() {
    let (model, fixture) = (puma560(), paper_fixture());
    let data = pairing_data(&model, &fixture, &all_pairings(), 17);
    let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
    let opts = IdentifiabilityOptions {
        block_readings: 50,
        ..IdentifiabilityOptions::default()
    };
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                rank::scaled_factor(
                    &problem,
                    model.params(),
                    &Loss::Squared,
                    &opts.rank_options(),
                )
                .unwrap()
            })
    };
    // Bit for bit: blocks are fixed by `block_readings` and merged in order.
    assert_eq!(run(1), run(3));
}
