//! `kincal model import-urdf`, `export-urdf` and `export-ur-kinematics`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use kincal::io::ur_kinematics::{UrKinematics, ur_kinematics, write_ur_kinematics};
use kincal::io::urdf::{self, ImportOptions};
use kincal::io::urdf_export::{self, ExportCheck, ExportOptions};
use kincal::io::urdf_patch;
use kincal::io::{self, PoseMmDeg, scales_toml};
use kincal::model::kinematics::Pose;
use serde::Serialize;

use super::inputs::{
    ChainArgs, FixtureArgs, check_chain_used, check_outputs, emit, emit_json, is_urdf,
    load_fixture, load_model_spec, require_suffix, root_in_world, urdf_options,
};

#[derive(Args)]
pub struct ImportUrdfArgs {
    /// The URDF file.
    urdf: PathBuf,
    #[command(flatten)]
    chain: ChainArgs,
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
    /// Also write the chain as model TOML here (atomically; never over the input).
    #[arg(short, long = "out", visible_alias = "output")]
    output: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct ExportUrdfArgs {
    /// The model: a built-in name (puma560), a model TOML file or a URDF file.
    model: String,
    /// The URDF to write; the encoder scales go to <stem>.scales.toml next to it.
    out: PathBuf,
    /// The URDF the model came from: write a copy of it in which only the chain's joint origins
    /// change (meshes, inertials, limits and everything else kept byte for byte). Default: the
    /// model itself when it is a URDF; without one, a complete URDF of the chain.
    #[arg(long)]
    source: Option<PathBuf>,
    #[command(flatten)]
    chain: ChainArgs,
    /// The fixture whose `root_in_world` placed the source URDF's base link in the world during
    /// calibration ("paper" has none: the base link is the world frame).
    #[command(flatten)]
    fixture: FixtureArgs,
    /// The <robot name> of a complete URDF (default: the model's name).
    #[arg(long)]
    robot_name: Option<String>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct ExportUrArgs {
    /// The calibrated model (6 revolute joints): built-in name, TOML or URDF.
    model: String,
    /// The kinematics parameters YAML to write (pass it to the UR driver as kinematics_params).
    out: PathBuf,
    #[command(flatten)]
    chain: ChainArgs,
    /// Where the description's base_link sits in the model's world frame,
    /// "x,y,z,alpha,beta,gamma" in mm and degrees (default: the fixture's root_in_world, else the
    /// world origin).
    #[arg(long, allow_hyphen_values = true)]
    base_link_in_world: Option<String>,
    #[command(flatten)]
    fixture: FixtureArgs,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

fn parse_pose(option: &str, text: &str) -> Result<[f64; 6]> {
    let values: Vec<f64> = text
        .split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| format!("{option}: {t:?} is not a finite number"))
        })
        .collect::<Result<_>>()?;
    <[f64; 6]>::try_from(values.as_slice()).map_err(|_| {
        anyhow::anyhow!(
            "{option}: expected 6 numbers x,y,z (mm),alpha,beta,gamma (deg), got {}",
            values.len()
        )
    })
}

pub fn run_import(args: ImportUrdfArgs) -> Result<()> {
    let root = match &args.root_in_world {
        None => [0.0; 6],
        Some(text) => parse_pose("--root-in-world", text)?,
    };
    let options = ImportOptions {
        continuous_limit_deg: args.continuous_limit_deg,
        ..urdf_options(&args.chain, root)?
    };
    options.validate()?;
    let mut import = urdf::read_urdf(&args.urdf, &options)?;
    let mut inputs = vec![args.urdf.clone()];
    match &args.scales {
        Some(scales) => {
            let list = scales_toml::read_scales(scales)?;
            scales_toml::apply_scales(&mut import.model, &list, scales)?;
            inputs.push(scales.clone());
        }
        None => {
            let side = scales_toml::scales_path(&args.urdf);
            if side.exists() {
                eprintln!(
                    "note: {} exists; pass --scales {} to apply its encoder scales (now all 1)",
                    side.display(),
                    side.display()
                );
            }
        }
    }
    if let Some(out) = &args.output {
        require_suffix("-o", out, &["toml"], "model TOML")?;
        check_outputs(&[out.as_path()], &inputs)?;
        io::save_model(out, &import.model)?;
        eprintln!("wrote {}", out.display());
    }
    let m = &import.model;
    if args.json {
        let params = super::model_view::model_params_json(m);
        let out = serde_json::json!({
            "name": m.name(),
            "joints": super::model_view::model_joints_json(m),
            "mimic_masters_off_chain": import.mimic_masters_off_chain,
            "params": params,
            "link_names": import.link_names,
            "folded_fixed_joints": import.folded_fixed_joints,
            "scales_file": args.scales,
        });
        return emit_json("model", &out);
    }
    let mut s = super::model_view::model_table(m)?;
    let placed = match options.root_in_world {
        r if r == [0.0; 6] => "at the world origin (--root-in-world places it)".to_string(),
        r => format!(
            "by --root-in-world at x {} y {} z {} mm, alpha {} beta {} gamma {} deg",
            r[0] + 0.0,
            r[1] + 0.0,
            r[2] + 0.0,
            r[3] + 0.0,
            r[4] + 0.0,
            r[5] + 0.0
        ),
    };
    writeln!(
        s,
        "\nbase: URDF link {:?} ({}), placed {placed}",
        import.base_link,
        if args.chain.base_link.is_some() {
            "--base-link"
        } else {
            "the URDF's root link; --base-link starts elsewhere"
        }
    )?;
    writeln!(s, "chain links: {}", import.link_names[1..].join(" -> "))?;
    if !import.folded_fixed_joints.is_empty() {
        writeln!(
            s,
            "fixed joints folded into links: {}",
            import.folded_fixed_joints.join(", ")
        )?;
    }
    for (joint, master) in &import.mimic_masters_off_chain {
        writeln!(
            s,
            "note: joint {joint:?} mimics {master:?}, which is off the chain: it is an actuated \
             joint here, its reading the mimic's value (multiplier * q_master + offset)"
        )?;
    }
    emit(&s)
}

/// What `export-urdf` did, for people and `--json`.
#[derive(Serialize)]
struct ExportReport {
    urdf: PathBuf,
    scales: PathBuf,
    /// The source URDF patched, if any.
    source: Option<PathBuf>,
    /// Joints whose origin changed (patch export).
    changed_joints: Vec<String>,
    /// A tool link the patch added.
    added_link: Option<String>,
    /// The written file read back as a standard URDF reader reads it, against the model.
    check: ExportCheck,
}

pub fn run_export(args: ExportUrdfArgs) -> Result<()> {
    require_suffix("out", &args.out, &["urdf"], "URDF")?;
    let mut specs = vec![args.model.as_str()];
    let source_spec = args.source.as_ref().map(|p| p.display().to_string());
    specs.extend(source_spec.as_deref());
    check_chain_used(&args.chain, &specs)?;
    let fixture = load_fixture(&args.fixture)?;
    let root = root_in_world(&fixture);
    let loaded = load_model_spec(&args.model, &args.chain, root)?;
    let model = &loaded.model;
    let source = match (&args.source, &loaded.urdf) {
        (Some(s), _) => {
            if !is_urdf(&s.display().to_string()) {
                bail!("--source {}: not a .urdf file", s.display());
            }
            Some(s.clone())
        }
        (None, Some((path, _))) => Some(path.clone()),
        (None, None) => None,
    };
    let mut inputs = loaded.files.clone();
    inputs.extend(source.clone());
    inputs.extend(fixture.path.clone());
    let scales = scales_toml::scales_path(&args.out);
    check_outputs(&[args.out.as_path(), scales.as_path()], &inputs)?;

    let report = match &source {
        Some(src) => {
            let options = urdf_options(&args.chain, root)?;
            let (files, patched) = urdf_patch::write_patched_urdf(src, &options, model, &args.out)?;
            let check = urdf_export::check_export(
                model,
                &patched.text,
                &args.out.display().to_string(),
                &options,
            )?;
            ExportReport {
                urdf: files.urdf,
                scales: files.scales,
                source: Some(src.clone()),
                changed_joints: patched.changed_joints,
                added_link: patched.added_link,
                check,
            }
        }
        None => {
            let options = ExportOptions {
                robot_name: args.robot_name.clone(),
                ..ExportOptions::default()
            };
            let files = urdf_export::write_urdf(model, &args.out, &options)?;
            let text = urdf_export::urdf_string(model, &options)?;
            let check = urdf_export::check_export(
                model,
                &text,
                &args.out.display().to_string(),
                &options.read_back(model),
            )?;
            ExportReport {
                urdf: files.urdf,
                scales: files.scales,
                source: None,
                changed_joints: Vec::new(),
                added_link: None,
                check,
            }
        }
    };
    if args.json {
        return emit_json("urdf-export", &report);
    }
    emit(&export_text(&report, model.n_joints())?)
}

fn export_text(r: &ExportReport, n_joints: usize) -> Result<String> {
    let mut s = String::new();
    match &r.source {
        Some(src) => writeln!(
            s,
            "wrote {} (a copy of {} with {} joint origins changed{}) and {}",
            r.urdf.display(),
            src.display(),
            r.changed_joints.len(),
            r.added_link
                .as_ref()
                .map_or(String::new(), |l| format!(", tool link {l} added")),
            r.scales.display()
        )?,
        None => writeln!(
            s,
            "wrote {} ({n_joints} joints; limits from the model, effort and velocity placeholders) and {}",
            r.urdf.display(),
            r.scales.display()
        )?,
    }
    scale_note(&mut s, &r.check, "URDF reader", Some(&r.scales))?;
    Ok(s)
}

/// What a reader that ignores encoder scales gets, and what to do about it.
fn scale_note(
    s: &mut String,
    check: &ExportCheck,
    reader: &str,
    side: Option<&Path>,
) -> Result<()> {
    let d = &check.read_back;
    writeln!(
        s,
        "read as a standard {reader} reads it (encoder scales ignored), the file is off the model \
         by RMS {:.4} mm, worst {:.4} mm (end-point, {} configurations over the joint ranges)",
        d.rms_mm, d.max_mm, d.samples
    )?;
    if !check.scales_all_one {
        writeln!(
            s,
            "note: the model has encoder scales other than 1, which a {reader} cannot carry{}. \
             For a controller that cannot take scales, recalibrate with `kincal calibrate \
             --fix-scales ...` (every scale held at 1): it reports what that costs on your data.",
            side.map_or(String::new(), |p| format!(
                " (kincal reads them from {})",
                p.display()
            ))
        )?;
    }
    Ok(())
}

/// What `export-ur-kinematics` did.
#[derive(Serialize)]
struct UrReport {
    file: PathBuf,
    kinematics: UrKinematics,
    /// The model with every scale 1 (what the file carries) against the model.
    check: ExportCheck,
}

pub fn run_export_ur(args: ExportUrArgs) -> Result<()> {
    require_suffix("out", &args.out, &["yaml", "yml"], "YAML")?;
    check_chain_used(&args.chain, &[&args.model])?;
    let fixture = load_fixture(&args.fixture)?;
    let root = root_in_world(&fixture);
    let loaded = load_model_spec(&args.model, &args.chain, root)?;
    let mut inputs = loaded.files.clone();
    inputs.extend(fixture.path.clone());
    check_outputs(&[args.out.as_path()], &inputs)?;
    let base = match &args.base_link_in_world {
        Some(text) => parse_pose("--base-link-in-world", text)?,
        None => fixture
            .root_in_world
            .map(|p: PoseMmDeg| p.to_array())
            .unwrap_or([0.0; 6]),
    };
    let model = &loaded.model;
    let k = ur_kinematics(model, &Pose::from_link_params(&base))?;
    write_ur_kinematics(&args.out, &k, model.name())?;
    let unit = urdf_export::with_unit_scales(model);
    let check = ExportCheck {
        read_back: urdf_export::fk_difference(model, &unit, 2000, 1),
        scales_all_one: unit.params() == model.params(),
    };
    let report = UrReport {
        file: args.out.clone(),
        kinematics: k,
        check,
    };
    if args.json {
        return emit_json("ur-kinematics-export", &report);
    }
    let mut s = String::new();
    writeln!(
        s,
        "wrote {} (hash {}); pass it to the UR driver as kinematics_params",
        report.file.display(),
        report.kinematics.hash
    )?;
    let t = report.kinematics.endpoint_in_tool0;
    writeln!(
        s,
        "the model's end-point in tool0 (set it as the TCP): x {:.4} y {:.4} z {:.4} mm, \
         alpha {:.4} beta {:.4} gamma {:.4} deg",
        t[0], t[1], t[2], t[3], t[4], t[5]
    )?;
    scale_note(&mut s, &report.check, "UR driver", None)?;
    emit(&s)
}
