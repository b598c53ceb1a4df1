//! `kincal demo`: the paper, reproduced end to end on a simulated PUMA 560, with a report.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use kincal::io;
use kincal::paper::{self, Reproduction, ReproductionData, ReproductionOptions, Stage};

use super::inputs::{emit, emit_json, json_document};
use crate::plots;

#[derive(Args)]
pub struct DemoArgs {
    /// Output folder (created; must not exist or be empty). Default: a fresh
    /// `kincal-demo-<seed>` folder in the current directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the simulated robot and of every noise draw.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// A smaller grid (about half the poses), for a quick look.
    #[arg(long)]
    pub quick: bool,
    /// Print summary.json to standard output instead of the summary table.
    #[arg(long)]
    pub json: bool,
    /// Override the simulated LVDT noise (mm, standard deviation).
    #[arg(long, value_name = "MM")]
    pub lvdt_mm: Option<f64>,
    /// Override the simulated gear backlash half-play per joint (deg).
    #[arg(long, value_name = "DEG")]
    pub backlash_deg: Option<f64>,
    /// Override the simulated joint repeatability (deg, standard deviation; seen by encoders).
    #[arg(long, value_name = "DEG")]
    pub repeatability_deg: Option<f64>,
    /// Override the encoder resolution (counts per degree; 0 = no quantisation).
    #[arg(long, value_name = "COUNTS")]
    pub counts_per_deg: Option<f64>,
}

fn stage_text(stage: Stage) -> &'static str {
    match stage {
        Stage::Planning => "planning the 460 mm and 610 mm shells (IK, via points)",
        Stage::Simulating => "simulating the true robot, ball-bar and noise",
        Stage::Identifiability => "counting identifiable parameters (Table I, SVD)",
        Stage::Calibrating => "calibrating from design values (Levenberg-Marquardt)",
        Stage::Uncertainty => "parameter covariance",
        Stage::Validating => "cross-validation and held-out poses",
    }
}

/// A fresh output folder: `--out` if given (refusing a non-empty one), else
/// `kincal-demo-<seed>`, `kincal-demo-<seed>-2`, ... It is chosen before the run and created
/// after it, so that a failed run leaves no empty folder behind.
fn output_dir(out: Option<PathBuf>, seed: u64) -> Result<PathBuf> {
    if let Some(dir) = out {
        if dir.exists() && (!dir.is_dir() || std::fs::read_dir(&dir)?.next().is_some()) {
            bail!(
                "{} exists and is not empty (or not a folder); kincal demo writes into a fresh folder",
                dir.display()
            );
        }
        return Ok(dir);
    }
    for k in 1.. {
        let name = if k == 1 {
            format!("kincal-demo-{seed}")
        } else {
            format!("kincal-demo-{seed}-{k}")
        };
        let dir = PathBuf::from(name);
        if !dir.exists() {
            return Ok(dir);
        }
    }
    unreachable!("an unbounded search finds a free name")
}

pub fn run(args: DemoArgs) -> Result<()> {
    let mut opts = if args.quick {
        ReproductionOptions::quick(args.seed)
    } else {
        ReproductionOptions::paper(args.seed)
    };
    let noise = &mut opts.noise;
    for (slot, value) in [
        (&mut noise.lvdt_mm, args.lvdt_mm),
        (&mut noise.backlash_deg, args.backlash_deg),
        (&mut noise.repeatability_deg, args.repeatability_deg),
        (&mut noise.counts_per_deg, args.counts_per_deg),
    ] {
        if let Some(v) = value {
            *slot = v;
        }
    }
    let dir = output_dir(args.out, args.seed)?;
    let start = Instant::now();
    let bar = super::progress::spinner();
    let mut last = Instant::now();
    let mut timings: Vec<(Stage, Duration)> = Vec::new();
    let mut current: Option<Stage> = None;
    let (rep, data) = paper::reproduce(&opts, &mut |stage| {
        if let Some(prev) = current {
            timings.push((prev, last.elapsed()));
        }
        current = Some(stage);
        last = Instant::now();
        bar.set_message(stage_text(stage));
    })?;
    if let Some(prev) = current {
        timings.push((prev, last.elapsed()));
    }
    bar.set_message("writing the report and figures");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let files = write_outputs(&dir, &rep, &data)?;
    bar.finish_and_clear();
    let elapsed = start.elapsed();

    if args.json {
        return emit_json("demo", &rep);
    }
    let mut s = String::new();
    write!(s, "{}", terminal_summary(&rep, &data))?;
    writeln!(s)?;
    let stages: Vec<String> = timings
        .iter()
        .map(|(s, d)| format!("{:?} {:.2} s", s, d.as_secs_f64()))
        .collect();
    writeln!(
        s,
        "time: {:.2} s in all ({})",
        elapsed.as_secs_f64(),
        stages.join(", ")
    )?;
    writeln!(s, "wrote {} files to {}:", files.len(), dir.display())?;
    for f in &files {
        writeln!(s, "  {}", f.display())?;
    }
    if !data.solver_summary.usable {
        writeln!(
            s,
            "calibrated.toml not written: the calibration is not usable ({})",
            data.solver_summary.usable_reason
        )?;
    }
    emit(&s)
}

/// Writes every output into `dir` and returns their paths.
fn write_outputs(dir: &Path, rep: &Reproduction, data: &ReproductionData) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let mut put = |name: &str, bytes: &[u8]| -> Result<()> {
        let path = dir.join(name);
        io::write_atomic(&path, bytes)?;
        files.push(path);
        Ok(())
    };
    put("summary.json", json_document("demo", rep)?.as_bytes())?;
    // A model file only ever holds a calibration one can use (as `kincal calibrate`).
    if data.solver_summary.usable {
        put(
            "calibrated.toml",
            io::model_to_toml(&data.calibrated).as_bytes(),
        )?;
    }
    put("truth.toml", io::model_to_toml(&data.truth).as_bytes())?;
    put("design.toml", io::model_to_toml(&data.nominal).as_bytes())?;
    put(
        "data_460mm.csv",
        io::write_dataset(&data.fit_data, &data.nominal, &data.fixture)?.as_bytes(),
    )?;
    put(
        "data_610mm.csv",
        io::write_dataset(&data.crossval_data, &data.nominal, &data.fixture)?.as_bytes(),
    )?;
    put(
        "calibration.json",
        json_document("solve", &data.solver_summary)?.as_bytes(),
    )?;
    put(
        "identifiability.json",
        json_document("identifiability", &data.identifiability)?.as_bytes(),
    )?;
    let mut figures = Vec::new();
    figures.extend(plots::residual_histogram(
        &dir.join("fig4_residual_histogram"),
        &data.fit_residuals_mm,
        "Fig. 4: final residuals, 460 mm shells",
    )?);
    figures.extend(plots::residual_vs_longitude(
        &dir.join("fig3_residual_vs_longitude"),
        &data.fit_longitude_deg,
        &data.fit_residuals_mm,
        "Fig. 3: final residuals vs longitude, 460 mm shells",
    )?);
    figures.extend(plots::residual_histogram(
        &dir.join("crossval_residual_histogram"),
        &data.crossval_residuals_mm,
        "Cross-validation: 610 mm shells with the 460 mm parameters",
    )?);
    figures.extend(plots::position_error_before_after(
        &dir.join("position_error_before_after"),
        &data.held_out_before_mm,
        &data.held_out_after_mm,
        "Plate-centre position error on held-out poses (610 mm shells)",
    )?);
    put("report.md", report_markdown(rep, data).as_bytes())?;
    files.extend(figures);
    Ok(files)
}

fn mark(ok: bool) -> &'static str {
    if ok { "ok" } else { "DIFFERS" }
}

const PAPER_TABLE1: [[usize; 3]; 3] = [[30, 32, 33], [32, 34, 35], [33, 35, 36]];
/// What paper.md states for a point on joint 6's axis; see the report for why kincal counts 30.
const PAPER_ON_AXIS: usize = 32;

/// The short table a person reads at a glance.
pub fn terminal_summary(rep: &Reproduction, data: &ReproductionData) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "kincal demo: the ball-bar paper on a simulated PUMA 560 (seed {})\n",
        rep.seed
    );
    let _ = writeln!(
        s,
        "Table I (parameters identified; rows = chucks, columns = spheres)"
    );
    for (k, row) in rep.table1.iter().enumerate() {
        let _ = writeln!(
            s,
            "  {} chuck{}  {:>3} {:>3} {:>3}   paper {:?}  {}",
            k + 1,
            if k == 0 { " " } else { "s" },
            row[0],
            row[1],
            row[2],
            PAPER_TABLE1[k],
            mark(*row == PAPER_TABLE1[k])
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "{:<52} {:>12} {:>10}", "figure", "kincal", "paper");
    let rows: Vec<(String, String, String)> = vec![
        (
            "parameters / identified (9 pairings)".into(),
            format!("{} / {}", rep.n_parameters, rep.identified),
            "54 / 36".into(),
        ),
        (
            "position-only, one sphere".into(),
            rep.position_only_identified.to_string(),
            "33".into(),
        ),
        (
            "position-only, point on joint 6's axis".into(),
            rep.position_only_on_axis_identified.to_string(),
            format!("{PAPER_ON_AXIS} (*)"),
        ),
        (
            "LM iterations from design values".into(),
            rep.iterations.to_string(),
            "<= 10".into(),
        ),
        (
            format!("fit RMS, 460 mm shells ({} readings)", rep.fit_readings),
            format!("{:.4} mm", rep.fit_rms_mm),
            "0.084 mm".into(),
        ),
        (
            format!(
                "cross-validation RMS, 610 mm shells ({})",
                rep.crossval_readings
            ),
            format!("{:.4} mm", rep.crossval_rms_mm),
            "0.110 mm".into(),
        ),
        (
            "Stewart-platform factor (position / leg RMS)".into(),
            format!("{:.2}", rep.cartesian_factor),
            "about 4".into(),
        ),
        (
            "  -> Cartesian error from the fit RMS".into(),
            format!("{:.3} mm", rep.cartesian_error_from_factor_mm),
            "0.34 mm".into(),
        ),
        (
            "held-out plate-centre error, design model".into(),
            format!("{:.3} mm", rep.position_error_before_mm),
            "-".into(),
        ),
        (
            "held-out plate-centre error, calibrated".into(),
            format!("{:.4} mm", rep.position_error_after_mm),
            "-".into(),
        ),
        (
            "  predicted from the parameter covariance".into(),
            format!("{:.4} mm", rep.position_error_predicted_mm),
            "-".into(),
        ),
    ];
    for (a, b, c) in rows {
        let _ = writeln!(s, "{a:<52} {b:>12} {c:>10}");
    }
    let _ = writeln!(
        s,
        "\n(*) paper.md says 32 (\"joint 6's offset is lost\"); the Jacobian's rank is {}: the scale \
         of joint 6 is lost with its offset, and tilting joint 6's axis is indistinguishable from \
         moving the wrist. See report.md.",
        rep.position_only_on_axis_identified
    );
    let usable = &data.solver_summary;
    let _ = writeln!(
        s,
        "calibration: {:?}, usable: {} ({})",
        usable.termination, usable.usable, usable.usable_reason
    );
    s
}

/// The Markdown report, figures linked beside it.
pub fn report_markdown(rep: &Reproduction, data: &ReproductionData) -> String {
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(w, "# kincal: the ball-bar paper, reproduced\n");
    let _ = writeln!(
        w,
        "A simulated PUMA 560 (every one of its 54 parameters perturbed by manufacturing \
         tolerances, seed {}) is calibrated from design values with ball-bar lengths, as in \
         *Complete parameter identification of a robot from partial pose information*. Noise: {}.\n",
        rep.seed, rep.noise
    );
    cell_section(w, rep, data);
    table1_section(w, rep);
    position_only_section(w, rep);
    solve_section(w, rep, data);
    crossval_section(w, rep);
    plate_centre_section(w, rep, data);
    table2_section(w, rep);
    s
}

/// The cell: fixture, planned shells, readings kept.
fn cell_section(w: &mut String, rep: &Reproduction, data: &ReproductionData) {
    let _ = writeln!(w, "## Cell\n");
    let _ = writeln!(
        w,
        "- Chucks: equilateral triangle of side {} mm on the table (world frame = chuck 1). \
         Spheres: equilateral triangle of side {} mm, {} mm above the end-point frame.",
        kincal::samples::PAPER_CHUCK_SIDE_MM,
        kincal::samples::PAPER_SPHERE_SIDE_MM,
        kincal::samples::PAPER_SPHERE_STANDOFF_MM
    );
    for (label, r) in [
        ("460 mm shells", &data.plan_fit_report),
        ("610 mm shells", &data.plan_crossval_report),
    ] {
        let _ = writeln!(
            w,
            "- {label}: {} grid points, {} data poses planned, {} via points, {} rejected \
             (unreachable {}, joint limit {}, singular {}, interference {}, arm on the table {}, no path {}).",
            r.grid_points,
            r.planned,
            r.via_points,
            r.grid_points - r.planned,
            r.rejected.unreachable,
            r.rejected.joint_limit,
            r.rejected.singular,
            r.rejected.interference,
            r.rejected.arm_interference,
            r.rejected.no_path
        );
    }
    let _ = writeln!(
        w,
        "- Readings kept: {} on the 460 mm shells, {} on the 610 mm shells.\n",
        rep.fit_readings, rep.crossval_readings
    );
}

/// Table I: identified parameters by pairing, beside the paper's.
fn table1_section(w: &mut String, rep: &Reproduction) {
    let _ = writeln!(w, "## Table I: identified parameters by pairing\n");
    let _ = writeln!(w, "| chucks \\ spheres | 1 | 2 | 3 | paper |");
    let _ = writeln!(w, "|---|---|---|---|---|");
    for (k, row) in rep.table1.iter().enumerate() {
        let _ = writeln!(
            w,
            "| {} | {} | {} | {} | {:?} |",
            k + 1,
            row[0],
            row[1],
            row[2],
            PAPER_TABLE1[k]
        );
    }
    let _ = writeln!(
        w,
        "\nAll nine pairings: {} of {} parameters identified (`5 n_r + 3 n_p + 6` = 36).\n",
        rep.identified, rep.n_parameters
    );
}

/// Position-only data: what one sphere's xyz and a point on axis 6 identify.
fn position_only_section(w: &mut String, rep: &Reproduction) {
    let _ = writeln!(w, "## Position-only data\n");
    let _ = writeln!(
        w,
        "- One off-axis sphere's xyz: **{}** identified (paper: 33; the three orientation \
         parameters of the last link escape).",
        rep.position_only_identified
    );
    let _ = writeln!(
        w,
        "- A point on joint 6's axis: **{}** identified. paper.md says 32, losing only joint 6's \
         offset. The Jacobian's rank says more is lost: a point on the axis does not move with \
         q6 at all, so joint 6's *scale* goes with its offset, the rotation about the axis \
         (`L6.beta`, `L7.alpha`) has no effect, and tilting axis 6 about the wrist is the same \
         as shifting the wrist; in exchange the point's offset from the axis (`L7.x`, `L7.y`) \
         becomes visible. 33 - 3 = 30. The paper's 32 is not consistent with its own model, \
         which carries a scale per joint.\n",
        rep.position_only_on_axis_identified
    );
}

/// The Levenberg-Marquardt trace from design values.
fn solve_section(w: &mut String, rep: &Reproduction, data: &ReproductionData) {
    let _ = writeln!(w, "## Levenberg-Marquardt from design values\n");
    let _ = writeln!(w, "| iteration | cost | lambda | scaled step | accepted |");
    let _ = writeln!(w, "|---|---|---|---|---|");
    for t in &rep.trace {
        let _ = writeln!(
            w,
            "| {} | {:.6e} | {:.1e} | {:.3e} | {} |",
            t.iteration, t.cost, t.lambda, t.step_norm_scaled, t.accepted
        );
    }
    let sum = &data.solver_summary;
    let _ = writeln!(
        w,
        "\n{} accepted iterations (paper: within ten); termination {:?}; usable: {} ({}).\n",
        rep.iterations, sum.termination, sum.usable, sum.usable_reason
    );
}

/// Cross-validation on the 610 mm shells, with the residual figures.
fn crossval_section(w: &mut String, rep: &Reproduction) {
    let _ = writeln!(w, "## Cross-validation\n");
    let _ = writeln!(w, "| set | readings | RMS residual (mm) | paper (mm) |");
    let _ = writeln!(w, "|---|---|---|---|");
    let _ = writeln!(
        w,
        "| 460 mm shells (fitted) | {} | {:.4} | 0.084 |",
        rep.fit_readings, rep.fit_rms_mm
    );
    let _ = writeln!(
        w,
        "| 610 mm shells (predicted) | {} | {:.4} | 0.110 |",
        rep.crossval_readings, rep.crossval_rms_mm
    );
    let _ = writeln!(
        w,
        "\nMean fitted residual {:.5} mm (paper: 0.0).\n",
        rep.fit_mean_mm
    );
    let _ = writeln!(w, "![Fig. 4](fig4_residual_histogram.png)\n");
    let _ = writeln!(w, "![Fig. 3](fig3_residual_vs_longitude.png)\n");
    let _ = writeln!(w, "![cross-validation](crossval_residual_histogram.png)\n");
}

/// The plate centre's position error (mm): true, predicted, and the Stewart-platform view.
fn plate_centre_section(w: &mut String, rep: &Reproduction, data: &ReproductionData) {
    let _ = writeln!(w, "## Accuracy where it matters: the plate centre\n");
    let _ = writeln!(
        w,
        "On the {} held-out poses of the 610 mm shells, the plate centre's position error \
         against the true robot is {:.3} mm RMS with the design model and **{:.4} mm** after \
         calibration ({:.0}x smaller); the parameter covariance predicts {:.4} mm ({:.2}x less \
         than the truth gives).\n",
        data.held_out_after_mm.len(),
        rep.position_error_before_mm,
        rep.position_error_after_mm,
        rep.position_error_improvement(),
        rep.position_error_predicted_mm,
        rep.position_error_true_over_predicted()
    );
    let _ = writeln!(
        w,
        "The prediction holds only what the noise model holds: independent noise per reading, \
         scaled to the fit. It leaves out the gears' backlash (the link lags the encoder by the \
         half-play, {} here, against the direction the joint last moved), a systematic joint \
         error no parameter models. Measured over seeds 1 to 8 (docs/usage.md, `kincal demo`), \
         backlash adds about a tenth (true error 0.193 mm RMS with it, 0.176 mm without, \
         against 0.140 and 0.133 mm predicted); the rest of the gap stays with the LVDT's noise \
         alone (1.34x), and one seed's figure is one draw of the calibration's error.\n",
        rep.backlash_words()
    );
    let _ = writeln!(w, "![position error](position_error_before_after.png)\n");
    let st = &data.stewart;
    let _ = writeln!(
        w,
        "Stewart-platform view (paper): the chuck triangle as base, the plate {:.1} mm above \
         it, six {:.0} mm legs. The plate-centre position error is **{:.2}x** the leg error \
         (x {:.2}, y {:.2}, z {:.2}); with the fitted {:.4} mm that is {:.3} mm (paper: about \
         4x, 0.34 mm). It is a worst case of one pose measured by six bars; the calibrated \
         robot does better because every parameter is fitted to all {} readings.\n",
        st.height_mm,
        st.leg_length_mm,
        st.position_factor,
        st.position_factor_xyz[0],
        st.position_factor_xyz[1],
        st.position_factor_xyz[2],
        rep.fit_rms_mm,
        rep.cartesian_error_from_factor_mm,
        rep.fit_readings
    );
}

/// Table II: design, true and optimized parameters, and the files written.
fn table2_section(w: &mut String, rep: &Reproduction) {
    let _ = writeln!(w, "## Table II: parameters\n");
    let _ = writeln!(
        w,
        "Design, true (simulated) and optimized values with the standard deviation of each \
         identified parameter; the {} held fixed (as the paper holds 18) were chosen by the \
         identifiability analysis.\n",
        rep.parameters.iter().filter(|p| p.held_fixed).count()
    );
    let _ = writeln!(
        w,
        "| parameter | unit | design | true | optimized | std dev | |"
    );
    let _ = writeln!(w, "|---|---|---|---|---|---|---|");
    for p in &rep.parameters {
        let _ = writeln!(
            w,
            "| {} | {} | {} | {:.6} | {:.6} | {} | {} |",
            p.name,
            p.unit,
            p.design,
            p.truth,
            p.optimized,
            p.std_dev.map(|v| format!("{v:.2e}")).unwrap_or_default(),
            if p.held_fixed { "held fixed" } else { "" }
        );
    }
    let _ = writeln!(
        w,
        "\nAs the paper cautions, an optimized value need not equal the true one: a held-fixed \
         parameter's error is absorbed by the free ones it cannot be told apart from \
         (identifiability.json lists the combinations). The end-point accuracy above is the \
         figure that counts.\n"
    );
    let _ = writeln!(
        w,
        "Files: summary.json (the figures), calibration.json (solver summary), \
         identifiability.json, calibrated.toml / truth.toml / design.toml (models), \
         data_460mm.csv / data_610mm.csv (the simulated readings)."
    );
}
