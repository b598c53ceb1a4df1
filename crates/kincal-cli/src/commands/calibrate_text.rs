//! The text of a calibration: the sections `kincal calibrate` prints and its report holds,
//! rendered from the library's [`CalibrationReport`].

use std::fmt::Write as _;

use kincal::solve::calibration::{CalibrationReport, HeldChoice};
use kincal::solve::diagnostics::{PointErrorStats, ResidualKind, ResidualStats};
use kincal::solve::validate::HeldOut;

use super::inputs::{fixed, num};

/// At most this many correlations and outliers are printed (`--json` has them all).
const MAX_LISTED: usize = 10;

/// The report, as titled sections of plain text.
pub struct Sections(pub Vec<(String, String)>);

impl Sections {
    pub fn terminal(&self) -> String {
        let mut s = String::new();
        for (title, body) in &self.0 {
            let _ = write!(s, "{title}\n{body}\n");
        }
        s
    }
}

fn residual_table(before: &[ResidualStats], after: &[ResidualStats]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<16} {:>5} {:>6} {:>14} {:>14} {:>14} {:>14}",
        "kind", "unit", "count", "RMS before", "RMS after", "max|r| after", "p99|r| after"
    );
    for a in after {
        let b = before.iter().find(|b| b.kind == a.kind);
        let _ = writeln!(
            s,
            "{:<16} {:>5} {:>6} {:>14} {:>14} {:>14} {:>14}",
            format!("{:?}", a.kind),
            a.unit,
            a.count,
            b.map_or("-".into(), |b| num(b.rms, 5)),
            num(a.rms, 5),
            num(a.max_abs, 5),
            num(a.p99_abs, 5)
        );
    }
    s
}

/// Readings per station, and per socket with the socket figures before and after.
pub fn station_table(report: &CalibrationReport) -> String {
    let mut s = String::new();
    for (name, n) in &report.station_readings {
        let _ = writeln!(s, "station {name}: {n} readings");
    }
    if !report.sockets_after.is_empty() {
        let _ = write!(
            s,
            "{}",
            socket_table(&report.sockets_before, &report.sockets_after)
        );
    }
    s
}

/// Consistency and distance error per station (mm), before and after.
pub fn socket_table(
    before: &[kincal::solve::sockets::StationSocketFigures],
    after: &[kincal::solve::sockets::StationSocketFigures],
) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<20} {:<18} {:>14} {:>14} {:>14} {:>14}",
        "station",
        "readings/socket",
        "consist. before",
        "consist. after",
        "dist.err before",
        "dist.err after"
    );
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| num(v, 4));
    for a in after {
        let b = before.iter().find(|b| b.station == a.station);
        let counts = a
            .sockets
            .iter()
            .map(|c| format!("{}:{}", c.socket, c.readings))
            .collect::<Vec<_>>()
            .join(" ");
        let _ = writeln!(
            s,
            "{:<20} {:<18} {:>14} {:>14} {:>14} {:>14}",
            a.station,
            counts,
            opt(b.map(|b| b.consistency_mm)),
            num(a.consistency_mm, 4),
            opt(b.and_then(|b| b.distance_error_mm)),
            opt(a.distance_error_mm)
        );
    }
    let _ = writeln!(
        s,
        "(mm; consistency: RMS 3-D distance of the ball from its socket's mean; distance error: | |m0 - m1| - known |)"
    );
    s
}

pub fn text_sections(report: &CalibrationReport) -> Sections {
    let mut sec = vec![("Problem".to_string(), problem_text(report))];
    if !report.station_readings.is_empty() {
        sec.push(("Stations".to_string(), station_table(report)));
    }
    sec.push(("Levenberg-Marquardt".to_string(), solver_text(report)));
    sec.push((
        "Residuals (measured - computed)".to_string(),
        residuals_text(report),
    ));
    sec.push(("Parameters".to_string(), parameters_text(report)));
    sec.push(("Uncertainty".to_string(), uncertainty_text(report)));
    sec.push((
        "Predicted end-point accuracy".to_string(),
        predicted_text(report),
    ));
    sec.push((
        "Residuals per pairing (chuck / sphere / bar)".to_string(),
        groups_text(report),
    ));
    sec.push((
        "Systematic residuals (per bar, per station)".to_string(),
        systematic_text(report),
    ));
    sec.push(("Outliers".to_string(), outliers_text(report)));
    Sections(sec)
}

/// The problem: sizes, the rank, what is held and why, the start.
fn problem_text(report: &CalibrationReport) -> String {
    let summary = &report.summary;
    let held_fixed = &report.held_fixed;
    let held_fixed_by = match report.held_fixed_by {
        HeldChoice::Identifiability => "identifiability",
        HeldChoice::AllFree => "all-free",
    };
    let rank_line = report.identifiability.as_ref().map(|ident| {
        format!(
            "identifiability: rank {} of {} unknowns (at most {} for end-point data); holding {} fixed",
            ident.rank,
            ident.n_params,
            ident.max_identifiable,
            ident.fixed.len()
        )
    });
    let mut s = String::new();
    let _ = writeln!(
        s,
        "model {}: {} readings ({} residuals), {} unknowns, {} free",
        report.model_name,
        report.n_readings,
        summary.n_residuals,
        summary.params.len(),
        summary.n_free
    );
    if let Some(line) = rank_line {
        let _ = writeln!(s, "{line}");
    }
    let _ = writeln!(
        s,
        "held fixed ({}, chosen by {held_fixed_by}): {}",
        held_fixed.len(),
        if held_fixed.is_empty() {
            "none".to_string()
        } else {
            held_fixed.join(", ")
        }
    );
    let _ = writeln!(s, "loss: {:?}", summary.loss);
    if let Some(g) = report
        .identifiability
        .as_ref()
        .and_then(|i| i.gauge.as_ref())
    {
        let _ = writeln!(
            s,
            "never seen: {} ({} directions): {}; held by convention: {}",
            g.what, g.dimension, g.reason, g.convention
        );
    }
    if let Some(p) = &summary.sensor_placement {
        let _ = writeln!(s, "start: the sensor frame {}", p.describe());
    }
    s
}

/// The iterations, the termination and the verdict.
fn solver_text(report: &CalibrationReport) -> String {
    let summary = &report.summary;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>5} {:>14} {:>10} {:>12} {:>10} {:>9}",
        "iter", "cost (1/2 chi2)", "lambda", "|step| (scaled)", "gradient", "accepted"
    );
    for r in &summary.trace {
        let _ = writeln!(
            s,
            "{:>5} {:>14.6e} {:>10.2e} {:>12.3e} {:>10.3e} {:>9}",
            r.iteration,
            r.cost,
            r.lambda,
            r.step_norm_scaled,
            r.gradient_max_norm,
            if r.accepted { "yes" } else { "no" }
        );
    }
    let _ = writeln!(
        s,
        "termination: {:?} after {} accepted steps ({} trials)",
        summary.termination, summary.iterations, summary.total_iterations
    );
    let _ = writeln!(
        s,
        "cost {:.6e} -> {:.6e}; rank {} of {} free; reduced chi-square {:.4} ({} degrees of freedom)",
        summary.initial_cost,
        summary.final_cost,
        summary.rank,
        summary.n_free,
        summary.reduced_chi_square,
        summary.degrees_of_freedom
    );
    let _ = writeln!(
        s,
        "verdict: {} ({})",
        if summary.usable {
            "USABLE"
        } else {
            "NOT USABLE"
        },
        summary.usable_reason
    );
    s
}

/// Residual statistics before and after, per kind and per measured point.
fn residuals_text(report: &CalibrationReport) -> String {
    let summary = &report.summary;
    let before = &report.residuals_before;
    let mut s = residual_table(before, &summary.residuals);
    if !report.point_errors_after.is_empty() {
        let _ = writeln!(s, "per measured point, 3-D distance |measured - computed|:");
        s.push_str(&point_error_lines("before", &report.point_errors_before));
        s.push_str(&point_error_lines("after", &report.point_errors_after));
    }
    s
}

/// Every unknown: before, after, change, sigma, held.
fn parameters_text(report: &CalibrationReport) -> String {
    let rows = &report.parameters;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<14} {:>5} {:>16} {:>16} {:>13} {:>12} {:>6}",
        "parameter",
        "unit",
        "before (unit)",
        "after (unit)",
        "change (unit)",
        "std (unit)",
        "fixed"
    );
    // A held link angle can move a little: the chart holds a rotation about an axis (L2.rz),
    // which the file's Euler angles spread over alpha, beta and gamma.
    let mut held_but_moved = false;
    for r in rows {
        let moved = fixed(r.after, 6) != fixed(r.before, 6);
        held_but_moved |= r.fixed && moved;
        let _ = writeln!(
            s,
            "{:<14} {:>5} {:>16} {:>16} {:>13} {:>12} {:>6}",
            r.name,
            r.unit,
            fixed(r.before, 6),
            fixed(r.after, 6),
            if r.fixed && !moved {
                "-".into()
            } else {
                num(r.change, 6)
            },
            match (r.fixed, r.std_dev) {
                (true, _) => "-".into(),
                (false, Some(sd)) => num(sd, 6),
                (false, None) => "undetermined".into(),
            },
            if r.fixed { "fixed" } else { "" }
        );
    }
    if held_but_moved {
        let _ = writeln!(
            s,
            "a link angle marked fixed can still change: what is held is the link's turn about \
             an axis (held fixed: {}), which the file's alpha, beta and gamma share",
            report.held_fixed.join(", ")
        );
    }
    if report.bar_offsets_identified {
        let _ = writeln!(
            s,
            "bar offsets are not part of the model file: add them to the bars' reference_length_mm"
        );
    }
    s
}

/// The residual sigma, the strongest correlations, the undetermined directions.
fn uncertainty_text(report: &CalibrationReport) -> String {
    let unc = report.uncertainty.as_ref();
    let unc_error = report.uncertainty_error.as_deref();
    let mut s = String::new();
    match unc {
        Some(u) => {
            let _ = writeln!(
                s,
                "residual sigma {:.4} (observed residual size in units of the stated sigmas; std devs are scaled by it)",
                u.residual_sigma
            );
            let threshold = report.correlation_threshold;
            if u.correlations.is_empty() {
                let _ = writeln!(s, "no correlation above {threshold} in magnitude");
            } else {
                let _ = writeln!(
                    s,
                    "{} correlations above {threshold} in magnitude, strongest first:",
                    u.correlations.len()
                );
                for c in u.correlations.iter().take(MAX_LISTED) {
                    let _ = writeln!(s, "  {:<14} {:<14} {:+.4}", c.a, c.b, c.rho);
                }
            }
            if !u.undetermined.is_empty() {
                let _ = writeln!(
                    s,
                    "{} direction(s) of the free parameters are not determined by the data:",
                    u.undetermined.len()
                );
                for d in u.undetermined.iter().take(MAX_LISTED) {
                    // The largest few components say what moves; --json has them all.
                    let parts: Vec<String> = d
                        .components
                        .iter()
                        .take(6)
                        .map(|(n, w)| format!("{w:+.3} {n}"))
                        .collect();
                    let more = if d.components.len() > 6 { " ..." } else { "" };
                    let _ = writeln!(s, "  {}{more}", parts.join(" "));
                }
            }
        }
        None => {
            let _ = writeln!(
                s,
                "no uncertainty figures: {}",
                unc_error.unwrap_or("unknown")
            );
        }
    }
    s
}

/// The verdict and why, in one line.
pub fn verdict_line(report: &CalibrationReport) -> String {
    let s = &report.summary;
    format!(
        "{}: {}",
        if s.usable { "USABLE" } else { "NOT USABLE" },
        s.usable_reason
    )
}

/// The stated sigma of each kind of residual the data hold, as `ball-bar 0.03 mm`.
fn stated_sigma_words(report: &CalibrationReport) -> String {
    let sg = &report.stated_sigmas;
    let kinds: Vec<String> = report
        .summary
        .residuals
        .iter()
        .map(|r| match r.kind {
            ResidualKind::BallBar => format!("ball-bar {} mm", sg.ballbar_mm),
            ResidualKind::Position => format!("position {} mm", sg.position_mm),
            ResidualKind::PosePosition => format!("pose position {} mm", sg.pose_position_mm),
            ResidualKind::PoseOrientation => {
                format!("pose orientation {} deg", sg.pose_orientation_deg)
            }
            ResidualKind::Socket => format!("socket {} mm", sg.socket_mm),
            ResidualKind::Distance => "distance (per reading)".to_string(),
            ResidualKind::Prior => "prior (per unknown)".to_string(),
        })
        .collect();
    kinds.join(", ")
}

fn outliers_text(report: &CalibrationReport) -> String {
    let mut s = String::new();
    let t = report.outlier_threshold_sigma;
    let fitted = report.uncertainty.as_ref().map(|u| u.residual_sigma);
    let _ = writeln!(
        s,
        "{} readings beyond {t} x the stated sigma ({}); {}",
        report.outliers.len(),
        stated_sigma_words(report),
        match fitted {
            Some(f) => format!(
                "{} beyond {t} x the fitted sigma ({} x the stated: the fit's own scatter)",
                report.outliers_beyond_fitted_sigma,
                fixed(f, 3)
            ),
            None => "no fitted sigma (no uncertainty figures)".to_string(),
        }
    );
    if !report.outliers.is_empty() {
        let _ = writeln!(
            s,
            "largest first (size in stated sigmas and in mm):\n{:>14} {:>8} {:>12} {:>12}",
            "reading", "pose", "size (sigma)", "size (mm)"
        );
        for o in report.outliers.iter().take(MAX_LISTED) {
            // The CSV line where the data came from a file, else the 1-based reading number.
            let _ = writeln!(
                s,
                "{:>14} {:>8} {:>12.2} {:>12.4}",
                o.reading.to_string(),
                o.pose_id,
                o.size_sigma,
                o.size_mm
            );
        }
    }
    s
}

fn predicted_text(report: &CalibrationReport) -> String {
    let mut s = String::new();
    match &report.predicted_accuracy {
        Some(p) => {
            let _ = writeln!(
                s,
                "predicted 1-sigma position error of the measured point (sphere) at the \
                 configurations of {} of the {} readings:",
                p.accuracy.configurations, p.n_readings
            );
            let a = &p.accuracy;
            let _ = writeln!(
                s,
                "  RMS {} mm, median {} mm, p95 {} mm, max {} mm",
                fixed(a.rms_mm, 4),
                fixed(a.p50_mm, 4),
                fixed(a.p95_mm, 4),
                fixed(a.max_mm, 4)
            );
            let _ = writeln!(
                s,
                "the parameter covariance propagated to the end-point: it holds the noise model's \
                 independent per-reading noise (scaled to the fit), not systematic errors the \
                 model lacks (backlash, compliance, thermal drift), which add to it"
            );
        }
        None => {
            let _ = writeln!(s, "none: there are no uncertainty figures");
        }
    }
    s
}

fn groups_text(report: &CalibrationReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<34} {:>8} {:>12} {:>12} {:>12}",
        "pairing", "readings", "mean (mm)", "RMS (mm)", "max|r| (mm)"
    );
    for g in &report.groups {
        let _ = writeln!(
            s,
            "{:<34} {:>8} {:>12} {:>12} {:>12}",
            g.label,
            g.readings,
            g.mean.map_or("-".into(), |m| fixed(m, 4)),
            fixed(g.rms, 4),
            fixed(g.max_abs, 4)
        );
    }
    let _ = writeln!(
        s,
        "(positions: RMS and max of the 3-D distance per reading; a pairing whose mean is off \
         the others points at its bar's length or its chuck)"
    );
    s
}

/// Bars and stations whose readings sit off the fit as a group, with the hints.
fn systematic_text(report: &CalibrationReport) -> String {
    let sy = &report.systematic;
    let mut s = String::new();
    if report.bar_offsets_identified {
        let _ = writeln!(s, "bar offsets are unknowns of this fit (see Parameters)");
    } else if !sy.bars.is_empty() {
        let _ = writeln!(
            s,
            "{:<12} {:>8} {:>12} {:>12} {:>14} {:>8}",
            "bar", "readings", "mean (mm)", "RMS (mm)", "offset (mm)", "z"
        );
        for b in &sy.bars {
            let offset = match (b.offset_mm, b.offset_sigma_mm) {
                (Some(o), Some(sd)) => format!("{} +- {}", fixed(o, 3), fixed(sd, 3)),
                _ => "not testable".to_string(),
            };
            let _ = writeln!(
                s,
                "{:<12} {:>8} {:>12} {:>12} {:>14} {:>8}",
                b.bar,
                b.readings,
                fixed(b.mean_mm, 4),
                fixed(b.rms_mm, 4),
                offset,
                b.z.map_or("-".into(), |z| fixed(z, 1))
            );
        }
    }
    for st in &sy.stations {
        let [x, y, z] = st.mean_mm;
        let _ = writeln!(
            s,
            "station {:<12} {:>6} readings, mean ({}, {}, {}) mm, z {}",
            st.station,
            st.readings,
            fixed(x, 4),
            fixed(y, 4),
            fixed(z, 4),
            fixed(st.z, 1)
        );
    }
    let _ = writeln!(
        s,
        "(offset: what freeing the bar's length offset would find, with the part the link \
         lengths absorb taken out; |z| >= {} is flagged)",
        sy.threshold_z
    );
    for h in &sy.hints {
        let _ = writeln!(s, "hint: {h}");
    }
    s
}

/// Per-point 3-D position errors, a line per kind.
pub fn point_error_lines(label: &str, stats: &[PointErrorStats]) -> String {
    let mut s = String::new();
    for p in stats {
        let _ = writeln!(
            s,
            "{label:<10} {:<14} {:>7} points: RMS {} mm, mean {}, p50 {}, p90 {}, p95 {}, p99 {}, max {} mm",
            format!("{:?}", p.kind),
            p.points,
            fixed(p.rms_mm, 4),
            fixed(p.mean_mm, 4),
            fixed(p.p50_mm, 4),
            fixed(p.p90_mm, 4),
            fixed(p.p95_mm, 4),
            fixed(p.p99_mm, 4),
            fixed(p.max_mm, 4)
        );
    }
    s
}

pub fn validation_text(h: &HeldOut, path: Option<&std::path::Path>) -> String {
    let c = &h.comparison;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} held-out readings{} (not fitted), design values -> calibrated:",
        c.n_readings,
        path.map_or(String::new(), |p| format!(" from {}", p.display()))
    );
    s.push_str(&residual_table(&c.before, &c.after));
    if !c.point_after.is_empty() {
        let _ = writeln!(s, "per measured point, 3-D distance:");
        s.push_str(&point_error_lines("before", &c.point_before));
        s.push_str(&point_error_lines("after", &c.point_after));
    }
    if let Some(p) = h.predicted_accuracy.as_ref().map(|p| &p.accuracy) {
        let _ = writeln!(
            s,
            "predicted 1-sigma end-point error there: RMS {} mm, p95 {} mm, max {} mm",
            fixed(p.rms_mm, 4),
            fixed(p.p95_mm, 4),
            fixed(p.max_mm, 4)
        );
    }
    s
}

/// What holding the encoder scales at 1 costs: the fit RMS of each kind beside the free fit's.
pub fn scales_cost_line(fixed: &CalibrationReport, free: &CalibrationReport) -> String {
    let parts: Vec<String> = fixed
        .summary
        .residuals
        .iter()
        .map(|a| {
            let b = free.summary.residuals.iter().find(|b| b.kind == a.kind);
            format!(
                "{:?} RMS {} {} (free scales: {})",
                a.kind,
                num(a.rms, 5),
                a.unit,
                b.map_or("-".into(), |b| num(b.rms, 5))
            )
        })
        .collect();
    format!(
        "encoder scales held at 1 (--fix-scales): {}",
        parts.join("; ")
    )
}
