//! `kincal model ...`: look at robot models, and write them as TOML.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use kincal::cell::plan::centred_on_backlash;
use kincal::{Model, io};

use super::inputs::{
    ChainArgs, check_chain_used, check_outputs, emit, emit_json, load_model_spec, require_suffix,
};

#[derive(Subcommand)]
pub enum ModelCommand {
    /// Print every parameter of a model with its name, unit and value.
    Show {
        /// A built-in model name (puma560), a model TOML file or a URDF file.
        model: String,
        #[command(flatten)]
        chain: ChainArgs,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Import a serial chain from a URDF file, print it, and write it as model TOML with -o.
    ImportUrdf(super::urdf::ImportUrdfArgs),
    /// Write a model as URDF (patching its source URDF when there is one), its encoder scales in
    /// <stem>.scales.toml.
    ExportUrdf(super::urdf::ExportUrdfArgs),
    /// Write a 6-joint model as the UR ROS 2 description's kinematics parameters (YAML).
    ExportUrKinematics(super::urdf::ExportUrArgs),
    /// Write a model as model TOML, losslessly.
    Convert {
        /// A built-in model name (puma560), a model TOML file or a URDF file.
        model: String,
        #[command(flatten)]
        chain: ChainArgs,
        /// Output TOML file (written atomically; never over the input).
        #[arg(short, long = "out", visible_alias = "output")]
        output: PathBuf,
        /// Move every revolute joint's offset by its scale times this backlash half-play (deg):
        /// a model calibrated from an approached plan (`plan --approach-deg`), centred for
        /// programs that come to their targets from either side (docs/usage.md, "Approach").
        #[arg(long, default_value_t = 0.0)]
        centre_backlash_deg: f64,
    },
}

/// Any model kincal reads, at the world origin: what the positional MODEL of `model ...` accepts.
pub fn resolve_model(spec: &str, chain: &ChainArgs) -> Result<(Model, Vec<PathBuf>)> {
    check_chain_used(chain, &[spec])?;
    let loaded = load_model_spec(spec, chain, [0.0; 6])?;
    Ok((loaded.model, loaded.files))
}

pub fn run(cmd: ModelCommand) -> Result<()> {
    match cmd {
        ModelCommand::ImportUrdf(args) => super::urdf::run_import(args),
        ModelCommand::ExportUrdf(args) => super::urdf::run_export(args),
        ModelCommand::ExportUrKinematics(args) => super::urdf::run_export_ur(args),
        ModelCommand::Show { model, chain, json } => {
            let (m, _) = resolve_model(&model, &chain)?;
            if json {
                return emit_json(
                    "model-parameters",
                    &serde_json::json!({
                        "model": m.name(),
                        "parameters": super::model_view::model_params_json(&m),
                        "joints": super::model_view::model_joints_json(&m),
                    }),
                );
            }
            emit(&super::model_view::model_table(&m)?)
        }
        ModelCommand::Convert {
            model,
            chain,
            output,
            centre_backlash_deg,
        } => {
            require_suffix("-o", &output, &["toml"], "model TOML")?;
            if !centre_backlash_deg.is_finite() {
                bail!("--centre-backlash-deg {centre_backlash_deg}: want a finite number of deg");
            }
            let (m, files) = resolve_model(&model, &chain)?;
            let m = if centre_backlash_deg != 0.0 {
                centred_on_backlash(&m, centre_backlash_deg)
                    .context("the centred offsets make no valid model")?
            } else {
                m
            };
            check_outputs(&[output.as_path()], &files)?;
            io::save_model(&output, &m).with_context(|| format!("writing model {}", m.name()))?;
            eprintln!("wrote {} ({} parameters)", output.display(), m.n_params());
            Ok(())
        }
    }
}
