//! `kincal import`: readings recorded by other tools, as kincal's measurement CSV.
//! `urscript-log`: what a kincal URScript logged on the controller; `mukca`: recordings of the
//! MUKCa socket tool, with a set-up file.

use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Subcommand};
use kincal::io;
use kincal::io::mukca::{MukcaOptions, import_mukca};
use kincal::io::urscript::{read_lengths_csv, read_urscript_log};
use kincal::model::{Joint, JointKind, JointParam, Model, ParamKind, param_count, param_index};

use super::inputs::{FixtureArgs, ModelArgs, check_outputs, emit, load_fixture, load_model};
use super::predict::load_plan;

#[derive(Subcommand)]
pub enum ImportCommand {
    /// A controller log of a `kincal plan --format urscript` program: `kincal import urscript-log
    /// --log log_history.txt --plan plan.csv --out data.csv`.
    UrscriptLog(UrLogArgs),
    /// MUKCa socket-tool folders (hole_0.csv, hole_1.csv: joint angles in rad): every folder a
    /// station with unknown sockets 0 and 1, their distance a reading.
    Mukca(MukcaArgs),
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

#[derive(Args)]
pub struct MukcaArgs {
    /// One folder per placement of the tool.
    #[arg(required = true)]
    folders: Vec<PathBuf>,
    /// The measurement CSV to write (joint readings in deg).
    #[arg(long)]
    out: PathBuf,
    /// The set-up to write: the ball (sphere 1 at the tip link's origin), the stations (frame
    /// known: the robot's base) and their unknown sockets, the sigmas.
    #[arg(long)]
    fixture_out: Option<PathBuf>,
    /// Centre-to-centre distance of sockets 0 and 1 (mm).
    #[arg(long, default_value_t = MukcaOptions::default().socket_distance_mm)]
    socket_distance_mm: f64,
    /// Its sigma (mm).
    #[arg(long, default_value_t = MukcaOptions::default().socket_distance_sigma_mm)]
    socket_distance_sigma_mm: f64,
    /// Sigma of a seated ball's centre per axis (mm).
    #[arg(long, default_value_t = MukcaOptions::default().socket_sigma_mm)]
    socket_sigma_mm: f64,
    /// Joints of the robot (the Panda's 7).
    #[arg(long, default_value_t = 7)]
    joints: usize,
}

pub fn run(cmd: ImportCommand) -> Result<()> {
    match cmd {
        ImportCommand::UrscriptLog(args) => urscript_log(args),
        ImportCommand::Mukca(args) => mukca(args),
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

fn mukca(args: MukcaArgs) -> Result<()> {
    let mut outputs = vec![args.out.as_path()];
    outputs.extend(args.fixture_out.as_deref());
    let inputs: Vec<PathBuf> = args.folders.clone();
    check_outputs(&outputs, &inputs)?;
    let options = MukcaOptions {
        socket_distance_mm: args.socket_distance_mm,
        socket_distance_sigma_mm: args.socket_distance_sigma_mm,
        socket_sigma_mm: args.socket_sigma_mm,
    };
    let imp = import_mukca(&args.folders, args.joints, &options)?;
    // The writer needs joint kinds only: a chain of revolute joints stands in for the robot.
    let model = revolute_chain(args.joints)?;
    io::save_dataset(&args.out, &imp.data, &model, &imp.fixture.fixture)?;
    if let Some(path) = &args.fixture_out {
        io::save_fixture(path, &imp.fixture)?;
    }
    let n = args.folders.len();
    eprintln!(
        "{} readings from {n} placement{} into {}",
        imp.data.len(),
        if n == 1 { "" } else { "s" },
        args.out.display()
    );
    Ok(())
}

/// `n` revolute joints (limits ±360 deg), zero geometry, unit scales.
fn revolute_chain(n: usize) -> Result<Model> {
    let joints = (0..n)
        .map(|j| Joint {
            name: format!("joint{}", j + 1),
            kind: JointKind::Revolute,
            lower: -360.0,
            upper: 360.0,
        })
        .collect();
    let mut params = vec![0.0; param_count(n)];
    for joint in 0..n {
        params[param_index(ParamKind::Joint {
            joint,
            which: JointParam::Scale,
        })] = 1.0;
    }
    Ok(Model::try_new("mukca", joints, params)?)
}
