//! Fewer readings: the exchange algorithm against brute force, the predicted accuracy against an
//! independent finite-difference covariance, selected and reconnected plans, and the URScript
//! program and log round trips.

mod common;
use common::random_rows;
use std::collections::HashMap;
use std::path::Path;
use std::sync::OnceLock;

use kincal::cell::exchange::{self, CandidateRows, Criterion, ExchangeOptions};
use kincal::cell::plan::*;
use kincal::cell::predict::{self, Observability, Region, plate_centre_mm};
use kincal::cell::select::{self, SelectOptions, SelectSize, select_plan};
use kincal::cell::simulate::{NoiseModel, perturb, simulate};
use kincal::io::urscript::{self, UrScriptOptions, WaitFor};
use kincal::paper::paper_tolerances;
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::identifiability::{IdentifiabilityOptions, analyze};
use kincal::*;
use nalgebra::{DMatrix, Vector3};

/// A small candidate pool: a 4 x 6 grid on every pairing with three wrist postures per point.
fn pool() -> &'static (Plan, PlanOptions) {
    static POOL: OnceLock<(Plan, PlanOptions)> = OnceLock::new();
    POOL.get_or_init(|| {
        let opts = PlanOptions {
            latitudes_deg: linspace(15.0, 65.0, 4),
            longitudes_deg: linspace(130.0, 230.0, 6),
            orientations_per_point: 3,
            ..PlanOptions::default()
        };
        let (plan, _) = plan_shells(&puma560(), &paper_fixture(), &opts).unwrap();
        (plan, opts)
    })
}

/// Every `k`-subset of `0..n`.
fn subsets(n: usize, k: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    let mut cur = Vec::new();
    fn rec(start: usize, n: usize, k: usize, cur: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
        if cur.len() == k {
            out.push(cur.clone());
            return;
        }
        for i in start..n {
            cur.push(i);
            rec(i + 1, n, k, cur, out);
            cur.pop();
        }
    }
    rec(0, n, k, &mut cur, &mut out);
    out
}

/// Information of a subset, written out here (not the library's).
fn gram(c: &CandidateRows, s: &[usize]) -> DMatrix<f64> {
    let x = DMatrix::from_fn(s.len(), c.dim, |r, j| c.rows[s[r] * c.dim + j]);
    x.transpose() * x
}

#[test]
fn exchange_finds_the_brute_force_optimum() {
    let (n, p, k) = (13, 4, 6);
    let w = DMatrix::from_fn(p, p, |i, j| if i == j { 1.0 + i as f64 } else { 0.2 });
    for seed in 1..=5 {
        let c = random_rows(n, p, seed);
        // Brute force over all 1716 designs, by LU determinant and explicit inverse.
        let all = subsets(n, k);
        let score = |s: &[usize], crit: Criterion| -> f64 {
            let m = gram(&c, s);
            match crit {
                Criterion::D => m.determinant().ln(),
                Criterion::A => -m.clone().try_inverse().unwrap().trace(),
                Criterion::I => -(&w * m.clone().try_inverse().unwrap()).trace(),
                Criterion::E => m.symmetric_eigenvalues().min(),
            }
        };
        for crit in [Criterion::D, Criterion::A, Criterion::E, Criterion::I] {
            let best = all
                .iter()
                .map(|s| score(s, crit))
                .fold(f64::NEG_INFINITY, f64::max);
            let sel = exchange::select(
                &c,
                Some(&w),
                &ExchangeOptions {
                    n: k,
                    criterion: crit,
                    restarts: 4,
                    seed,
                    ..ExchangeOptions::default()
                },
            )
            .unwrap();
            assert_eq!(sel.selected.len(), k);
            let got = score(&sel.selected, crit);
            // The reported value is the design's own.
            let reported = match crit {
                Criterion::D | Criterion::E => sel.value,
                _ => -sel.value,
            };
            assert!(
                (reported - got).abs() < 1e-9 * got.abs().max(1.0),
                "{crit:?}"
            );
            assert!(
                got >= best - 1e-9 * best.abs().max(1.0),
                "{crit:?} seed {seed}: {got} below the optimum {best}"
            );
        }
    }
}

/// Larger pools: 24 candidates, 6 chosen (134596 designs, every one tried here), criterion I.
/// The selection (the greedy start and 2 random ones) finds the optimum of each of 12; from the
/// greedy start alone one of them (seed 103) stops 4.7% above it, where no single swap helps.
#[test]
fn exchange_finds_the_brute_force_optimum_of_a_larger_pool() {
    let (n, p, k) = (24, 4, 6);
    let w = DMatrix::from_fn(p, p, |i, j| if i == j { 2.0 + i as f64 } else { 0.1 });
    let all = subsets(n, k);
    for seed in 100..112 {
        let c = random_rows(n, p, seed);
        let loss = |s: &[usize]| (&w * gram(&c, s).try_inverse().unwrap()).trace();
        let best = all.iter().map(|s| loss(s)).fold(f64::INFINITY, f64::min);
        let opts = ExchangeOptions {
            n: k,
            criterion: Criterion::I,
            seed,
            ..ExchangeOptions::default()
        };
        let got = loss(&exchange::select(&c, Some(&w), &opts).unwrap().selected);
        assert!(
            got <= best * (1.0 + 1e-9),
            "seed {seed}: {got} against the optimum {best}"
        );
    }
}

#[test]
fn exchange_is_deterministic_and_caps_groups() {
    let mut c = random_rows(300, 6, 9);
    c.groups = (0..300).map(|i| i % 7).collect();
    let opts = ExchangeOptions {
        n: 25,
        max_groups: Some(3),
        seed: 4,
        ..ExchangeOptions::default()
    };
    let a = exchange::select(&c, None, &opts).unwrap();
    let b = exchange::select(&c, None, &opts).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.selected.len(), 25);
    let mut groups: Vec<usize> = a.selected.iter().map(|&i| c.groups[i]).collect();
    groups.sort_unstable();
    groups.dedup();
    assert!(groups.len() <= 3 && a.groups == groups.len(), "{groups:?}");
    // Without the cap the design is at least as good.
    let free = exchange::select(
        &c,
        None,
        &ExchangeOptions {
            max_groups: None,
            ..opts
        },
    )
    .unwrap();
    assert!(free.value >= a.value - 1e-9);
    assert!(exchange::select(&c, None, &ExchangeOptions { n: 301, ..opts }).is_err());
    assert!(
        exchange::select(
            &c,
            None,
            &ExchangeOptions {
                criterion: Criterion::I,
                ..opts
            }
        )
        .is_err()
    );
}

#[test]
fn observability_indices_of_known_singular_values() {
    let o = Observability::from_singular_values(&[4.0, 2.0, 1.0, 1e-14], 3);
    assert_eq!(o.identified, 3);
    assert!((o.o1_geometric_mean - 2.0).abs() < 1e-12);
    assert_eq!(o.o3_smallest, 1.0);
    assert!((o.o4_noise_amplification - 0.25).abs() < 1e-15);
    assert!((o.condition_number - 4.0).abs() < 1e-15);
    assert!((o.o5_harmonic - 1.0 / 1.75).abs() < 1e-15);
}

/// World position of `point` with the model's parameters `p`.
fn position(model: &Model, p: &[f64], q: &[f64], point: &Vector3<f64>) -> Vector3<f64> {
    let m = model.with_params(p).unwrap();
    let chain = Chain::new(&m);
    let mut ws = Workspace::new(&chain);
    forward_kinematics(&chain, &mut ws, q).transform_point(point)
}

#[test]
fn predicted_error_matches_a_finite_difference_covariance() {
    let (model, fixture) = (puma560(), paper_fixture());
    let (candidates, _) = pool();
    // Every fourth candidate: a plan of about 150 readings.
    let mut plan = Plan::default();
    for p in candidates
        .points
        .iter()
        .filter(|p| p.kind == PointKind::Data)
        .step_by(4)
    {
        plan.points.push(p.clone());
    }
    let sigma = 0.05;
    let sigmas = NoiseSigmas {
        ballbar_mm: sigma,
        ..NoiseSigmas::default()
    };
    let held = Region::from_plan(&plan, plate_centre_mm(&fixture));
    let region = Region {
        configurations: held.configurations[..5].to_vec(),
        ..held
    };
    let data = predict::plan_dataset(&model, &fixture, &plan).unwrap();
    let problem = Problem::new(&model, &fixture, &data, sigmas);
    let pred = predict::predict(&problem, &region).unwrap();
    assert_eq!(pred.readings, plan.n_data());
    assert_eq!(pred.undetermined, 0);

    // Independent: the free set's Jacobian by central differences of the bar lengths.
    let ident = analyze(
        &problem,
        &problem.initial_params(),
        &IdentifiabilityOptions::default(),
    )
    .unwrap();
    let free: Vec<usize> = ident.free.iter().map(|p| p.index).collect();
    assert_eq!(free.len(), pred.free);
    let p0 = model.params().to_vec();
    let h = 1e-5;
    let step = |j: usize, d: f64| {
        let mut p = p0.clone();
        p[j] += d;
        p
    };
    let mut jac = DMatrix::zeros(plan.n_data(), free.len());
    for (r, pt) in plan.points.iter().enumerate() {
        let (c, s) = (fixture.chucks_mm[pt.chuck], fixture.spheres_mm[pt.sphere]);
        for (k, &j) in free.iter().enumerate() {
            let lp = (position(&model, &step(j, h), &pt.q, &s) - c).norm();
            let lm = (position(&model, &step(j, -h), &pt.q, &s) - c).norm();
            jac[(r, k)] = (lp - lm) / (2.0 * h) / sigma;
        }
    }
    let cov = (jac.transpose() * &jac).try_inverse().unwrap();
    for (q, got) in region.configurations.iter().zip(&pred.points) {
        let pt = region.point_in_endpoint_mm;
        let mut g = DMatrix::zeros(3, free.len());
        for (k, &j) in free.iter().enumerate() {
            let d = (position(&model, &step(j, h), q, &pt)
                - position(&model, &step(j, -h), q, &pt))
                / (2.0 * h);
            for a in 0..3 {
                g[(a, k)] = d[a];
            }
        }
        let want = (&g * &cov * g.transpose()).trace().sqrt();
        assert!(
            (got.sigma_mm - want).abs() < 1e-3 * want,
            "{} vs {want}",
            got.sigma_mm
        );
    }
    let rms = (pred.points.iter().map(|p| p.sigma_mm.powi(2)).sum::<f64>() / 5.0).sqrt();
    assert!((pred.rms_mm - rms).abs() < 1e-12);

    // The selection's criterion I (its own Sherman-Morrison path) gives the same RMS.
    let groups = vec![0; data.len()];
    let info = select::information_rows(&problem, groups).unwrap();
    let w = select::region_weight(&problem, &info, &region);
    let all: Vec<usize> = (0..data.len()).collect();
    let via_select = select::predicted_rms_mm(&info, &w, &all);
    assert!((via_select - pred.rms_mm).abs() < 1e-6 * pred.rms_mm);
}

/// Bar length on the nominal robot.
fn bar_length(model: &Model, fixture: &Fixture, p: &PlanPoint) -> f64 {
    let s = fixture.spheres_mm[p.sphere];
    (position(model, model.params(), &p.q, &s) - fixture.chucks_mm[p.chuck]).norm()
}

#[test]
fn selected_plan_keeps_chosen_points_and_checked_moves() {
    let (model, fixture) = (puma560(), paper_fixture());
    let (candidates, opts) = pool();
    let region = Region::random(&model, &fixture, 200, 20.0, plate_centre_mm(&fixture), 3);
    assert_eq!(region.configurations.len(), 200);
    let sel = SelectOptions {
        size: SelectSize::Readings(60),
        max_pairings: Some(5),
        ..SelectOptions::default()
    };
    let sigmas = NoiseSigmas::default();
    let (plan, report) =
        select_plan(&model, &fixture, sigmas, candidates, opts, &region, &sel).unwrap();
    let again = select_plan(&model, &fixture, sigmas, candidates, opts, &region, &sel).unwrap();
    assert_eq!(plan, again.0, "the same seed gives the same plan");
    assert_eq!(plan.n_data(), 60);
    assert_eq!(report.selected, 60);
    assert!(report.pairings <= 5);
    let mut pairings: Vec<(usize, usize)> =
        plan.points.iter().map(|p| (p.chuck, p.sphere)).collect();
    pairings.dedup();
    assert_eq!(pairings.len(), report.pairings, "each pairing visited once");
    // Every data point is a candidate's, in the candidates' order.
    let cand: Vec<&PlanPoint> = candidates
        .points
        .iter()
        .filter(|p| p.kind == PointKind::Data)
        .collect();
    let mut at = 0;
    for p in plan.points.iter().filter(|p| p.kind == PointKind::Data) {
        at += cand[at..]
            .iter()
            .position(|c| *c == p)
            .expect("a candidate, in order")
            + 1;
    }
    // Independent check of every move: limits, and the bar in travel on 0.25-deg samples.
    let bar = &fixture.bars[0];
    for w in plan.points.windows(2) {
        assert!(model.within_limits(&w[1].q));
        if (w[0].chuck, w[0].sphere) != (w[1].chuck, w[1].sphere) {
            continue;
        }
        let step = w[0]
            .q
            .iter()
            .zip(&w[1].q)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let n = (step / 0.25).ceil().max(1.0) as usize;
        for s in 0..=n {
            let t = s as f64 / n as f64;
            let mut p = w[0].clone();
            p.q = w[0]
                .q
                .iter()
                .zip(&w[1].q)
                .map(|(a, b)| a + (b - a) * t)
                .collect();
            let l = bar_length(&model, &fixture, &p);
            assert!(bar.in_travel(l), "move sample at {l} mm");
        }
    }
    // The prediction is better than the pool's worst-case and finite.
    assert!(report.predicted_rms_mm.is_finite() && report.predicted_rms_mm > 0.0);
    assert!(report.candidates_predicted_rms_mm < report.predicted_rms_mm);

    // A target: the smallest size meeting it (the size below it does not).
    let target = report.predicted_rms_mm;
    let sel_t = SelectOptions {
        size: SelectSize::TargetRmsMm(target),
        max_pairings: None,
        ..sel
    };
    let (tplan, t) =
        select_plan(&model, &fixture, sigmas, candidates, opts, &region, &sel_t).unwrap();
    assert!(t.predicted_rms_mm <= target);
    assert_eq!(tplan.n_data(), t.selected);
    assert!(t.selected <= 60, "no cap: at most the capped size");
    if let Some(&(_, below)) = t.sizes_tried.iter().find(|(n, _)| *n == t.selected - 1) {
        assert!(below > target);
    }
    let too_low = SelectOptions {
        size: SelectSize::TargetRmsMm(1e-6),
        ..sel_t
    };
    assert!(
        select_plan(
            &model, &fixture, sigmas, candidates, opts, &region, &too_low
        )
        .is_err()
    );
}

#[test]
fn urscript_of_the_demo_plan_parses_back_into_the_same_poses() {
    let (model, fixture) = (puma560(), paper_fixture());
    let (plan, _) = plan_shells(&model, &fixture, &PlanOptions::default()).unwrap();
    assert_eq!(plan.n_data(), 835);
    let text =
        urscript::write_urscript(&plan, &model, &fixture, &UrScriptOptions::default()).unwrap();
    let moves = urscript::parse_urscript_moves(&text, Path::new("demo.script")).unwrap();
    assert_eq!(moves.len(), plan.points.len());
    for (k, (m, p)) in moves.iter().zip(&plan.points).enumerate() {
        assert_eq!(m.index, k);
        assert_eq!(m.kind, p.kind);
        assert_eq!(m.q_deg, p.q, "point {k}: the same bits");
    }
    // One mounting dialogue per pairing, one length request per reading.
    assert_eq!(text.matches("popup(\"Mount").count(), 9);
    assert_eq!(
        text.matches("request_float_from_primary_client").count(),
        835
    );
    let din = UrScriptOptions {
        wait: WaitFor::DigitalInput(3),
        ..UrScriptOptions::default()
    };
    let text = urscript::write_urscript(&plan, &model, &fixture, &din).unwrap();
    assert_eq!(text.matches("get_standard_digital_in(3)").count(), 2 * 835);
    // A damaged line is named.
    let bad = text.replacen("movej([d2r(", "movej([d2r(x", 1);
    let e = urscript::parse_urscript_moves(&bad, Path::new("demo.script")).unwrap_err();
    assert!(e.to_string().starts_with("demo.script:"), "{e}");
}

#[test]
fn urscript_log_becomes_the_measurement_data() {
    let (model, fixture) = (puma560(), paper_fixture());
    let (candidates, _) = pool();
    let plan = Plan {
        points: candidates.points[..120].to_vec(),
    };
    let truth = perturb(&model, &paper_tolerances(), 5);
    let run = simulate(&truth, &fixture, &plan, &NoiseModel::default(), 5).unwrap();
    // A controller log as a UR writes it: a time stamp and source before each message.
    let mut log = String::from("2026-12-15 10:00:00.000 Program kincal_plan started\n");
    let mut lengths = HashMap::new();
    for (i, r) in run.data.readings().iter().enumerate() {
        let Observation::BallBar { length_mm, .. } = r.observation else {
            unreachable!()
        };
        let q: Vec<String> = run
            .data
            .q(i)
            .iter()
            .map(|d| format!("{}", (d.to_radians() * 1e6).round() as i64))
            .collect();
        // Every other reading without a length (digital input): it comes from the file.
        let um = if i % 2 == 0 {
            ((length_mm * 1000.0).round() as i64).to_string()
        } else {
            lengths.insert(r.pose_id as usize, length_mm);
            "-1".to_string()
        };
        log.push_str(&format!(
            "2026-12-15 10:00:{:02}.000 ROBOT_CONTROLLER kincal_reading [{}, {um}, {}]\n",
            i % 60,
            r.pose_id,
            q.join(", ")
        ));
    }
    let path = Path::new("log_history.txt");
    let data = urscript::read_urscript_log(&log, path, &plan, &model, &fixture, &lengths).unwrap();
    assert_eq!(data.len(), run.data.len());
    for i in 0..data.len() {
        assert_eq!(data.reading(i).pose_id, run.data.reading(i).pose_id);
        for (a, b) in data.q(i).iter().zip(run.data.q(i)) {
            assert!((a - b).abs() < 0.51e-6_f64.to_degrees(), "{a} vs {b}");
        }
        match (data.reading(i).observation, run.data.reading(i).observation) {
            (
                Observation::BallBar {
                    chuck,
                    sphere,
                    bar,
                    length_mm,
                },
                Observation::BallBar {
                    chuck: c,
                    sphere: s,
                    bar: b,
                    length_mm: l,
                },
            ) => {
                assert_eq!((chuck, sphere, bar), (c, s, b));
                assert!((length_mm - l).abs() <= 0.5e-3 + 1e-12);
            }
            _ => panic!("not a ball-bar reading"),
        }
    }
    // Bad lines are named by line; a missing length is an error.
    let e = urscript::read_urscript_log(&log, path, &plan, &model, &fixture, &HashMap::new())
        .unwrap_err();
    assert!(e.to_string().contains("log_history.txt:3:"), "{e}");
    let via = plan
        .points
        .iter()
        .position(|p| p.kind == PointKind::Via)
        .unwrap();
    let bad = format!("{log}kincal_reading [{via}, 460000, 0, 0, 0, 0, 0, 0]\n");
    let e = urscript::read_urscript_log(&bad, path, &plan, &model, &fixture, &lengths).unwrap_err();
    assert!(e.to_string().contains("not a data point"), "{e}");
    assert!(
        urscript::read_urscript_log("nothing", path, &plan, &model, &fixture, &lengths).is_err()
    );
}

/// The selection weighs readings by the documented joint repeatability unless told otherwise:
/// its criterion (on the weighed rows) is then above the sigma-only prediction of the same
/// readings, which is what a weight of 0 gives.
#[test]
fn default_selection_weighs_readings_by_the_joint_repeatability() {
    let (model, fixture) = (puma560(), paper_fixture());
    let (candidates, opts) = pool();
    let region = Region::random(&model, &fixture, 100, 20.0, plate_centre_mm(&fixture), 5);
    let sigmas = NoiseSigmas::default();
    let run = |sel: &SelectOptions| {
        select_plan(&model, &fixture, sigmas, candidates, opts, &region, sel)
            .unwrap()
            .1
    };
    let default = SelectOptions {
        size: SelectSize::Readings(40),
        ..SelectOptions::default()
    };
    assert_eq!(default.joint_noise_deg, select::DEFAULT_JOINT_NOISE_DEG);
    let weighed = run(&default);
    assert_eq!(weighed.joint_noise_deg, select::DEFAULT_JOINT_NOISE_DEG);
    let plain = run(&SelectOptions {
        joint_noise_deg: 0.0,
        ..default.clone()
    });
    // Without the weight the criterion is the predicted mean squared error itself.
    let rel = (plain.criterion_value - plain.predicted_rms_mm.powi(2)).abs();
    assert!(rel < 1e-9 * plain.criterion_value, "{plain:?}");
    // With it every reading's rows shrink, so its criterion exceeds its own prediction.
    assert!(
        weighed.criterion_value > 1.5 * weighed.predicted_rms_mm.powi(2),
        "{weighed:?}"
    );
}

/// Where the exchange stops, no swap of a member for a candidate (every pair: the pool is
/// smaller than the candidates a Fedorov step tries; losses by explicit inverses) improves the
/// design.
#[test]
fn exchange_stops_where_no_swap_improves() {
    let (n, p, k) = (60, 5, 12);
    let w = DMatrix::from_fn(p, p, |i, j| if i == j { 1.0 + i as f64 } else { 0.3 });
    for seed in 1..=4 {
        let c = random_rows(n, p, 40 + seed);
        for crit in [Criterion::D, Criterion::A, Criterion::I] {
            let loss = |s: &[usize]| -> f64 {
                let m = gram(&c, s);
                match crit {
                    Criterion::D => -m.determinant().ln(),
                    Criterion::A => m.try_inverse().unwrap().trace(),
                    _ => (&w * m.try_inverse().unwrap()).trace(),
                }
            };
            let sel = exchange::select(
                &c,
                Some(&w),
                &ExchangeOptions {
                    n: k,
                    criterion: crit,
                    restarts: 0,
                    ..ExchangeOptions::default()
                },
            )
            .unwrap();
            let here = loss(&sel.selected);
            let mut adds: Vec<(usize, f64)> = (0..n)
                .filter(|i| !sel.selected.contains(i))
                .map(|i| {
                    let mut s = sel.selected.clone();
                    s.push(i);
                    (i, loss(&s))
                })
                .collect();
            adds.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            for &(add, _) in &adds {
                for &out in &sel.selected {
                    let mut s: Vec<usize> =
                        sel.selected.iter().copied().filter(|&i| i != out).collect();
                    s.push(add);
                    let swapped = loss(&s);
                    assert!(
                        swapped >= here - 1e-8 * here.abs().max(1.0),
                        "{crit:?} seed {seed}: swapping {out} for {add} gives {swapped} < {here}"
                    );
                }
            }
        }
    }
}

#[test]
fn branch_pool_plans_each_arm_configuration_apart() {
    let (model, fixture) = (puma560(), paper_fixture());
    let opts = PlanOptions {
        latitudes_deg: linspace(15.0, 65.0, 3),
        longitudes_deg: linspace(130.0, 230.0, 4),
        pairings: vec![Pairing {
            chuck: 0,
            sphere: 0,
        }],
        ..PlanOptions::default()
    };
    // One branch is the shell plan itself.
    let (single, _) = plan_shell_branches(&model, &fixture, &opts, 1).unwrap();
    assert_eq!(single, plan_shells(&model, &fixture, &opts).unwrap().0);
    let (plan, reports) = plan_shell_branches(&model, &fixture, &opts, 4).unwrap();
    assert!(
        reports.len() >= 2,
        "the PUMA reaches the shell in more than one branch"
    );
    assert!(reports.len() <= 4);
    assert_eq!(
        plan.n_data(),
        reports.iter().map(|r| r.planned).sum::<usize>()
    );
    assert_eq!(
        plan,
        plan_shell_branches(&model, &fixture, &opts, 4).unwrap().0
    );
    // Each branch is one bar mounting of its own, in the plan's order.
    let mounting = mountings(&model, &fixture, &opts, &plan).unwrap();
    let mut expected = Vec::new();
    for (b, r) in reports.iter().enumerate() {
        expected.extend(std::iter::repeat_n(b, r.planned));
    }
    assert_eq!(mounting, expected);
    let single_mountings = mountings(&model, &fixture, &opts, &single).unwrap();
    assert!(single_mountings.iter().all(|&m| m == 0));
    // Each branch's data points, in the plan's order.
    let data: Vec<&PlanPoint> = plan
        .points
        .iter()
        .filter(|p| p.kind == PointKind::Data)
        .collect();
    let mut branches: Vec<Vec<&PlanPoint>> = Vec::new();
    let mut start = 0;
    for r in &reports {
        branches.push(data[start..start + r.planned].to_vec());
        start += r.planned;
    }
    let wrapped = |d: f64| {
        let d = d.abs() % 360.0;
        d.min(360.0 - d)
    };
    for (b, points) in branches.iter().enumerate() {
        for p in points {
            // Every point is on the shell at nominal.
            assert!(
                (bar_length(&model, &fixture, p) - fixture.bars[0].reference_length_mm).abs()
                    < 1e-3
            );
        }
        // Any grid point two branches share has joint readings far apart.
        for other in &branches[..b] {
            for p in points {
                for o in other.iter().filter(|o| {
                    o.latitude_deg == p.latitude_deg && o.longitude_deg == p.longitude_deg
                }) {
                    let far =
                        p.q.iter()
                            .zip(&o.q)
                            .map(|(x, y)| wrapped(x - y))
                            .fold(0.0, f64::max);
                    assert!(far > BRANCH_SEPARATION, "{far} deg apart");
                }
            }
        }
    }
}
