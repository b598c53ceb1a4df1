//! `kincal validate`: residual statistics of a model on a data set, per kind of reading, and
//! against a reference model (typically the design) when one is given.

use std::fmt::Write as _;

use anyhow::{Result, bail};
use clap::Args;
use kincal::solve::diagnostics::{ResidualStats, residual_statistics};
use kincal::solve::validate::endpoint_errors_over_points;
use kincal::{Model, Problem};
use serde::Serialize;

use super::inputs::{DataArgs, Inputs, ModelArgs, emit, emit_json, load_inputs, load_model, num};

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
    /// End-point errors against `--truth` (the reference's first, if given).
    truth_errors: Vec<TruthErrors>,
}

/// Another model of the same chain (`--reference`, `--truth`), checked against `model`.
fn load_other(option: &str, spec: &str, args: &ValidateArgs, inputs: &Inputs) -> Result<Model> {
    let margs = ModelArgs {
        model: spec.to_string(),
        ..args.data.model.clone()
    };
    let (other, _) = load_model(&margs, &inputs.fixture)?;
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
    let inputs = load_inputs(&args.data)?;
    let fx = &inputs.fixture;
    let problem = Problem::new(&inputs.model, &fx.fixture, &inputs.data, fx.sigmas);
    let after = residual_statistics(&problem, inputs.model.params());
    let reference = match &args.reference {
        None => None,
        Some(spec) => Some(load_other("--reference", spec, &args, &inputs)?),
    };
    let before = reference.as_ref().map(|r| {
        let p = Problem::new(r, &fx.fixture, &inputs.data, fx.sigmas);
        residual_statistics(&p, r.params())
    });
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
    if args.json {
        return emit_json(
            "validation",
            &ValidateJson {
                model: inputs.model.name().to_string(),
                readings: inputs.data.len(),
                before,
                after,
                truth_errors,
            },
        );
    }

    let mut s = String::new();
    writeln!(
        s,
        "{} readings; residual = measured - computed, in each kind's unit",
        inputs.data.len()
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
    for a in &after {
        if let Some(b) = before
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
    if !truth_errors.is_empty() {
        writeln!(
            s,
            "\nend-point position error against the true model (every sphere, every reading):"
        )?;
        let labels = if truth_errors.len() == 2 {
            vec!["reference", "model"]
        } else {
            vec!["model"]
        };
        for (label, e) in labels.iter().zip(&truth_errors) {
            writeln!(
                s,
                "  {label:<10} RMS {} mm, max {} mm over {} points",
                num(e.rms_mm, 5),
                num(e.max_mm, 5),
                e.points
            )?;
        }
    }
    emit(&s)
}
