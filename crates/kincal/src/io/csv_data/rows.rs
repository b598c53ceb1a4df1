//! The data rows of a measurement CSV: each parsed on its own ([`RowParser`]), then taken in
//! file order into the dataset ([`Rows`]).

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

/// One data row as it reads on its own, before the checks that need the rows before it.
#[derive(Clone, Copy, Debug)]
pub(super) struct Parsed {
    pub line: usize,
    pub kind: ObservationKind,
    /// `None` without a pose column: the id is then the row's number.
    pub pose_id: Option<u64>,
    pub observation: Observation,
}

/// Reads one data row on its own: its cells and the errors they can have. Shared by the threads
/// that parse blocks of a file.
pub(super) struct RowParser<'a> {
    pub layout: &'a Layout,
    pub fixed_kind: Option<ObservationKind>,
    pub fixture: &'a Fixture,
    pub header_line: usize,
}

impl RowParser<'_> {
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

    /// Parses data row `rec`, its joint readings into `q`.
    pub fn parse(&self, ctx: &Ctx, rec: &Record, q: &mut [f64]) -> Result<Parsed, IoError> {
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
        let pose_id = match layout.col(Col::Pose) {
            Some(c) => Some(parse_u64(ctx, line, &layout.names[c], rec.get(c))?),
            None => None,
        };
        for (j, &c) in layout.joints.iter().enumerate() {
            q[j] = if kind == ObservationKind::Distance {
                0.0
            } else {
                parse_num(ctx, line, &layout.names[c], rec.get(c), rec.window(c))?
            };
        }
        Ok(Parsed {
            line,
            kind,
            pose_id,
            observation: self.observation(ctx, rec, kind)?,
        })
    }

    /// The row's observation, by its kind.
    fn observation(
        &self,
        ctx: &Ctx,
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
        match kind {
            ObservationKind::BallBar => {
                let chuck = id(Col::Chuck, "chucks", fixture.chucks_mm.len())?;
                let sphere = id(Col::Sphere, "spheres", fixture.spheres_mm.len())?;
                let bar = parse_bar(ctx, line, layout, |c| rec.get(c), fixture)?;
                let length_mm = num(Col::Length)?;
                if length_mm <= 0.0 {
                    return Err(ctx.err(
                        IoErrorKind::Invalid,
                        line,
                        Some(layout.name_of(Col::Length)),
                        format!("{length_mm} is not a length; a ball-bar length is positive"),
                    ));
                }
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
                Ok(Observation::Position {
                    sphere,
                    position_mm: vec3(Col::X, Col::Y, Col::Z)?,
                })
            }
            ObservationKind::Pose => Ok(Observation::Pose {
                position_mm: vec3(Col::X, Col::Y, Col::Z)?,
                rotation_vector_deg: vec3(Col::Rx, Col::Ry, Col::Rz)?,
            }),
            ObservationKind::Socket | ObservationKind::Distance | ObservationKind::Prior => {
                socket_row(ctx, line, layout, |c| rec.get(c), kind, fixture)
            }
        }
    }
}

/// The data rows, taken in file order into the dataset: what needs the rows before (repeats,
/// the row number, the unit evidence) and the warnings.
pub(super) struct Rows<'a> {
    layout: &'a Layout,
    model: &'a Model,
    fixture: &'a Fixture,
    /// Data rows so far (the default pose id is the row's 1-based number).
    row: u64,
    pub data: Dataset,
    /// The current row's joint readings.
    pub q: Vec<f64>,
    extra: Vec<String>,
    revolute: Vec<usize>,
    duplicates: Duplicates,
    pub units: UnitEvidence,
    /// Per bar, the outside-travel warning's text after the length (made at its first use: a
    /// random-pose file warns on every row).
    travel_text: Vec<Option<String>>,
}

impl<'a> Rows<'a> {
    pub fn new(layout: &'a Layout, model: &'a Model, fixture: &'a Fixture) -> Self {
        let mut data = Dataset::new(model.n_readings());
        data.extra_names = layout.extra_names.clone();
        Rows {
            layout,
            model,
            fixture,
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
            travel_text: vec![None; fixture.bars.len()],
        }
    }

    /// Reads one data row into the dataset.
    pub fn read(&mut self, parser: &RowParser, ctx: &mut Ctx, rec: &Record) -> Result<(), IoError> {
        let parsed = parser.parse(ctx, rec, &mut self.q)?;
        let layout = self.layout;
        let station = layout.col(Col::Station).map_or("", |c| trim(rec.get(c)));
        self.accept(
            ctx,
            &parsed,
            station,
            layout.extras.iter().map(|&c| rec.get(c)),
        );
        Ok(())
    }

    /// Takes row `p`, with joint readings `self.q`, its station's name (trimmed, `""` for
    /// none) and its extra cells, into the dataset.
    pub fn accept<'s>(
        &mut self,
        ctx: &mut Ctx,
        p: &Parsed,
        station: &str,
        extras: impl Iterator<Item = &'s str>,
    ) {
        let (layout, fixture, line) = (self.layout, self.fixture, p.line);
        self.row += 1;
        let pose_id = p.pose_id.unwrap_or(self.row);
        let (kind, observation) = (p.kind, p.observation);
        match observation {
            Observation::BallBar { bar, length_mm, .. } => {
                let b = &fixture.bars[bar];
                if !b.in_travel(length_mm) {
                    let text = &mut self.travel_text[bar];
                    ctx.warn(
                        WarningKind::OutsideTravel,
                        line,
                        layout.name_of(Col::Length),
                        || {
                            let rest = text.get_or_insert_with(|| {
                                format!(
                                    " mm is outside the travel of bar {} ({}..{} mm)",
                                    b.name,
                                    b.min_length_mm(),
                                    b.max_length_mm()
                                )
                            });
                            let mut message = length_mm.to_string();
                            message.push_str(rest);
                            message
                        },
                    );
                }
                self.units
                    .ballbar(line, bar, length_mm, b.reference_length_mm);
            }
            Observation::Position { position_mm, .. } | Observation::Pose { position_mm, .. } => {
                self.units.position(line, position_mm.norm());
            }
            _ => {}
        }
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
        if kind != ObservationKind::Distance {
            for (j, joint) in self.model.reading_joints().enumerate() {
                let v = self.q[j];
                if !joint.within_limits(v) {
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
        }
        self.units.row(line, &self.q, &self.revolute);
        self.extra.clear();
        self.extra.extend(extras.map(str::to_string));
        self.data.push_with_extra(&self.q, reading, &self.extra);
        self.data.set_last_line(line);
        if !station.is_empty() {
            let i = self.data.len() - 1;
            self.data.set_station(i, station);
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
