//! `kincal import urscript-log`: the readings a kincal URScript logged on the controller, as the
//! measurement CSV.

use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};
use kincal::io;
use kincal::io::urscript::{read_lengths_csv, read_urscript_log};

use super::inputs::{FixtureArgs, ModelArgs, check_outputs, emit, load_fixture, load_model};
use super::predict::load_plan;

#[derive(Subcommand)]
pub enum ImportCommand {
    /// A controller log of a `kincal plan --format urscript` program: `kincal import urscript-log
    /// --log log_history.txt --plan plan.csv --out data.csv`.
    UrscriptLog(UrLogArgs),
}

#[derive(Args)]
pub struct UrLogArgs {
    /// The controller log (any text file holding the script's kincal_reading lines).
    #[arg(long)]
    log: PathBuf,
    /// The plan CSV the script was written from.
    #[arg(long)]
    plan: PathBuf,
    /// Bar lengths for readings the script logged without one (--wait din:N): a CSV with columns
    /// index (the plan index) and length_mm.
    #[arg(long)]
    lengths: Option<PathBuf>,
    /// Where to write the measurement CSV.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    fixture: FixtureArgs,
}

pub fn run(cmd: ImportCommand) -> Result<()> {
    match cmd {
        ImportCommand::UrscriptLog(args) => urscript_log(args),
    }
}

fn urscript_log(args: UrLogArgs) -> Result<()> {
    let loaded = load_fixture(&args.fixture)?;
    let (model, model_files) = load_model(&args.model, &loaded)?;
    let mut inputs = model_files;
    inputs.extend([args.log.clone(), args.plan.clone()]);
    inputs.extend(args.lengths.clone());
    inputs.extend(loaded.path.clone());
    check_outputs(&[args.out.as_path()], &inputs)?;
    let plan = load_plan(&args.plan, &model, &loaded.fixture)?;
    let lengths = match &args.lengths {
        Some(p) => read_lengths_csv(p)?,
        None => HashMap::new(),
    };
    let text = io::read_text(&args.log)?;
    let data = read_urscript_log(&text, &args.log, &plan, &model, &loaded.fixture, &lengths)?;
    io::save_dataset(&args.out, &data, &model, &loaded.fixture)?;
    emit(&format!(
        "{} readings of {} data points in the plan; wrote {}\n",
        data.len(),
        plan.n_data(),
        args.out.display()
    ))
}
