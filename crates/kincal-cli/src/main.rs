//! `kincal`: the command-line tool. It parses arguments, calls the library and prints; it holds
//! no domain logic.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod commands;
mod plots;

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
    /// Plan ball-bar shells off-line: `kincal plan --out plan.csv`.
    Plan(commands::plan::PlanArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Benchmark(args) => commands::benchmark::run(args),
        Command::Demo(args) => commands::demo::run(args),
        Command::Model(cmd) => commands::model::run(cmd),
        Command::Plan(args) => commands::plan::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err}");
            for cause in err.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::FAILURE
        }
    }
}
