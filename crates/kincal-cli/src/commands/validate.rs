//! `kincal validate`: residual statistics of a model on a data set, per kind of reading, and
//! against a reference model (typically the design) when one is given.

use std::fmt::Write as _;

use anyhow::{Result, bail};
use clap::Args;
use kincal::Problem;
use kincal::validate::{ResidualStats, residual_statistics};
use serde::Serialize;

use super::inputs::{DataArgs, ModelArgs, emit, emit_json, load_inputs, load_model, num};

#[derive(Args)]
pub struct ValidateArgs {
    #[command(flatten)]
    data: DataArgs,
    /// A reference model to compare with (built-in name, TOML or URDF), e.g. the design values
    /// the calibration started from: its statistics are shown as "before".
    #[arg(long)]
    reference: Option<String>,
    /// Print JSON instead of tables.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct ValidateJson {
    model: String,
    readings: usize,
    /// Statistics of the reference model (`--reference`), if given.
    before: Option<Vec<ResidualStats>>,
    /// Statistics of `--model`.
    after: Vec<ResidualStats>,
}

pub fn run(args: ValidateArgs) -> Result<()> {
    let inputs = load_inputs(&args.data)?;
    let fx = &inputs.fixture;
    let problem = Problem::new(&inputs.model, &fx.fixture, &inputs.data, fx.sigmas);
    let after = residual_statistics(&problem, inputs.model.params());
    let before = match &args.reference {
        None => None,
        Some(spec) => {
            let margs = ModelArgs {
                model: spec.clone(),
                ..args.data.model.clone()
            };
            let (reference, _) = load_model(&margs, fx)?;
            let same_joints = reference.n_joints() == inputs.model.n_joints()
                && reference
                    .joints()
                    .iter()
                    .zip(inputs.model.joints())
                    .all(|(a, b)| a.kind == b.kind);
            if !same_joints {
                bail!(
                    "--reference {spec}: its {} joints do not match the model's {} (count and kinds)",
                    reference.n_joints(),
                    inputs.model.n_joints()
                );
            }
            let p = Problem::new(&reference, &fx.fixture, &inputs.data, fx.sigmas);
            Some(residual_statistics(&p, reference.params()))
        }
    };
    if args.json {
        return emit_json(&ValidateJson {
            model: inputs.model.name().to_string(),
            readings: inputs.data.len(),
            before,
            after,
        });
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
    emit(&s)
}
