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
    let err = |line: usize, column: &str, message: String| {
        let e = IoError::new(IoErrorKind::Invalid, path, message).at_line(line);
        if column == "-" {
            e
        } else {
            e.with_field(Field::Column(column.to_string()))
        }
    };
    let mut r = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(input);
    let header = r
        .headers()
        .map_err(|e| err(1, "-", format!("cannot read the header: {e}")))?
        .clone();
    let want = plan_csv_header(model);
    for (k, name) in want.iter().enumerate() {
        match header.get(k) {
            Some(h) if h == name => {}
            Some(h) => {
                return Err(err(
                    1,
                    name,
                    format!("header column {} is {h:?}, expected {name:?}", k + 1),
                ));
            }
            None => return Err(err(1, name, "missing header column".into())),
        }
    }
    if header.len() != want.len() {
        return Err(err(
            1,
            "-",
            format!("{} header columns, expected {}", header.len(), want.len()),
        ));
    }
    let mut plan = Plan::default();
    for rec in r.records() {
        let rec = rec.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line() as usize);
            err(line, "-", e.to_string())
        })?;
        let line = rec.position().map_or(0, |p| p.line() as usize);
        if rec.len() != want.len() {
            return Err(err(
                line,
                "-",
                format!("{} fields, expected {}", rec.len(), want.len()),
            ));
        }
        let num = |k: usize| -> Result<f64, IoError> {
            let s = &rec[k];
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(
                        line,
                        &want[k],
                        format!("expected a finite number, got {s:?}"),
                    )
                })
        };
        let id = |k: usize, count: usize| -> Result<usize, IoError> {
            let s = &rec[k];
            match s.parse::<usize>() {
                Ok(v) if v >= 1 && v <= count => Ok(v - 1),
                _ => Err(err(
                    line,
                    &want[k],
                    format!("expected an id from 1 to {count}, got {s:?}"),
                )),
            }
        };
        let kind = match &rec[1] {
            "data" => PointKind::Data,
            "via" => PointKind::Via,
            other => {
                return Err(err(
                    line,
                    "kind",
                    format!("expected data or via, got {other:?}"),
                ));
            }
        };
        let mut q = Vec::with_capacity(model.n_readings());
        for (j, joint) in model.reading_joints().enumerate() {
            let v = num(8 + j)?;
            if !joint.within_limits(v) {
                return Err(err(
                    line,
                    &want[8 + j],
                    format!(
                        "{v} is outside joint {}'s limits [{}, {}]",
                        joint.name, joint.lower, joint.upper
                    ),
                ));
            }
            q.push(v);
        }
        plan.points.push(PlanPoint {
            kind,
            chuck: id(2, fixture.chucks_mm.len())?,
            sphere: id(3, fixture.spheres_mm.len())?,
            bar: id(4, fixture.bars.len())?,
            shell_radius_mm: num(5)?,
            latitude_deg: num(6)?,
            longitude_deg: num(7)?,
            q,
        });
    }
    Ok(plan)
}
