//! `kincal validate`: residual statistics of a model on a data set, per kind of reading, and
//! against a reference model (typically the design) when one is given.

use std::fmt::Write as _;

use anyhow::{Result, bail};
use clap::Args;
use kincal::solve::diagnostics::{
    PointErrorStats, ResidualStats, point_error_statistics, residual_statistics,
};
use kincal::solve::sockets::{StationSocketFigures, fit_stations, socket_figures};
use kincal::solve::validate::endpoint_errors_over_points;
use kincal::{Model, Problem};
use serde::Serialize;

use super::calibrate_text::socket_table;
use super::inputs::{
    DataArgs, Inputs, build_stations, emit, emit_json, load_inputs_among, load_model_spec, num,
    root_in_world,
};

#[derive(Args)]
pub struct ValidateArgs {
    #[command(flatten)]
    data: DataArgs,
    /// A reference model to compare with (built-in name, TOML or URDF), e.g. the design values
    /// the calibration started from: its statistics are shown as "before".
    #[arg(long)]
    reference: Option<String>,
    /// The true model of a simulation (`kincal simulate --truth-out`): also report the
    /// end-point position error (mm) of every sphere against it at the data's joint readings.
    #[arg(long)]
    truth: Option<String>,
    /// Re-fit only the stations' unknowns (frames, sockets) of the data, the robot held: the
    /// honest prediction for placements not used in the calibration. Residuals are then those
    /// of the re-fit.
    #[arg(long)]
    fit_stations: bool,
    /// Print JSON instead of tables.
    #[arg(long)]
    json: bool,
}

/// End-point position error against the true model, at the data's configurations.
#[derive(Serialize)]
struct TruthErrors {
    /// Model compared with the truth.
    model: String,
    /// Readings (each one's joint vector) times spheres.
    points: usize,
    rms_mm: f64,
    max_mm: f64,
}

#[derive(Serialize)]
struct ValidateJson {
    model: String,
    readings: usize,
    /// Statistics of the reference model (`--reference`), if given.
    before: Option<Vec<ResidualStats>>,
    /// Statistics of `--model`.
    after: Vec<ResidualStats>,
    /// Per measured point (position and pose readings): the 3-D distance |measured - computed|,
    /// one per reading, of the reference (if given) and of `--model`.
    point_before: Option<Vec<PointErrorStats>>,
    point_after: Vec<PointErrorStats>,
    /// End-point errors against `--truth` (the reference's first, if given).
    truth_errors: Vec<TruthErrors>,
    /// Socket figures per station of the reference (if given) and of `--model`.
    sockets_before: Vec<StationSocketFigures>,
    sockets_after: Vec<StationSocketFigures>,
}

/// Another model of the same chain (`--reference`, `--truth`), checked against `model`.
fn load_other(option: &str, spec: &str, args: &ValidateArgs, inputs: &Inputs) -> Result<Model> {
    let other =
        load_model_spec(spec, &args.data.model.chain, root_in_world(&inputs.fixture))?.model;
    let same_joints = other.n_joints() == inputs.model.n_joints()
        && other
            .joints()
            .iter()
            .zip(inputs.model.joints())
            .all(|(a, b)| a.kind == b.kind);
    if !same_joints {
        bail!(
            "{option} {spec}: its {} joints do not match the model's {} (count and kinds)",
            other.n_joints(),
            inputs.model.n_joints()
        );
    }
    Ok(other)
}

pub fn run(args: ValidateArgs) -> Result<()> {
    let others: Vec<&str> = args
        .reference
        .iter()
        .chain(&args.truth)
        .map(String::as_str)
        .collect();
    let inputs = load_inputs_among(&args.data, &others)?;
    let fx = &inputs.fixture;
    let reference = match &args.reference {
        None => None,
        Some(spec) => Some(load_other("--reference", spec, &args, &inputs)?),
    };
    // Statistics of `model`: at the stations' closed-form start, or re-fitted (robot held).
    type Stats = (Vec<ResidualStats>, Vec<PointErrorStats>);
    let stats = |model: &Model| -> Result<Stats> {
        let stations = build_stations(&inputs, model)?;
        let problem = Problem {
            stations: stations.as_ref(),
            ..Problem::new(model, &fx.fixture, &inputs.data, fx.sigmas)
        };
        let params = if args.fit_stations && stations.is_some() {
            fit_stations(&problem)?.params
        } else {
            problem.initial_params()
        };
        Ok((
            residual_statistics(&problem, &params),
            point_error_statistics(&problem, &params),
        ))
    };
    let (after, point_after) = stats(&inputs.model)?;
    let (before, point_before) = match reference.as_ref().map(stats).transpose()? {
        Some((b, p)) => (Some(b), Some(p)),
        None => (None, None),
    };
    let sockets_after = socket_figures(&inputs.model, &fx.fixture, &inputs.data);
    let sockets_before = reference
        .as_ref()
        .map(|r| socket_figures(r, &fx.fixture, &inputs.data))
        .unwrap_or_default();
    let mut truth_errors = Vec::new();
    if let Some(spec) = &args.truth {
        let truth = load_other("--truth", spec, &args, &inputs)?;
        let q_list: Vec<Vec<f64>> = (0..inputs.data.len())
            .map(|i| inputs.data.q(i).to_vec())
            .collect();
        for m in reference.iter().chain([&inputs.model]) {
            let e = endpoint_errors_over_points(&truth, m, &fx.fixture.spheres_mm, &q_list)?;
            truth_errors.push(TruthErrors {
                model: m.name().to_string(),
                points: e.distances_mm.len(),
                rms_mm: e.rms_mm,
                max_mm: e.max_mm,
            });
        }
    }
    let v = ValidateJson {
        model: inputs.model.name().to_string(),
        readings: inputs.data.len(),
        before,
        after,
        point_before,
        point_after,
        truth_errors,
        sockets_before,
        sockets_after,
    };
    if args.json {
        return emit_json("validation", &v);
    }
    emit(&validation_text(&v)?)
}

/// The figures as the terminal shows them.
fn validation_text(v: &ValidateJson) -> Result<String> {
    let mut s = residual_text(v)?;
    if !v.point_after.is_empty() {
        s.push_str(&point_text(v)?);
    }
    if !v.truth_errors.is_empty() {
        writeln!(
            s,
            "\nend-point position error against the true model (every sphere, every reading):"
        )?;
        let labels = if v.truth_errors.len() == 2 {
            vec!["reference", "model"]
        } else {
            vec!["model"]
        };
        for (label, e) in labels.iter().zip(&v.truth_errors) {
            writeln!(
                s,
                "  {label:<10} RMS {} mm, max {} mm over {} points",
                num(e.rms_mm, 5),
                num(e.max_mm, 5),
                e.points
            )?;
        }
    }
    if !v.sockets_after.is_empty() {
        writeln!(
            s,
            "\nsocket figures per station (before: --reference, after: --model):"
        )?;
        s.push_str(&socket_table(&v.sockets_before, &v.sockets_after));
    }
    Ok(s)
}

/// Residual statistics per kind, of the reference (if given) and of the model.
fn residual_text(v: &ValidateJson) -> Result<String> {
    let mut s = String::new();
    writeln!(
        s,
        "{} readings; residual = measured - computed, in each kind's unit, per coordinate (a \
         position reading counts 3; the mean is of the signed x, y and z)",
        v.readings
    )?;
    writeln!(
        s,
        "{:<16} {:<10} {:>5} {:>6} {:>12} {:>12} {:>12} {:>12} {:>12} {:>12}",
        "kind", "model", "unit", "count", "mean", "RMS", "max|r|", "p50|r|", "p90|r|", "p99|r|"
    )?;
    let line = |s: &mut String, label: &str, st: &ResidualStats| {
        let _ = writeln!(
            s,
            "{:<16} {:<10} {:>5} {:>6} {:>12} {:>12} {:>12} {:>12} {:>12} {:>12}",
            format!("{:?}", st.kind),
            label,
            st.unit,
            st.count,
            num(st.mean, 5),
            num(st.rms, 5),
            num(st.max_abs, 5),
            num(st.p50_abs, 5),
            num(st.p90_abs, 5),
            num(st.p99_abs, 5)
        );
    };
    for a in &v.after {
        if let Some(b) = v
            .before
            .as_ref()
            .and_then(|v| v.iter().find(|b| b.kind == a.kind))
        {
            line(&mut s, "reference", b);
            line(&mut s, "model", a);
            if a.rms > 0.0 {
                writeln!(
                    s,
                    "{:<16} RMS reduced {:.1} times by the model",
                    "",
                    b.rms / a.rms
                )?;
            }
        } else {
            line(&mut s, "model", a);
        }
    }
    Ok(s)
}

/// The per-point 3-D errors of the reference (if given) and of the model.
fn point_text(v: &ValidateJson) -> Result<String> {
    let mut s = String::new();
    writeln!(
        s,
        "\nper measured point: the 3-D distance |measured - computed| (mm), one per reading"
    )?;
    writeln!(
        s,
        "{:<16} {:<10} {:>7} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "kind", "model", "points", "RMS", "mean", "p50", "p95", "p99", "max"
    )?;
    let refs = v.point_before.iter().flatten().map(|p| ("reference", p));
    for (label, p) in refs.chain(v.point_after.iter().map(|p| ("model", p))) {
        writeln!(
            s,
            "{:<16} {:<10} {:>7} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}",
            format!("{:?}", p.kind),
            label,
            p.points,
            num(p.rms_mm, 5),
            num(p.mean_mm, 5),
            num(p.p50_mm, 5),
            num(p.p95_mm, 5),
            num(p.p99_mm, 5),
            num(p.max_mm, 5)
        )?;
    }
    Ok(s)
}
