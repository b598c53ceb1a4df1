//! `kincal plan`: plan the ball-bar shells off-line and write the plan as CSV.

use std::fmt::Write as _;
use std::fs;
use std::io::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use kincal::plan::{Pairing, PlanOptions, linspace, plan_shells, write_plan_csv};
use kincal::samples;

use super::inputs::{emit, emit_json};

#[derive(Args)]
pub struct PlanArgs {
    /// Where to write the plan CSV (written atomically: a temporary file, then a rename).
    #[arg(long)]
    out: PathBuf,
    /// A built-in model name (puma560).
    #[arg(long, default_value = "puma560")]
    model: String,
    /// Bar: its name (bar460, bar610) or 1-based index in the paper fixture.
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
    let Some(model) = samples::model(&args.model) else {
        bail!(
            "unknown model {:?}; built-in models: {}",
            args.model,
            samples::MODEL_NAMES.join(", ")
        );
    };
    let fixture = samples::paper_fixture();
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

    // Atomic write: a temporary file next to the target, then a rename.
    let dir = match args.out.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = args
        .out
        .file_name()
        .with_context(|| format!("--out {} has no file name", args.out.display()))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let write = || -> Result<()> {
        let mut f =
            fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
        let mut buf = Vec::new();
        write_plan_csv(&plan, &model, &mut buf)?;
        f.write_all(&buf)
            .and_then(|_| f.sync_all())
            .with_context(|| format!("cannot write {}", tmp.display()))?;
        fs::rename(&tmp, &args.out)
            .with_context(|| format!("cannot rename {} to {}", tmp.display(), args.out.display()))
    };
    if let Err(e) = write() {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }

    if args.json {
        return emit_json(&report);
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
