//! Shared pieces of the data commands (`simulate`, `calibrate`, `validate`, `identifiability`):
//! loading `--model`, `--fixture` and `--data` with their warnings on stderr, parameter-name
//! lists, and printing to stdout without panicking on a closed pipe.

use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use kincal::io::json::Versioned;
use kincal::io::scales_toml;
use kincal::io::urdf::{self, ImportOptions};
use kincal::io::{self, CsvOptions, PoseMmDeg, Warning};
use kincal::{Dataset, Fixture, Model, NoiseSigmas, samples};

/// Warnings printed one by one before the rest are only counted.
const MAX_WARNINGS_SHOWN: usize = 10;

/// `--model` and, for a URDF, where its chain starts and ends.
#[derive(Args, Debug, Clone)]
pub struct ModelArgs {
    /// The robot: a built-in model name (puma560), a model TOML file, or a URDF file (.urdf).
    #[arg(long, default_value = "puma560")]
    pub model: String,
    /// URDF only: the link the chain starts from (default: the URDF's root link).
    #[arg(long)]
    pub base_link: Option<String>,
    /// URDF only: the link whose frame is the end-point frame (default: the one leaf).
    #[arg(long)]
    pub tip_link: Option<String>,
}

/// `--fixture`.
#[derive(Args, Debug, Clone)]
pub struct FixtureArgs {
    /// The set-up: "paper" (the built-in fixture of the paper: 3 chucks, 3 spheres, bars bar460
    /// and bar610) or a fixture TOML file.
    #[arg(long, default_value = "paper")]
    pub fixture: String,
}

/// `--model`, `--fixture` and `--data` together.
#[derive(Args, Debug, Clone)]
pub struct DataArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub fixture: FixtureArgs,
    /// The measurement CSV (see docs/formats.md).
    #[arg(long)]
    pub data: PathBuf,
    /// Noise sigmas (the weights), overriding the fixture's: KEY=VALUE,... over ballbar_mm,
    /// position_mm, pose_position_mm, pose_orientation_deg (the built-in fixture: ball-bar
    /// 0.03 mm, the others 0.01).
    #[arg(long)]
    pub sigma: Option<String>,
}

/// A loaded fixture with its noise sigmas and, for URDF robots, the root placement.
pub struct LoadedFixture {
    pub fixture: Fixture,
    pub sigmas: NoiseSigmas,
    pub root_in_world: Option<PoseMmDeg>,
    /// The file it came from (`None` for the built-in one).
    pub path: Option<PathBuf>,
}

/// Everything a data command reads.
pub struct Inputs {
    pub model: Model,
    pub fixture: LoadedFixture,
    pub data: Dataset,
    /// The input files (for [`io::ensure_not_input`]).
    pub files: Vec<PathBuf>,
}

/// The fixture: built-in "paper", else a fixture TOML file.
pub fn load_fixture(args: &FixtureArgs) -> Result<LoadedFixture> {
    let path = Path::new(&args.fixture);
    if args.fixture == "paper" && !path.is_file() {
        return Ok(LoadedFixture {
            fixture: samples::paper_fixture(),
            sigmas: NoiseSigmas::default(),
            root_in_world: None,
            path: None,
        });
    }
    if !path.is_file() && !args.fixture.ends_with(".toml") {
        bail!(
            "--fixture {:?}: no such file, and not the built-in fixture \"paper\"",
            args.fixture
        );
    }
    let file = io::load_fixture(path)?;
    Ok(LoadedFixture {
        fixture: file.fixture,
        sigmas: file.sigmas,
        root_in_world: file.root_in_world,
        path: Some(path.to_path_buf()),
    })
}

/// The model: a built-in name, a `.urdf` file (placed by the fixture's `root_in_world`), or a
/// model TOML file. Returns the files it read (a URDF's scales side file among them).
pub fn load_model(args: &ModelArgs, fixture: &LoadedFixture) -> Result<(Model, Vec<PathBuf>)> {
    let path = Path::new(&args.model);
    let is_urdf = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("urdf"));
    if (args.base_link.is_some() || args.tip_link.is_some()) && !is_urdf {
        bail!("--base-link and --tip-link apply to a .urdf --model only");
    }
    if is_urdf {
        let options = ImportOptions {
            base_link: args.base_link.clone(),
            tip_link: args.tip_link.clone(),
            root_in_world: fixture
                .root_in_world
                .map(|p| p.to_array())
                .unwrap_or([0.0; 6]),
            ..ImportOptions::default()
        };
        options.validate()?;
        let mut import = urdf::read_urdf(path, &options)?;
        let side = scales_toml::scales_path(path);
        let mut files = vec![path.to_path_buf()];
        if side.is_file() {
            let list = scales_toml::read_scales(&side)?;
            scales_toml::apply_scales(&mut import.model, &list, &side)?;
            eprintln!("note: applied encoder scales from {}", side.display());
            files.push(side);
        }
        return Ok((import.model, files));
    }
    if path.is_file() {
        return Ok((io::load_model(path)?, vec![path.to_path_buf()]));
    }
    if let Some(m) = samples::model(&args.model) {
        return Ok((m, Vec::new()));
    }
    if args.model.ends_with(".toml") || args.model.contains(std::path::MAIN_SEPARATOR) {
        // Let the loader say what is wrong with the path.
        return Ok((io::load_model(path)?, vec![path.to_path_buf()]));
    }
    bail!(
        "--model {:?}: not a file, and not a built-in model ({})",
        args.model,
        samples::MODEL_NAMES.join(", ")
    )
}

/// Prints reader warnings to stderr: the first few in full, then a count.
/// `not_listed` counts warnings the reader found but did not list.
pub fn print_warnings(warnings: &[Warning], not_listed: usize) {
    for w in warnings.iter().take(MAX_WARNINGS_SHOWN) {
        eprintln!("warning: {w}");
    }
    let more = warnings.len().saturating_sub(MAX_WARNINGS_SHOWN) + not_listed;
    if more > 0 {
        eprintln!("warning: ... and {more} more warnings like these");
    }
}

/// Loads the fixture, the model and the measurement CSV.
pub fn load_inputs(args: &DataArgs) -> Result<Inputs> {
    let mut fixture = load_fixture(&args.fixture)?;
    if let Some(text) = &args.sigma {
        apply_sigmas(&mut fixture.sigmas, text)?;
    }
    let (model, model_path) = load_model(&args.model, &fixture)?;
    let loaded = io::load_dataset(&args.data, &model, &fixture.fixture, &CsvOptions::default())?;
    print_warnings(&loaded.warnings, loaded.warnings_not_listed);
    let mut files: Vec<PathBuf> = vec![args.data.clone()];
    files.extend(model_path);
    files.extend(fixture.path.clone());
    Ok(Inputs {
        model,
        fixture,
        data: loaded.value,
        files,
    })
}

/// Overrides noise sigmas from `--sigma KEY=VALUE,...`.
fn apply_sigmas(sigmas: &mut NoiseSigmas, text: &str) -> Result<()> {
    for (key, v) in parse_key_values("--sigma", text)? {
        if v <= 0.0 {
            bail!("--sigma: {key} must be positive, got {v}");
        }
        match key.as_str() {
            "ballbar_mm" => sigmas.ballbar_mm = v,
            "position_mm" => sigmas.position_mm = v,
            "pose_position_mm" => sigmas.pose_position_mm = v,
            "pose_orientation_deg" => sigmas.pose_orientation_deg = v,
            _ => bail!(
                "--sigma: unknown key {key:?}; keys: ballbar_mm, position_mm, pose_position_mm, \
                 pose_orientation_deg"
            ),
        }
    }
    Ok(())
}

/// Splits a comma-separated list of names, dropping blanks.
pub fn split_names(list: &[String]) -> Vec<String> {
    list.iter()
        .flat_map(|s| s.split(','))
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(str::to_string)
        .collect()
}

/// Checks that every name is one of `known` (the problem's unknowns), naming the option.
pub fn check_names(option: &str, names: &[String], known: &[String]) -> Result<()> {
    for name in names {
        if !known.iter().any(|k| k == name) {
            bail!(
                "{option}: unknown parameter {name:?}; names look like L3.x, L2.beta, J2.offset, \
                 J6.scale, bar460.offset (`kincal model show MODEL` lists a model's)"
            );
        }
    }
    Ok(())
}

/// Refuses outputs that are inputs or that name the same file twice.
pub fn check_outputs(outputs: &[&Path], inputs: &[PathBuf]) -> Result<()> {
    for (k, out) in outputs.iter().enumerate() {
        io::ensure_not_input(out, inputs)?;
        if outputs[..k].iter().any(|o| io::same_file(o, out)) {
            bail!("{} is given as two different outputs", out.display());
        }
    }
    Ok(())
}

/// Parses `key=value,key=value` into pairs of a key and a finite number.
pub fn parse_key_values(option: &str, text: &str) -> Result<Vec<(String, f64)>> {
    text.split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|item| {
            let (key, value) = item
                .split_once('=')
                .with_context(|| format!("{option}: {item:?} is not KEY=VALUE"))?;
            let v: f64 = value
                .trim()
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite())
                .with_context(|| format!("{option}: {key}: {value:?} is not a finite number"))?;
            Ok((key.trim().to_string(), v))
        })
        .collect()
}

/// An error that ends the program with a chosen exit code after printing its message.
#[derive(Debug)]
pub struct ExitWith {
    pub code: u8,
    pub message: String,
}

impl fmt::Display for ExitWith {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for ExitWith {}

/// Writes `text` to stdout through a lock. A closed pipe (`kincal ... | head`) comes back as an
/// `io::Error` of kind `BrokenPipe`, which `main` turns into a quiet exit.
pub fn emit(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()?;
    Ok(())
}

/// `value` as a pretty JSON document of kind `kind` (`{"schema": "kincal.<kind>/1", ...}`),
/// with a trailing newline.
pub fn json_document<T: serde::Serialize + ?Sized>(kind: &str, value: &T) -> Result<String> {
    let mut s = serde_json::to_string_pretty(&Versioned::new(kind, value))?;
    s.push('\n');
    Ok(s)
}

/// Writes `value` to stdout as a JSON document of kind `kind` ([`json_document`]).
pub fn emit_json<T: serde::Serialize + ?Sized>(kind: &str, value: &T) -> Result<()> {
    emit(&json_document(kind, value)?)
}

/// Whether an error chain holds a broken-pipe write error.
pub fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|e| {
        e.downcast_ref::<std::io::Error>()
            .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// `v` with enough digits for a table column: fixed for ordinary sizes, scientific otherwise.
pub fn num(v: f64, decimals: usize) -> String {
    if v == 0.0 || (1e-3..1e7).contains(&v.abs()) {
        format!("{v:.decimals$}")
    } else {
        format!("{v:.3e}")
    }
}
