//! `kincal model ...`: look at robot models.

use anyhow::{Result, bail};
use clap::Subcommand;
use kincal::samples;

#[derive(Subcommand)]
pub enum ModelCommand {
    /// Print every parameter of a model with its name, unit and value.
    Show {
        /// A built-in model name (puma560).
        model: String,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Import a serial chain from a URDF file and print it.
    ImportUrdf(super::urdf::ImportUrdfArgs),
    /// Write a model as URDF, its encoder scales in <stem>.scales.toml.
    ExportUrdf(super::urdf::ExportUrdfArgs),
}

pub fn run(cmd: ModelCommand) -> Result<()> {
    match cmd {
        ModelCommand::ImportUrdf(args) => super::urdf::run_import(args),
        ModelCommand::ExportUrdf(args) => super::urdf::run_export(args),
        ModelCommand::Show { model, json } => {
            let Some(m) = samples::model(&model) else {
                bail!(
                    "unknown model {model:?}; built-in models: {}",
                    samples::MODEL_NAMES.join(", ")
                );
            };
            if json {
                let rows: Vec<_> = (0..m.n_params())
                    .map(|i| {
                        serde_json::json!({
                            "name": m.param_name(i),
                            "unit": m.param_unit(i).to_string(),
                            "value": m.params()[i],
                            "fixed": m.fixed()[i],
                        })
                    })
                    .collect();
                println!("{}", serde_json::to_string_pretty(&rows)?);
                return Ok(());
            }
            println!(
                "model {}: {} joints ({} revolute, {} prismatic), {} parameters, at most {} identifiable (5 n_r + 3 n_p + 6)",
                m.name(),
                m.n_joints(),
                m.n_revolute(),
                m.n_prismatic(),
                m.n_params(),
                m.max_identifiable()
            );
            println!("{:<12} {:>5} {:>14}", "parameter", "unit", "value");
            for i in 0..m.n_params() {
                println!(
                    "{:<12} {:>5} {:>14}",
                    m.param_name(i),
                    m.param_unit(i).to_string(),
                    format!("{}", m.params()[i])
                );
            }
            println!("\njoint limits (reading q; deg for revolute, mm for prismatic):");
            for j in m.joints() {
                println!("  {:<4} {:?} [{}, {}]", j.name, j.kind, j.lower, j.upper);
            }
            Ok(())
        }
    }
}
