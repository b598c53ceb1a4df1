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

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use kincal::solve::identifiability::{self, IdentifiabilityOptions};
use kincal::solve::lm::{CalibrationOptions, CalibrationSummary, FixedParams};
use kincal::solve::loss::{self, Loss, Outlier};
use kincal::solve::uncertainty::{self, Uncertainty, UncertaintyOptions};
use kincal::solve::validate::{ResidualStats, residual_statistics};
use kincal::{Problem, io};
use serde::Serialize;

use super::inputs::{
    DataArgs, ExitWith, canonical_names, check_outputs, emit, emit_json, load_inputs, num,
    split_names,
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

/// One row of the parameter table.
#[derive(Serialize)]
struct ParamRow {
    name: String,
    unit: String,
    before: f64,
    after: f64,
    change: f64,
    std_dev: Option<f64>,
    fixed: bool,
}

/// Everything `--json` prints.
#[derive(Serialize)]
struct CalibrateJson<'a> {
    /// How the held-fixed set was chosen: "identifiability" or "all-free".
    held_fixed_by: &'static str,
    held_fixed: Vec<String>,
    residuals_before: &'a [ResidualStats],
    summary: &'a CalibrationSummary,
    parameters: &'a [ParamRow],
    uncertainty: Option<&'a Uncertainty>,
    uncertainty_error: Option<String>,
    outlier_threshold_sigma: f64,
    outliers: &'a [Outlier],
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
    let loss = parse_loss(&args.loss)?;
    let inputs = load_inputs(&args.data)?;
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
    let np = problem.n_params();
    let names: Vec<String> = (0..np).map(|i| problem.param_name(i)).collect();
    let fix = canonical_names("--fix", &split_names(&args.fix), &problem)?;
    let free = canonical_names("--free", &split_names(&args.free), &problem)?;
    if let Some(n) = fix.iter().find(|n| free.contains(n)) {
        bail!("{n} is given to both --fix and --free");
    }
    // The model file's own fixed list is honoured unless --free overrides it.
    let mut force_fixed = fix.clone();
    for (i, &f) in model.fixed().iter().enumerate() {
        if f && !free.contains(&names[i]) && !force_fixed.contains(&names[i]) {
            force_fixed.push(names[i].clone());
        }
    }

    let initial = problem.initial_params();
    let (held_fixed_by, fixed_indices, rank_line) = if args.all_free {
        let ix: Vec<usize> = force_fixed
            .iter()
            .filter_map(|n| names.iter().position(|m| m == n))
            .collect();
        ("all-free", ix, None)
    } else {
        let opts = IdentifiabilityOptions {
            force_fixed: force_fixed.clone(),
            force_free: free.clone(),
            ..IdentifiabilityOptions::default()
        };
        let ident = identifiability::analyze(&problem, &initial, &opts)
            .context("choosing the parameters to hold fixed (identifiability analysis)")?;
        let line = format!(
            "identifiability: rank {} of {} unknowns (at most {} for end-point data); holding {} fixed",
            ident.rank,
            np,
            ident.max_identifiable,
            ident.fixed.len()
        );
        let ix = ident.fixed.iter().map(|p| p.index).collect();
        ("identifiability", ix, Some(line))
    };

    let options = CalibrationOptions {
        max_iterations: args.max_iterations,
        loss,
        fixed: FixedParams::Indices(fixed_indices.clone()),
        require_identified: !args.allow_partial,
        ..CalibrationOptions::default()
    };
    let summary = kincal::calibrate(&problem, &options)?;
    let before = residual_statistics(&problem, &initial);
    let unc = uncertainty::summary_uncertainty(&problem, &summary, &UncertaintyOptions::default());
    let (unc, unc_error) = match unc {
        Ok(u) => (Some(u), None),
        Err(e) => (None, Some(e.to_string())),
    };
    let outliers = loss::outlier_report(&problem, &summary.params, OUTLIER_THRESHOLD_SIGMA);

    let std_by_index: HashMap<usize, Option<f64>> = unc
        .iter()
        .flat_map(|u| u.params.iter().map(|p| (p.index, p.std_dev)))
        .collect();
    // Rows hold the model's values (link angles as alpha, beta, gamma) and their deviations.
    let model_std = unc
        .as_ref()
        .map(|u| u.model_std_devs(&problem, &summary.params));
    let rows: Vec<ParamRow> = (0..np)
        .map(|i| ParamRow {
            name: if i < model.n_params() {
                model.param_name(i)
            } else {
                names[i].clone()
            },
            unit: if i < model.n_params() {
                model.param_unit(i).to_string()
            } else {
                "mm".into()
            },
            before: initial[i],
            after: summary.params[i],
            change: summary.params[i] - initial[i],
            std_dev: match &model_std {
                Some(m) if i < model.n_params() && summary.free[i] => m[i],
                _ => std_by_index.get(&i).copied().flatten(),
            },
            fixed: !summary.free[i],
        })
        .collect();

    let calibrated = model.with_params(&summary.params[..model.n_params()])?;
    let write_model = summary.usable || args.allow_unusable;
    let written = write_model.then_some(&args.out);
    let held_fixed: Vec<String> = fixed_indices.iter().map(|&i| names[i].clone()).collect();

    let sections = text_sections(
        &problem,
        &summary,
        &before,
        &rows,
        unc.as_ref(),
        unc_error.as_deref(),
        &outliers,
        rank_line,
        held_fixed_by,
        &held_fixed,
    );
    if let Some(report) = &args.report {
        let md = sections.markdown(&format!(
            "Calibration of {} on {}",
            model.name(),
            args.data.data.display()
        ));
        io::write_atomic(report, md.as_bytes())?;
    }
    // The model last: a failure above (say, an unwritable report) leaves no model behind.
    if write_model {
        io::save_model(&args.out, &calibrated)?;
    }

    if args.json {
        emit_json(&CalibrateJson {
            held_fixed_by,
            held_fixed,
            residuals_before: &before,
            summary: &summary,
            parameters: &rows,
            uncertainty: unc.as_ref(),
            uncertainty_error: unc_error,
            outlier_threshold_sigma: OUTLIER_THRESHOLD_SIGMA,
            outliers: &outliers,
            model_written: written,
        })?;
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

fn text_sections(
    problem: &Problem,
    summary: &CalibrationSummary,
    before: &[ResidualStats],
    rows: &[ParamRow],
    unc: Option<&Uncertainty>,
    unc_error: Option<&str>,
    outliers: &[Outlier],
    rank_line: Option<String>,
    held_fixed_by: &str,
    held_fixed: &[String],
) -> Sections {
    let mut sec = Vec::new();

    let mut s = String::new();
    let _ = writeln!(
        s,
        "model {}: {} readings ({} residuals), {} unknowns, {} free",
        problem.model.name(),
        problem.data.len(),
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
    if let Some(p) = &summary.sensor_placement {
        let _ = writeln!(
            s,
            "start: the sensor frame placed in closed form (Kabsch) from {} points: L1 turned \
             {:.3} deg and shifted {:.1} mm; point RMS {:.3} -> {:.3} mm",
            p.n_points, p.rotation_deg, p.shift_mm, p.rms_before_mm, p.rms_after_mm
        );
    }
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
    if problem.identify_bar_offsets {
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
            // The threshold the uncertainty above was computed with.
            let threshold = UncertaintyOptions::default().correlation_threshold;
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
        let _ = writeln!(s, "no reading beyond {OUTLIER_THRESHOLD_SIGMA} sigma");
    } else {
        let _ = writeln!(
            s,
            "{} readings beyond {OUTLIER_THRESHOLD_SIGMA} sigma, largest first:",
            outliers.len()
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
