//! The measurement CSV's header: the file column of every known column, joint and extra column.

use super::columns::{Class, Col, N_COLS, classify, col_label, kind_word, required};
use super::report::Ctx;
use crate::io::csv_records::Record;
use crate::io::{IoError, IoErrorKind};
use crate::measure::measurement::ObservationKind;
use crate::model::{JointKind, Model};

/// The layout the header declares.
pub(super) struct Layout {
    pub n_cols: usize,
    /// File column of each known column, by `Col as usize`.
    pub at: [Option<usize>; N_COLS],
    /// File column of each joint, in joint order.
    pub joints: Vec<usize>,
    /// File columns of the extra columns, in order, and their names as written.
    pub extras: Vec<usize>,
    pub extra_names: Vec<String>,
    /// Header names, as written (trimmed), for messages.
    pub names: Vec<String>,
}

impl Layout {
    #[inline]
    pub fn has(&self, c: Col) -> bool {
        self.at[c as usize].is_some()
    }
    #[inline]
    pub fn col(&self, c: Col) -> Option<usize> {
        self.at[c as usize]
    }
    /// The header name of known column `c`, which the file has.
    pub fn name_of(&self, c: Col) -> &str {
        &self.names[self.col(c).expect("a column the row's kind needs")]
    }
}

/// The layout of header record `header` (at `line`) against the model's joints.
pub(super) fn parse_header(
    ctx: &Ctx,
    line: usize,
    header: &Record,
    model: &Model,
) -> Result<Layout, IoError> {
    let mut layout = Layout {
        n_cols: header.len(),
        at: [None; N_COLS],
        joints: vec![usize::MAX; model.n_readings()],
        extras: Vec::new(),
        extra_names: Vec::new(),
        names: header.iter().map(|s| s.trim().to_string()).collect(),
    };
    check_delimiter(ctx, line, header)?;
    let classes: Vec<Class> = header.iter().map(classify).collect();
    check_is_header(ctx, line, header, &classes)?;
    for (c, class) in classes.into_iter().enumerate() {
        layout.place(ctx, line, header, model, c, class)?;
    }
    check_every_joint(ctx, line, &layout, model)?;
    Ok(layout)
}

/// A header of one column holding `;`, tab or `|`: a file with another delimiter.
fn check_delimiter(ctx: &Ctx, line: usize, header: &Record) -> Result<(), IoError> {
    if header.len() == 1
        && let only = header.get(0)
        && let Some(d) = [';', '\t', '|'].into_iter().find(|&d| only.contains(d))
    {
        return Err(ctx.err(
            IoErrorKind::Syntax,
            line,
            None,
            format!(
                "the header is one column holding {d:?} characters: the file looks \
                 {d:?}-delimited; kincal reads comma-separated values (save as CSV with ',')"
            ),
        ));
    }
    Ok(())
}

/// A first line without a known column but with a number is data, not a header.
fn check_is_header(
    ctx: &Ctx,
    line: usize,
    header: &Record,
    classes: &[Class],
) -> Result<(), IoError> {
    if !classes
        .iter()
        .any(|c| matches!(c, Class::Known(_) | Class::Joint(..)))
        && header.iter().any(|f| f.trim().parse::<f64>().is_ok())
    {
        return Err(ctx.err(
            IoErrorKind::MissingHeader,
            line,
            None,
            "the first line is data, not a header; start the file with the column names, e.g. pose,chuck,sphere,q1_deg,...,length_mm".into(),
        ));
    }
    Ok(())
}

/// Header column `c` (0-based) named again, first seen at column `first`.
fn duplicate(ctx: &Ctx, line: usize, name: &str, first: usize, c: usize) -> IoError {
    ctx.err(
        IoErrorKind::Invalid,
        line,
        Some(name),
        format!(
            "appears twice in the header (columns {} and {})",
            first + 1,
            c + 1
        ),
    )
}

impl Layout {
    /// Records header column `c` of class `class`.
    fn place(
        &mut self,
        ctx: &Ctx,
        line: usize,
        header: &Record,
        model: &Model,
        c: usize,
        class: Class,
    ) -> Result<(), IoError> {
        let name = &self.names[c];
        match class {
            Class::WrongUnit(msg) => {
                return Err(ctx.err(IoErrorKind::Units, line, Some(name), msg));
            }
            Class::Extra => {
                if let Some(first) = self
                    .extras
                    .iter()
                    .find(|&&e| header_eq_ignore_case(header.get(e), header.get(c)))
                {
                    return Err(duplicate(ctx, line, name, *first, c));
                }
                self.extras.push(c);
                self.extra_names.push(header.get(c).to_string());
            }
            Class::Joint(j, unit) => {
                check_joint_column(ctx, line, name, model, j, unit)?;
                if self.joints[j] != usize::MAX {
                    return Err(duplicate(ctx, line, name, self.joints[j], c));
                }
                self.joints[j] = c;
            }
            Class::Known(col) => {
                if let Some(first) = self.col(col) {
                    return Err(duplicate(ctx, line, name, first, c));
                }
                self.at[col as usize] = Some(c);
            }
        }
        Ok(())
    }
}

/// Column `name` reads joint `j` (0-based) in `unit` (deg or mm, `None` for a bare `q1`): the
/// model must have that joint, of the unit's kind.
fn check_joint_column(
    ctx: &Ctx,
    line: usize,
    name: &str,
    model: &Model,
    j: usize,
    unit: Option<JointKind>,
) -> Result<(), IoError> {
    let Some(joint) = model.reading_joints().nth(j) else {
        return Err(ctx.err(
            IoErrorKind::JointCount,
            line,
            Some(name),
            format!(
                "the model {} has {} joints, so its readings are q1..q{}",
                model.name(),
                model.n_readings(),
                model.n_readings()
            ),
        ));
    };
    if let Some(u) = unit
        && u != joint.kind
    {
        let (kind, want) = match joint.kind {
            JointKind::Revolute => ("revolute", "deg"),
            JointKind::Prismatic => ("prismatic", "mm"),
        };
        return Err(ctx.err(
            IoErrorKind::Units,
            line,
            Some(name),
            format!(
                "joint {} ({}) is {kind}: its readings are in {want} (q{}_{want})",
                j + 1,
                joint.name,
                j + 1
            ),
        ));
    }
    Ok(())
}

/// Every joint of the model has a column.
fn check_every_joint(
    ctx: &Ctx,
    line: usize,
    layout: &Layout,
    model: &Model,
) -> Result<(), IoError> {
    if let Some(j) = layout.joints.iter().position(|&c| c == usize::MAX) {
        let found = layout.joints.iter().filter(|&&c| c != usize::MAX).count();
        return Err(ctx.err(
            IoErrorKind::JointCount,
            line,
            None,
            format!(
                "no column for joint {} (q{}): the model {} has {} joints and the header names {found} joint columns",
                j + 1,
                j + 1,
                model.name(),
                model.n_readings()
            ),
        ));
    }
    Ok(())
}

/// The kind of every row of a file without a `kind` column.
pub(super) fn implied_kind(
    ctx: &Ctx,
    line: usize,
    layout: &Layout,
) -> Result<ObservationKind, IoError> {
    let has_pos = layout.has(Col::X) || layout.has(Col::Y) || layout.has(Col::Z);
    let has_rot = layout.has(Col::Rx) || layout.has(Col::Ry) || layout.has(Col::Rz);
    let kind = match (layout.has(Col::Length), has_pos || has_rot) {
        (true, true) => {
            return Err(ctx.err(
                IoErrorKind::Missing,
                line,
                None,
                "the header has both ball-bar (length_mm) and position columns; add a kind column (ballbar|position|pose) to say which each row is".into(),
            ));
        }
        (false, false) if layout.has(Col::Socket) => ObservationKind::Socket,
        (true, false) => ObservationKind::BallBar,
        (false, true) if has_rot => ObservationKind::Pose,
        (false, true) => ObservationKind::Position,
        (false, false) => {
            return Err(ctx.err(
                IoErrorKind::Missing,
                line,
                None,
                "no measurement columns: expected length_mm (ball-bar), x_mm,y_mm,z_mm (position) or x_mm..rz_deg (pose)".into(),
            ));
        }
    };
    if let Some(&missing) = required(kind).iter().find(|&&r| !layout.has(r)) {
        return Err(ctx.err(
            IoErrorKind::Missing,
            line,
            None,
            format!(
                "{} data needs a {} column",
                kind_word(kind),
                col_label(missing)
            ),
        ));
    }
    Ok(kind)
}

/// Whether two header names differ only in case or surrounding spaces (`X_mm` and `x_mm`).
fn header_eq_ignore_case(a: &str, b: &str) -> bool {
    a.trim().eq_ignore_ascii_case(b.trim())
}
