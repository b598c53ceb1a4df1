//! Fewer readings on the demo's simulated PUMA 560 cell: the 835-reading grid of the 460 mm
//! shells against selected and random subsets of it, by held-out end-point error against the
//! truth (the 610 mm shells' configurations, the sphere plate's centre), and the predicted RMS
//! against the Monte Carlo one.
//!
//! `cargo run --release -p kincal --example plan_study -- [SEEDS] [RANDOM_SUBSETS] [BACKLASH_DEG]
//! [POSTURES]` (defaults 20, 5, the demo noise's 0.004 and 9 wrist postures per grid point in the
//! candidate pool; 1 makes the grid itself the pool). Environment: `LATS`, `LONS` (MIN,MAX,COUNT)
//! for the pool's grid, `TILTS`, `ROLLS` for its postures, `RESTARTS` for the exchange's random
//! starts, `JOINT_NOISE_DEG` for the selection's joint noise (default
//! `select::DEFAULT_JOINT_NOISE_DEG`, 0.02 deg, the cell's repeatability), `LINK_RADIUS_MM` for
//! the planner's arm check, `SELECT_NOISE=cell` to weigh the selection's readings by the simulated
//! cell's own noise instead (the LVDT's sigma and the joint readings' quantisation and backlash),
//! `CRITERIA` (e.g. `i,d`) for the selections to run, `NO_RANDOM` to skip the
//! random subsets, `SELECT_BACKLASH_DEG` for the backlash the selection compares its starts by
//! (default `select::DEFAULT_BACKLASH_DEG`; 0: the least criterion), `BIAS` to print each
//! selection's held-out error from the backlash alone, `NO_BOUND` to skip the information bound, `PREDICT_ONLY` to stop
//! before the Monte Carlo, `BRANCHES` for the IK branches per pairing in the pool
//! (`plan::plan_shell_branches`; default 1), `MAX_PAIRINGS` for the selection's cap on bar
//! mountings, `SEED_BASE` to simulate seeds `SEED_BASE + 1 ..= SEED_BASE + SEEDS` (development runs
//! on other seeds than the evaluation's), `APPROACH_DEG` for the unidirectional approach
//! (`PlanOptions::approach_deg`) of the selections and random subsets, which adds the grid
//! approached the same way beside the paper's grid (the ratios are printed against both), and
//! `CENTRE_DEG` for the backlash the approached plans' calibrations are centred on (default the
//! selection's, `SELECT_BACKLASH_DEG`; 0: not centred), and `SELECT_SEED` for the selection's
//! seed of random starts (default 1).

use kincal::cell::exchange::Criterion;
use kincal::cell::exchange_bound::approximate_i_bound;
use kincal::cell::plan::{self, Plan, PlanOptions, PointKind};
use kincal::cell::predict::{self, Region, plate_centre_mm};
use kincal::cell::select::{self, SelectOptions, SelectSize, select_plan};
use kincal::cell::simulate::{perturb, simulate};
use kincal::paper::{ReproductionOptions, paper_noise, paper_tolerances};
use kincal::random::rng_from_seed;
use kincal::solve::calibration::{WorkflowOptions, calibrate_with_report};
use kincal::solve::validate::endpoint_position_errors;
use kincal::{Fixture, Model, NoiseSigmas, Problem, samples};
use rand::RngExt;

struct Design {
    name: String,
    plans: Vec<Plan>,
    predicted_rms_mm: f64,
    /// Approached plans' calibrations are centred on the stated backlash
    /// (`plan::centred_on_backlash`, `CENTRE_DEG`).
    centre_deg: f64,
}

/// Held-out RMS end-point error (mm) of a calibration from `plan`'s simulated readings, its
/// revolute joints' offsets moved by `centre_deg` (`plan::centred_on_backlash`).
fn held_out(
    nominal: &Model,
    truth: &Model,
    fixture: &Fixture,
    plan: &Plan,
    sigmas: NoiseSigmas,
    noise: &kincal::cell::simulate::NoiseModel,
    seed: u64,
    region: &Region,
    centre_deg: f64,
) -> f64 {
    let data = simulate(truth, fixture, plan, noise, seed).unwrap().data;
    let problem = Problem::new(nominal, fixture, &data, sigmas);
    let report = calibrate_with_report(&problem, &WorkflowOptions::default()).unwrap();
    let calibrated =
        plan::centred_on_backlash(&report.calibrated_model(nominal).unwrap(), centre_deg).unwrap();
    endpoint_position_errors(
        truth,
        &calibrated,
        &region.point_in_endpoint_mm,
        &region.configurations,
    )
    .unwrap()
    .rms_mm
}

/// The simulated cell's reading noise as a selection can model it: the ball-bar's own sigma (mm)
/// and the error of a logged joint reading against its link's angle (deg, 1 sigma), from the
/// encoder's quantisation (uniform over a count, `1 / (counts sqrt 12)`) and the backlash (the
/// half-play, signed by the last motion). The servo repeatability does not count: the encoders
/// see it.
fn cell_noise(noise: &kincal::cell::simulate::NoiseModel) -> (f64, f64) {
    let quantisation = if noise.counts_per_deg > 0.0 {
        1.0 / (noise.counts_per_deg * 12f64.sqrt())
    } else {
        0.0
    };
    (noise.lvdt_mm, quantisation.hypot(noise.backlash_deg))
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seeds: u64 = args.get(1).map_or(20, |s| s.parse().unwrap());
    let subsets: usize = args.get(2).map_or(5, |s| s.parse().unwrap());
    let mut noise = paper_noise();
    if let Some(b) = args.get(3) {
        noise.backlash_deg = b.parse().unwrap();
    }
    // The selection weighs each reading by the default joint noise, as `kincal plan` does,
    // unless JOINT_NOISE_DEG says otherwise (0: by the ball-bar sigma alone), or by the cell's
    // own noise model with SELECT_NOISE=cell (see `cell_noise`).
    let cell = std::env::var("SELECT_NOISE").is_ok_and(|v| v == "cell");
    let joint_noise_deg: f64 = if cell {
        cell_noise(&noise).1
    } else {
        std::env::var("JOINT_NOISE_DEG")
            .map_or(select::DEFAULT_JOINT_NOISE_DEG, |v| v.parse().unwrap())
    };
    let restarts: usize =
        std::env::var("RESTARTS").map_or(SelectOptions::default().restarts, |v| v.parse().unwrap());
    // Development runs take other seeds than the evaluation's 1..=SEEDS.
    let seed_base: u64 = std::env::var("SEED_BASE").map_or(0, |v| v.parse().unwrap());
    let nominal = samples::puma560();
    let fixture = samples::paper_fixture();
    let repro = ReproductionOptions::paper(1);
    let sigmas = NoiseSigmas {
        ballbar_mm: repro.ballbar_sigma_mm,
        ..NoiseSigmas::default()
    };
    // The sigmas the selection weighs readings by.
    let select_sigmas = if cell {
        NoiseSigmas {
            ballbar_mm: cell_noise(&noise).0,
            ..sigmas
        }
    } else {
        sigmas
    };
    let fit_opts: PlanOptions = repro.plan_fit.clone();
    let (grid, _) = plan::plan_shells(&nominal, &fixture, &fit_opts).unwrap();
    let (held, _) = plan::plan_shells(&nominal, &fixture, &repro.plan_crossval).unwrap();
    // The candidates: the same shells with every wrist posture at each grid point.
    let per_point: usize = args.get(4).map_or(9, |s| s.parse().unwrap());
    let mut pool_opts = PlanOptions {
        orientations_per_point: per_point,
        ..fit_opts.clone()
    };
    if let (Ok(a), Ok(b)) = (std::env::var("LATS"), std::env::var("LONS")) {
        let grid = |s: &str| {
            let v: Vec<f64> = s.split(',').map(|v| v.parse().unwrap()).collect();
            plan::linspace(v[0], v[1], v[2] as usize)
        };
        pool_opts.latitudes_deg = grid(&a);
        pool_opts.longitudes_deg = grid(&b);
    }
    if let (Ok(t), Ok(r)) = (std::env::var("TILTS"), std::env::var("ROLLS")) {
        let list = |s: &str| s.split(',').map(|v| v.parse().unwrap()).collect();
        pool_opts.orientation = plan::OrientationStrategy::Varied {
            tilts_deg: list(&t),
            rolls_deg: list(&r),
        };
    }
    if let Ok(r) = std::env::var("LINK_RADIUS_MM") {
        pool_opts.link_radius_mm = r.parse().unwrap();
    }
    // The pool is planned without the approach: the selections and random subsets get theirs
    // when they are connected (plan::reconnect).
    let approach_deg: f64 = std::env::var("APPROACH_DEG").map_or(0.0, |v| v.parse().unwrap());
    let select_backlash_deg: f64 = std::env::var("SELECT_BACKLASH_DEG")
        .map_or(select::DEFAULT_BACKLASH_DEG, |v| v.parse().unwrap());
    // An approached plan's calibration is centred on the stated backlash, as its user would.
    let centre_deg: f64 = if approach_deg > 0.0 {
        std::env::var("CENTRE_DEG").map_or(select_backlash_deg, |v| v.parse().unwrap())
    } else {
        0.0
    };
    let select_opts = PlanOptions {
        approach_deg,
        ..pool_opts.clone()
    };
    let t = std::time::Instant::now();
    let branches: usize = std::env::var("BRANCHES").map_or(1, |v| v.parse().unwrap());
    let (pool, _) = plan::plan_shell_branches(&nominal, &fixture, &pool_opts, branches).unwrap();
    eprintln!(
        "candidates: {} data points, {} vias ({:.2} s)",
        pool.n_data(),
        pool.n_via(),
        t.elapsed().as_secs_f64()
    );
    let region = Region::from_plan(&held, plate_centre_mm(&fixture));
    let predicted = |plan: &Plan| {
        let data = predict::plan_dataset(&nominal, &fixture, plan).unwrap();
        let problem = Problem::new(&nominal, &fixture, &data, sigmas);
        predict::predict(&problem, &region).unwrap().rms_mm
    };
    // The information bound: no n readings of the pool predict better than the optimal
    // approximate design spread over n. At the ball-bar sigma alone (the model of the
    // predictions), and with each reading's joint noise added (the selection's model; the grid's
    // figure on its own rows the same way).
    if std::env::var("NO_BOUND").is_err() {
        let mut noises = vec![0.0];
        if joint_noise_deg > 0.0 {
            noises.push(joint_noise_deg);
        }
        for joint_noise in noises {
            information_bound(
                &nominal,
                &fixture,
                &pool,
                &grid,
                &region,
                if joint_noise > 0.0 {
                    select_sigmas
                } else {
                    sigmas
                },
                joint_noise,
            );
        }
    }
    let mut designs = vec![Design {
        name: format!("grid {}", grid.n_data()),
        predicted_rms_mm: predicted(&grid),
        plans: vec![grid.clone()],
        centre_deg: 0.0,
    }];
    if approach_deg > 0.0 {
        let opts = PlanOptions {
            approach_deg,
            ..fit_opts.clone()
        };
        let (approached, report) = plan::plan_shells(&nominal, &fixture, &opts).unwrap();
        eprintln!(
            "grid approached by {approach_deg} deg: {} approach vias, {} unapproached",
            report.approach.via_points, report.approach.unapproached
        );
        designs.push(Design {
            name: format!("grid {} appr", approached.n_data()),
            predicted_rms_mm: predicted(&approached),
            plans: vec![approached],
            centre_deg,
        });
    }
    for (n, criterion) in [
        (60, Criterion::D),
        (60, Criterion::I),
        (120, Criterion::D),
        (120, Criterion::A),
        (120, Criterion::E),
        (120, Criterion::I),
    ] {
        // CRITERIA=i (say) runs only those criteria's selections.
        if std::env::var("CRITERIA")
            .is_ok_and(|c| !c.split(',').any(|c| Criterion::parse(c) == Some(criterion)))
        {
            continue;
        }
        let t = std::time::Instant::now();
        let opts = SelectOptions {
            size: SelectSize::Readings(n),
            criterion,
            joint_noise_deg,
            backlash_deg: select_backlash_deg,
            restarts,
            seed: std::env::var("SELECT_SEED").map_or(1, |v| v.parse().unwrap()),
            max_pairings: std::env::var("MAX_PAIRINGS")
                .ok()
                .map(|v| v.parse().unwrap()),
        };
        let (plan, report) = select_plan(
            &nominal,
            &fixture,
            select_sigmas,
            &pool,
            &select_opts,
            &region,
            &opts,
        )
        .unwrap();
        eprintln!(
            "select {n} {criterion:?}: {:.2} s, backlash error {:.4} mm, {} exchanges (start {}), {} pairings, {} vias (+{} approach, {} unapproached), {} kept paths, predicted {:.4} mm{}",
            t.elapsed().as_secs_f64(),
            report.backlash_error_mm,
            report.exchanges,
            report.start,
            report.pairings,
            report.reconnect.via_points,
            report.reconnect.approach.via_points,
            report.reconnect.approach.unapproached,
            report.reconnect.kept_paths,
            report.predicted_rms_mm,
            if criterion == Criterion::I {
                format!(
                    " ({:.4} mm on the weighed rows)",
                    report.criterion_value.max(0.0).sqrt()
                )
            } else {
                String::new()
            }
        );
        if std::env::var("BIAS").is_ok() {
            // The backlash alone on the nominal robot: the held-out error its fit leaves.
            let backlash = kincal::cell::simulate::NoiseModel {
                backlash_deg: noise.backlash_deg,
                ..kincal::cell::simulate::NoiseModel::none()
            };
            let bias = held_out(
                &nominal, &nominal, &fixture, &plan, sigmas, &backlash, 0, &region, centre_deg,
            );
            eprintln!("  backlash-only held-out error {bias:.4} mm");
        }
        designs.push(Design {
            name: format!("select {n} {criterion:?}"),
            predicted_rms_mm: predicted(&plan),
            plans: vec![plan],
            centre_deg,
        });
    }
    if std::env::var("PREDICT_ONLY").is_ok() {
        return;
    }
    // Random subsets of the same candidates, connected the same way (NO_RANDOM skips them).
    let random_sizes: &[usize] = if std::env::var("NO_RANDOM").is_ok() {
        &[]
    } else {
        &[60, 120]
    };
    for &n in random_sizes {
        let mut plans = Vec::new();
        let mut rng = rng_from_seed(0xabc + n as u64);
        for _ in 0..seeds as usize * subsets {
            let mut keep = vec![false; pool.n_data()];
            let mut chosen = 0;
            while chosen < n {
                let k = rng.random_range(0..keep.len());
                if !keep[k] {
                    keep[k] = true;
                    chosen += 1;
                }
            }
            plans.push(
                plan::reconnect(&nominal, &fixture, &select_opts, &pool, &keep)
                    .unwrap()
                    .0,
            );
        }
        let pred: Vec<f64> = plans.iter().take(20).map(predicted).collect();
        designs.push(Design {
            name: format!("random {n}"),
            predicted_rms_mm: median(&pred),
            plans,
            centre_deg,
        });
    }
    println!(
        "noise: {noise:?}; selection's joint noise {joint_noise_deg} deg; {seeds} seeds (truth and noise); held-out: {} configurations",
        region.configurations.len()
    );
    println!(
        "{:<16} {:>9} {:>11} {:>11} {:>11} {:>11} {:>10}",
        "design", "readings", "predicted", "MC rms", "median", "p90", "MC/pred"
    );
    // The paper's grid first, then (with APPROACH_DEG) the grid approached: the references of
    // the MC/grid ratios (RMS over seeds) and the median/grid one.
    let (mut grid_mc, mut grid_median, mut approached_mc) = (0.0, 0.0, None);
    for (index, d) in designs.iter().enumerate() {
        let mut errs = Vec::new();
        for seed in seed_base + 1..=seed_base + seeds {
            let truth = perturb(&nominal, &paper_tolerances(), seed);
            let per_seed = d.plans.len() / seeds as usize;
            let plans: Vec<&Plan> = if d.plans.len() == 1 {
                vec![&d.plans[0]]
            } else {
                let k = (seed - seed_base) as usize;
                d.plans[(k - 1) * per_seed..k * per_seed].iter().collect()
            };
            for p in plans {
                errs.push(held_out(
                    &nominal,
                    &truth,
                    &fixture,
                    p,
                    sigmas,
                    &noise,
                    seed ^ 0x460,
                    &region,
                    d.centre_deg,
                ));
            }
        }
        let mc = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        let med = median(&errs);
        if index == 0 {
            (grid_mc, grid_median) = (mc, med);
        } else if d.name.ends_with("appr") {
            approached_mc = Some(mc);
        }
        let mut s = errs.clone();
        s.sort_by(f64::total_cmp);
        let p90 = s[((0.9 * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
        println!(
            "{:<16} {:>9} {:>9.4}mm {:>9.4}mm {:>9.4}mm {:>9.4}mm {:>10.2}   median/grid {:.2}  MC/grid {:.2}{}",
            d.name,
            d.plans[0]
                .points
                .iter()
                .filter(|p| p.kind == PointKind::Data)
                .count(),
            d.predicted_rms_mm,
            mc,
            med,
            p90,
            mc / d.predicted_rms_mm,
            med / grid_median,
            mc / grid_mc,
            approached_mc.map_or(String::new(), |a| format!("  MC/grid appr {:.2}", mc / a))
        );
    }
}

/// Prints the information bound on criterion I for designs of a few sizes from `pool`, against
/// the grid's prediction, with readings weighed by `joint_noise_deg` (see
/// `select::noise_weighted`).
fn information_bound(
    nominal: &Model,
    fixture: &Fixture,
    pool: &Plan,
    grid: &Plan,
    region: &Region,
    sigmas: NoiseSigmas,
    joint_noise_deg: f64,
) {
    let t = std::time::Instant::now();
    let rows = |plan: &Plan| {
        let data = predict::plan_dataset(nominal, fixture, plan).unwrap();
        let problem = Problem::new(nominal, fixture, &data, sigmas);
        let info = select::information_rows(&problem, vec![0; data.len()]).unwrap();
        let weight = select::region_weight(&problem, &info, region);
        (
            select::noise_weighted(&problem, &info, joint_noise_deg),
            weight,
        )
    };
    let (info, weight) = rows(pool);
    let (grid_info, grid_weight) = rows(grid);
    let members: Vec<usize> = (0..grid_info.rows.len()).collect();
    let grid_pred = select::predicted_rms_mm(&grid_info, &grid_weight, &members);
    let all: Vec<usize> = (0..info.rows.len()).collect();
    match approximate_i_bound(&info.rows, &weight, 1e-3, 20_000) {
        Some(b) => {
            eprintln!(
                "information bound, joint noise {joint_noise_deg} deg ({} iterations, {:.1} s, gap {:.2}%, support {}): pool of {} {:.4} mm; grid {} predicted {:.4} mm",
                b.iterations,
                t.elapsed().as_secs_f64(),
                100.0 * (b.phi - b.lower_bound) / b.phi,
                b.support,
                all.len(),
                select::predicted_rms_mm(&info, &weight, &all),
                grid.n_data(),
                grid_pred
            );
            for n in [60, 120, 150, 200] {
                eprintln!(
                    "  any {n} readings of the pool: predicted RMS >= {:.4} mm ({:.2}x the grid's prediction)",
                    b.rms_bound_mm(n),
                    b.rms_bound_mm(n) / grid_pred
                );
            }
        }
        None => eprintln!("information bound: the pool's information is singular"),
    }
}
