//! `kincal plan`: plan the ball-bar shells off-line and write the plan as CSV.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use kincal::cell::plan::{Pairing, PlanOptions, linspace, plan_shells};
use kincal::io;
use kincal::io::plan_csv::write_plan_csv;

use super::inputs::{
    FixtureArgs, ModelArgs, check_outputs, emit, emit_json, load_fixture, load_model,
};

#[derive(Args)]
pub struct PlanArgs {
    /// Where to write the plan CSV (written atomically: a temporary file, then a rename).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    fixture: FixtureArgs,
    /// Bar: its name (bar460, bar610 in the paper fixture) or 1-based index in the fixture.
    #[arg(long, default_value = "bar460")]
    bar: String,
    /// Latitudes as MIN,MAX,COUNT (deg above the table).
    #[arg(long, default_value = "12,72,7")]
    latitudes: String,
    /// Longitudes as MIN,MAX,COUNT (deg about world z from +x; the robot sits at -x).
    #[arg(long, default_value = "120,240,15")]
    longitudes: String,
    /// Pairings as CHUCK-SPHERE pairs, 1-based, comma-separated (e.g. 1-1,2-3); default all 9.
    #[arg(long)]
    pairings: Option<String>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

fn parse_grid(s: &str, what: &str) -> Result<Vec<f64>> {
    let v: Vec<&str> = s.split(',').map(str::trim).collect();
    if v.len() != 3 {
        bail!("--{what} expects MIN,MAX,COUNT, got {s:?}");
    }
    let a: f64 = v[0]
        .parse()
        .with_context(|| format!("--{what}: MIN {:?}", v[0]))?;
    let b: f64 = v[1]
        .parse()
        .with_context(|| format!("--{what}: MAX {:?}", v[1]))?;
    let n: usize = v[2]
        .parse()
        .with_context(|| format!("--{what}: COUNT {:?}", v[2]))?;
    Ok(linspace(a, b, n))
}

fn parse_pairings(s: &str) -> Result<Vec<Pairing>> {
    s.split(',')
        .map(|p| {
            let (c, sp) = p
                .trim()
                .split_once('-')
                .with_context(|| format!("--pairings: {p:?} is not CHUCK-SPHERE"))?;
            let c: usize = c
                .parse()
                .with_context(|| format!("--pairings: chuck {c:?}"))?;
            let sp: usize = sp
                .parse()
                .with_context(|| format!("--pairings: sphere {sp:?}"))?;
            if c == 0 || sp == 0 {
                bail!("--pairings: chucks and spheres are numbered from 1");
            }
            Ok(Pairing {
                chuck: c - 1,
                sphere: sp - 1,
            })
        })
        .collect()
}

pub fn run(args: PlanArgs) -> Result<()> {
    let loaded = load_fixture(&args.fixture)?;
    let (model, model_file) = load_model(&args.model, &loaded)?;
    let inputs: Vec<PathBuf> = model_file.into_iter().chain(loaded.path.clone()).collect();
    check_outputs(&[args.out.as_path()], &inputs)?;
    let fixture = loaded.fixture;
    let bar = match fixture.bar_index(&args.bar) {
        Some(b) => b,
        None => match args.bar.parse::<usize>() {
            Ok(k) if k >= 1 && k <= fixture.bars.len() => k - 1,
            _ => bail!(
                "unknown bar {:?}; bars: {}",
                args.bar,
                fixture
                    .bars
                    .iter()
                    .map(|b| b.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        },
    };
    let opts = PlanOptions {
        bar,
        latitudes_deg: parse_grid(&args.latitudes, "latitudes")?,
        longitudes_deg: parse_grid(&args.longitudes, "longitudes")?,
        pairings: match &args.pairings {
            Some(p) => parse_pairings(p)?,
            None => Vec::new(),
        },
        ..PlanOptions::default()
    };
    let (plan, report) = plan_shells(&model, &fixture, &opts)?;

    let mut csv = Vec::new();
    write_plan_csv(&plan, &model, &mut csv)?;
    io::write_atomic(&args.out, &csv)?;

    if args.json {
        return emit_json("plan", &report);
    }
    let mut s = String::new();
    writeln!(
        s,
        "plan for {} on {} ({} mm shells): {} data points, {} via points, {} of {} grid points rejected",
        model.name(),
        report.bar,
        report.shell_radius_mm,
        report.planned,
        report.via_points,
        report.rejected.total(),
        report.grid_points
    )?;
    writeln!(
        s,
        "{:>5} {:>6} {:>5} {:>7} {:>5} {:>11} {:>6} {:>8} {:>11} {:>7} {:>7} {:>8}",
        "chuck",
        "sphere",
        "grid",
        "planned",
        "vias",
        "unreachable",
        "limits",
        "singular",
        "interfering",
        "no path",
        "min |J|",
        "max dev"
    )?;
    for p in &report.pairings {
        writeln!(
            s,
            "{:>5} {:>6} {:>5} {:>7} {:>5} {:>11} {:>6} {:>8} {:>11} {:>7} {:>7.3} {:>6.1}mm",
            p.chuck,
            p.sphere,
            p.grid_points,
            p.planned,
            p.via_points,
            p.rejected.unreachable,
            p.rejected.joint_limit,
            p.rejected.singular,
            p.rejected.interference,
            p.rejected.no_path,
            p.min_manipulability,
            p.max_bar_deviation_mm
        )?;
    }
    writeln!(s, "wrote {}", args.out.display())?;
    emit(&s)
}
