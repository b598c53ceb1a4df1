//! `kincal model import-urdf` and `kincal model export-urdf`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use kincal::io::scales_toml;
use kincal::io::urdf::{self, ExportOptions, ImportOptions};
use kincal::samples;

use super::inputs::{emit, emit_json};

/// Where the chain starts and ends in a URDF, and where it sits in the world.
#[derive(Args)]
pub struct ChainArgs {
    /// The link the chain starts from (default: the URDF's root link).
    #[arg(long)]
    base: Option<String>,
    /// The link whose frame is the end-point frame (default: the one leaf below the base).
    #[arg(long)]
    tip: Option<String>,
    /// Pose of the base link in the world frame, "x,y,z,alpha,beta,gamma" in mm and degrees
    /// (Trans * Rz * Ry * Rx, like a link).
    #[arg(long, allow_hyphen_values = true)]
    root_in_world: Option<String>,
    /// Limits ±DEG for continuous joints.
    #[arg(long, default_value_t = ImportOptions::default().continuous_limit_deg)]
    continuous_limit_deg: f64,
    /// Encoder scales side file to apply (written by export-urdf as <stem>.scales.toml).
    #[arg(long)]
    scales: Option<PathBuf>,
}

#[derive(Args)]
pub struct ImportUrdfArgs {
    /// The URDF file.
    urdf: PathBuf,
    #[command(flatten)]
    chain: ChainArgs,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct ExportUrdfArgs {
    /// A built-in model name (puma560) or a URDF file to re-export.
    model: String,
    /// The URDF to write; the encoder scales go to <stem>.scales.toml next to it.
    out: PathBuf,
    #[command(flatten)]
    chain: ChainArgs,
    /// The <robot name> (default: the model's name).
    #[arg(long)]
    robot_name: Option<String>,
}

fn import_options(chain: &ChainArgs) -> Result<ImportOptions> {
    let root_in_world = match &chain.root_in_world {
        None => [0.0; 6],
        Some(text) => {
            let values: Vec<f64> = text
                .split(',')
                .map(|t| {
                    t.trim()
                        .parse::<f64>()
                        .with_context(|| format!("--root-in-world: {t:?} is not a number"))
                })
                .collect::<Result<_>>()?;
            let Ok(pose) = <[f64; 6]>::try_from(values.as_slice()) else {
                bail!(
                    "--root-in-world: expected 6 numbers x,y,z (mm),alpha,beta,gamma (deg), got {}",
                    values.len()
                );
            };
            pose
        }
    };
    let options = ImportOptions {
        base_link: chain.base.clone(),
        tip_link: chain.tip.clone(),
        root_in_world,
        continuous_limit_deg: chain.continuous_limit_deg,
    };
    options.validate()?;
    Ok(options)
}

/// Imports `path`, applying the scales file if one is given (and noting one that is not).
fn import(path: &Path, chain: &ChainArgs) -> Result<(urdf::UrdfImport, Option<PathBuf>)> {
    let mut import = urdf::read_urdf(path, &import_options(chain)?)?;
    match &chain.scales {
        Some(scales) => {
            let list = scales_toml::read_scales(scales)?;
            scales_toml::apply_scales(&mut import.model, &list, scales)?;
        }
        None => {
            let side = scales_toml::scales_path(path);
            if side.exists() {
                eprintln!(
                    "note: {} exists; pass --scales {} to apply its encoder scales (now all 1)",
                    side.display(),
                    side.display()
                );
            }
        }
    }
    Ok((import, chain.scales.clone()))
}

pub fn run_import(args: ImportUrdfArgs) -> Result<()> {
    let (import, scales) = import(&args.urdf, &args.chain)?;
    let m = &import.model;
    if args.json {
        let params = super::model_view::model_params_json(m);
        let out = serde_json::json!({
            "name": m.name(),
            "joints": m.joints(),
            "params": params,
            "link_names": import.link_names,
            "folded_fixed_joints": import.folded_fixed_joints,
            "scales_file": scales,
        });
        return emit_json("model", &out);
    }
    let mut s = super::model_view::model_table(m)?;
    writeln!(s, "\nURDF links: {}", import.link_names.join(" -> "))?;
    if !import.folded_fixed_joints.is_empty() {
        writeln!(
            s,
            "fixed joints folded into links: {}",
            import.folded_fixed_joints.join(", ")
        )?;
    }
    emit(&s)
}

pub fn run_export(args: ExportUrdfArgs) -> Result<()> {
    let (model, mut options) = match samples::model(&args.model) {
        Some(m) => (m, ExportOptions::default()),
        None => {
            let path = Path::new(&args.model);
            if !path.exists() {
                bail!(
                    "{:?} is neither a built-in model ({}) nor a file",
                    args.model,
                    samples::MODEL_NAMES.join(", ")
                );
            }
            refuse_to_overwrite(&args.out, path)?;
            let (import, _) = import(path, &args.chain)?;
            let options = ExportOptions::from_import(&import);
            (import.model, options)
        }
    };
    if args.robot_name.is_some() {
        options.robot_name = args.robot_name;
    }
    let files = urdf::write_urdf(&model, &args.out, &options)?;
    let mut s = String::new();
    writeln!(
        s,
        "wrote {} ({} joints) and {}",
        files.urdf.display(),
        model.n_joints(),
        files.scales.display()
    )?;
    emit(&s)
}

fn refuse_to_overwrite(out: &Path, input: &Path) -> Result<()> {
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same(out, input) || same(&scales_toml::scales_path(out), input) {
        bail!("refusing to overwrite the input {}", input.display());
    }
    Ok(())
}
