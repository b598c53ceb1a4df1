//! `kincal compensate`: a robot program (joint or pose targets) corrected for the calibration.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use kincal::cell::compensate::{
    CompensateOptions, CompensatedRow, CompensationSummary, RowStatus, compensate_joint_targets,
    compensate_pose_targets, summarize,
};
use kincal::io::targets_csv::{Targets, read_targets, status_name, write_compensated};
use serde::Serialize;

use super::inputs::{
    ExitWith, FixtureArgs, ModelArgs, check_outputs, emit, emit_json, load_fixture,
    load_model_among, load_model_spec, require_suffix, root_in_world,
};

/// Failed rows printed one by one before the rest are only counted.
const MAX_FAILURES_SHOWN: usize = 10;

#[derive(Args)]
pub struct CompensateArgs {
    /// The calibrated model (`--model cal.toml`), and the chain flags for any URDF given.
    #[command(flatten)]
    model: ModelArgs,
    /// The model the program was written for (its controller's kinematics): built-in name,
    /// TOML or URDF.
    #[arg(long)]
    nominal: String,
    #[command(flatten)]
    fixture: FixtureArgs,
    /// The targets CSV: joint columns q1_deg.. (joint targets) or x_mm,y_mm,z_mm,alpha_deg,
    /// beta_deg,gamma_deg (pose targets, joint columns optional as hints); see docs/formats.md.
    #[arg(long)]
    targets: PathBuf,
    /// The compensated CSV to write (every input row and column, plus status and residuals).
    #[arg(long)]
    out: PathBuf,
    /// Seed of the IK restarts for pose targets without a joint hint.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print the summary and failed rows as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Failure {
    row: usize,
    line: usize,
    status: RowStatus,
    message: String,
}

#[derive(Serialize)]
struct CompensateReport {
    targets: PathBuf,
    out: PathBuf,
    /// "joints" or "poses".
    kind: &'static str,
    summary: CompensationSummary,
    failures: Vec<Failure>,
}

pub fn run(args: CompensateArgs) -> Result<()> {
    require_suffix("--out", &args.out, &["csv"], "CSV")?;
    let fixture = load_fixture(&args.fixture)?;
    let (calibrated, mut inputs) = load_model_among(&args.model, &fixture, &[&args.nominal])?;
    let nominal = load_model_spec(&args.nominal, &args.model.chain, root_in_world(&fixture))?;
    inputs.extend(nominal.files);
    inputs.extend(fixture.path.clone());
    inputs.push(args.targets.clone());
    check_outputs(&[args.out.as_path()], &inputs)?;
    let file = read_targets(&args.targets, &nominal.model)?;
    let opts = CompensateOptions {
        seed: args.seed,
        ..CompensateOptions::default()
    };
    let (kind, rows): (&str, Vec<CompensatedRow>) = match &file.targets {
        Targets::Joints(q) => (
            "joints",
            compensate_joint_targets(&calibrated, &nominal.model, q, &opts)?,
        ),
        Targets::Poses(p) => (
            "poses",
            compensate_pose_targets(&calibrated, &nominal.model, p, &opts)?,
        ),
    };
    write_compensated(&args.out, &file, &rows)?;
    let failures: Vec<Failure> = rows
        .iter()
        .filter(|r| r.status != RowStatus::Ok)
        .map(|r| Failure {
            row: r.row,
            line: file.lines[r.row - 1],
            status: r.status,
            message: r.message.clone(),
        })
        .collect();
    let report = CompensateReport {
        targets: args.targets.clone(),
        out: args.out.clone(),
        kind,
        summary: summarize(&rows),
        failures,
    };
    if args.json {
        emit_json("compensation", &report)?;
    } else {
        emit(&report_text(&report)?)?;
    }
    if report.summary.failed > 0 {
        return Err(ExitWith {
            code: 2,
            message: format!(
                "{} of {} targets could not be compensated (status column of {}; their targets \
                 are left blank)",
                report.summary.failed,
                report.summary.rows,
                args.out.display()
            ),
        }
        .into());
    }
    Ok(())
}

fn report_text(r: &CompensateReport) -> Result<String> {
    let mut s = String::new();
    let s_ = &r.summary;
    writeln!(
        s,
        "wrote {}: {} {} targets, {} compensated, {} failed; worst residual {:.3e} mm, {:.3e} deg",
        r.out.display(),
        s_.rows,
        if r.kind == "joints" { "joint" } else { "pose" },
        s_.ok,
        s_.failed,
        s_.max_position_residual_mm,
        s_.max_orientation_residual_deg
    )?;
    for f in r.failures.iter().take(MAX_FAILURES_SHOWN) {
        writeln!(
            s,
            "  {}:{}: row {}: {}: {}",
            r.targets.display(),
            f.line,
            f.row,
            status_name(f.status),
            f.message
        )?;
    }
    if r.failures.len() > MAX_FAILURES_SHOWN {
        writeln!(
            s,
            "  ... and {} more failed rows",
            r.failures.len() - MAX_FAILURES_SHOWN
        )?;
    }
    Ok(s)
}
