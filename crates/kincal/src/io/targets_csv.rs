//! The targets CSV of `kincal compensate` and the compensated copy it writes
//! (documented for users in `docs/formats.md`).
//!
//! - **Joint targets**: columns `q1_deg .. qN_deg` (`qN_mm` for a prismatic joint; a bare `qN`
//!   is read in the joint's unit), one robot program point per row. A plan CSV is a targets file.
//! - **Pose targets**: columns `x_mm, y_mm, z_mm, alpha_deg, beta_deg, gamma_deg` (the end-point
//!   frame in the world, `Trans * Rz(alpha) * Ry(beta) * Rx(gamma)`), optionally with joint
//!   columns as configuration hints (a row's hint cells all filled or all blank).
//!
//! The output keeps every input column and row, in order: the target columns hold the
//! compensated values (blank for a failed row, so that nothing uncompensated is sent by
//! mistake), the joint columns of a pose file the calibrated joints, and four columns are added:
//! `status, position_residual_mm, orientation_residual_deg, message`.

use std::path::Path;

use crate::cell::compensate::{CompensatedRow, PoseTarget, RowStatus};
use crate::io::{Field, IoError, IoErrorKind};
use crate::model::{JointKind, Model};

/// The pose columns, in order.
pub const POSE_COLUMNS: [&str; 6] = ["x_mm", "y_mm", "z_mm", "alpha_deg", "beta_deg", "gamma_deg"];

/// The targets of a file.
#[derive(Clone, Debug, PartialEq)]
pub enum Targets {
    Joints(Vec<Vec<f64>>),
    Poses(Vec<PoseTarget>),
}

/// A read targets file: its cells (to copy through) and its targets.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetsFile {
    pub header: Vec<String>,
    pub records: Vec<Vec<String>>,
    /// 1-based line of each record.
    pub lines: Vec<usize>,
    /// Column of each joint (0-based joint order); empty for a pose file without hints.
    pub joint_columns: Vec<usize>,
    /// Columns of the pose, for a pose file.
    pub pose_columns: Option<[usize; 6]>,
    pub targets: Targets,
}

impl TargetsFile {
    pub fn len(&self) -> usize {
        self.records.len()
    }
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }
}

fn joint_column(header: &[String], j: usize, kind: JointKind) -> Result<Option<usize>, String> {
    let unit = kind.unit().to_string();
    let other = match kind {
        JointKind::Revolute => "mm",
        JointKind::Prismatic => "deg",
    };
    let bare = format!("q{}", j + 1);
    if header.iter().any(|h| *h == format!("{bare}_{other}")) {
        return Err(format!(
            "column {bare}_{other}: joint {} is {kind:?}, its readings are in {unit}",
            j + 1
        ));
    }
    Ok(header
        .iter()
        .position(|h| *h == format!("{bare}_{unit}") || *h == bare))
}

/// Reads a targets file for `model` (its joints name the joint columns).
pub fn read_targets(path: &Path, model: &Model) -> Result<TargetsFile, IoError> {
    let text = crate::io::read_text(path)?;
    parse_targets(&text, path, model)
}

/// Parses targets `text` (`path` names it in errors).
pub fn parse_targets(text: &str, path: &Path, model: &Model) -> Result<TargetsFile, IoError> {
    let bad = |kind, line: usize, message: String| IoError::new(kind, path, message).at_line(line);
    let mut r = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let header: Vec<String> = r
        .headers()
        .map_err(|e| bad(IoErrorKind::Syntax, 1, e.to_string()))?
        .iter()
        .map(str::to_string)
        .collect();
    let (joint_columns, pose_columns) = target_columns(&header, path, model)?;
    let mut records = Vec::new();
    let mut lines = Vec::new();
    for rec in r.records() {
        let rec = rec.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line() as usize);
            bad(IoErrorKind::ColumnCount, line, e.to_string())
        })?;
        lines.push(rec.position().map_or(0, |p| p.line() as usize));
        records.push(rec.iter().map(str::to_string).collect::<Vec<_>>());
    }
    if records.is_empty() {
        return Err(IoError::new(IoErrorKind::Empty, path, "no targets"));
    }
    let number = |line: usize, rec: &[String], c: usize| -> Result<f64, IoError> {
        rec[c]
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| {
                bad(
                    IoErrorKind::Type,
                    line,
                    format!("{:?} is not a finite number", rec[c]),
                )
                .with_field(Field::Column(header[c].clone()))
            })
    };
    let joints = |line: usize, rec: &[String]| -> Result<Vec<f64>, IoError> {
        joint_columns
            .iter()
            .map(|&c| number(line, rec, c))
            .collect()
    };
    let targets = match pose_columns {
        None => Targets::Joints(
            records
                .iter()
                .zip(&lines)
                .map(|(rec, &line)| joints(line, rec))
                .collect::<Result<_, _>>()?,
        ),
        Some(cols) => Targets::Poses(
            records
                .iter()
                .zip(&lines)
                .map(|(rec, &line)| {
                    let mut pose = [0.0; 6];
                    for (v, &c) in pose.iter_mut().zip(&cols) {
                        *v = number(line, rec, c)?;
                    }
                    let blank = joint_columns.iter().all(|&c| rec[c].is_empty());
                    let joint_hint = if blank {
                        None
                    } else {
                        Some(joints(line, rec)?)
                    };
                    Ok(PoseTarget { pose, joint_hint })
                })
                .collect::<Result<_, IoError>>()?,
        ),
    };
    Ok(TargetsFile {
        header,
        records,
        lines,
        joint_columns,
        pose_columns,
        targets,
    })
}

/// The joint columns (all of them or none) and the pose columns (all or none) of a header.
type Columns = (Vec<usize>, Option<[usize; 6]>);

fn target_columns(header: &[String], path: &Path, model: &Model) -> Result<Columns, IoError> {
    let bad = |kind, message: String| IoError::new(kind, path, message).at_line(1);
    let mut joint_columns = Vec::new();
    for (j, joint) in model.reading_joints().enumerate() {
        match joint_column(header, j, joint.kind) {
            Err(m) => return Err(bad(IoErrorKind::Units, m)),
            Ok(Some(c)) => joint_columns.push(c),
            Ok(None) => {}
        }
    }
    let pose: Vec<Option<usize>> = POSE_COLUMNS
        .iter()
        .map(|c| header.iter().position(|h| h == c))
        .collect();
    let pose_columns = if pose.iter().any(Option::is_some) {
        if let Some(k) = pose.iter().position(Option::is_none) {
            return Err(bad(
                IoErrorKind::Missing,
                format!(
                    "a pose file needs all of {}; {} is missing",
                    POSE_COLUMNS.join(", "),
                    POSE_COLUMNS[k]
                ),
            ));
        }
        Some(std::array::from_fn(|k| pose[k].expect("checked")))
    } else {
        None
    };
    let n = model.n_readings();
    if !joint_columns.is_empty() && joint_columns.len() != n {
        return Err(bad(
            IoErrorKind::JointCount,
            format!(
                "the model {} has {n} joints, so the joint columns are q1..q{n}; found {}",
                model.name(),
                joint_columns.len()
            ),
        ));
    }
    if pose_columns.is_none() && joint_columns.is_empty() {
        return Err(bad(
            IoErrorKind::Missing,
            format!(
                "no target columns: joint targets need q1_deg..q{n}_deg (qN_mm for a prismatic \
                 joint), pose targets {}",
                POSE_COLUMNS.join(", ")
            ),
        ));
    }
    Ok((joint_columns, pose_columns))
}

/// The compensated copy of `file` as CSV text (see the module docs).
pub fn compensated_csv(file: &TargetsFile, rows: &[CompensatedRow]) -> Result<String, IoError> {
    let fail =
        |e: &dyn std::fmt::Display| IoError::new(IoErrorKind::Io, Path::new("-"), e.to_string());
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header = file.header.clone();
    header.extend(
        [
            "status",
            "position_residual_mm",
            "orientation_residual_deg",
            "message",
        ]
        .map(String::from),
    );
    w.write_record(&header).map_err(|e| fail(&e))?;
    for (rec, row) in file.records.iter().zip(rows) {
        let mut out = rec.clone();
        let ok = row.status == RowStatus::Ok;
        let (target_cols, values): (Vec<usize>, &[f64]) = match file.pose_columns {
            None => (file.joint_columns.clone(), &row.output),
            Some(cols) => (cols.to_vec(), &row.output),
        };
        for (k, &c) in target_cols.iter().enumerate() {
            out[c] = if ok {
                values[k].to_string()
            } else {
                String::new()
            };
        }
        if file.pose_columns.is_some() {
            for (k, &c) in file.joint_columns.iter().enumerate() {
                out[c] = if ok {
                    row.joints[k].to_string()
                } else {
                    String::new()
                };
            }
        }
        let status = status_name(row.status);
        out.extend([
            status.to_string(),
            row.position_residual_mm.to_string(),
            row.orientation_residual_deg.to_string(),
            row.message.clone(),
        ]);
        w.write_record(&out).map_err(|e| fail(&e))?;
    }
    let bytes = w.into_inner().map_err(|e| fail(&e))?;
    Ok(String::from_utf8(bytes).expect("CSV of strings is UTF-8"))
}

/// The status as written in the file.
pub fn status_name(s: RowStatus) -> &'static str {
    match s {
        RowStatus::Ok => "ok",
        RowStatus::Limit => "limit",
        RowStatus::Singular => "singular",
        RowStatus::Unreachable => "unreachable",
        RowStatus::Invalid => "invalid",
    }
}

/// Writes the compensated copy atomically.
pub fn write_compensated(
    path: &Path,
    file: &TargetsFile,
    rows: &[CompensatedRow],
) -> Result<(), IoError> {
    let text = compensated_csv(file, rows)?;
    crate::io::write_atomic(path, text.as_bytes())
}
