//! The plan CSV: the configurations `kincal plan` proposes (data points and via points), one per
//! row, for the robot to run and `kincal simulate` to replay. Documented in `docs/formats.md`.

use std::io::{BufRead, Write};
use std::path::Path;

use super::{Field, IoError, IoErrorKind};
use crate::cell::plan::{Plan, PlanPoint, PointKind};
use crate::measure::fixture::Fixture;
use crate::model::Model;

/// Column names of a plan file for `model`: `index,kind,chuck,sphere,bar,shell_radius_mm,
/// latitude_deg,longitude_deg,q1_deg..` (`qN_mm` for a prismatic joint).
pub fn plan_csv_header(model: &Model) -> Vec<String> {
    let mut h: Vec<String> = [
        "index",
        "kind",
        "chuck",
        "sphere",
        "bar",
        "shell_radius_mm",
        "latitude_deg",
        "longitude_deg",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for (j, joint) in model.reading_joints().enumerate() {
        h.push(format!("q{}_{}", j + 1, joint.kind.unit()));
    }
    h
}

/// Writes a plan as CSV (chuck, sphere and bar 1-based; floats in shortest round-trip form).
pub fn write_plan_csv(plan: &Plan, model: &Model, out: impl Write) -> Result<(), IoError> {
    let path = Path::new("plan");
    let io = |e: csv::Error| IoError::new(IoErrorKind::Io, path, e.to_string());
    let mut w = csv::Writer::from_writer(out);
    w.write_record(plan_csv_header(model)).map_err(io)?;
    for (i, p) in plan.points.iter().enumerate() {
        let mut rec = vec![
            i.to_string(),
            match p.kind {
                PointKind::Data => "data".into(),
                PointKind::Via => "via".into(),
            },
            (p.chuck + 1).to_string(),
            (p.sphere + 1).to_string(),
            (p.bar + 1).to_string(),
            p.shell_radius_mm.to_string(),
            p.latitude_deg.to_string(),
            p.longitude_deg.to_string(),
        ];
        rec.extend(p.q.iter().map(|v| v.to_string()));
        w.write_record(&rec).map_err(io)?;
    }
    w.flush().map_err(|e| IoError::os(path, "writing", &e))
}

/// Reads a plan written by [`write_plan_csv`]; `file` names the source in errors. Checks the
/// header, every number, the 1-based ids against `fixture` and the joint readings against
/// `model`'s limits.
pub fn read_plan_csv(
    input: impl BufRead,
    file: &str,
    model: &Model,
    fixture: &Fixture,
) -> Result<Plan, IoError> {
    let path = Path::new(file);
    let mut r = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(input);
    let header = r
        .headers()
        .map_err(|e| plan_error(path, 1, "-", format!("cannot read the header: {e}")))?
        .clone();
    let want = plan_csv_header(model);
    check_header(path, &header, &want)?;
    let mut plan = Plan::default();
    for rec in r.records() {
        let rec = rec.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line() as usize);
            plan_error(path, line, "-", e.to_string())
        })?;
        let row = PlanRow {
            path,
            line: rec.position().map_or(0, |p| p.line() as usize),
            rec: &rec,
            want: &want,
        };
        plan.points.push(row.point(model, fixture)?);
    }
    Ok(plan)
}

/// An error at `line` (1-based) of the plan CSV, in `column` ("-" for the whole line).
fn plan_error(path: &Path, line: usize, column: &str, message: String) -> IoError {
    let e = IoError::new(IoErrorKind::Invalid, path, message).at_line(line);
    if column == "-" {
        e
    } else {
        e.with_field(Field::Column(column.to_string()))
    }
}

/// The header is exactly `want`, in order.
fn check_header(path: &Path, header: &csv::StringRecord, want: &[String]) -> Result<(), IoError> {
    for (k, name) in want.iter().enumerate() {
        match header.get(k) {
            Some(h) if h == name => {}
            Some(h) => {
                return Err(plan_error(
                    path,
                    1,
                    name,
                    format!("header column {} is {h:?}, expected {name:?}", k + 1),
                ));
            }
            None => return Err(plan_error(path, 1, name, "missing header column".into())),
        }
    }
    if header.len() != want.len() {
        return Err(plan_error(
            path,
            1,
            "-",
            format!("{} header columns, expected {}", header.len(), want.len()),
        ));
    }
    Ok(())
}

/// One record of the plan CSV at `line`, its columns named by `want`.
struct PlanRow<'a> {
    path: &'a Path,
    line: usize,
    rec: &'a csv::StringRecord,
    want: &'a [String],
}

impl PlanRow<'_> {
    fn error(&self, column: &str, message: String) -> IoError {
        plan_error(self.path, self.line, column, message)
    }

    /// Column `k` as a finite number.
    fn num(&self, k: usize) -> Result<f64, IoError> {
        let s = &self.rec[k];
        s.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| {
                self.error(
                    &self.want[k],
                    format!("expected a finite number, got {s:?}"),
                )
            })
    }

    /// Column `k` as a 1-based id of one of `count` items, returned 0-based.
    fn id(&self, k: usize, count: usize) -> Result<usize, IoError> {
        let s = &self.rec[k];
        match s.parse::<usize>() {
            Ok(v) if v >= 1 && v <= count => Ok(v - 1),
            _ => Err(self.error(
                &self.want[k],
                format!("expected an id from 1 to {count}, got {s:?}"),
            )),
        }
    }

    /// The plan point: kind, pairing, shell and joint values (within the limits).
    fn point(&self, model: &Model, fixture: &Fixture) -> Result<PlanPoint, IoError> {
        if self.rec.len() != self.want.len() {
            return Err(self.error(
                "-",
                format!("{} fields, expected {}", self.rec.len(), self.want.len()),
            ));
        }
        let kind = match &self.rec[1] {
            "data" => PointKind::Data,
            "via" => PointKind::Via,
            other => {
                return Err(self.error("kind", format!("expected data or via, got {other:?}")));
            }
        };
        let mut q = Vec::with_capacity(model.n_readings());
        for (j, joint) in model.reading_joints().enumerate() {
            let v = self.num(8 + j)?;
            if !joint.within_limits(v) {
                return Err(self.error(
                    &self.want[8 + j],
                    format!(
                        "{v} is outside joint {}'s limits [{}, {}]",
                        joint.name, joint.lower, joint.upper
                    ),
                ));
            }
            q.push(v);
        }
        Ok(PlanPoint {
            kind,
            chuck: self.id(2, fixture.chucks_mm.len())?,
            sphere: self.id(3, fixture.spheres_mm.len())?,
            bar: self.id(4, fixture.bars.len())?,
            shell_radius_mm: self.num(5)?,
            latitude_deg: self.num(6)?,
            longitude_deg: self.num(7)?,
            q,
        })
    }
}
