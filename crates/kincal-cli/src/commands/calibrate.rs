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
use kincal::solve::diagnostics::{PointErrorStats, ResidualKind, ResidualStats};
use kincal::solve::identifiability::IdentifiabilityOptions;
use kincal::solve::lm::CalibrationOptions;
use kincal::solve::loss::Loss;
use kincal::solve::rank::DEFAULT_RANK_TOLERANCE;
use kincal::solve::timing::StageClock;
use kincal::solve::uncertainty::UncertaintyOptions;
use kincal::solve::validate::{self, HeldOut};
use kincal::{Problem, io};
use serde::Serialize;

use super::calibrate_report::{ReportForm, ReportText, write_report};
use super::inputs::{
    DataArgs, ExitWith, build_stations, check_names, check_outputs, emit, emit_json, fixed,
    json_document, load_inputs, num, print_warnings, require_suffix, split_names,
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
    #[arg(long, default_value_t = DEFAULT_RANK_TOLERANCE)]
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

/// The default iteration limit of a solve with stations or sockets.
const STATION_MAX_ITERATIONS: usize = 1000;

pub fn run(args: CalibrateArgs) -> Result<()> {
    let mut clock = StageClock::start();
    let loss = parse_loss(&args.loss)?;
    let mut inputs = load_inputs(&args.data)?;
    let held_data = match &args.validate_data {
        Some(path) => {
            let loaded = io::load_dataset(
                path,
                &inputs.model,
                &inputs.fixture.fixture,
                &io::CsvOptions::default(),
            )?;
            print_warnings(&loaded.warnings, loaded.warnings_not_listed);
            inputs.files.push(path.clone());
            Some(loaded.value)
        }
        None => None,
    };
    let read_s = clock.lap();
    let form = args.report.as_deref().map(ReportForm::of);
    let report_file = form.as_ref().map(ReportForm::main_file);
    let mut outputs = vec![args.out.as_path()];
    // A report folder is made when the report is written; its files are checked then.
    if !matches!(form, Some(ReportForm::Folder(_))) {
        outputs.extend(report_file.as_deref());
    }
    check_outputs(&outputs, &inputs.files)?;
    // After the input check, whose refusal says more when an output is an input.
    require_suffix("--out", &args.out, &["toml"], "model TOML")?;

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
    let check_s = clock.lap();
    let mut report = calibrate_with_report(&problem, &options)?;
    // What holding the scales costs: the same workflow with them free.
    let scales_cost = if args.fix_scales {
        let free_scales = calibrate_with_report(
            &problem,
            &WorkflowOptions {
                fix: user_fix,
                ..options.clone()
            },
        )?;
        Some(scales_cost_line(&report, &free_scales))
    } else {
        None
    };
    clock.lap();
    let calibrated = report.calibrated_model(model)?;
    let usable = report.summary.usable;
    let write_model = usable || args.allow_unusable;
    let written = write_model.then_some(&args.out);

    let held_problem = held_data.as_ref().map(|d| Problem { data: d, ..problem });
    let held = held_problem.as_ref().map(|p| {
        validate::held_out(
            p,
            &problem.initial_params(),
            &report.summary.params,
            report.uncertainty.as_ref(),
        )
    });
    let mut sections = text_sections(&report);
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
        let mut s = sections.terminal();
        if let Some(line) = &scales_cost {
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

/// Readings per station, and per socket with the socket figures before and after.
pub fn station_table(report: &CalibrationReport) -> String {
    let mut s = String::new();
    for (name, n) in &report.station_readings {
        let _ = writeln!(s, "station {name}: {n} readings");
    }
    if !report.sockets_after.is_empty() {
        let _ = write!(
            s,
            "{}",
            socket_table(&report.sockets_before, &report.sockets_after)
        );
    }
    s
}

/// Consistency and distance error per station (mm), before and after.
pub fn socket_table(
    before: &[kincal::solve::sockets::StationSocketFigures],
    after: &[kincal::solve::sockets::StationSocketFigures],
) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<20} {:<18} {:>14} {:>14} {:>14} {:>14}",
        "station",
        "readings/socket",
        "consist. before",
        "consist. after",
        "dist.err before",
        "dist.err after"
    );
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| num(v, 4));
    for a in after {
        let b = before.iter().find(|b| b.station == a.station);
        let counts = a
            .sockets
            .iter()
            .map(|c| format!("{}:{}", c.socket, c.readings))
            .collect::<Vec<_>>()
            .join(" ");
        let _ = writeln!(
            s,
            "{:<20} {:<18} {:>14} {:>14} {:>14} {:>14}",
            a.station,
            counts,
            opt(b.map(|b| b.consistency_mm)),
            num(a.consistency_mm, 4),
            opt(b.and_then(|b| b.distance_error_mm)),
            opt(a.distance_error_mm)
        );
    }
    let _ = writeln!(
        s,
        "(mm; consistency: RMS 3-D distance of the ball from its socket's mean; distance error: | |m0 - m1| - known |)"
    );
    s
}

fn text_sections(report: &CalibrationReport) -> Sections {
    let summary = &report.summary;
    let before = &report.residuals_before;
    let rows = &report.parameters;
    let unc = report.uncertainty.as_ref();
    let unc_error = report.uncertainty_error.as_deref();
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
    if let Some(g) = report
        .identifiability
        .as_ref()
        .and_then(|i| i.gauge.as_ref())
    {
        let _ = writeln!(
            s,
            "never seen: {} ({} directions): {}; held by convention: {}",
            g.what, g.dimension, g.reason, g.convention
        );
    }
    if let Some(p) = &summary.sensor_placement {
        let _ = writeln!(s, "start: the sensor frame {}", p.describe());
    }
    sec.push(("Problem".to_string(), s));
    if !report.station_readings.is_empty() {
        sec.push(("Stations".to_string(), station_table(report)));
    }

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

    let mut s = residual_table(before, &summary.residuals);
    if !report.point_errors_after.is_empty() {
        let _ = writeln!(s, "per measured point, 3-D distance |measured - computed|:");
        s.push_str(&point_error_lines("before", &report.point_errors_before));
        s.push_str(&point_error_lines("after", &report.point_errors_after));
    }
    sec.push(("Residuals (measured - computed)".to_string(), s));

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
            "{:<14} {:>5} {:>16} {:>16} {:>13} {:>12} {:>6}",
            r.name,
            r.unit,
            fixed(r.before, 6),
            fixed(r.after, 6),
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

    sec.push((
        "Predicted end-point accuracy".to_string(),
        predicted_text(report),
    ));
    sec.push((
        "Residuals per pairing (chuck / sphere / bar)".to_string(),
        groups_text(report),
    ));
    sec.push(("Outliers".to_string(), outliers_text(report)));
    Sections(sec)
}

/// The verdict and why, in one line.
fn verdict_line(report: &CalibrationReport) -> String {
    let s = &report.summary;
    format!(
        "{}: {}",
        if s.usable { "USABLE" } else { "NOT USABLE" },
        s.usable_reason
    )
}

/// The stated sigma of each kind of residual the data hold, as `ball-bar 0.03 mm`.
fn stated_sigma_words(report: &CalibrationReport) -> String {
    let sg = &report.stated_sigmas;
    let kinds: Vec<String> = report
        .summary
        .residuals
        .iter()
        .map(|r| match r.kind {
            ResidualKind::BallBar => format!("ball-bar {} mm", sg.ballbar_mm),
            ResidualKind::Position => format!("position {} mm", sg.position_mm),
            ResidualKind::PosePosition => format!("pose position {} mm", sg.pose_position_mm),
            ResidualKind::PoseOrientation => {
                format!("pose orientation {} deg", sg.pose_orientation_deg)
            }
            ResidualKind::Socket => format!("socket {} mm", sg.socket_mm),
            ResidualKind::Distance => "distance (per reading)".to_string(),
            ResidualKind::Prior => "prior (per unknown)".to_string(),
        })
        .collect();
    kinds.join(", ")
}

fn outliers_text(report: &CalibrationReport) -> String {
    let mut s = String::new();
    let t = report.outlier_threshold_sigma;
    let fitted = report.uncertainty.as_ref().map(|u| u.residual_sigma);
    let _ = writeln!(
        s,
        "{} readings beyond {t} x the stated sigma ({}); {}",
        report.outliers.len(),
        stated_sigma_words(report),
        match fitted {
            Some(f) => format!(
                "{} beyond {t} x the fitted sigma ({} x the stated: the fit's own scatter)",
                report.outliers_beyond_fitted_sigma,
                fixed(f, 3)
            ),
            None => "no fitted sigma (no uncertainty figures)".to_string(),
        }
    );
    if !report.outliers.is_empty() {
        let _ = writeln!(
            s,
            "largest first (size in stated sigmas and in mm):\n{:>8} {:>8} {:>12} {:>12}",
            "row", "pose", "size (sigma)", "size (mm)"
        );
        for o in report.outliers.iter().take(MAX_LISTED) {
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
    s
}

fn predicted_text(report: &CalibrationReport) -> String {
    let mut s = String::new();
    match &report.predicted_accuracy {
        Some(p) => {
            let _ = writeln!(
                s,
                "predicted 1-sigma position error of the measured point (sphere) at the \
                 configurations of {} of the {} readings:",
                p.accuracy.configurations, p.n_readings
            );
            let a = &p.accuracy;
            let _ = writeln!(
                s,
                "  RMS {} mm, median {} mm, p95 {} mm, max {} mm",
                fixed(a.rms_mm, 4),
                fixed(a.p50_mm, 4),
                fixed(a.p95_mm, 4),
                fixed(a.max_mm, 4)
            );
            let _ = writeln!(
                s,
                "the parameter covariance propagated to the end-point: it holds the noise model's \
                 independent per-reading noise (scaled to the fit), not systematic errors the \
                 model lacks (backlash, compliance, thermal drift), which add to it"
            );
        }
        None => {
            let _ = writeln!(s, "none: there are no uncertainty figures");
        }
    }
    s
}

fn groups_text(report: &CalibrationReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<34} {:>8} {:>12} {:>12} {:>12}",
        "pairing", "readings", "mean (mm)", "RMS (mm)", "max|r| (mm)"
    );
    for g in &report.groups {
        let _ = writeln!(
            s,
            "{:<34} {:>8} {:>12} {:>12} {:>12}",
            g.label,
            g.readings,
            g.mean.map_or("-".into(), |m| fixed(m, 4)),
            fixed(g.rms, 4),
            fixed(g.max_abs, 4)
        );
    }
    let _ = writeln!(
        s,
        "(positions: RMS and max of the 3-D distance per reading; a pairing whose mean is off \
         the others points at its bar's length or its chuck)"
    );
    s
}

/// Per-point 3-D position errors, a line per kind.
pub fn point_error_lines(label: &str, stats: &[PointErrorStats]) -> String {
    let mut s = String::new();
    for p in stats {
        let _ = writeln!(
            s,
            "{label:<10} {:<14} {:>7} points: RMS {} mm, mean {}, p50 {}, p90 {}, p95 {}, p99 {}, max {} mm",
            format!("{:?}", p.kind),
            p.points,
            fixed(p.rms_mm, 4),
            fixed(p.mean_mm, 4),
            fixed(p.p50_mm, 4),
            fixed(p.p90_mm, 4),
            fixed(p.p95_mm, 4),
            fixed(p.p99_mm, 4),
            fixed(p.max_mm, 4)
        );
    }
    s
}

fn validation_text(h: &HeldOut, path: Option<&std::path::Path>) -> String {
    let c = &h.comparison;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} held-out readings{} (not fitted), design values -> calibrated:",
        c.n_readings,
        path.map_or(String::new(), |p| format!(" from {}", p.display()))
    );
    s.push_str(&residual_table(&c.before, &c.after));
    if !c.point_after.is_empty() {
        let _ = writeln!(s, "per measured point, 3-D distance:");
        s.push_str(&point_error_lines("before", &c.point_before));
        s.push_str(&point_error_lines("after", &c.point_after));
    }
    if let Some(p) = h.predicted_accuracy.as_ref().map(|p| &p.accuracy) {
        let _ = writeln!(
            s,
            "predicted 1-sigma end-point error there: RMS {} mm, p95 {} mm, max {} mm",
            fixed(p.rms_mm, 4),
            fixed(p.p95_mm, 4),
            fixed(p.max_mm, 4)
        );
    }
    s
}

/// What holding the encoder scales at 1 costs: the fit RMS of each kind beside the free fit's.
fn scales_cost_line(fixed: &CalibrationReport, free: &CalibrationReport) -> String {
    let parts: Vec<String> = fixed
        .summary
        .residuals
        .iter()
        .map(|a| {
            let b = free.summary.residuals.iter().find(|b| b.kind == a.kind);
            format!(
                "{:?} RMS {} {} (free scales: {})",
                a.kind,
                num(a.rms, 5),
                a.unit,
                b.map_or("-".into(), |b| num(b.rms, 5))
            )
        })
        .collect();
    format!(
        "encoder scales held at 1 (--fix-scales): {}",
        parts.join("; ")
    )
}
