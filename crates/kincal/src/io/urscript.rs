//! A plan as a Universal Robots program (URScript), and the log it writes back as a measurement
//! data set (documented for users in `docs/formats.md`).
//!
//! The script visits every point of the plan with `movej` (joint values written in degrees
//! inside `d2r(...)`, so the text holds the plan's numbers exactly), asks for a bar mounting at
//! each change of pairing, and at each data point stops, waits, and logs one line:
//!
//! ```text
//! kincal_reading [INDEX, LENGTH_UM, Q1_URAD, ..., Q6_URAD]
//! ```
//!
//! `INDEX` is the plan point's index (the plan CSV's `index` column), `LENGTH_UM` the bar length
//! in micrometres the operator typed (`-1` when waiting on a digital input: the lengths then come
//! from the LVDT's own file), the joints the controller's actual positions in microradians
//! (whole numbers: URScript prints floats with few digits). [`read_urscript_log`] finds these
//! lines anywhere in a controller log and turns them into ball-bar readings.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use crate::cell::plan::{Plan, PointKind};
use crate::io::{IoError, IoErrorKind, fmt_f64};
use crate::measure::fixture::Fixture;
use crate::measure::measurement::{Dataset, Observation, Reading};
use crate::model::{JointKind, Model};

/// What the script waits for at each data point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WaitFor {
    /// The operator types the bar length into a dialogue (`request_float_from_primary_client`).
    Operator,
    /// Standard digital input `n` goes high (the LVDT's logger took its reading), then low.
    DigitalInput(u8),
}

/// Settings of the script.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UrScriptOptions {
    pub wait: WaitFor,
    /// Joint speed and acceleration of every `movej` (deg/s, deg/s^2). Defaults 20 and 40.
    pub speed_deg_s: f64,
    pub acceleration_deg_s2: f64,
    /// Pause after arriving at a data point, before waiting (s). Default 0.5.
    pub settle_s: f64,
}

impl Default for UrScriptOptions {
    fn default() -> Self {
        UrScriptOptions {
            wait: WaitFor::Operator,
            speed_deg_s: 20.0,
            acceleration_deg_s2: 40.0,
            settle_s: 0.5,
        }
    }
}

/// Why a script cannot be written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UrScriptError {
    #[error("URScript drives six revolute joints; the model has {0}")]
    Joints(String),
    #[error("plan point {index}: {message}")]
    Point { index: usize, message: String },
    #[error("invalid option: {0}")]
    Option(String),
}

/// The marker of a logged reading.
pub const LOG_MARKER: &str = "kincal_reading";

/// Writes `plan` as a URScript program for `model` (six revolute joints) in `fixture`.
pub fn write_urscript(
    plan: &Plan,
    model: &Model,
    fixture: &Fixture,
    opts: &UrScriptOptions,
) -> Result<String, UrScriptError> {
    check_urscript_input(model, opts)?;
    let n_data = plan.n_data();
    let mut s = String::new();
    let w = &mut s;
    write_header(w, plan, model, opts);
    let mut pairing = None;
    let mut reading = 0;
    for (index, p) in plan.points.iter().enumerate() {
        if p.q.len() != 6 || p.q.iter().any(|v| !v.is_finite()) {
            return Err(UrScriptError::Point {
                index,
                message: "needs six finite joint values".into(),
            });
        }
        let bar = fixture
            .bars
            .get(p.bar)
            .ok_or_else(|| UrScriptError::Point {
                index,
                message: format!("bar {} is not in the fixture", p.bar + 1),
            })?;
        if pairing != Some((p.chuck, p.sphere, p.bar)) {
            pairing = Some((p.chuck, p.sphere, p.bar));
            write_pairing_change(w, p, &bar.name);
        }
        let joints: Vec<String> =
            p.q.iter()
                .map(|v| format!("d2r({})", fmt_f64(*v)))
                .collect();
        let kind = match p.kind {
            PointKind::Data => "data",
            PointKind::Via => "via",
        };
        let _ = writeln!(
            w,
            "  movej([{}], a=kincal_a, v=kincal_v) # {kind} {index}",
            joints.join(", ")
        );
        if p.kind == PointKind::Data {
            reading += 1;
            write_reading(w, opts, index, reading, n_data);
        }
    }
    let _ = writeln!(
        w,
        "  popup(\"kincal plan done: {reading} readings\", \"kincal\")"
    );
    let _ = writeln!(w, "end");
    let _ = writeln!(w, "kincal_plan()");
    Ok(s)
}

/// A UR arm (six revolute joints) and usable speeds, acceleration and settle time.
fn check_urscript_input(model: &Model, opts: &UrScriptOptions) -> Result<(), UrScriptError> {
    if model.n_joints() != 6 || model.joints().iter().any(|j| j.kind != JointKind::Revolute) {
        return Err(UrScriptError::Joints(format!(
            "{} joints, not all revolute or not six",
            model.n_joints()
        )));
    }
    for (name, v) in [
        ("speed_deg_s", opts.speed_deg_s),
        ("acceleration_deg_s2", opts.acceleration_deg_s2),
    ] {
        if !(v > 0.0 && v.is_finite()) {
            return Err(UrScriptError::Option(format!("{name} must be positive")));
        }
    }
    if !(opts.settle_s >= 0.0 && opts.settle_s.is_finite()) {
        return Err(UrScriptError::Option("settle_s must be >= 0".into()));
    }
    Ok(())
}

/// The program's comments, its speed and acceleration (rad/s, rad/s^2 from deg), and the
/// logging function.
fn write_header(w: &mut String, plan: &Plan, model: &Model, opts: &UrScriptOptions) {
    let n_data = plan.n_data();
    let _ = writeln!(
        w,
        "# kincal plan for {}: {} data points, {} via points.",
        model.name(),
        n_data,
        plan.n_via()
    );
    let _ = writeln!(
        w,
        "# Joint values in degrees (d2r converts). Each reading is logged as\n\
         # {LOG_MARKER} [plan index, length in um (-1: from the LVDT's file), q1..q6 in urad];\n\
         # `kincal import urscript-log` turns the controller log into the measurement CSV."
    );
    let _ = writeln!(w, "def kincal_plan():");
    let _ = writeln!(w, "  kincal_v = d2r({})", fmt_f64(opts.speed_deg_s));
    let _ = writeln!(w, "  kincal_a = d2r({})", fmt_f64(opts.acceleration_deg_s2));
    let _ = writeln!(w, "  def kincal_log(index, length_um):");
    let _ = writeln!(w, "    q = get_actual_joint_positions()");
    let q: Vec<String> = (0..6)
        .map(|j| format!("floor(q[{j}] * 1000000 + 0.5)"))
        .collect();
    let _ = writeln!(
        w,
        "    textmsg(\"{LOG_MARKER} \", [index, length_um, {}])",
        q.join(", ")
    );
    let _ = writeln!(w, "  end");
}

/// The operator's prompt to mount the bar of point `p`'s pairing.
fn write_pairing_change(w: &mut String, p: &crate::cell::plan::PlanPoint, bar_name: &str) {
    let _ = writeln!(
        w,
        "  # pairing: chuck {}, sphere {}, bar {}",
        p.chuck + 1,
        p.sphere + 1,
        bar_name
    );
    let _ = writeln!(
        w,
        "  popup(\"Mount {} between chuck {} and sphere {}, then press Continue\", \"kincal\", blocking=True)",
        bar_name,
        p.chuck + 1,
        p.sphere + 1
    );
}

/// After reaching data point `index` (reading `reading` of `n_data`): settle, wait for the
/// length (typed in, or a digital input), log it.
fn write_reading(
    w: &mut String,
    opts: &UrScriptOptions,
    index: usize,
    reading: usize,
    n_data: usize,
) {
    if opts.settle_s > 0.0 {
        let _ = writeln!(w, "  sleep({})", fmt_f64(opts.settle_s));
    }
    match opts.wait {
        WaitFor::Operator => {
            let _ = writeln!(
                w,
                "  kincal_len = request_float_from_primary_client(\"Reading {reading} of {n_data} (plan point {index}): bar length in mm?\")"
            );
            let _ = writeln!(w, "  kincal_log({index}, floor(kincal_len * 1000 + 0.5))");
        }
        WaitFor::DigitalInput(n) => {
            let _ = writeln!(w, "  while not get_standard_digital_in({n}): sync() end");
            let _ = writeln!(w, "  kincal_log({index}, -1)");
            let _ = writeln!(w, "  while get_standard_digital_in({n}): sync() end");
        }
    }
}

/// One `movej` of a script written by [`write_urscript`].
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptMove {
    pub kind: PointKind,
    /// The plan point's index (from the line's comment).
    pub index: usize,
    /// Joint values (deg), as written inside `d2r(...)`.
    pub q_deg: Vec<f64>,
}

/// The moves of a script written by [`write_urscript`], in order; `path` names it in errors.
pub fn parse_urscript_moves(text: &str, path: &Path) -> Result<Vec<ScriptMove>, IoError> {
    let mut moves = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line_no = k + 1;
        let t = line.trim();
        let Some(rest) = t.strip_prefix("movej([") else {
            continue;
        };
        let bad = |m: String| IoError::new(IoErrorKind::Syntax, path, m).at_line(line_no);
        let (list, tail) = rest
            .split_once(']')
            .ok_or_else(|| bad("movej without a closing ]".into()))?;
        let q_deg = list
            .split(',')
            .map(|item| {
                let item = item.trim();
                item.strip_prefix("d2r(")
                    .and_then(|v| v.strip_suffix(')'))
                    .and_then(|v| v.parse::<f64>().ok())
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| bad(format!("{item:?} is not d2r(<degrees>)")))
            })
            .collect::<Result<Vec<f64>, IoError>>()?;
        let comment = tail
            .split_once('#')
            .map(|(_, c)| c.trim())
            .ok_or_else(|| bad("movej without its # data|via INDEX comment".into()))?;
        let (kind, index) = comment
            .split_once(' ')
            .ok_or_else(|| bad(format!("comment {comment:?} is not data|via INDEX")))?;
        let kind = match kind {
            "data" => PointKind::Data,
            "via" => PointKind::Via,
            other => return Err(bad(format!("{other:?} is neither data nor via"))),
        };
        let index = index
            .trim()
            .parse()
            .map_err(|_| bad(format!("plan index {index:?} is not a whole number")))?;
        moves.push(ScriptMove { kind, index, q_deg });
    }
    Ok(moves)
}

/// The readings a controller log holds (lines with [`LOG_MARKER`]), as ball-bar readings of
/// `plan`'s data points: `pose` is the plan index, chuck, sphere and bar come from the plan, the
/// joints from the log (urad to deg), the length from the log or, where it logged `-1`, from
/// `lengths_mm` (plan index to mm). A reading logged twice keeps the last.
pub fn read_urscript_log(
    text: &str,
    path: &Path,
    plan: &Plan,
    model: &Model,
    fixture: &Fixture,
    lengths_mm: &HashMap<usize, f64>,
) -> Result<Dataset, IoError> {
    let nj = model.n_joints();
    let mut readings: Vec<(usize, Vec<f64>, f64)> = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line_no = k + 1;
        let Some(pos) = line.find(LOG_MARKER) else {
            continue;
        };
        let bad = |m: String| IoError::new(IoErrorKind::Syntax, path, m).at_line(line_no);
        let rest = &line[pos + LOG_MARKER.len()..];
        let open = rest
            .find('[')
            .ok_or_else(|| bad("no [ after the marker".into()))?;
        let close = rest.find(']').ok_or_else(|| bad("no closing ]".into()))?;
        let values: Vec<i64> = rest[open + 1..close.max(open + 1)]
            .split(',')
            .map(|v| {
                let v = v.trim();
                // URScript may print a whole float as 123.0.
                v.parse::<i64>()
                    .ok()
                    .or_else(|| {
                        v.parse::<f64>()
                            .ok()
                            .filter(|f| f.fract() == 0.0)
                            .map(|f| f as i64)
                    })
                    .ok_or_else(|| bad(format!("{v:?} is not a whole number")))
            })
            .collect::<Result<_, _>>()?;
        if values.len() != 2 + nj {
            return Err(bad(format!(
                "{} values, expected {} (index, length_um, {nj} joints)",
                values.len(),
                2 + nj
            )));
        }
        let index = usize::try_from(values[0])
            .ok()
            .filter(|&i| i < plan.points.len() && plan.points[i].kind == PointKind::Data)
            .ok_or_else(|| {
                bad(format!(
                    "plan index {} is not a data point of the plan",
                    values[0]
                ))
            })?;
        let length_mm = if values[1] >= 0 {
            values[1] as f64 / 1000.0
        } else {
            *lengths_mm.get(&index).ok_or_else(|| {
                bad(format!(
                    "plan point {index}: no length logged and none in the lengths file"
                ))
            })?
        };
        if !(length_mm > 0.0 && length_mm.is_finite()) {
            return Err(bad(format!("plan point {index}: length {length_mm} mm")));
        }
        let q: Vec<f64> = values[2..]
            .iter()
            .map(|&u| (u as f64 * 1e-6).to_degrees())
            .collect();
        readings.retain(|r| r.0 != index);
        readings.push((index, q, length_mm));
    }
    if readings.is_empty() {
        return Err(IoError::new(
            IoErrorKind::Empty,
            path,
            format!("no {LOG_MARKER} lines: is this the log of a kincal script?"),
        ));
    }
    readings.sort_by_key(|r| r.0);
    let mut data = Dataset::new(nj);
    for (index, q, length_mm) in readings {
        let p = &plan.points[index];
        if p.chuck >= fixture.chucks_mm.len()
            || p.sphere >= fixture.spheres_mm.len()
            || p.bar >= fixture.bars.len()
        {
            return Err(IoError::new(
                IoErrorKind::UnknownId,
                path,
                format!("plan point {index}: chuck, sphere or bar outside the fixture"),
            ));
        }
        data.push(
            &q,
            Reading {
                pose_id: index as u64,
                observation: Observation::BallBar {
                    chuck: p.chuck,
                    sphere: p.sphere,
                    bar: p.bar,
                    length_mm,
                },
            },
        );
    }
    Ok(data)
}

/// Bar lengths by plan index from a CSV with columns `index` and `length_mm` (others ignored),
/// for readings logged without a length.
pub fn read_lengths_csv(path: &Path) -> Result<HashMap<usize, f64>, IoError> {
    let text = crate::io::read_text(path)?;
    let mut r = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let header = r
        .headers()
        .map_err(|e| IoError::new(IoErrorKind::Syntax, path, e.to_string()).at_line(1))?
        .clone();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h.eq_ignore_ascii_case(name))
            .ok_or_else(|| {
                IoError::new(IoErrorKind::Missing, path, "missing header column")
                    .at_line(1)
                    .with_field(crate::io::Field::Column(name.into()))
            })
    };
    let (ci, cl) = (col("index")?, col("length_mm")?);
    let mut out = HashMap::new();
    for rec in r.records() {
        let rec = rec.map_err(|e| IoError::new(IoErrorKind::Syntax, path, e.to_string()))?;
        let line = rec.position().map_or(0, |p| p.line() as usize);
        let at = |column: &str, m: String, kind| {
            IoError::new(kind, path, m)
                .at_line(line)
                .with_field(crate::io::Field::Column(column.into()))
        };
        let (i, l) = (rec.get(ci).unwrap_or(""), rec.get(cl).unwrap_or(""));
        let index: usize = i.parse().map_err(|_| {
            at(
                "index",
                format!("{i:?} is not a plan index"),
                IoErrorKind::Type,
            )
        })?;
        let length: f64 = l
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite() && *v > 0.0)
            .ok_or_else(|| {
                at(
                    "length_mm",
                    format!("{l:?} is not a positive length"),
                    IoErrorKind::Invalid,
                )
            })?;
        if out.insert(index, length).is_some() {
            return Err(at(
                "index",
                format!("plan index {index} given twice"),
                IoErrorKind::Invalid,
            ));
        }
    }
    Ok(out)
}
