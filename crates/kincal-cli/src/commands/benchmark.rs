//! `kincal benchmark`: the peer-sized calibration problem, timed.
//!
//! The problem is the one `../shared/peers/peer_bench.py --mode dist` solves, in kincal's terms: a
//! PUMA 560 whose every parameter is perturbed (the paper's tolerances: 1 mm, 0.15 deg, 5e-4),
//! `--readings` ball-bar lengths at random configurations inside the joint limits, round-robin
//! over the paper fixture's 9 chuck-sphere pairings, with 0.02 mm of LVDT noise and no other
//! error; all 54 parameters free, from the design values. Only the calibration (`calibrate`) is
//! timed; building the data is timed separately.

use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use kincal::cell::predict::plate_centre_mm;
use kincal::cell::simulate::{NoiseModel, perturb, random_ballbar_dataset};
use kincal::model::FreeSet;
use kincal::paper::paper_tolerances;
use kincal::samples::{paper_fixture, puma560};
use kincal::solve::lm::{CalibrationOptions, calibrate};
use kincal::solve::timing::TimeSpread;
use kincal::solve::validate::compare_with_truth;
use kincal::{NoiseSigmas, Problem};
use serde::Serialize;

#[derive(Args)]
pub struct BenchmarkArgs {
    /// Ball-bar readings in the calibration data set.
    #[arg(long, default_value_t = 8000)]
    pub readings: usize,
    /// Calibrations to time (the median, min and max are reported).
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
    /// Worker threads (default: all cores, rayon's global pool).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Seed of the true robot and of the data.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Held-out configurations for the accuracy figures.
    #[arg(long, default_value_t = 1000)]
    pub held_out: usize,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// LVDT noise of the benchmark data (mm, standard deviation), as in peer_bench.py.
const NOISE_MM: f64 = 0.02;
/// The held-out configurations' seed is the benchmark seed with these bits flipped.
const HELD_OUT_SEED_XOR: u64 = 0x5eed_4e1d;

/// What `kincal benchmark` measured.
#[derive(Serialize)]
struct BenchmarkReport {
    readings: usize,
    free_params: usize,
    repeat: usize,
    /// `None`: rayon's global pool.
    threads: Option<usize>,
    threads_used: usize,
    seed: u64,
    noise_mm: f64,
    /// Wall time of building the calibration data (simulation), seconds.
    data_build_s: f64,
    /// Heap bytes of the calibration data set (joint readings and readings).
    data_bytes: usize,
    /// Wall time of each calibration, seconds, in run order.
    times_s: Vec<f64>,
    median_s: f64,
    min_s: f64,
    max_s: f64,
    /// Accepted LM steps and all trials of the (deterministic) solve.
    iterations: usize,
    total_iterations: usize,
    termination: String,
    usable: bool,
    rank: usize,
    fit_rms_mm: f64,
    held_out_configurations: usize,
    /// RMS world distance (mm) between the calibrated and the true robot's sphere-plate centre
    /// over the held-out configurations (no alignment: the chucks fix the world frame).
    held_out_position_rms_mm: f64,
    /// The same with the design model, before calibration.
    held_out_position_rms_before_mm: f64,
    /// RMS error (mm) of the calibrated model's predicted bar lengths against noise-free true
    /// lengths at the held-out configurations (all 9 pairings).
    held_out_distance_rms_mm: f64,
    /// Held-out position RMS (mm) after the best rigid alignment of the calibrated points onto
    /// the true ones: the figure peer_bench.py reports for its ball-bar mode.
    held_out_position_rms_aligned_mm: f64,
}

fn seconds(d: Duration) -> f64 {
    d.as_secs_f64()
}

fn run_pool<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<T> {
    match threads {
        None => Ok(f()),
        Some(k) => Ok(rayon::ThreadPoolBuilder::new()
            .num_threads(k)
            .build()
            .context("building the thread pool")?
            .install(f)),
    }
}

/// Most simulated readings a command makes (`benchmark --readings`, `simulate --random`): about
/// 1 GB of readings.
pub const MAX_READINGS: usize = 10_000_000;

pub fn run(args: BenchmarkArgs) -> Result<()> {
    check_ranges(&args)?;
    let report = measure(&args)?;
    if args.json {
        print!("{}", super::inputs::json_document("benchmark", &report)?);
        return Ok(());
    }
    print_report(&report);
    Ok(())
}

/// Every option in its range before any work starts.
fn check_ranges(args: &BenchmarkArgs) -> Result<()> {
    if args.readings < 100 {
        bail!(
            "--readings must be at least 100 (54 parameters), got {}",
            args.readings
        );
    }
    if args.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    if args.threads == Some(0) {
        bail!("--threads must be at least 1");
    }
    if args.held_out == 0 {
        bail!("--held-out must be at least 1");
    }
    for (option, value, most) in [
        ("--readings", args.readings, MAX_READINGS),
        ("--repeat", args.repeat, 1000),
        ("--held-out", args.held_out, 1_000_000),
        ("--threads", args.threads.unwrap_or(1), 1024),
    ] {
        if value > most {
            bail!("{option} {value} is above the limit of {most}");
        }
    }
    Ok(())
}

/// Simulates the data set, times the calibrations and checks the result on held-out
/// configurations against the true robot.
fn measure(args: &BenchmarkArgs) -> Result<BenchmarkReport> {
    let nominal = puma560();
    let fixture = paper_fixture();
    let truth = perturb(&nominal, &paper_tolerances(), args.seed);
    let noise = NoiseModel {
        lvdt_mm: NOISE_MM,
        ..NoiseModel::none()
    };

    let t0 = Instant::now();
    let data = random_ballbar_dataset(&truth, &fixture, 0, args.readings, &noise, args.seed)?;
    let data_build_s = seconds(t0.elapsed());
    let data_bytes =
        data.len() * (data.n_joints() * size_of::<f64>() + size_of::<kincal::Reading>());

    let sigmas = NoiseSigmas {
        ballbar_mm: NOISE_MM,
        ..NoiseSigmas::default()
    };
    let problem = Problem::new(&nominal, &fixture, &data, sigmas);
    let options = CalibrationOptions {
        free: Some(FreeSet::all_free(problem.n_params())),
        threads: None,
        ..CalibrationOptions::default()
    };
    // The pool is built once, outside the timed region (calibrate would build one per call).
    let (summaries, times) = run_pool(args.threads, || {
        let mut times = Vec::with_capacity(args.repeat);
        let mut last = None;
        for _ in 0..args.repeat {
            let t = Instant::now();
            let s = calibrate(&problem, &options);
            times.push(seconds(t.elapsed()));
            last = Some(s);
        }
        (last.expect("repeat >= 1"), times)
    })?;
    let threads_used = run_pool(args.threads, rayon::current_num_threads)?;
    let summary = summaries.context("calibration failed")?;
    let calibrated = nominal.with_params(&summary.params[..nominal.n_params()])?;

    // Held-out: other configurations (another seed), noise-free lengths of the true robot.
    let held = random_ballbar_dataset(
        &truth,
        &fixture,
        0,
        args.held_out,
        &NoiseModel::none(),
        args.seed ^ HELD_OUT_SEED_XOR,
    )?;
    let plate_centre = plate_centre_mm(&fixture);
    let vs_truth = compare_with_truth(
        &truth,
        &nominal,
        &calibrated,
        &fixture,
        &held,
        &plate_centre,
    )?;
    let spread = TimeSpread::of(&times);
    Ok(BenchmarkReport {
        readings: args.readings,
        free_params: summary.n_free,
        repeat: args.repeat,
        threads: args.threads,
        threads_used,
        seed: args.seed,
        noise_mm: NOISE_MM,
        data_build_s,
        data_bytes,
        median_s: spread.median_s,
        min_s: spread.min_s,
        max_s: spread.max_s,
        times_s: times,
        iterations: summary.iterations,
        total_iterations: summary.total_iterations,
        termination: format!("{:?}", summary.termination),
        usable: summary.usable,
        rank: summary.rank,
        fit_rms_mm: summary.residuals.first().map_or(f64::NAN, |s| s.rms),
        held_out_configurations: vs_truth.configurations,
        held_out_position_rms_mm: vs_truth.position_rms_mm,
        held_out_position_rms_before_mm: vs_truth.position_rms_before_mm,
        held_out_distance_rms_mm: vs_truth.distance_rms_mm,
        held_out_position_rms_aligned_mm: vs_truth.position_rms_aligned_mm,
    })
}

fn print_report(report: &BenchmarkReport) {
    println!(
        "kincal benchmark: {} ball-bar readings (0.02 mm noise, 9 pairings), {} free parameters, {} thread(s)",
        report.readings, report.free_params, report.threads_used
    );
    println!(
        "  data build          {:.3} s ({:.1} MB)",
        report.data_build_s,
        report.data_bytes as f64 / 1e6
    );
    println!(
        "  calibration         median {:.4} s, min {:.4} s, max {:.4} s over {} run(s)",
        report.median_s, report.min_s, report.max_s, report.repeat
    );
    println!(
        "  solve               {} iterations ({} trials), {}, rank {}, usable {}",
        report.iterations, report.total_iterations, report.termination, report.rank, report.usable
    );
    println!("  fit RMS             {:.5} mm", report.fit_rms_mm);
    println!(
        "  held-out ({} configurations): position RMS {:.5} mm (design {:.3} mm; {:.5} mm after a best rigid alignment), distance RMS {:.5} mm",
        report.held_out_configurations,
        report.held_out_position_rms_mm,
        report.held_out_position_rms_before_mm,
        report.held_out_position_rms_aligned_mm,
        report.held_out_distance_rms_mm
    );
}
