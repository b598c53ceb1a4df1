//! The data rows of a measurement CSV, read one by one into the dataset.

use nalgebra::Vector3;

use super::cells::{parse_id, parse_kind, parse_num, parse_u64, resolve_bar, trim};
use super::columns::{Col, col_label, kind_word, required};
use super::duplicates::{Duplicates, key_of};
use super::header::Layout;
use super::report::Ctx;
use super::units::UnitEvidence;
use crate::io::csv_records::Record;
use crate::io::{IoError, IoErrorKind, WarningKind};
use crate::measure::fixture::Fixture;
use crate::measure::measurement::{Dataset, Observation, ObservationKind, Reading};
use crate::model::{JointKind, Model};

/// The data rows, read one by one into the dataset.
pub(super) struct Rows<'a> {
    layout: &'a Layout,
    fixed_kind: Option<ObservationKind>,
    model: &'a Model,
    fixture: &'a Fixture,
    header_line: usize,
    /// Data rows so far (the default pose id is the row's 1-based number).
    row: u64,
    pub data: Dataset,
    q: Vec<f64>,
    extra: Vec<String>,
    revolute: Vec<usize>,
    duplicates: Duplicates,
    pub units: UnitEvidence,
}

impl<'a> Rows<'a> {
    pub fn new(
        layout: &'a Layout,
        fixed_kind: Option<ObservationKind>,
        model: &'a Model,
        fixture: &'a Fixture,
        header_line: usize,
    ) -> Self {
        let mut data = Dataset::new(model.n_readings());
        data.extra_names = layout.extra_names.clone();
        Rows {
            layout,
            fixed_kind,
            model,
            fixture,
            header_line,
            row: 0,
            data,
            q: vec![0.0; model.n_readings()],
            extra: Vec::with_capacity(layout.extras.len()),
            revolute: (model.reading_joints().enumerate())
                .filter(|(_, joint)| joint.kind == JointKind::Revolute)
                .map(|(j, _)| j)
                .collect(),
            duplicates: Duplicates::default(),
            units: UnitEvidence::new(model),
        }
    }

    /// The row's kind: the file's, or its `kind` cell (whose columns must be present).
    fn kind(&self, ctx: &Ctx, rec: &Record) -> Result<ObservationKind, IoError> {
        if let Some(k) = self.fixed_kind {
            return Ok(k);
        }
        let layout = self.layout;
        let c = layout.col(Col::Kind).expect("kind column");
        let k = parse_kind(ctx, rec.line, rec.get(c))?;
        if let Some(&missing) = required(k).iter().find(|&&r| !layout.has(r)) {
            return Err(ctx.err(
                IoErrorKind::Missing,
                rec.line,
                Some("kind"),
                format!(
                    "a {} row needs a {} column, and the header has none",
                    kind_word(k),
                    col_label(missing)
                ),
            ));
        }
        Ok(k)
    }

    /// Reads one data row into the dataset.
    pub fn read(&mut self, ctx: &mut Ctx, rec: &Record) -> Result<(), IoError> {
        let (layout, line) = (self.layout, rec.line);
        if rec.len() != layout.n_cols {
            return Err(ctx.err(
                IoErrorKind::ColumnCount,
                line,
                None,
                format!(
                    "{} columns, but the header (line {}) has {}",
                    rec.len(),
                    self.header_line,
                    layout.n_cols
                ),
            ));
        }
        let kind = self.kind(ctx, rec)?;
        self.row += 1;
        let pose_id = match layout.col(Col::Pose) {
            Some(c) => parse_u64(ctx, line, &layout.names[c], rec.get(c))?,
            None => self.row,
        };
        for (j, &c) in layout.joints.iter().enumerate() {
            self.q[j] = if kind == ObservationKind::Distance {
                0.0
            } else {
                parse_num(ctx, line, &layout.names[c], rec.get(c), rec.window(c))?
            };
        }
        let observation = self.observation(ctx, rec, kind)?;
        let reading = Reading {
            pose_id,
            observation,
        };
        if let Some(first) = self.duplicates.earlier(key_of(&reading), line, &self.data) {
            let column = if layout.has(Col::Pose) {
                "pose"
            } else {
                "kind"
            };
            ctx.warn(WarningKind::Duplicate, line, column, || {
                let what = match observation {
                    Observation::BallBar { chuck, sphere, .. } => {
                        format!("pose {pose_id}, chuck {}, sphere {}", chuck + 1, sphere + 1)
                    }
                    Observation::Position { sphere, .. } => {
                        format!("position of sphere {} at pose {pose_id}", sphere + 1)
                    }
                    Observation::Pose { .. } => format!("pose {pose_id}"),
                    _ => format!("{} row at pose {pose_id}", kind_word(kind)),
                };
                format!("{what} repeats line {first}")
            });
        }
        for (j, joint) in self.model.reading_joints().enumerate() {
            let v = self.q[j];
            if kind != ObservationKind::Distance && !joint.within_limits(v) {
                ctx.warn(
                    WarningKind::OutsideLimits,
                    line,
                    &layout.names[layout.joints[j]],
                    || {
                        let unit = joint.kind.unit();
                        format!(
                            "{v} {unit} is outside joint {}'s limits [{}, {}] {unit}",
                            joint.name, joint.lower, joint.upper
                        )
                    },
                );
            }
        }
        self.units.row(line, &self.q, &self.revolute);
        self.extra.clear();
        self.extra
            .extend(layout.extras.iter().map(|&c| rec.get(c).to_string()));
        self.data.push_with_extra(&self.q, reading, &self.extra);
        self.data.set_last_line(line);
        if let Some(c) = layout.col(Col::Station) {
            let name = trim(rec.get(c));
            if !name.is_empty() {
                let i = self.data.len() - 1;
                self.data.set_station(i, name);
            }
        }
        Ok(())
    }

    /// The row's observation, by its kind.
    fn observation(
        &mut self,
        ctx: &mut Ctx,
        rec: &Record,
        kind: ObservationKind,
    ) -> Result<Observation, IoError> {
        let (layout, fixture, line) = (self.layout, self.fixture, rec.line);
        let num = |col: Col| -> Result<f64, IoError> {
            let c = layout.col(col).expect("required column present");
            parse_num(ctx, line, &layout.names[c], rec.get(c), rec.window(c))
        };
        let vec3 = |a: Col, b: Col, c: Col| -> Result<Vector3<f64>, IoError> {
            Ok(Vector3::new(num(a)?, num(b)?, num(c)?))
        };
        let id = |col: Col, what: &str, available: usize| -> Result<usize, IoError> {
            let c = layout.col(col).expect("id column present");
            parse_id(ctx, line, &layout.names[c], rec.get(c), available, what)
        };
        let units = &mut self.units;
        match kind {
            ObservationKind::BallBar => {
                let chuck = id(Col::Chuck, "chucks", fixture.chucks_mm.len())?;
                let sphere = id(Col::Sphere, "spheres", fixture.spheres_mm.len())?;
                let bar = parse_bar(ctx, line, layout, |c| rec.get(c), fixture)?;
                let length_mm = num(Col::Length)?;
                let length_col = &layout.names[layout.col(Col::Length).expect("length")];
                if length_mm <= 0.0 {
                    return Err(ctx.err(
                        IoErrorKind::Invalid,
                        line,
                        Some(length_col),
                        format!("{length_mm} is not a length; a ball-bar length is positive"),
                    ));
                }
                let b = &fixture.bars[bar];
                if !b.in_travel(length_mm) {
                    ctx.warn(WarningKind::OutsideTravel, line, length_col, || {
                        format!(
                            "{length_mm} mm is outside the travel of bar {} ({}..{} mm)",
                            b.name,
                            b.min_length_mm(),
                            b.max_length_mm()
                        )
                    });
                }
                units.ballbar(line, bar, length_mm, b.reference_length_mm);
                Ok(Observation::BallBar {
                    chuck,
                    sphere,
                    bar,
                    length_mm,
                })
            }
            ObservationKind::Position => {
                let sphere = match layout.col(Col::Sphere) {
                    Some(_) => id(Col::Sphere, "spheres", fixture.spheres_mm.len())?,
                    None if fixture.spheres_mm.is_empty() => {
                        return Err(ctx.err(
                            IoErrorKind::UnknownId,
                            line,
                            None,
                            "a position row measures sphere 1 (there is no sphere column), but the fixture has no spheres".into(),
                        ));
                    }
                    None => 0,
                };
                let position_mm = vec3(Col::X, Col::Y, Col::Z)?;
                units.position(line, position_mm.norm());
                Ok(Observation::Position {
                    sphere,
                    position_mm,
                })
            }
            ObservationKind::Pose => {
                let position_mm = vec3(Col::X, Col::Y, Col::Z)?;
                let rotation_vector_deg = vec3(Col::Rx, Col::Ry, Col::Rz)?;
                units.position(line, position_mm.norm());
                Ok(Observation::Pose {
                    position_mm,
                    rotation_vector_deg,
                })
            }
            ObservationKind::Socket | ObservationKind::Distance | ObservationKind::Prior => {
                socket_row(ctx, line, layout, |c| rec.get(c), kind, fixture)
            }
        }
    }
}

/// A socket or distance row's observation and duplicate key.
fn socket_row<'r>(
    ctx: &Ctx,
    line: usize,
    layout: &Layout,
    cell: impl Fn(usize) -> &'r str,
    kind: ObservationKind,
    fixture: &Fixture,
) -> Result<Observation, IoError> {
    let socket_id = |col: Col| -> Result<usize, IoError> {
        let c = layout.col(col).expect("required column present");
        Ok(parse_u64(ctx, line, &layout.names[c], cell(c))? as usize)
    };
    let num = |col: Col| -> Result<f64, IoError> {
        let c = layout.col(col).expect("required column present");
        parse_num(ctx, line, &layout.names[c], cell(c), cell(c).as_bytes())
    };
    let a = socket_id(Col::Socket)?;
    if kind == ObservationKind::Socket {
        let sphere = match layout.col(Col::Sphere) {
            Some(c) => parse_id(
                ctx,
                line,
                &layout.names[c],
                cell(c),
                fixture.spheres_mm.len(),
                "spheres",
            )?,
            None => 0,
        };
        return Ok(Observation::Socket { sphere, socket: a });
    }
    let b = socket_id(Col::SocketB)?;
    let (length_mm, sigma_mm) = (num(Col::Length)?, num(Col::SigmaMm)?);
    if !(length_mm > 0.0 && sigma_mm > 0.0) {
        return Err(ctx.err(
            IoErrorKind::Invalid,
            line,
            Some("sigma_mm"),
            format!("distance {length_mm} mm, sigma {sigma_mm} mm: both must be positive"),
        ));
    }
    let obs = Observation::Distance {
        a,
        b,
        length_mm,
        sigma_mm,
    };
    Ok(obs)
}

fn parse_bar<'r>(
    ctx: &Ctx,
    line: usize,
    layout: &Layout,
    cell: impl Fn(usize) -> &'r str,
    fixture: &Fixture,
) -> Result<usize, IoError> {
    let column = layout.col(Col::Bar);
    let text = column.map_or("", &cell);
    if fixture.bars.is_empty() {
        return Err(ctx.err(
            IoErrorKind::UnknownId,
            line,
            column.map(|c| layout.names[c].as_str()),
            "a ball-bar row needs a bar, and the fixture has no [[bar]]".into(),
        ));
    }
    if trim(text).is_empty() {
        return Ok(0);
    }
    resolve_bar(text, fixture).ok_or_else(|| {
        let names: Vec<&str> = fixture.bars.iter().map(|b| b.name.as_str()).collect();
        ctx.err(
            IoErrorKind::UnknownId,
            line,
            column.map(|c| layout.names[c].as_str()),
            format!(
                "{:?} is not a bar of the fixture; expected a name ({}) or an index 1..{}",
                text.trim(),
                names.join(", "),
                names.len()
            ),
        )
    })
}
