//! `kincal plan`: plan the ball-bar shells off-line, or choose the fewest readings from them
//! (`--select N`, `--target-mm E`), and write the plan as CSV, JSON or a URScript program, with
//! its observability and predicted accuracy.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use kincal::cell::exchange::Criterion;
use kincal::cell::plan::interference::{Obstacle, check_plan};
use kincal::cell::plan::{
    ApproachReport, MAX_GRID_LINES, Pairing, Plan, PlanOptions, PlanReport, linspace, plan_file,
    plan_shells,
};
use kincal::cell::predict::Prediction;
use kincal::cell::select::{
    DEFAULT_BACKLASH_DEG, DEFAULT_JOINT_NOISE_DEG, SelectOptions, SelectReport, SelectSize,
    select_plan,
};
use kincal::io;
use kincal::io::plan_csv::write_plan_csv;
use kincal::io::urscript::{UrScriptOptions, WaitFor, write_urscript};
use kincal::measure::fixture::Fixture;
use kincal::model::Model;
use serde::Serialize;

use super::inputs::{
    FixtureArgs, ModelArgs, apply_sigmas, check_outputs, emit, emit_json, fixed, json_document,
    load_fixture, load_model, require_suffix, warn_placement,
};
use super::predict;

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
    /// Choose this many readings from the candidate pool (the grid with --postures wrist
    /// postures at each point) by the exchange algorithm.
    #[arg(long, conflicts_with = "target_mm")]
    select: Option<usize>,
    /// Choose the fewest readings whose predicted RMS end-point error over the region is at most
    /// this (mm).
    #[arg(long)]
    target_mm: Option<f64>,
    /// Selection criterion: d (det of the information), a (its inverse's trace), e (its
    /// smallest eigenvalue) or i (the predicted end-point error over --region).
    #[arg(long, default_value = "i")]
    criterion: String,
    /// At most this many chuck/sphere pairings (bar mountings) in a selected plan.
    #[arg(long)]
    max_pairings: Option<usize>,
    /// Wrist postures per grid point in the candidate pool of --select / --target-mm (of the 9
    /// tilt/roll combinations).
    #[arg(long, default_value_t = 9)]
    postures: usize,
    /// Seed of the selection's random starts and of a random region.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Noise of each joint's reading (deg, 1 sigma) beyond the sensor's sigma: the selection then
    /// shuns readings whose length the joints' noise moves most; 0 weighs the readings by the
    /// sigmas alone. Best as the reading's error against the link (an encoder count over sqrt 12
    /// and the backlash, in quadrature) with --sigma at the sensor's own (docs/usage.md).
    #[arg(long, default_value_t = DEFAULT_JOINT_NOISE_DEG)]
    joint_noise_deg: f64,
    /// Gear backlash half-play of each joint (deg): every start's design is run on the nominal
    /// robot with this backlash alone and calibrated, and the one of least predicted error plus
    /// the error its backlash leaves wins; 0 keeps the design of best criterion (docs/usage.md).
    #[arg(long, default_value_t = DEFAULT_BACKLASH_DEG)]
    backlash_deg: f64,
    /// Unidirectional approach: a via point before each reading at its joints minus this angle on
    /// every revolute joint (deg), so that each joint comes to every reading turning the same way
    /// and a gear backlash becomes a joint offset; 0 is off (docs/usage.md, "Approach").
    #[arg(long, default_value_t = PlanOptions::default().approach_deg)]
    approach_deg: f64,
    /// Random starts of the exchange, after the greedy one.
    #[arg(long, default_value_t = SelectOptions::default().restarts)]
    restarts: usize,
    /// Where the accuracy matters, for the prediction and criterion i: `plan` (the plan's data
    /// points; with a selection, the candidates'), `shells:BAR`, `random:N` or a plan CSV.
    #[arg(long, default_value = "plan")]
    region: String,
    /// Output format: csv, json or urscript (default: by the extension of --out: .json, .script
    /// or .urscript, else csv).
    #[arg(long)]
    format: Option<String>,
    /// URScript: wait at each reading for the operator to type the length (`operator`) or for
    /// standard digital input N (`din:N`).
    #[arg(long, default_value = "operator")]
    wait: String,
    /// Noise sigmas overriding the fixture's for the prediction: KEY=VALUE,...
    #[arg(long)]
    sigma: Option<String>,
    /// Write the predicted-error figure as STEM.png and STEM.svg.
    #[arg(long)]
    figure: Option<PathBuf>,
    /// Lowest end-point frame origin above the chuck plane (mm) at every sample of every move:
    /// the sphere plate must not touch the table.
    #[arg(long, default_value_t = PlanOptions::default().min_endpoint_height_mm)]
    min_plate_height_mm: f64,
    /// The bar stays this far inside its travel (mm) along every move on the nominal model,
    /// room for the true robot's deviation.
    #[arg(long, default_value_t = PlanOptions::default().travel_margin_mm)]
    travel_margin_mm: f64,
    /// Lowest normalised manipulability |det J_n| at every point and along every move (the
    /// table's "min |J|" column reports what the plan reached).
    #[arg(long, default_value_t = PlanOptions::default().min_manipulability)]
    min_manipulability: f64,
    /// Radius of the capsule about each link (mm; the segment between consecutive joint
    /// origins, and from the last joint to the end point), kept --min-plate-height-mm from the
    /// table and from every chuck (the table's "arm" column counts what it rejects).
    #[arg(long, default_value_t = PlanOptions::default().link_radius_mm)]
    link_radius_mm: f64,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct PlanJson<'a> {
    #[serde(flatten)]
    plan: &'a PlanReport,
    selection: Option<&'a SelectReport>,
    /// `None` when the plan cannot be predicted (no data points, say); the text says why.
    prediction: Option<&'a Prediction>,
}

#[derive(Clone, Copy, PartialEq)]
enum Format {
    Csv,
    Json,
    UrScript,
}

fn format_of(args: &PlanArgs) -> Result<Format> {
    let name = match &args.format {
        Some(f) => f.to_ascii_lowercase(),
        None => args
            .out
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .unwrap_or_default(),
    };
    Ok(match name.as_str() {
        "json" => Format::Json,
        "urscript" | "script" => Format::UrScript,
        "csv" | "" => Format::Csv,
        _ if args.format.is_none() => Format::Csv,
        other => bail!("--format {other:?}: expected csv, json or urscript"),
    })
}

fn parse_wait(s: &str) -> Result<WaitFor> {
    if s == "operator" {
        return Ok(WaitFor::Operator);
    }
    if let Some(n) = s.strip_prefix("din:") {
        let n: u8 = n
            .parse()
            .ok()
            .filter(|&n| n < 8)
            .with_context(|| format!("--wait din:N: {n:?} is not an input 0 to 7"))?;
        return Ok(WaitFor::DigitalInput(n));
    }
    bail!("--wait {s:?}: expected operator or din:N")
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
    // Checked before the grid is made: a huge COUNT must not allocate first.
    if n > MAX_GRID_LINES {
        bail!("--{what}: COUNT {n} is above the limit of {MAX_GRID_LINES}");
    }
    if !(a.is_finite() && b.is_finite()) {
        bail!("--{what}: MIN and MAX must be finite numbers");
    }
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
    let format = format_of(&args)?;
    match format {
        Format::Csv => require_suffix("--out", &args.out, &["csv"], "plan CSV")?,
        Format::Json => require_suffix("--out", &args.out, &["json"], "plan JSON")?,
        Format::UrScript => {
            require_suffix("--out", &args.out, &["script", "urscript"], "URScript")?
        }
    }
    let loaded = load_fixture(&args.fixture)?;
    let (model, model_file) = load_model(&args.model, &loaded)?;
    warn_placement(&model, &loaded.fixture);
    let inputs: Vec<PathBuf> = model_file.into_iter().chain(loaded.path.clone()).collect();
    let figure_files: Vec<PathBuf> = args
        .figure
        .iter()
        .flat_map(|f| [f.with_extension("png"), f.with_extension("svg")])
        .collect();
    let mut outputs = vec![args.out.as_path()];
    outputs.extend(figure_files.iter().map(PathBuf::as_path));
    check_outputs(&outputs, &inputs)?;
    let fixture = loaded.fixture;
    let bar = bar_index(&args.bar, &fixture)?;
    let wait = parse_wait(&args.wait)?;
    let criterion = Criterion::parse(&args.criterion)
        .with_context(|| format!("--criterion {:?}: expected d, a, e or i", args.criterion))?;
    let mut sigmas = loaded.sigmas;
    if let Some(text) = &args.sigma {
        apply_sigmas(&mut sigmas, text)?;
    }
    let size = match (args.select, args.target_mm) {
        (Some(n), _) => Some(SelectSize::Readings(n)),
        (None, Some(e)) => Some(SelectSize::TargetRmsMm(e)),
        (None, None) => None,
    };
    let opts = plan_options(&args, bar, size.is_some())?;
    // A selection's pool goes unapproached: the selected readings get theirs when connected.
    let pool_opts = if size.is_some() {
        PlanOptions {
            approach_deg: 0.0,
            ..opts.clone()
        }
    } else {
        opts.clone()
    };
    let (grid, report) = plan_shells(&model, &fixture, &pool_opts)?;
    let region = predict::parse_region(&args.region, &grid, &model, &fixture, args.seed)?;
    let (plan, selection) = match size {
        None => (grid, None),
        Some(size) => {
            let sel = SelectOptions {
                size,
                criterion,
                max_pairings: args.max_pairings,
                restarts: args.restarts,
                seed: args.seed,
                joint_noise_deg: args.joint_noise_deg,
                backlash_deg: args.backlash_deg,
            };
            let (plan, r) = select_plan(&model, &fixture, sigmas, &grid, &opts, &region, &sel)?;
            (plan, Some(r))
        }
    };
    // The plan's own data points are the region of an unselected plan's `plan` keyword.
    let region = if size.is_some() || args.region != "plan" {
        region
    } else {
        predict::parse_region("plan", &plan, &model, &fixture, args.seed)?
    };
    // A plan is written even when it cannot be predicted (too few points for the analysis).
    let prediction = predict::predict_plan(&model, &fixture, sigmas, &plan, &region);

    let bytes = plan_bytes(format, wait, &plan, &model, &fixture)?;
    io::write_atomic(&args.out, &bytes)?;
    let mut figures = Vec::new();
    if let Some(stem) = &args.figure {
        match &prediction {
            Ok(p) => figures = predict::figure(stem, p, "predicted end-point error of the plan")?,
            Err(e) => bail!("no figure: the plan cannot be predicted: {e}"),
        }
    }

    if args.json {
        return emit_json(
            "plan",
            &PlanJson {
                plan: &report,
                selection: selection.as_ref(),
                prediction: prediction.as_ref().ok(),
            },
        );
    }
    let mut s = String::new();
    render_report(&mut s, &report, model.name(), selection.is_some())?;
    if let Some(r) = &selection {
        render_selection(&mut s, r, &args.criterion)?;
    }
    match &prediction {
        Ok(p) => predict::render(&mut s, p, &sigmas, &args.region)?,
        Err(e) => writeln!(s, "no prediction: {e}")?,
    }
    writeln!(s, "wrote {}", args.out.display())?;
    for f in figures {
        writeln!(s, "wrote {}", f.display())?;
    }
    emit(&s)
}

/// The bar by name, or by its 1-based index.
fn bar_index(name: &str, fixture: &Fixture) -> Result<usize> {
    if let Some(b) = fixture.bar_index(name) {
        return Ok(b);
    }
    match name.parse::<usize>() {
        Ok(k) if k >= 1 && k <= fixture.bars.len() => Ok(k - 1),
        _ => bail!(
            "unknown bar {:?}; bars: {}",
            name,
            fixture
                .bars
                .iter()
                .map(|b| b.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// The planner's options from the arguments; `select` makes a candidate pool (`--postures`).
fn plan_options(args: &PlanArgs, bar: usize, select: bool) -> Result<PlanOptions> {
    let mut opts = PlanOptions {
        bar,
        latitudes_deg: parse_grid(&args.latitudes, "latitudes")?,
        longitudes_deg: parse_grid(&args.longitudes, "longitudes")?,
        pairings: match &args.pairings {
            Some(p) => parse_pairings(p)?,
            None => Vec::new(),
        },
        min_endpoint_height_mm: args.min_plate_height_mm,
        travel_margin_mm: args.travel_margin_mm,
        min_manipulability: args.min_manipulability,
        link_radius_mm: args.link_radius_mm,
        approach_deg: args.approach_deg,
        ..PlanOptions::default()
    };
    if select {
        if args.postures == 0 {
            bail!("--postures must be at least 1");
        }
        opts.orientations_per_point = args.postures;
    }
    for (name, v) in [
        ("--min-plate-height-mm", args.min_plate_height_mm),
        ("--travel-margin-mm", args.travel_margin_mm),
        ("--min-manipulability", args.min_manipulability),
        ("--link-radius-mm", args.link_radius_mm),
        ("--joint-noise-deg", args.joint_noise_deg),
        ("--backlash-deg", args.backlash_deg),
        ("--approach-deg", args.approach_deg),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            bail!("{name} {v}: want a finite number, 0 or more");
        }
    }
    Ok(opts)
}

/// The plan file's bytes in `format`.
fn plan_bytes(
    format: Format,
    wait: WaitFor,
    plan: &Plan,
    model: &Model,
    fixture: &Fixture,
) -> Result<Vec<u8>> {
    Ok(match format {
        Format::Csv => {
            let mut csv = Vec::new();
            write_plan_csv(plan, model, &mut csv)?;
            csv
        }
        Format::Json => json_document("plan-file", &plan_file(plan, model, fixture))?.into_bytes(),
        Format::UrScript => {
            let o = UrScriptOptions {
                wait,
                ..UrScriptOptions::default()
            };
            write_urscript(plan, model, fixture, &o)?.into_bytes()
        }
    })
}

/// The planner's summary line, where the base stands, and the per-pairing table.
fn render_report(s: &mut String, report: &PlanReport, model: &str, pool: bool) -> Result<()> {
    writeln!(
        s,
        "{} for {} on {} ({} mm shells): {} data points, {} via points, {} of {} grid points rejected",
        if pool { "candidates" } else { "plan" },
        model,
        report.bar,
        report.shell_radius_mm,
        report.planned,
        report.via_points,
        report.rejected.total(),
        report.grid_points
    )?;
    if let Some(b) = &report.base {
        writeln!(
            s,
            "robot base (joint 1) at x {} y {} z {} mm, {} mm from chuck {}{}; links checked as {} mm capsules against the table at z {} mm",
            fixed(b.base_world_mm[0], 1),
            fixed(b.base_world_mm[1], 1),
            fixed(b.base_world_mm[2], 1),
            fixed(b.nearest_chuck_distance_mm, 1),
            b.nearest_chuck + 1,
            if b.inside_fixture {
                ": INSIDE the fixture"
            } else {
                ""
            },
            fixed(report.link_radius_mm, 1),
            fixed(report.table_height_mm, 1),
        )?;
    }
    writeln!(
        s,
        "{:>5} {:>6} {:>5} {:>7} {:>5} {:>11} {:>6} {:>8} {:>11} {:>5} {:>7} {:>7} {:>8}",
        "chuck",
        "sphere",
        "grid",
        "planned",
        "vias",
        "unreachable",
        "limits",
        "singular",
        "interfering",
        "arm",
        "no path",
        "min |J|",
        "max dev"
    )?;
    for p in &report.pairings {
        writeln!(
            s,
            "{:>5} {:>6} {:>5} {:>7} {:>5} {:>11} {:>6} {:>8} {:>11} {:>5} {:>7} {:>7.3} {:>6.1}mm",
            p.chuck,
            p.sphere,
            p.grid_points,
            p.planned,
            p.via_points,
            p.rejected.unreachable,
            p.rejected.joint_limit,
            p.rejected.singular,
            p.rejected.interference,
            p.rejected.arm_interference,
            p.rejected.no_path,
            p.min_manipulability,
            p.max_bar_deviation_mm
        )?;
    }
    render_approach(s, &report.approach)
}

/// The unidirectional approach's line, when it is on.
fn render_approach(s: &mut String, a: &ApproachReport) -> Result<()> {
    if a.approach_deg > 0.0 {
        writeln!(
            s,
            "approach: {} data points approached with every joint turning positively (up to {} deg, {} via points){}",
            a.approached,
            a.approach_deg,
            a.via_points,
            if a.unapproached > 0 {
                format!(
                    "; {} not: no approach point passes the checks there",
                    a.unapproached
                )
            } else {
                String::new()
            }
        )?;
    }
    Ok(())
}

/// What the selection chose and what it predicts.
fn render_selection(s: &mut String, r: &SelectReport, criterion: &str) -> Result<()> {
    writeln!(
        s,
        "selected {} of {} readings by criterion {} with joint noise {} deg (value {:.6e}; {} exchanges, start {}), {} pairings (bar mountings), {} via points ({} moves replanned, {} kept the candidates' path)",
        r.selected,
        r.candidates,
        criterion.to_ascii_lowercase(),
        r.joint_noise_deg,
        r.criterion_value,
        r.exchanges,
        r.start,
        r.pairings,
        r.reconnect.via_points,
        r.reconnect.replanned_moves,
        r.reconnect.kept_paths
    )?;
    writeln!(
        s,
        "predicted RMS over the region: all {} candidates {:.4} mm, the selection {:.4} mm",
        r.candidates, r.candidates_predicted_rms_mm, r.predicted_rms_mm
    )?;
    render_approach(s, &r.reconnect.approach)?;
    if r.backlash_deg > 0.0 {
        writeln!(
            s,
            "backlash {} deg alone leaves {:.4} mm RMS over the region in a calibration from the selection{} (not in the prediction)",
            r.backlash_deg,
            r.backlash_error_mm,
            if r.reconnect.approach.approach_deg > 0.0 {
                ", its offsets centred on the backlash"
            } else {
                ""
            }
        )?;
    }
    for (n, rms) in &r.sizes_tried {
        writeln!(s, "  tried {n} readings: {rms:.4} mm")?;
    }
    Ok(())
}

/// Warns when `plan` brings the arm's links (capsules of the planner's default radius) within the
/// planner's default margin of the table or a chuck, at a point or along a move of one pairing.
pub fn warn_arm_interference(model: &Model, fixture: &Fixture, plan: &Plan, name: &str) {
    let d = PlanOptions::default();
    let r = check_plan(
        model,
        fixture,
        plan,
        d.link_radius_mm,
        d.min_endpoint_height_mm,
        d.path_sample_step,
    );
    let Some(first) = r.first.first() else {
        return;
    };
    let what = match first.clearance.obstacle {
        Obstacle::Table => "the table".to_string(),
        Obstacle::Chuck(c) => format!("chuck {c}"),
    };
    eprintln!(
        "warning: {name}: the arm comes within {} mm of the table or a chuck at {} of {} points \
         and along {} moves (links as {} mm capsules); first at point {}{}: link {} is {} mm \
         from {what}",
        fixed(r.margin_mm, 1),
        r.interfering_points,
        r.points,
        r.interfering_moves,
        fixed(r.link_radius_mm, 1),
        first.index + 1,
        if first.on_move {
            " (the move into it)"
        } else {
            ""
        },
        first.clearance.link,
        fixed(first.clearance.clearance_mm, 1),
    );
}
