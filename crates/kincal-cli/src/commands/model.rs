//! `kincal model ...`: look at robot models, and write them as TOML.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Subcommand;
use kincal::{Model, io};

use super::inputs::{FixtureArgs, ModelArgs, emit, emit_json, load_fixture, load_model};

#[derive(Subcommand)]
pub enum ModelCommand {
    /// Print every parameter of a model with its name, unit and value.
    Show {
        /// A built-in model name (puma560), a model TOML file or a URDF file.
        model: String,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Import a serial chain from a URDF file and print it.
    ImportUrdf(super::urdf::ImportUrdfArgs),
    /// Write a model as URDF, its encoder scales in <stem>.scales.toml.
    ExportUrdf(super::urdf::ExportUrdfArgs),
    /// Write a model (built-in name or TOML file) as model TOML, losslessly.
    Convert {
        /// A built-in model name (puma560), a model TOML file or a URDF file.
        model: String,
        /// Output TOML file (written atomically; never over the input).
        #[arg(short, long)]
        output: PathBuf,
    },
}

/// A built-in model by name, a model TOML file or a URDF (its whole chain, from the root link to
/// the one leaf, at the world origin): what `--model` accepts everywhere.
pub fn resolve_model(spec: &str) -> Result<Model> {
    let args = ModelArgs {
        model: spec.to_string(),
        base_link: None,
        tip_link: None,
    };
    let fixture = load_fixture(&FixtureArgs {
        fixture: "paper".into(),
    })?;
    Ok(load_model(&args, &fixture)?.0)
}

pub fn run(cmd: ModelCommand) -> Result<()> {
    match cmd {
        ModelCommand::ImportUrdf(args) => super::urdf::run_import(args),
        ModelCommand::ExportUrdf(args) => super::urdf::run_export(args),
        ModelCommand::Show { model, json } => {
            let m = resolve_model(&model)?;
            if json {
                return emit_json(
                    "model-parameters",
                    &serde_json::json!({
                        "model": m.name(),
                        "parameters": super::model_view::model_params_json(&m),
                    }),
                );
            }
            emit(&super::model_view::model_table(&m)?)
        }
        ModelCommand::Convert { model, output } => {
            let m = resolve_model(&model)?;
            io::ensure_not_input(&output, &[Path::new(&model)])?;
            io::save_model(&output, &m).with_context(|| format!("writing model {}", m.name()))?;
            eprintln!("wrote {} ({} parameters)", output.display(), m.n_params());
            Ok(())
        }
    }
}
