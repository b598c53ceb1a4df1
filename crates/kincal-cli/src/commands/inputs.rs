//! Shared pieces of the data commands (`simulate`, `calibrate`, `validate`, `identifiability`):
//! loading `--model`, `--fixture` and `--data` with their warnings on stderr, parameter-name
//! lists, and printing to stdout without panicking on a closed pipe.

use kincal::measure::stations::{Stations, StationsSpec};
use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use kincal::io::json::Versioned;
use kincal::io::scales_toml;
use kincal::io::urdf::{self, ImportOptions};
use kincal::io::{self, CsvOptions, PoseMmDeg, Warning};
use kincal::{Chain, Dataset, Fixture, Model, NoiseSigmas, samples};

/// Warnings printed one by one before the rest are only counted.
const MAX_WARNINGS_SHOWN: usize = 10;

/// Where a URDF's serial chain starts and ends: the same flags on every command that reads a
/// model. They apply to every URDF the command reads (`--model`, `--reference`, `--nominal`, a
/// source URDF); built-in and TOML models ignore them.
#[derive(Args, Debug, Clone, Default)]
pub struct ChainArgs {
    /// URDF only: the link the chain starts from (default: the URDF's root link).
    #[arg(long, alias = "base")]
    pub base_link: Option<String>,
    /// URDF only: the link whose frame is the end-point frame (default: the one leaf).
    #[arg(long, alias = "tip")]
    pub tip_link: Option<String>,
}

/// `--model` and, for a URDF, where its chain starts and ends.
#[derive(Args, Debug, Clone)]
pub struct ModelArgs {
    /// The robot: a built-in model name (puma560), a model TOML file, or a URDF file (.urdf).
    #[arg(long, default_value = "puma560")]
    pub model: String,
    #[command(flatten)]
    pub chain: ChainArgs,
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
    /// Stations, sockets and unknown fixture points the file declares.
    pub stations: StationsSpec,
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
            stations: StationsSpec::default(),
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
        stations: file.stations,
        path: Some(path.to_path_buf()),
    })
}

/// A loaded model, the files it came from and, for a URDF, the import with its link names.
pub struct LoadedModel {
    pub model: Model,
    pub files: Vec<PathBuf>,
    pub urdf: Option<(PathBuf, urdf::UrdfImport)>,
}

/// Whether a model spec names a URDF file.
pub fn is_urdf(spec: &str) -> bool {
    Path::new(spec)
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("urdf"))
}

/// The import options for a URDF: the chain flags and the base link's place in the world.
pub fn urdf_options(chain: &ChainArgs, root_in_world: [f64; 6]) -> Result<ImportOptions> {
    let options = ImportOptions {
        base_link: chain.base_link.clone(),
        tip_link: chain.tip_link.clone(),
        root_in_world,
        ..ImportOptions::default()
    };
    options.validate()?;
    Ok(options)
}

/// Refuses `--base-link`/`--tip-link` when none of the models the command reads is a URDF.
pub fn check_chain_used(chain: &ChainArgs, specs: &[&str]) -> Result<()> {
    if (chain.base_link.is_some() || chain.tip_link.is_some()) && !specs.iter().any(|s| is_urdf(s))
    {
        bail!("--base-link and --tip-link apply to a .urdf model, and none is given");
    }
    Ok(())
}

/// Any model kincal reads: a built-in name, a `.urdf` file (its chain chosen by `chain`, its base
/// link at `root_in_world`, its scales side file applied when present), or a model TOML file.
pub fn load_model_spec(
    spec: &str,
    chain: &ChainArgs,
    root_in_world: [f64; 6],
) -> Result<LoadedModel> {
    let path = Path::new(spec);
    if is_urdf(spec) {
        let options = urdf_options(chain, root_in_world)?;
        let mut import = urdf::read_urdf(path, &options)?;
        let side = scales_toml::scales_path(path);
        let mut files = vec![path.to_path_buf()];
        let model_import = import.clone();
        if side.is_file() {
            let list = scales_toml::read_scales(&side)?;
            scales_toml::apply_scales(&mut import.model, &list, &side)?;
            eprintln!("note: applied encoder scales from {}", side.display());
            files.push(side);
        }
        return Ok(LoadedModel {
            model: import.model,
            files,
            urdf: Some((path.to_path_buf(), model_import)),
        });
    }
    let toml = |path: &Path| -> Result<LoadedModel> {
        Ok(LoadedModel {
            model: io::load_model(path)?,
            files: vec![path.to_path_buf()],
            urdf: None,
        })
    };
    if path.is_file() {
        return toml(path);
    }
    if let Some(m) = samples::model(spec) {
        return Ok(LoadedModel {
            model: m,
            files: Vec::new(),
            urdf: None,
        });
    }
    if spec.ends_with(".toml") || spec.contains(std::path::MAIN_SEPARATOR) {
        // Let the loader say what is wrong with the path.
        return toml(path);
    }
    bail!(
        "model {spec:?}: not a file, and not a built-in model ({})",
        samples::MODEL_NAMES.join(", ")
    )
}

/// The fixture's placement of a URDF base link in the world (zero without one).
pub fn root_in_world(fixture: &LoadedFixture) -> [f64; 6] {
    fixture
        .root_in_world
        .map(|p| p.to_array())
        .unwrap_or([0.0; 6])
}

/// `--model` placed by the fixture: the model and the files it read (a URDF's scales side file
/// among them).
pub fn load_model(args: &ModelArgs, fixture: &LoadedFixture) -> Result<(Model, Vec<PathBuf>)> {
    load_model_among(args, fixture, &[])
}

/// [`load_model`] for a command that also reads the models `others` (the chain flags may be
/// meant for one of those).
pub fn load_model_among(
    args: &ModelArgs,
    fixture: &LoadedFixture,
    others: &[&str],
) -> Result<(Model, Vec<PathBuf>)> {
    let mut specs = vec![args.model.as_str()];
    specs.extend_from_slice(others);
    check_chain_used(&args.chain, &specs)?;
    let loaded = load_model_spec(&args.model, &args.chain, root_in_world(fixture))?;
    if loaded.urdf.is_none()
        && let (Some(_), Some(fx)) = (&fixture.root_in_world, &fixture.path)
    {
        bail!(
            "--fixture {}: its [root_in_world] places a URDF robot's base link, but --model {} \
             is a kincal model, whose first link ([[link]] 1) places its base in the world: \
             move the placement into that link, or remove [root_in_world]",
            fx.display(),
            args.model
        );
    }
    Ok((loaded.model, loaded.files))
}

/// Refuses an output whose suffix is not one of `suffixes` (lower case, without the dot):
/// `calibrate --out x.urdf` would otherwise write TOML into a file named `.urdf`.
pub fn require_suffix(option: &str, path: &Path, suffixes: &[&str], writes: &str) -> Result<()> {
    // `-` (stdout) has no suffix; the output check says why it is refused.
    if path == Path::new("-") {
        kincal::io::check_output(path)?;
        return Ok(());
    }
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    if ext.as_deref().is_some_and(|e| suffixes.contains(&e)) {
        return Ok(());
    }
    let want: Vec<String> = suffixes.iter().map(|s| format!(".{s}")).collect();
    bail!(
        "{option} {}: this writes {writes}; name the file {}",
        path.display(),
        want.join(" or ")
    )
}

/// Warns on stderr when the robot's base (joint 1's origin) stands on the fixture: a robot
/// placed there (a URDF without `[root_in_world]` sits on chuck 1) gives readings no real cell
/// could, and a calibration that starts far from the truth.
pub fn warn_placement(model: &Model, fixture: &Fixture) {
    let base = Chain::new(model).base_world_mm();
    if let Some(p) = fixture.base_placement(&base)
        && p.inside_fixture
    {
        eprintln!(
            "warning: the robot's base (joint 1 at x {} y {} z {} mm in the world frame) stands \
             inside the fixture, {} mm from chuck {}: place it with the model's first link, or \
             for a URDF with [root_in_world] in the fixture TOML (docs/formats.md)",
            fixed(p.base_world_mm[0], 1),
            fixed(p.base_world_mm[1], 1),
            fixed(p.base_world_mm[2], 1),
            fixed(p.nearest_chuck_distance_mm, 1),
            p.nearest_chuck + 1
        );
    }
}

/// Prints reader warnings to stderr: the first few in full, then a count.
/// `not_listed` counts warnings the reader found but did not list.
pub fn print_warnings(warnings: &[Warning], not_listed: usize) {
    use std::fmt::Write as _;
    // One write: stderr is unbuffered, and a warning's parts would be a system call each.
    let mut text = String::new();
    for w in warnings.iter().take(MAX_WARNINGS_SHOWN) {
        let _ = writeln!(text, "warning: {w}");
    }
    let more = warnings.len().saturating_sub(MAX_WARNINGS_SHOWN) + not_listed;
    if more > 0 {
        let _ = writeln!(text, "warning: ... and {more} more warnings like these");
    }
    eprint!("{text}");
}

/// Loads the fixture, the model and the measurement CSV.
pub fn load_inputs(args: &DataArgs) -> Result<Inputs> {
    load_inputs_among(args, &[])
}

/// [`load_inputs`] for a command that also reads the models `others`.
pub fn load_inputs_among(args: &DataArgs, others: &[&str]) -> Result<Inputs> {
    load_inputs_showing(args, others, &indicatif::ProgressBar::hidden())
}

/// How the commands read measurement CSVs: files of 1 MB or more in blocks on the worker pool
/// when it has more than one thread (at 10^5 readings on 2 cores, 12 % of `calibrate`'s wall).
pub(crate) fn csv_options() -> CsvOptions {
    CsvOptions {
        parallel: rayon::current_num_threads() > 1,
        ..CsvOptions::default()
    }
}

/// [`load_inputs_among`] while `bar` shows progress: its warnings print with the bar set aside.
pub fn load_inputs_showing(
    args: &DataArgs,
    others: &[&str],
    bar: &indicatif::ProgressBar,
) -> Result<Inputs> {
    let mut fixture = load_fixture(&args.fixture)?;
    if let Some(text) = &args.sigma {
        apply_sigmas(&mut fixture.sigmas, text)?;
    }
    let (model, model_path) = load_model_among(&args.model, &fixture, others)?;
    warn_placement(&model, &fixture.fixture);
    let loaded = io::load_dataset(&args.data, &model, &fixture.fixture, &csv_options())?;
    bar.suspend(|| print_warnings(&loaded.warnings, loaded.warnings_not_listed));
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
pub fn apply_sigmas(sigmas: &mut NoiseSigmas, text: &str) -> Result<()> {
    let pairs = parse_key_values("--sigma", text)?;
    for (k, (key, v)) in pairs.iter().enumerate() {
        let (key, v) = (key.clone(), *v);
        if pairs[..k].iter().any(|(other, _)| *other == key) {
            bail!("--sigma: {key} is given twice");
        }
        if !NoiseSigmas::in_range(v) {
            let (lo, hi) = NoiseSigmas::RANGE;
            bail!(
                "--sigma: {key} = {v} is outside the accepted range [{lo:e}, {hi:e}] (mm or deg)"
            );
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

/// Checks that every name is one of `known` (the problem's unknowns; `L2.alpha` names the
/// unknown `L2.rz`), naming the option.
pub fn check_names(option: &str, names: &[String], known: &[String]) -> Result<()> {
    for name in names {
        let own = kincal::model::chart::canonical_name(name);
        if !known.contains(&own) {
            bail!(
                "{option}: unknown parameter {name:?}; names look like L3.x, L2.rz (or L2.alpha), \
                 J2.offset, J6.scale, bar460.offset (`kincal model show MODEL` lists a model's)"
            );
        }
    }
    Ok(())
}

/// Refuses outputs that are inputs, that name the same file twice, or that cannot be written
/// ([`io::check_output`]: not a regular file, no such directory), before any work is done.
pub fn check_outputs(outputs: &[&Path], inputs: &[PathBuf]) -> Result<()> {
    for (k, out) in outputs.iter().enumerate() {
        io::check_output(out)?;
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
    let mut out = Vec::new();
    let mut ser = serde_json::Serializer::with_formatter(&mut out, UnsignedZeros::default());
    serde::Serialize::serialize(&Versioned::new(kind, value), &mut ser)?;
    let mut s = String::from_utf8(out)?;
    s.push('\n');
    Ok(s)
}

/// serde_json's pretty printer with every `-0` written `0`: a negative zero is an artefact of
/// arithmetic, not a figure.
#[derive(Default)]
struct UnsignedZeros(serde_json::ser::PrettyFormatter<'static>);

impl serde_json::ser::Formatter for UnsignedZeros {
    fn write_f64<W: ?Sized + std::io::Write>(&mut self, w: &mut W, v: f64) -> std::io::Result<()> {
        self.0.write_f64(w, v + 0.0)
    }
    fn write_f32<W: ?Sized + std::io::Write>(&mut self, w: &mut W, v: f32) -> std::io::Result<()> {
        self.0.write_f32(w, v + 0.0)
    }
    fn begin_array<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.begin_array(w)
    }
    fn end_array<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.end_array(w)
    }
    fn begin_array_value<W: ?Sized + std::io::Write>(
        &mut self,
        w: &mut W,
        first: bool,
    ) -> std::io::Result<()> {
        self.0.begin_array_value(w, first)
    }
    fn end_array_value<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.end_array_value(w)
    }
    fn begin_object<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.begin_object(w)
    }
    fn end_object<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.end_object(w)
    }
    fn begin_object_key<W: ?Sized + std::io::Write>(
        &mut self,
        w: &mut W,
        first: bool,
    ) -> std::io::Result<()> {
        self.0.begin_object_key(w, first)
    }
    fn begin_object_value<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.begin_object_value(w)
    }
    fn end_object_value<W: ?Sized + std::io::Write>(&mut self, w: &mut W) -> std::io::Result<()> {
        self.0.end_object_value(w)
    }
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
        fixed(v, decimals)
    } else {
        format!("{v:.3e}")
    }
}

/// The stations of the inputs, when the fixture declares any or the data name stations or
/// sockets: unknown frames and sockets started in closed form from `model` (the nominal one).
pub fn build_stations(inputs: &Inputs, model: &Model) -> Result<Option<Stations>> {
    let uses = inputs.data.has_stations()
        || inputs.data.readings().iter().any(|r| {
            matches!(
                r.observation,
                kincal::Observation::Socket { .. } | kincal::Observation::Distance { .. }
            )
        });
    let spec = &inputs.fixture.stations;
    if spec.is_empty() && !uses {
        return Ok(None);
    }
    let fx = &inputs.fixture.fixture;
    let mut stations = spec
        .for_data(&inputs.data, fx.chucks_mm.len(), fx.spheres_mm.len())
        .map_err(|e| anyhow::anyhow!("stations: {e}"))?;
    kincal::solve::start::closed_form_starts(model, fx, &inputs.data, &mut stations);
    Ok(Some(stations))
}

/// `v` with `decimals` decimals, never `-0.000`: a value that rounds to zero prints unsigned.
/// `v` with at most `decimals` decimals and no trailing zeros (`89.99999999971945` -> `90`,
/// `-572.3000000000001` -> `-572.3`), never `-0`: for tables, where the file keeps every digit.
pub fn trimmed(v: f64, decimals: usize) -> String {
    let text = fixed(v, decimals);
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

pub fn fixed(v: f64, decimals: usize) -> String {
    let text = format!("{v:.decimals$}");
    match text.strip_prefix('-') {
        Some(rest) if rest.bytes().all(|b| b == b'0' || b == b'.') => rest.to_string(),
        _ => text,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trimmed_numbers_drop_zeros_and_never_read_minus_zero() {
        assert_eq!(trimmed(89.99999999971945, 6), "90");
        assert_eq!(trimmed(-572.3000000000001, 6), "-572.3");
        assert_eq!(trimmed(-1e-12, 6), "0");
        assert_eq!(trimmed(-0.0, 6), "0");
        assert_eq!(trimmed(1500.0, 6), "1500");
        assert_eq!(trimmed(0.0012345678, 6), "0.001235");
    }

    #[test]
    fn json_documents_hold_no_negative_zero() {
        let doc =
            json_document("test", &serde_json::json!({"a": -0.0, "b": [-0.0, -1.5]})).unwrap();
        assert!(!doc.contains("-0"), "{doc}");
        assert!(doc.contains("-1.5"), "{doc}");
    }

    #[test]
    fn negative_zero_and_tiny_negatives_print_unsigned() {
        assert_eq!(fixed(-0.0, 4), "0.0000");
        assert_eq!(fixed(-1e-9, 3), "0.000");
        assert_eq!(fixed(-0.0006, 3), "-0.001");
        assert_eq!(num(-0.0, 2), "0.00");
        assert_eq!(num(-2.5, 1), "-2.5");
    }
}
