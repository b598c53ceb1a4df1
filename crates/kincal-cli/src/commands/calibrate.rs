//! `kincal calibrate`: identify the parameters from measured data (Levenberg-Marquardt), report
//! what happened and how well the parameters are known, and write the calibrated model.
//!
//! Held fixed by default: the set `identifiability::analyze` chooses (like the paper's Table
//! II), plus the model's declared fixed parameters and `--fix`; `--free` keeps parameters free
//! in that choice, `--all-free` skips it.
//!
//! A result that is not usable (not converged, or residuals far above the stated sigmas) exits
//! with code 2 and writes no model; `--allow-unusable` writes it anyway and exits 0. The
//! `--report` file is written in both cases, for it is what explains the failure.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use kincal::solve::calibration::{
    CalibrationReport, HeldChoice, WorkflowOptions, calibrate_with_report, solve_workflow,
};
use kincal::solve::identifiability::IdentifiabilityOptions;
use kincal::solve::lm::CalibrationOptions;
use kincal::solve::loss::Loss;
use kincal::solve::timing::StageClock;
use kincal::solve::uncertainty::UncertaintyOptions;
use kincal::solve::validate::{self, HeldOut};
use kincal::{Dataset, Problem, io};
use serde::Serialize;

use super::calibrate_report::{ReportForm, ReportText, write_report};
use super::calibrate_text::{
    Sections, scales_cost_line, text_sections, validation_text, verdict_line,
};
use super::inputs::{
    DataArgs, ExitWith, Inputs, build_stations, check_names, check_outputs, csv_options, emit,
    emit_json, json_document, load_inputs_showing, print_warnings, require_suffix, split_names,
};
use super::progress::{progress_text, spinner_for_data};

/// Readings whose weighted residual exceeds this many sigma are listed as outliers.
const OUTLIER_THRESHOLD_SIGMA: f64 = 4.0;
/// Exit code of a finished solve whose result is not usable.
pub const EXIT_UNUSABLE: u8 = 2;

#[derive(Args)]
pub struct CalibrateArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Where to write the calibrated model TOML (atomically; never over an input).
    #[arg(long)]
    out: PathBuf,
    /// Also write the report with figures: `x.html` (one self-contained file, figures inline),
    /// `x.md` (Markdown, PNG and SVG figures beside it as `x_<figure>.png`), or a folder (both,
    /// and the JSON).
    #[arg(long)]
    report: Option<PathBuf>,
    /// Held-out readings (a measurement CSV of the same cell, not fitted): the report and the
    /// tables add their residuals and predicted accuracy with the calibrated model.
    #[arg(long)]
    validate_data: Option<PathBuf>,
    /// Print the summary and uncertainty as JSON instead of tables.
    #[arg(long)]
    json: bool,
    /// Also print the wall time of each stage (read, check, identifiability, solve,
    /// uncertainty, report, write) to stderr; `--json` always has them (`stage_times_s`).
    #[arg(long)]
    verbose: bool,
    /// Parameters to hold fixed, comma-separated (L3.x,J2.offset,...).
    #[arg(long, value_delimiter = ',')]
    fix: Vec<String>,
    /// Parameters to keep free in the held-fixed choice (an error if the data cannot tell them
    /// from one another).
    #[arg(long, value_delimiter = ',', conflicts_with = "all_free")]
    free: Vec<String>,
    /// Free every parameter except --fix and the model's declared fixed ones (no
    /// identifiability choice; the solver's damping handles the undetermined directions).
    #[arg(long)]
    all_free: bool,
    /// Robust loss: squared (default), huber:SCALE or cauchy:SCALE (SCALE in sigma).
    #[arg(long, default_value = "squared")]
    loss: String,
    /// Also estimate one length offset (mm) per ball-bar.
    #[arg(long)]
    identify_bar_offsets: bool,
    /// Most LM iterations (accepted or rejected). Default 50, or 1000 with stations or sockets
    /// (socket data of one placement leave long, flat valleys the solver crawls along).
    #[arg(long)]
    max_iterations: Option<usize>,
    /// Relative tolerance on the singular values of the column-scaled Jacobian for every rank
    /// this command counts (the held-fixed choice, the rank at the solution, the undetermined
    /// directions of the covariance).
    // Written "1e-9", not clap's "0.000000001"; a test checks it is DEFAULT_RANK_TOLERANCE.
    #[arg(long, default_value = "1e-9")]
    rank_tolerance: f64,
    /// Write the model and exit 0 even when the result is not usable.
    #[arg(long)]
    allow_unusable: bool,
    /// Hold every encoder scale at 1 (for a controller or URDF that cannot take scales), and
    /// report what that costs: the fit with free scales beside it.
    #[arg(long)]
    fix_scales: bool,
    /// Accept an experiment that determines fewer parameters than a full set-up of its kind
    /// would (e.g. two chucks only): the undetermined ones are held, the result can be usable.
    #[arg(long)]
    allow_partial: bool,
    /// Flag the result "poorly determined" (not usable) when the predicted end-point position
    /// uncertainty over the joints' ranges is above this many mm.
    #[arg(long, default_value_t = WorkflowOptions::default().max_predicted_error_mm)]
    max_predicted_error_mm: f64,
}

fn parse_loss(text: &str) -> Result<Loss> {
    let t = text.trim().to_ascii_lowercase();
    if t == "squared" || t == "none" {
        return Ok(Loss::Squared);
    }
    let (kind, scale) = t.split_once(':').with_context(|| {
        format!("--loss {text:?}: expected squared, huber:SCALE or cauchy:SCALE")
    })?;
    let scale: f64 = scale
        .parse()
        .with_context(|| format!("--loss {text:?}: SCALE {scale:?} is not a number"))?;
    let loss = match kind {
        "huber" => Loss::Huber { scale },
        "cauchy" => Loss::Cauchy { scale },
        _ => bail!(
            "--loss {text:?}: unknown loss {kind:?}; use squared, huber:SCALE or cauchy:SCALE"
        ),
    };
    loss.validate()
        .with_context(|| format!("--loss {text:?}"))?;
    Ok(loss)
}

/// Everything `--json` prints: the library's report and where the model went.
#[derive(Serialize)]
struct CalibrateJson<'a> {
    #[serde(flatten)]
    report: &'a CalibrationReport,
    /// With `--validate-data`: the held-out readings' figures.
    validation: Option<&'a HeldOut>,
    model_written: Option<&'a PathBuf>,
}

/// The default iteration limit of a solve with stations or sockets.
const STATION_MAX_ITERATIONS: usize = 1000;

/// The workflow's options from the command line: `--fix`/`--free` checked against the
/// problem's unknowns; also the user's own `--fix` list (without `--fix-scales`).
fn workflow_options(
    args: &CalibrateArgs,
    problem: &Problem,
    loss: Loss,
) -> Result<(WorkflowOptions, Vec<String>)> {
    let stations = problem.stations;
    let names = problem.unknowns().names();
    let user_fix = split_names(&args.fix);
    let mut fix = user_fix.clone();
    if args.fix_scales {
        let scales = names
            .iter()
            .filter(|n| n.starts_with('J') && n.ends_with(".scale"));
        fix.extend(scales.filter(|n| !user_fix.contains(n)).cloned());
    }
    let free = split_names(&args.free);
    check_names("--fix", &fix, &names)?;
    check_names("--free", &free, &names)?;
    if let Some(n) = fix.iter().find(|n| free.contains(n)) {
        bail!("{n} is given to both --fix and --free");
    }
    let options = WorkflowOptions {
        solver: CalibrationOptions {
            max_iterations: args.max_iterations.unwrap_or(if stations.is_some() {
                STATION_MAX_ITERATIONS
            } else {
                CalibrationOptions::default().max_iterations
            }),
            loss,
            require_identified: !args.allow_partial,
            rank_tolerance: args.rank_tolerance,
            ..CalibrationOptions::default()
        },
        identifiability: IdentifiabilityOptions {
            rank_tolerance: args.rank_tolerance,
            ..IdentifiabilityOptions::default()
        },
        uncertainty: UncertaintyOptions {
            rank_tolerance: args.rank_tolerance,
            ..UncertaintyOptions::default()
        },
        choice: if args.all_free {
            HeldChoice::AllFree
        } else {
            HeldChoice::Identifiability
        },
        fix,
        free,
        outlier_threshold_sigma: OUTLIER_THRESHOLD_SIGMA,
        max_predicted_error_mm: args.max_predicted_error_mm,
    };
    Ok((options, user_fix))
}

/// What `calibrate` prints without `--json`: the sections, then what it wrote.
fn terminal_text(
    sections: &Sections,
    scales_cost: Option<&str>,
    written: Option<&PathBuf>,
    report_files: &[PathBuf],
) -> Result<String> {
    let mut s = sections.terminal();
    if let Some(line) = scales_cost {
        writeln!(s, "{line}")?;
    }
    match written {
        Some(p) => writeln!(s, "wrote {}", p.display())?,
        None => writeln!(
            s,
            "no model written: the result is not usable (--allow-unusable writes it anyway)"
        )?,
    }
    if let Some(first) = report_files.first() {
        let more = report_files.len() - 1;
        match more {
            0 => writeln!(s, "wrote {}", first.display())?,
            _ => writeln!(s, "wrote {} (and {more} more files)", first.display())?,
        }
    }
    Ok(s)
}

/// The `--validate-data` readings, if given (their file joins the inputs).
fn load_held_out(args: &CalibrateArgs, inputs: &mut Inputs) -> Result<Option<Dataset>> {
    let Some(path) = &args.validate_data else {
        return Ok(None);
    };
    let loaded = io::load_dataset(path, &inputs.model, &inputs.fixture.fixture, &csv_options())?;
    print_warnings(&loaded.warnings, loaded.warnings_not_listed);
    inputs.files.push(path.clone());
    Ok(Some(loaded.value))
}

/// Refuses outputs that are inputs or of the wrong kind; the form of `--report`.
fn check_calibrate_outputs(args: &CalibrateArgs, inputs: &[PathBuf]) -> Result<Option<ReportForm>> {
    let form = args.report.as_deref().map(ReportForm::of);
    let report_file = form.as_ref().map(ReportForm::main_file);
    let mut outputs = vec![args.out.as_path()];
    // A report folder is made when the report is written; its files are checked then.
    if !matches!(form, Some(ReportForm::Folder(_))) {
        outputs.extend(report_file.as_deref());
    }
    check_outputs(&outputs, inputs)?;
    // After the input check, whose refusal says more when an output is an input.
    require_suffix("--out", &args.out, &["toml"], "model TOML")?;

    Ok(form)
}

/// With `--fix-scales`, what holding the scales costs: the same workflow with them free.
fn scales_cost(
    args: &CalibrateArgs,
    problem: &Problem,
    options: &WorkflowOptions,
    user_fix: Vec<String>,
    report: &CalibrationReport,
) -> Result<Option<String>> {
    if !args.fix_scales {
        return Ok(None);
    }
    let free_scales = calibrate_with_report(
        problem,
        &WorkflowOptions {
            fix: user_fix,
            ..options.clone()
        },
    )?;
    Ok(Some(scales_cost_line(report, &free_scales)))
}

pub fn run(args: CalibrateArgs) -> Result<()> {
    let mut clock = StageClock::start();
    let loss = parse_loss(&args.loss)?;
    let bar = spinner_for_data(&args.data.data);
    let mut inputs = load_inputs_showing(&args.data, &[], &bar)?;
    let held_data = load_held_out(&args, &mut inputs)?;
    let read_s = clock.lap();
    let form = check_calibrate_outputs(&args, &inputs.files)?;

    let model = &inputs.model;
    let stations = build_stations(&inputs, model)?;
    let problem = Problem {
        identify_bar_offsets: args.identify_bar_offsets,
        stations: stations.as_ref(),
        ..Problem::new(
            model,
            &inputs.fixture.fixture,
            &inputs.data,
            inputs.fixture.sigmas,
        )
    };
    let (options, user_fix) = workflow_options(&args, &problem, loss)?;
    let check_s = clock.lap();
    let progress = |p| bar.set_message(progress_text(p));
    let solved = solve_workflow(&problem, &options, &progress)?;
    // The model is staged (written and flushed beside its path) while the figures are computed,
    // and put in place at the end if the result is usable. The figures can only take
    // usability away: a solve that is not usable stages nothing (unless --allow-unusable).
    // The staging thread stays off rayon's pool: on one thread, the pool's only worker is this
    // one, which waits for it.
    let may_write = solved.summary().usable || args.allow_unusable;
    let calibrated = solved.calibrated_model(model)?;
    let (report, staged) = std::thread::scope(|s| {
        let staging = may_write.then(|| s.spawn(|| io::stage_model(&args.out, &calibrated)));
        let report = solved.report(&progress);
        let staged = staging.map(|h| {
            h.join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
        });
        (report, staged)
    });
    let mut report = report?;
    bar.finish_and_clear();
    let scales_cost = scales_cost(&args, &problem, &options, user_fix, &report)?;
    clock.lap();
    let usable = report.summary.usable;
    let write_model = usable || args.allow_unusable;
    let written = write_model.then_some(&args.out);
    // Not usable: the staged file is removed unasked, and a failure to stage it is no error.
    let staged = match staged {
        Some(staged) if write_model => Some(staged?),
        // (Not reached: a usable report comes from a usable solve.)
        None if write_model => Some(io::stage_model(&args.out, &calibrated)?),
        _ => None,
    };

    let held_problem = held_data.as_ref().map(|d| Problem { data: d, ..problem });
    let held = held_problem.as_ref().map(|p| {
        validate::held_out(
            p,
            &problem.initial_params(),
            &report.summary.params,
            report.uncertainty.as_ref(),
        )
    });
    // The text is printed, or written into a report; `--json` alone needs none.
    let mut sections = if args.json && form.is_none() {
        Sections(Vec::new())
    } else {
        text_sections(&report)
    };
    if let Some(h) = &held {
        sections.0.push((
            "Validation on held-out data".to_string(),
            validation_text(h, args.validate_data.as_deref()),
        ));
    }
    let render_s = clock.lap();
    let mut report_files = Vec::new();
    if let Some(form) = &form {
        let text = ReportText {
            title: format!(
                "Calibration of {} on {}",
                model.name(),
                args.data.data.display()
            ),
            verdict: verdict_line(&report),
            usable,
            sections: &sections.0,
        };
        let json = json_document(
            "calibration",
            &CalibrateJson {
                report: &report,
                validation: held.as_ref(),
                model_written: written,
            },
        )?;
        let held_pair = held_problem.as_ref().zip(held.as_ref());
        report_files = write_report(form, &problem, &report, &text, held_pair, &json)?;
    }
    // The model last: a failure above (say, an unwritable report) leaves no model behind.
    if let Some(staged) = staged {
        staged.commit()?;
    }
    let times = &mut report.stage_times_s;
    times.read_s = read_s;
    times.check_s = check_s;
    times.report_s += render_s;
    times.write_s = clock.lap();
    times.total_s = clock.total();
    if args.verbose {
        eprintln!("time: {}", times.summary_line());
    }
    let summary = &report.summary;

    if args.json {
        emit_json(
            "calibration",
            &CalibrateJson {
                report: &report,
                validation: held.as_ref(),
                model_written: written,
            },
        )?;
    } else {
        emit(&terminal_text(
            &sections,
            scales_cost.as_deref(),
            written,
            &report_files,
        )?)?;
    }
    if !summary.usable && !args.allow_unusable {
        return Err(ExitWith {
            code: EXIT_UNUSABLE,
            message: format!(
                "the calibration is not usable: {} (exit code {EXIT_UNUSABLE})",
                summary.usable_reason
            ),
        }
        .into());
    }
    Ok(())
}
