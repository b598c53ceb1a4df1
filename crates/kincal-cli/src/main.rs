//! `kincal`: the command-line tool. It parses arguments, calls the library and prints; it holds
//! no domain logic.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod commands;
mod plots;
mod startup;

#[derive(Parser)]
#[command(
    name = "kincal",
    version,
    about = "Robot kinematic calibration from partial pose measurements"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Time the peer-sized calibration problem: `kincal benchmark --readings 8000 --json`.
    Benchmark(commands::benchmark::BenchmarkArgs),
    /// Reproduce the paper end to end on a simulated PUMA 560 and write a report.
    Demo(commands::demo::DemoArgs),
    /// Inspect robot models: `kincal model show puma560`, `kincal model show robot.toml`.
    #[command(subcommand)]
    Model(commands::model::ModelCommand),
    /// Inspect measurement set-ups: `kincal fixture show --fixture paper`.
    #[command(subcommand)]
    Fixture(commands::fixture::FixtureCommand),
    /// Plan ball-bar shells off-line: `kincal plan --out plan.csv`.
    Plan(commands::plan::PlanArgs),
    /// Predict a plan's accuracy before the robot moves: `kincal predict --plan plan.csv`.
    Predict(commands::predict::PredictArgs),
    /// Turn other tools' recordings into the measurement CSV: `kincal import urscript-log --log L
    /// --plan P --out data.csv`, `kincal import mukca FOLDER... --out data.csv`.
    #[command(subcommand)]
    Import(commands::import::ImportCommand),
    /// Simulate ball-bar readings of a perturbed robot: `kincal simulate --plan plan.csv --out data.csv`.
    Simulate(commands::simulate::SimulateArgs),
    /// Calibrate a model from measured data: `kincal calibrate --data data.csv --out calibrated.toml`.
    Calibrate(commands::calibrate::CalibrateArgs),
    /// Residual statistics of a model on data: `kincal validate --model calibrated.toml --data data.csv`.
    Validate(commands::validate::ValidateArgs),
    /// What the data identify: `kincal identifiability --data data.csv`.
    Identifiability(commands::identifiability::IdentifiabilityArgs),
    /// Correct a robot program for the calibration:
    /// `kincal compensate --model cal.toml --nominal puma560 --targets program.csv --out out.csv`.
    Compensate(commands::compensate::CompensateArgs),
}

fn main() -> ExitCode {
    startup::keep_freed_memory();
    // The command runs on a thread of rayon's pool, not beside it: each parallel part is then
    // split from a worker that takes its share, instead of handed to the pool and waited for.
    // Its threads get the main thread's stack (8 MiB; rayon's default is 2), so that deep input
    // recursing in a parser fails the same way on either. (RAYON_NUM_THREADS still sets their
    // number; building fails only if the pool exists, and then it is used as it is.) The pool's
    // threads set up their heaps while this one parses the command line.
    let _ = rayon::ThreadPoolBuilder::new()
        .stack_size(8 << 20)
        .build_global();
    startup::huge_pages_for_pool_heaps();
    let cli = startup::parse_from(std::env::args_os().collect());
    let result = rayon::scope(|_| match cli.command {
        Command::Benchmark(args) => commands::benchmark::run(args),
        Command::Demo(args) => commands::demo::run(args),
        Command::Model(cmd) => commands::model::run(cmd),
        Command::Fixture(cmd) => commands::fixture::run(cmd),
        Command::Import(cmd) => commands::import::run(cmd),
        Command::Plan(args) => commands::plan::run(args),
        Command::Predict(args) => commands::predict::run(args),
        Command::Simulate(args) => commands::simulate::run(args),
        Command::Calibrate(args) => commands::calibrate::run(args),
        Command::Validate(args) => commands::validate::run(args),
        Command::Identifiability(args) => commands::identifiability::run(args),
        Command::Compensate(args) => commands::compensate::run(args),
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // A closed pipe (`kincal ... | head`) is the reader's choice, not a failure.
        Err(err) if commands::inputs::is_broken_pipe(&err) => ExitCode::SUCCESS,
        Err(err) if err.downcast_ref::<commands::inputs::ExitWith>().is_some() => {
            let exit = err
                .downcast_ref::<commands::inputs::ExitWith>()
                .expect("checked");
            eprintln!("error: {exit}");
            ExitCode::from(exit.code)
        }
        Err(err) => {
            eprintln!("error: {err}");
            for cause in err.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::FAILURE
        }
    }
}
