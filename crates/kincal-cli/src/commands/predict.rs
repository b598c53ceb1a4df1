//! `kincal predict`: how accurate a plan will make the robot, before the robot moves. Also the
//! region and prediction rendering `kincal plan` shares.

use std::fmt::Write as _;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use kincal::cell::plan::{self, Plan, PlanOptions};
use kincal::cell::predict::{self, Prediction, Region, plate_centre_mm};
use kincal::io::plan_csv::read_plan_csv;
use kincal::{Fixture, Model, NoiseSigmas, Problem};

use super::inputs::{
    FixtureArgs, ModelArgs, apply_sigmas, check_outputs, emit, emit_json, load_fixture, load_model,
};
use crate::plots;

#[derive(Args)]
pub struct PredictArgs {
    /// The plan CSV (from `kincal plan`).
    #[arg(long)]
    plan: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    fixture: FixtureArgs,
    /// Where the accuracy matters: `plan` (its own data points), `shells:BAR` (the default shell
    /// grid on bar BAR, e.g. shells:bar610), `random:N` (N configurations within the limits, the
    /// plate above the table), or a plan CSV whose data points to use.
    #[arg(long, default_value = "plan")]
    region: String,
    /// Seed of a random region.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Noise sigmas overriding the fixture's: KEY=VALUE,... (ballbar_mm, ...).
    #[arg(long)]
    sigma: Option<String>,
    /// Write the figure (predicted error map and histogram) as STEM.png and STEM.svg.
    #[arg(long)]
    figure: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// Reads a plan CSV.
pub fn load_plan(path: &Path, model: &Model, fixture: &Fixture) -> Result<Plan> {
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    Ok(read_plan_csv(
        BufReader::new(file),
        &path.display().to_string(),
        model,
        fixture,
    )?)
}

/// The region named by `--region` (see [`PredictArgs`]); `own` is the plan the `plan` keyword
/// means.
pub fn parse_region(
    text: &str,
    own: &Plan,
    model: &Model,
    fixture: &Fixture,
    seed: u64,
) -> Result<Region> {
    let point = plate_centre_mm(fixture);
    if text == "plan" {
        return Ok(Region::from_plan(own, point));
    }
    if let Some(bar) = text.strip_prefix("shells:") {
        let Some(b) = fixture.bar_index(bar) else {
            bail!("--region shells:{bar}: no such bar in the fixture");
        };
        let opts = PlanOptions {
            bar: b,
            ..PlanOptions::default()
        };
        let (shells, _) = plan::plan_shells(model, fixture, &opts)?;
        return Ok(Region::from_plan(&shells, point));
    }
    if let Some(n) = text.strip_prefix("random:") {
        let n: usize = n
            .parse()
            .ok()
            .filter(|&n| n > 0)
            .with_context(|| format!("--region random:N: {n:?} is not a positive count"))?;
        return Ok(Region::random(model, fixture, n, 20.0, point, seed));
    }
    let path = Path::new(text);
    if !path.is_file() {
        bail!("--region {text:?}: not plan, shells:BAR, random:N or a plan CSV file");
    }
    Ok(Region::from_plan(&load_plan(path, model, fixture)?, point))
}

/// The prediction of `plan` over `region`.
pub fn predict_plan(
    model: &Model,
    fixture: &Fixture,
    sigmas: NoiseSigmas,
    plan: &Plan,
    region: &Region,
) -> Result<Prediction> {
    let data = predict::plan_dataset(model, fixture, plan)?;
    let problem = Problem::new(model, fixture, &data, sigmas);
    Ok(predict::predict(&problem, region)?)
}

/// The prediction as text lines.
pub fn render(s: &mut String, p: &Prediction, sigmas: &NoiseSigmas, region: &str) -> Result<()> {
    let o = &p.observability;
    writeln!(
        s,
        "observability ({} readings, {} identified; column-scaled Jacobian): O1 (geometric mean) {:.4e}, O3 (smallest) {:.4e}, O4 (noise amplification) {:.4e}, condition number {:.4e}",
        p.readings,
        o.identified,
        o.o1_geometric_mean,
        o.o3_smallest,
        o.o4_noise_amplification,
        o.condition_number
    )?;
    writeln!(
        s,
        "predicted 1-sigma end-point error over {} configurations ({region}; ball-bar sigma {} mm): RMS {:.4} mm, p95 {:.4} mm, max {:.4} mm",
        p.points.len(),
        sigmas.ballbar_mm,
        p.rms_mm,
        p.p95_mm,
        p.max_mm
    )?;
    if p.undetermined > 0 {
        writeln!(
            s,
            "note: {} direction(s) of the free set are not determined by this plan; the prediction leaves them out",
            p.undetermined
        )?;
    }
    Ok(())
}

/// Draws the prediction figure.
pub fn figure(stem: &Path, p: &Prediction, title: &str) -> Result<Vec<PathBuf>> {
    let positions: Vec<[f64; 3]> = p.points.iter().map(|q| q.position_mm).collect();
    let sigma: Vec<f64> = p.points.iter().map(|q| q.sigma_mm).collect();
    plots::predicted_error(stem, &positions, &sigma, title)
}

pub fn run(args: PredictArgs) -> Result<()> {
    let mut loaded = load_fixture(&args.fixture)?;
    if let Some(text) = &args.sigma {
        apply_sigmas(&mut loaded.sigmas, text)?;
    }
    let (model, model_files) = load_model(&args.model, &loaded)?;
    let mut inputs: Vec<PathBuf> = model_files;
    inputs.push(args.plan.clone());
    inputs.extend(loaded.path.clone());
    if let Some(stem) = &args.figure {
        let (png, svg) = (stem.with_extension("png"), stem.with_extension("svg"));
        check_outputs(&[png.as_path(), svg.as_path()], &inputs)?;
    }
    let fixture = &loaded.fixture;
    let plan = load_plan(&args.plan, &model, fixture)?;
    let region = parse_region(&args.region, &plan, &model, fixture, args.seed)?;
    let p = predict_plan(&model, fixture, loaded.sigmas, &plan, &region)?;
    let mut written = Vec::new();
    if let Some(stem) = &args.figure {
        written = figure(
            stem,
            &p,
            &format!("{}: predicted end-point error", args.plan.display()),
        )?;
    }
    if args.json {
        return emit_json("prediction", &p);
    }
    let mut s = String::new();
    render(&mut s, &p, &loaded.sigmas, &args.region)?;
    for f in written {
        writeln!(s, "wrote {}", f.display())?;
    }
    emit(&s)
}
