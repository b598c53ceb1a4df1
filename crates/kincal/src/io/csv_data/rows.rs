//! The data rows of a measurement CSV: each parsed on its own ([`RowParser`]), then taken in
//! file order into the dataset ([`Rows`]).

use nalgebra::Vector3;

use super::cells::{
    id_index, parse_id, parse_kind, parse_num, parse_u64, resolve_bar, resolve_bar_bytes, trim,
};
use super::columns::{Col, col_label, kind_word, required};
use super::duplicates::{Duplicates, key_of};
use super::header::Layout;
use super::number::{parse_short_decimal_end, parse_short_digits};
use super::report::Ctx;
use super::units::UnitEvidence;
use crate::io::csv_records::{Record, Records};
use crate::io::{IoError, IoErrorKind, MAX_ABS_VALUE, WarningKind};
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
    /// The columns, when every row is a ball-bar reading that [`RowParser::parse_plain`] can
    /// read in place.
    plain: Option<Vec<Plain>>,
}

/// A column of a file of ball-bar readings alone, as [`RowParser::parse_plain`] reads it.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Plain {
    Pose,
    Chuck,
    Sphere,
    Bar,
    Joint(usize),
    Length,
}

impl<'a> RowParser<'a> {
    pub fn new(
        layout: &'a Layout,
        fixed_kind: Option<ObservationKind>,
        fixture: &'a Fixture,
        header_line: usize,
    ) -> Self {
        let mut parser = RowParser {
            layout,
            fixed_kind,
            fixture,
            header_line,
            plain: None,
        };
        parser.plain = parser.plain_columns();
        parser
    }

    /// The columns of a file whose rows are all ball-bar readings (no kind, station or extra
    /// column; a fixture with bars), each one a pose, id, bar, joint or length.
    fn plain_columns(&self) -> Option<Vec<Plain>> {
        let layout = self.layout;
        let ballbar = self.fixed_kind == Some(ObservationKind::BallBar);
        let needed = [Col::Chuck, Col::Sphere, Col::Length];
        if !ballbar
            || self.fixture.bars.is_empty()
            || !layout.extras.is_empty()
            || !needed.iter().all(|&c| layout.has(c))
        {
            return None;
        }
        let known = [
            (Col::Pose, Plain::Pose),
            (Col::Chuck, Plain::Chuck),
            (Col::Sphere, Plain::Sphere),
            (Col::Bar, Plain::Bar),
            (Col::Length, Plain::Length),
        ];
        (0..layout.n_cols)
            .map(|c| match layout.joints.iter().position(|&jc| jc == c) {
                Some(j) => Some(Plain::Joint(j)),
                None => known
                    .iter()
                    .find(|&&(col, _)| layout.col(col) == Some(c))
                    .map(|&(_, p)| p),
            })
            .collect()
    }

    /// Data row `line` read in place from `text` (the row and the rest of its block), when the
    /// file allows it and every cell is plain and valid: digits for ids, decimals that
    /// [`super::number::parse_short_decimal`] reads, a bar's name or index, commas, a line end.
    /// Returns the row as [`RowParser::parse`] reads it (its joint readings in `q`) and the
    /// bytes before its line end; `None` for anything else (a comment, a blank, a quote, white
    /// space, another form of number, an error), which `parse` then reads. Most rows need no
    /// record of their cells.
    #[inline]
    pub fn parse_plain(&self, line: usize, text: &[u8], q: &mut [f64]) -> Option<(Parsed, usize)> {
        let columns = self.plain.as_deref()?;
        let fixture = self.fixture;
        let (mut pose_id, mut chuck, mut sphere, mut bar, mut length_mm) = (None, 0, 0, 0, 0.0);
        let mut at = 0;
        for (k, &column) in columns.iter().enumerate() {
            let cell = text.get(at..)?;
            let len = match column {
                Plain::Joint(j) => {
                    let (v, n) = parse_short_decimal_end(cell, MAX_ABS_VALUE as u64)?;
                    q[j] = v;
                    n
                }
                Plain::Length => {
                    let (v, n) = parse_short_decimal_end(cell, MAX_ABS_VALUE as u64)?;
                    length_mm = v;
                    n
                }
                Plain::Pose => {
                    let (v, n) = parse_short_digits(cell)?;
                    pose_id = Some(v);
                    n
                }
                Plain::Chuck => {
                    let (v, n) = parse_short_digits(cell)?;
                    chuck = id_index(v, fixture.chucks_mm.len())?;
                    n
                }
                Plain::Sphere => {
                    let (v, n) = parse_short_digits(cell)?;
                    sphere = id_index(v, fixture.spheres_mm.len())?;
                    n
                }
                Plain::Bar => {
                    let n = cell
                        .iter()
                        .position(|&b| matches!(b, b',' | b'\r' | b'\n' | b'"'))?;
                    bar = resolve_bar_bytes(&cell[..n], fixture)?;
                    n
                }
            };
            at += len;
            let end = *text.get(at)?;
            if k + 1 < columns.len() {
                if end != b',' {
                    return None;
                }
                at += 1;
            } else if !(end == b'\n' || (end == b'\r' && text.get(at + 1) == Some(&b'\n'))) {
                return None;
            }
        }
        // Not a length: `parse` words the error.
        if length_mm <= 0.0 {
            return None;
        }
        let observation = Observation::BallBar {
            chuck,
            sphere,
            bar,
            length_mm,
        };
        let kind = ObservationKind::BallBar;
        Some((
            Parsed {
                line,
                kind,
                pose_id,
                observation,
            },
            at,
        ))
    }

    /// The next row of `records` read in place ([`RowParser::parse_plain`], its joint readings in
    /// `q`) and moved past; `None` at the end and when the next line is for
    /// [`Records::next_record`].
    #[inline]
    pub fn next_plain<R: std::io::Read>(
        &self,
        records: &mut Records<'_, R>,
        q: &mut [f64],
    ) -> Result<Option<Parsed>, IoError> {
        let Some((line, text)) = records.peek_line()? else {
            return Ok(None);
        };
        Ok(self.parse_plain(line, text, q).map(|(parsed, len)| {
            records.skip_line(len);
            parsed
        }))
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

#[cfg(test)]
mod tests {
    use std::path::Path;

    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::super::header::{implied_kind, parse_header};
    use super::*;
    use crate::io::csv_records::Records;
    use crate::samples::{paper_fixture, puma560};

    /// A random data row for `header`'s columns, sometimes with a cell changed into one of the
    /// forms the in-place reader must leave to `parse` (or read the same).
    fn random_row(rng: &mut ChaCha8Rng, header: &[&str]) -> String {
        let cells: Vec<String> = header
            .iter()
            .map(|&name| {
                let plain = match name {
                    "pose" => rng.random_range(0..2_000_000u32).to_string(),
                    "chuck" | "sphere" => rng.random_range(1..=4u32).to_string(),
                    "bar" => ["bar460", "1", "bar460", "2"][rng.random_range(0..4)].to_string(),
                    "length_mm" => format!("{:?}", rng.random_range(300.0..2000.0f64)),
                    "station" => "".to_string(),
                    _ => {
                        let digits = rng.random_range(0..6);
                        format!("{:.digits$}", rng.random_range(-400.0..400.0f64))
                    }
                };
                if !rng.random_bool(0.15) {
                    return plain;
                }
                let odd = [
                    "",
                    " ",
                    "+1.5",
                    "1e2",
                    "\"7\"",
                    "0",
                    "-0",
                    "-3",
                    "5.",
                    ".5",
                    "00012",
                    "1 ",
                    " 1",
                    "12345678",
                    "0.1234567890123456789",
                    "1234567.1234567",
                    "12345678.5",
                    "bar9",
                    "3",
                    "x",
                    "#",
                    "1,",
                    "1.2.3",
                    "-",
                    "inf",
                    "NaN",
                    "9999999999",
                    "1000000000.5",
                ];
                if rng.random_bool(0.5) {
                    odd[rng.random_range(0..odd.len())].to_string()
                } else {
                    format!("{plain}{}", odd[rng.random_range(0..odd.len())])
                }
            })
            .collect();
        let mut row = cells.join(",");
        match rng.random_range(0..12) {
            0 => row.push_str("\r\n"),
            1 => row.push_str(",\n"),
            2 => row.insert(0, '#'),
            3 => {
                row.pop();
                row.push('\n');
            }
            _ => row.push('\n'),
        }
        row
    }

    #[test]
    fn a_row_read_in_place_is_the_row_parse_reads() {
        let (model, fixture) = (puma560(), paper_fixture());
        let path = Path::new("t.csv");
        let ctx = Ctx::new(path);
        let joints = ["q1_deg", "q2_deg", "q3_deg", "q4_deg", "q5_deg", "q6_deg"];
        let mut writer = vec!["pose", "chuck", "sphere", "bar"];
        writer.extend(joints);
        writer.push("length_mm");
        let mut shuffled = vec!["length_mm", "sphere"];
        shuffled.extend(joints.iter().rev());
        shuffled.push("chuck");
        let mut station = writer.clone();
        station.push("station");
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut in_place = 0;
        for (header, plain) in [(&writer, true), (&shuffled, true), (&station, false)] {
            let header_text = format!("{}\n", header.join(","));
            let mut records = Records::over_text(&header_text, path, 1);
            let header_record = records.next_record().unwrap().unwrap();
            let layout = parse_header(&ctx, 1, &header_record, &model).unwrap();
            let kind = Some(implied_kind(&ctx, 1, &layout).unwrap());
            let parser = RowParser::new(&layout, kind, &fixture, 1);
            assert_eq!(parser.plain.is_some(), plain, "{header:?}");
            for _ in 0..4000 {
                let row = random_row(&mut rng, header);
                // The rest of the block after the row, as the reader sees it.
                let text = format!("{row}{}", "1,2,3,4,5,6,7,8,9,10,11\n".repeat(2));
                let (mut q_in_place, mut q) = (vec![7.0; 6], vec![0.0; 6]);
                let Some((p, len)) = parser.parse_plain(5, text.as_bytes(), &mut q_in_place) else {
                    continue;
                };
                in_place += 1;
                let mut records = Records::over_text(&text, path, 5);
                let record = records.next_record().unwrap().unwrap();
                let want = parser.parse(&ctx, &record, &mut q).unwrap();
                assert_eq!(format!("{p:?}"), format!("{want:?}"), "{row:?}");
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&q_in_place), bits(&q), "{row:?}");
                assert_eq!(len, row.trim_end_matches(['\r', '\n']).len(), "{row:?}");
            }
        }
        assert!(in_place > 800, "only {in_place} rows read in place");
    }
}
