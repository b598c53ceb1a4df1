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
    CalibrationReport, HeldChoice, WorkflowOptions, calibrate_with_report,
};
use kincal::solve::diagnostics::ResidualStats;
use kincal::solve::identifiability::IdentifiabilityOptions;
use kincal::solve::lm::CalibrationOptions;
use kincal::solve::loss::Loss;
use kincal::solve::rank::DEFAULT_RANK_TOLERANCE;
use kincal::solve::timing::StageClock;
use kincal::solve::uncertainty::UncertaintyOptions;
use kincal::{Problem, io};
use serde::Serialize;

use super::inputs::{
    DataArgs, ExitWith, check_names, check_outputs, emit, emit_json, load_inputs, num, split_names,
};

/// Readings whose weighted residual exceeds this many sigma are listed as outliers.
const OUTLIER_THRESHOLD_SIGMA: f64 = 4.0;
/// At most this many correlations and outliers are printed (`--json` has them all).
const MAX_LISTED: usize = 10;
/// Exit code of a finished solve whose result is not usable.
pub const EXIT_UNUSABLE: u8 = 2;

#[derive(Args)]
pub struct CalibrateArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Where to write the calibrated model TOML (atomically; never over an input).
    #[arg(long)]
    out: PathBuf,
    /// Also write the report as Markdown here.
    #[arg(long)]
    report: Option<PathBuf>,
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
    /// Most LM iterations (accepted or rejected).
    #[arg(long, default_value_t = CalibrationOptions::default().max_iterations)]
    max_iterations: usize,
    /// Relative tolerance on the singular values of the column-scaled Jacobian for every rank
    /// this command counts (the held-fixed choice, the rank at the solution, the undetermined
    /// directions of the covariance).
    #[arg(long, default_value_t = DEFAULT_RANK_TOLERANCE)]
    rank_tolerance: f64,
    /// Write the model and exit 0 even when the result is not usable.
    #[arg(long)]
    allow_unusable: bool,
    /// Accept an experiment that determines fewer parameters than a full set-up of its kind
    /// would (e.g. two chucks only): the undetermined ones are held, the result can be usable.
    #[arg(long)]
    allow_partial: bool,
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
    model_written: Option<&'a PathBuf>,
}

/// The report, as titled sections of plain text.
struct Sections(Vec<(String, String)>);

impl Sections {
    fn terminal(&self) -> String {
        let mut s = String::new();
        for (title, body) in &self.0 {
            let _ = write!(s, "{title}\n{body}\n");
        }
        s
    }
    fn markdown(&self, heading: &str) -> String {
        let mut s = format!("# {heading}\n\n");
        for (title, body) in &self.0 {
            let _ = write!(s, "## {title}\n\n```text\n{body}```\n\n");
        }
        s
    }
}

fn residual_table(before: &[ResidualStats], after: &[ResidualStats]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<16} {:>5} {:>6} {:>14} {:>14} {:>14} {:>14}",
        "kind", "unit", "count", "RMS before", "RMS after", "max|r| after", "p99|r| after"
    );
    for a in after {
        let b = before.iter().find(|b| b.kind == a.kind);
        let _ = writeln!(
            s,
            "{:<16} {:>5} {:>6} {:>14} {:>14} {:>14} {:>14}",
            format!("{:?}", a.kind),
            a.unit,
            a.count,
            b.map_or("-".into(), |b| num(b.rms, 5)),
            num(a.rms, 5),
            num(a.max_abs, 5),
            num(a.p99_abs, 5)
        );
    }
    s
}

pub fn run(args: CalibrateArgs) -> Result<()> {
    let mut clock = StageClock::start();
    let loss = parse_loss(&args.loss)?;
    let inputs = load_inputs(&args.data)?;
    let read_s = clock.lap();
    let mut outputs = vec![args.out.as_path()];
    outputs.extend(args.report.as_deref());
    check_outputs(&outputs, &inputs.files)?;

    let model = &inputs.model;
    let problem = Problem {
        identify_bar_offsets: args.identify_bar_offsets,
        ..Problem::new(
            model,
            &inputs.fixture.fixture,
            &inputs.data,
            inputs.fixture.sigmas,
        )
    };
    let names = problem.unknowns().names();
    let fix = split_names(&args.fix);
    let free = split_names(&args.free);
    check_names("--fix", &fix, &names)?;
    check_names("--free", &free, &names)?;
    if let Some(n) = fix.iter().find(|n| free.contains(n)) {
        bail!("{n} is given to both --fix and --free");
    }
    let options = WorkflowOptions {
        solver: CalibrationOptions {
            max_iterations: args.max_iterations,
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
    };
    let check_s = clock.lap();
    let mut report = calibrate_with_report(&problem, &options)?;
    clock.lap();
    let calibrated = report.calibrated_model(model)?;
    let sections = text_sections(&report);
    let md = args.report.as_ref().map(|_| {
        sections.markdown(&format!(
            "Calibration of {} on {}",
            model.name(),
            args.data.data.display()
        ))
    });
    let render_s = clock.lap();
    if let (Some(path), Some(md)) = (&args.report, &md) {
        io::write_atomic(path, md.as_bytes())?;
    }
    let summary = &report.summary;
    let write_model = summary.usable || args.allow_unusable;
    // The model last: a failure above (say, an unwritable report) leaves no model behind.
    if write_model {
        io::save_model(&args.out, &calibrated)?;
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
    let written = write_model.then_some(&args.out);

    if args.json {
        emit_json(
            "calibration",
            &CalibrateJson {
                report: &report,
                model_written: written,
            },
        )?;
    } else {
        let mut s = sections.terminal();
        match written {
            Some(p) => writeln!(s, "wrote {}", p.display())?,
            None => writeln!(
                s,
                "no model written: the result is not usable (--allow-unusable writes it anyway)"
            )?,
        }
        if let Some(r) = &args.report {
            writeln!(s, "wrote {}", r.display())?;
        }
        emit(&s)?;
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

fn text_sections(report: &CalibrationReport) -> Sections {
    let summary = &report.summary;
    let before = &report.residuals_before;
    let rows = &report.parameters;
    let unc = report.uncertainty.as_ref();
    let unc_error = report.uncertainty_error.as_deref();
    let outliers = &report.outliers;
    let held_fixed = &report.held_fixed;
    let held_fixed_by = match report.held_fixed_by {
        HeldChoice::Identifiability => "identifiability",
        HeldChoice::AllFree => "all-free",
    };
    let rank_line = report.identifiability.as_ref().map(|ident| {
        format!(
            "identifiability: rank {} of {} unknowns (at most {} for end-point data); holding {} fixed",
            ident.rank,
            ident.n_params,
            ident.max_identifiable,
            ident.fixed.len()
        )
    });
    let mut sec = Vec::new();

    let mut s = String::new();
    let _ = writeln!(
        s,
        "model {}: {} readings ({} residuals), {} unknowns, {} free",
        report.model_name,
        report.n_readings,
        summary.n_residuals,
        summary.params.len(),
        summary.n_free
    );
    if let Some(line) = rank_line {
        let _ = writeln!(s, "{line}");
    }
    let _ = writeln!(
        s,
        "held fixed ({}, chosen by {held_fixed_by}): {}",
        held_fixed.len(),
        if held_fixed.is_empty() {
            "none".to_string()
        } else {
            held_fixed.join(", ")
        }
    );
    let _ = writeln!(s, "loss: {:?}", summary.loss);
    sec.push(("Problem".to_string(), s));

    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>5} {:>14} {:>10} {:>12} {:>10} {:>9}",
        "iter", "cost (1/2 chi2)", "lambda", "|step| (scaled)", "gradient", "accepted"
    );
    for r in &summary.trace {
        let _ = writeln!(
            s,
            "{:>5} {:>14.6e} {:>10.2e} {:>12.3e} {:>10.3e} {:>9}",
            r.iteration,
            r.cost,
            r.lambda,
            r.step_norm_scaled,
            r.gradient_max_norm,
            if r.accepted { "yes" } else { "no" }
        );
    }
    let _ = writeln!(
        s,
        "termination: {:?} after {} accepted steps ({} trials)",
        summary.termination, summary.iterations, summary.total_iterations
    );
    let _ = writeln!(
        s,
        "cost {:.6e} -> {:.6e}; rank {} of {} free; reduced chi-square {:.4} ({} degrees of freedom)",
        summary.initial_cost,
        summary.final_cost,
        summary.rank,
        summary.n_free,
        summary.reduced_chi_square,
        summary.degrees_of_freedom
    );
    let _ = writeln!(
        s,
        "verdict: {} ({})",
        if summary.usable {
            "USABLE"
        } else {
            "NOT USABLE"
        },
        summary.usable_reason
    );
    sec.push(("Levenberg-Marquardt".to_string(), s));

    sec.push((
        "Residuals (measured - computed)".to_string(),
        residual_table(before, &summary.residuals),
    ));

    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<14} {:>5} {:>16} {:>16} {:>13} {:>12} {:>6}",
        "parameter",
        "unit",
        "before (unit)",
        "after (unit)",
        "change (unit)",
        "std (unit)",
        "fixed"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<14} {:>5} {:>16.6} {:>16.6} {:>13} {:>12} {:>6}",
            r.name,
            r.unit,
            r.before,
            r.after,
            if r.fixed {
                "-".into()
            } else {
                num(r.change, 6)
            },
            match (r.fixed, r.std_dev) {
                (true, _) => "-".into(),
                (false, Some(sd)) => num(sd, 6),
                (false, None) => "undetermined".into(),
            },
            if r.fixed { "fixed" } else { "" }
        );
    }
    if report.bar_offsets_identified {
        let _ = writeln!(
            s,
            "bar offsets are not part of the model file: add them to the bars' reference_length_mm"
        );
    }
    sec.push(("Parameters".to_string(), s));

    let mut s = String::new();
    match unc {
        Some(u) => {
            let _ = writeln!(
                s,
                "residual sigma {:.4} (observed residual size in units of the stated sigmas; std devs are scaled by it)",
                u.residual_sigma
            );
            let threshold = report.correlation_threshold;
            if u.correlations.is_empty() {
                let _ = writeln!(s, "no correlation above {threshold} in magnitude");
            } else {
                let _ = writeln!(
                    s,
                    "{} correlations above {threshold} in magnitude, strongest first:",
                    u.correlations.len()
                );
                for c in u.correlations.iter().take(MAX_LISTED) {
                    let _ = writeln!(s, "  {:<14} {:<14} {:+.4}", c.a, c.b, c.rho);
                }
            }
            if !u.undetermined.is_empty() {
                let _ = writeln!(
                    s,
                    "{} direction(s) of the free parameters are not determined by the data:",
                    u.undetermined.len()
                );
                for d in u.undetermined.iter().take(MAX_LISTED) {
                    // The largest few components say what moves; --json has them all.
                    let parts: Vec<String> = d
                        .components
                        .iter()
                        .take(6)
                        .map(|(n, w)| format!("{w:+.3} {n}"))
                        .collect();
                    let more = if d.components.len() > 6 { " ..." } else { "" };
                    let _ = writeln!(s, "  {}{more}", parts.join(" "));
                }
            }
        }
        None => {
            let _ = writeln!(
                s,
                "no uncertainty figures: {}",
                unc_error.unwrap_or("unknown")
            );
        }
    }
    sec.push(("Uncertainty".to_string(), s));

    let mut s = String::new();
    if outliers.is_empty() {
        let _ = writeln!(
            s,
            "no reading beyond {} sigma",
            report.outlier_threshold_sigma
        );
    } else {
        let _ = writeln!(
            s,
            "{} readings beyond {} sigma, largest first:",
            outliers.len(),
            report.outlier_threshold_sigma
        );
        let _ = writeln!(
            s,
            "{:>8} {:>8} {:>12} {:>12}",
            "row", "pose", "size (sigma)", "size (mm)"
        );
        for o in outliers.iter().take(MAX_LISTED) {
            // Data rows are numbered from 1, like the CSV's readings.
            let _ = writeln!(
                s,
                "{:>8} {:>8} {:>12.2} {:>12.4}",
                o.reading + 1,
                o.pose_id,
                o.size_sigma,
                o.size_mm
            );
        }
    }
    sec.push(("Outliers".to_string(), s));
    Sections(sec)
}
