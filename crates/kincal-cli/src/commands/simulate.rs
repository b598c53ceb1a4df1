//! `kincal simulate`: a seeded "true" robot (the model perturbed within tolerances) driven
//! through a plan, or through random configurations, writing the ball-bar readings as a
//! measurement CSV and the truth as a model TOML.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use kincal::cell::simulate::{self, NoiseModel, READINGS_SEED_SALT, ToleranceModel};
use kincal::io;
use kincal::io::plan_csv::read_plan_csv;
use serde::Serialize;

use super::inputs::{
    FixtureArgs, ModelArgs, check_outputs, emit, emit_json, load_fixture, load_model,
    parse_key_values, require_suffix, warn_placement,
};

#[derive(Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    fixture: FixtureArgs,
    /// A plan CSV written by `kincal plan`: the robot visits every point, reading at data points.
    #[arg(long, conflicts_with = "random", required_unless_present = "random")]
    plan: Option<PathBuf>,
    /// Instead of a plan: this many readings at random configurations within the joint limits,
    /// pairings round-robin, with no travel check (lengths are whatever the poses give).
    #[arg(long)]
    random: Option<usize>,
    /// With --random: the bar, by name or 1-based index.
    #[arg(long, default_value = "1")]
    bar: String,
    /// Seed of the perturbation and of every noise draw; the same seed gives the same files.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where to write the measurement CSV (atomically; never over an input).
    #[arg(long)]
    out: PathBuf,
    /// Where to write the true (perturbed) model as TOML.
    #[arg(long)]
    truth_out: Option<PathBuf>,
    /// Noise, "none" or KEY=VALUE,... over lvdt_mm (0.02), repeatability_deg (0.02),
    /// backlash_deg (0.004), counts_per_deg (200; 0 = no quantisation),
    /// compliance_deg_per_nmm (off). Unnamed keys keep their defaults.
    #[arg(long)]
    noise: Option<String>,
    /// Manufacturing tolerances (standard deviations), "none" or KEY=VALUE,... over
    /// length_mm (0.5), angle_deg (0.05), encoder_offset (0.05 deg or mm), scale (5e-4).
    #[arg(long)]
    tolerance: Option<String>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// What `simulate` did, for `--json`.
#[derive(Serialize)]
struct SimulateReport {
    model: String,
    seed: u64,
    readings_kept: usize,
    /// Plan indices of data points refused because the true length was out of the bar's travel.
    refused_out_of_travel: Vec<usize>,
    /// With --random: readings whose length lies outside the bar's travel (kept).
    outside_travel_kept: usize,
    noise: NoiseModel,
    tolerance: ToleranceModel,
    /// The true robot's largest length errors: (name, unit, truth - model).
    largest_deviations: Vec<(String, String, f64)>,
    data_file: PathBuf,
    truth_file: Option<PathBuf>,
}

fn parse_noise(text: Option<&str>) -> Result<NoiseModel> {
    let Some(text) = text else {
        return Ok(NoiseModel::default());
    };
    if text.trim() == "none" {
        return Ok(NoiseModel::none());
    }
    let mut n = NoiseModel::default();
    for (key, v) in parse_key_values("--noise", text)? {
        match key.as_str() {
            "lvdt_mm" => n.lvdt_mm = v,
            "repeatability_deg" => n.repeatability_deg = v,
            "backlash_deg" => n.backlash_deg = v,
            "counts_per_deg" => n.counts_per_deg = v,
            "compliance_deg_per_nmm" => n.compliance_deg_per_nmm = Some(v),
            _ => bail!(
                "--noise: unknown key {key:?}; keys: lvdt_mm, repeatability_deg, backlash_deg, \
                 counts_per_deg, compliance_deg_per_nmm"
            ),
        }
    }
    n.validate().map_err(|e| anyhow::anyhow!("--noise: {e}"))?;
    Ok(n)
}

fn parse_tolerance(text: Option<&str>) -> Result<ToleranceModel> {
    let Some(text) = text else {
        return Ok(ToleranceModel::default());
    };
    if text.trim() == "none" {
        return Ok(ToleranceModel {
            length_mm: 0.0,
            angle_deg: 0.0,
            encoder_offset: 0.0,
            scale: 0.0,
        });
    }
    let mut t = ToleranceModel::default();
    for (key, v) in parse_key_values("--tolerance", text)? {
        if v < 0.0 {
            bail!("--tolerance: {key} must not be negative, got {v}");
        }
        match key.as_str() {
            "length_mm" => t.length_mm = v,
            "angle_deg" => t.angle_deg = v,
            "encoder_offset" => t.encoder_offset = v,
            "scale" => t.scale = v,
            _ => bail!(
                "--tolerance: unknown key {key:?}; keys: length_mm, angle_deg, encoder_offset, scale"
            ),
        }
    }
    t.validate()
        .map_err(|e| anyhow::anyhow!("--tolerance: {e}"))?;
    Ok(t)
}

pub fn run(args: SimulateArgs) -> Result<()> {
    require_suffix("--out", &args.out, &["csv"], "measurement CSV")?;
    if let Some(t) = &args.truth_out {
        require_suffix("--truth-out", t, &["toml"], "model TOML")?;
    }
    let noise = parse_noise(args.noise.as_deref())?;
    let tolerance = parse_tolerance(args.tolerance.as_deref())?;
    let fixture = load_fixture(&args.fixture)?;
    let (nominal, model_path) = load_model(&args.model, &fixture)?;
    warn_placement(&nominal, &fixture.fixture);
    let mut inputs: Vec<PathBuf> = Vec::new();
    inputs.extend(model_path);
    inputs.extend(fixture.path.clone());
    inputs.extend(args.plan.clone());
    let mut outputs = vec![args.out.as_path()];
    outputs.extend(args.truth_out.as_deref());
    check_outputs(&outputs, &inputs)?;

    let fx = &fixture.fixture;
    let truth = simulate::perturb(&nominal, &tolerance, args.seed);
    let simulated = simulate_readings(&args, &nominal, &truth, fx, &noise)?;
    if simulated.data.is_empty() {
        bail!(
            "every one of the {} data points fell outside the bar's travel: no readings to write",
            simulated.refused.len()
        );
    }
    write_outputs(&args, &simulated.data, &nominal, &truth, fx)?;
    let report = SimulateReport {
        model: nominal.name().to_string(),
        seed: args.seed,
        readings_kept: simulated.data.len(),
        refused_out_of_travel: simulated.refused,
        outside_travel_kept: simulated.outside_kept,
        noise,
        tolerance,
        largest_deviations: simulate::largest_length_deviations(&nominal, &truth, 5),
        data_file: args.out.clone(),
        truth_file: args.truth_out.clone(),
    };
    if args.json {
        return emit_json("simulation", &report);
    }
    emit(&report_text(&report)?)
}

/// The simulated readings, and what the bar's travel did to them.
struct Simulated {
    data: kincal::Dataset,
    /// Plan indices of data points refused (true length out of the bar's travel).
    refused: Vec<usize>,
    /// With --random: readings outside the bar's travel (kept).
    outside_kept: usize,
}

/// Reads the true robot at the plan's data points (`--plan`) or at `--random N` configurations.
fn simulate_readings(
    args: &SimulateArgs,
    nominal: &kincal::model::Model,
    truth: &kincal::model::Model,
    fx: &kincal::Fixture,
    noise: &NoiseModel,
) -> Result<Simulated> {
    let readings_seed = args.seed ^ READINGS_SEED_SALT;
    match (&args.plan, args.random) {
        (Some(plan_path), _) => {
            let file = std::fs::File::open(plan_path)
                .with_context(|| format!("cannot open the plan {}", plan_path.display()))?;
            let plan = read_plan_csv(
                std::io::BufReader::new(file),
                &plan_path.display().to_string(),
                nominal,
                fx,
            )?;
            if plan.n_data() == 0 {
                bail!("{}: the plan has no data points", plan_path.display());
            }
            super::plan::warn_arm_interference(
                nominal,
                fx,
                &plan,
                &plan_path.display().to_string(),
            );
            let run = simulate::simulate(truth, fx, &plan, noise, readings_seed)?;
            Ok(Simulated {
                data: run.data,
                refused: run.out_of_travel,
                outside_kept: 0,
            })
        }
        (None, Some(n)) => {
            if n == 0 {
                bail!("--random: need at least 1 reading");
            }
            let most = super::benchmark::MAX_READINGS;
            if n > most {
                bail!("--random {n} is above the limit of {most} readings");
            }
            let bar = bar_index(fx, &args.bar)?;
            let data = simulate::random_ballbar_dataset(truth, fx, bar, n, noise, readings_seed)?;
            let outside_kept = simulate::readings_outside_travel(&data, fx);
            Ok(Simulated {
                data,
                refused: Vec::new(),
                outside_kept,
            })
        }
        (None, None) => bail!("give --plan PLAN.csv or --random N"),
    }
}

/// `--bar`: a bar's name, or its 1-based number.
fn bar_index(fx: &kincal::Fixture, bar: &str) -> Result<usize> {
    Ok(match fx.bar_index(bar) {
        Some(b) => b,
        None => match bar.parse::<usize>() {
            Ok(k) if k >= 1 && k <= fx.bars.len() => k - 1,
            _ => bail!(
                "--bar {:?}: the fixture's bars are {}",
                bar,
                fx.bars
                    .iter()
                    .map(|b| b.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        },
    })
}

/// Writes the data CSV and the truth TOML: both files or neither (a stale truth beside new data
/// would mislead).
fn write_outputs(
    args: &SimulateArgs,
    data: &kincal::Dataset,
    nominal: &kincal::model::Model,
    truth: &kincal::model::Model,
    fx: &kincal::Fixture,
) -> Result<()> {
    let csv = io::write_dataset(data, nominal, fx).map_err(|mut e| {
        e.path = args.out.clone();
        e
    })?;
    let truth_toml = io::model_to_toml(truth);
    let mut files: Vec<(&Path, &[u8])> = vec![(args.out.as_path(), csv.as_bytes())];
    if let Some(t) = &args.truth_out {
        files.push((t.as_path(), truth_toml.as_bytes()));
    }
    io::write_all_atomic(&files)?;
    Ok(())
}

/// The report as text.
fn report_text(report: &SimulateReport) -> Result<String> {
    let (noise, tolerance) = (&report.noise, &report.tolerance);
    let mut s = String::new();
    writeln!(
        s,
        "simulated {} (perturbed, seed {}): {} readings kept, {} refused (true length outside the bar's travel)",
        report.model,
        report.seed,
        report.readings_kept,
        report.refused_out_of_travel.len()
    )?;
    if report.outside_travel_kept > 0 {
        writeln!(
            s,
            "note: --random draws configurations without a travel check; {} readings lie outside the bar's travel (kept; the reader will warn)",
            report.outside_travel_kept
        )?;
    }
    writeln!(
        s,
        "noise: LVDT {} mm, repeatability {} deg, backlash {} deg, {} counts/deg{}",
        noise.lvdt_mm,
        noise.repeatability_deg,
        noise.backlash_deg,
        noise.counts_per_deg,
        match noise.compliance_deg_per_nmm {
            Some(k) => format!(", compliance {k} deg/(N mm)"),
            None => String::new(),
        }
    )?;
    writeln!(
        s,
        "tolerances (1 sigma): lengths {} mm, angles {} deg, encoder offsets {}, scales {}",
        tolerance.length_mm, tolerance.angle_deg, tolerance.encoder_offset, tolerance.scale
    )?;
    let largest: Vec<String> = report
        .largest_deviations
        .iter()
        .map(|(n, u, d)| format!("{n} {d:+.3} {u}"))
        .collect();
    if !largest.is_empty() {
        writeln!(
            s,
            "largest length errors of the truth: {}",
            largest.join(", ")
        )?;
    }
    writeln!(s, "wrote {}", report.data_file.display())?;
    if let Some(t) = &report.truth_file {
        writeln!(s, "wrote {} (the true model)", t.display())?;
    }
    Ok(s)
}
