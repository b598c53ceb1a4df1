//! The measurement CSV: one reading per row, with a header naming the columns.
//!
//! ```text
//! pose,chuck,sphere,bar,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,length_mm
//! 1,1,1,bar460,10.5,-30.25,120.0,0.0,45.0,0.0,460.0132
//! ```
//!
//! Columns (names are matched without regard to case or surrounding spaces):
//! - `kind` (optional): `ballbar`, `position` or `pose` for each row. Without it every row is of
//!   the kind the columns imply: `length_mm` ball-bar, `rx_deg..` pose, `x_mm..` position.
//! - `pose` (optional): the planned pose id, an integer >= 0 (default: the row's 1-based number).
//! - `chuck`, `sphere`: 1-based ids into the fixture. `bar`: a bar name or 1-based index
//!   (names first); optional, blank or absent means bar 1.
//! - `q1 .. qN` or `q1_deg` / `q1_mm`: the controller's joint readings, deg for revolute joints,
//!   mm for prismatic ones; exactly the model's joints.
//! - `length_mm`; `x_mm, y_mm, z_mm` (world frame); `rx_deg, ry_deg, rz_deg` (rotation vector of
//!   `world_from_endpoint`).
//! - `station` (optional): the name of the station (instrument set-up or fixture placement) the
//!   reading was taken at; positions are then in that station's frame. Blank or absent: the
//!   first station (the world).
//! - `kind = socket`: the ball (`sphere`, default 1) sits in socket `socket` (the tool's id,
//!   an integer >= 0) of the row's station; no measurement columns.
//! - `kind = distance`: a known distance `length_mm` with sigma `sigma_mm` between sockets
//!   `socket` and `socket_b` of the row's station; its joint cells are ignored (may be blank).
//! - Anything else is kept, verbatim and in order, in `Dataset::extra_names/extra_values`.
//!
//! Lines starting with `#` are comments; blank lines are skipped; a UTF-8 byte order mark and
//! CRLF line ends are accepted. Cells a row's kind does not use are ignored (the writer leaves
//! them blank).
//!
//! Errors (reading stops): bad header, wrong column counts, non-numbers, NaN or infinity,
//! ids outside the fixture, joint columns that do not match the model, and values whose scale
//! says they are metres or radians (see [`CsvOptions::check_units`]). Warnings (reading goes on):
//! a repeated (pose, chuck, sphere), a ball-bar length outside its bar's travel, a joint reading
//! outside its limits.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::Vector3;

use super::csv_records::{Record, Records};
use super::{
    Field, IoError, IoErrorKind, Loaded, MAX_ABS_VALUE, Warning, WarningKind, underflowed,
};
use crate::measure::fixture::Fixture;
use crate::measure::measurement::{Dataset, Observation, ObservationKind, Reading};
use crate::model::{JointKind, Model};

/// How to read a measurement CSV.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CsvOptions {
    /// Reject data whose scale points to a unit mistake (default `true`):
    /// - every ball-bar length below 1/100 of its bar's reference length (metres, not mm);
    /// - every position within 1/100 of the model's reach, when that reach is at least 100 mm
    ///   (metres, not mm; needs two rows or more);
    /// - every revolute reading within ±2π while some revolute joint's limits span 180 deg or
    ///   more (radians, not degrees; needs two rows or more and a reading that is not zero).
    pub check_units: bool,
}

impl Default for CsvOptions {
    fn default() -> Self {
        CsvOptions { check_units: true }
    }
}

/// A known non-joint column (joint columns are kept apart, in `Layout::joints`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Col {
    Kind,
    Pose,
    Chuck,
    Sphere,
    Bar,
    Length,
    X,
    Y,
    Z,
    Rx,
    Ry,
    Rz,
    Station,
    Socket,
    SocketB,
    SigmaMm,
}

/// A header name's meaning: a known column, a unit mistake (the message), or an extra column.
pub(super) enum Class {
    Known(Col),
    /// A joint reading (0-based joint) and the unit its suffix gave (`None` for a bare `q1`).
    Joint(usize, Option<JointKind>),
    WrongUnit(String),
    Extra,
}

pub(super) fn classify(raw: &str) -> Class {
    let name = raw.trim().to_ascii_lowercase();
    let known = match name.as_str() {
        "kind" => Some(Col::Kind),
        "pose" => Some(Col::Pose),
        "chuck" => Some(Col::Chuck),
        "sphere" => Some(Col::Sphere),
        "bar" => Some(Col::Bar),
        "length_mm" => Some(Col::Length),
        "x_mm" => Some(Col::X),
        "y_mm" => Some(Col::Y),
        "z_mm" => Some(Col::Z),
        "rx_deg" => Some(Col::Rx),
        "ry_deg" => Some(Col::Ry),
        "rz_deg" => Some(Col::Rz),
        "station" => Some(Col::Station),
        "socket" => Some(Col::Socket),
        "socket_b" => Some(Col::SocketB),
        "sigma_mm" => Some(Col::SigmaMm),
        _ => None,
    };
    if let Some(c) = known {
        return Class::Known(c);
    }
    for base in ["length", "x", "y", "z"] {
        for unit in ["m", "cm", "in"] {
            if name == format!("{base}_{unit}") {
                return Class::WrongUnit(format!(
                    "kincal expects mm: name the column {base}_mm and give the values in mm"
                ));
            }
        }
    }
    for base in ["rx", "ry", "rz"] {
        if name == format!("{base}_rad") {
            return Class::WrongUnit(format!(
                "kincal expects degrees: name the column {base}_deg and give the values in deg"
            ));
        }
    }
    if let Some(rest) = name.strip_prefix('q') {
        let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
        if digits > 0 {
            let (num, unit) = rest.split_at(digits);
            if let Ok(k) = num.parse::<usize>()
                && k >= 1
            {
                match unit {
                    "" => return Class::Joint(k - 1, None),
                    "_deg" => return Class::Joint(k - 1, Some(JointKind::Revolute)),
                    "_mm" => return Class::Joint(k - 1, Some(JointKind::Prismatic)),
                    "_rad" => {
                        return Class::WrongUnit(format!(
                            "kincal expects revolute joint readings in degrees: name the column q{k}_deg (or q{k}) and give the values in deg"
                        ));
                    }
                    _ => {}
                }
            }
        }
    }
    Class::Extra
}

/// The layout the header declares.
struct Layout {
    n_cols: usize,
    /// File column of each known column, by `Col as usize`.
    at: [Option<usize>; N_COLS],
    /// File column of each joint, in joint order.
    joints: Vec<usize>,
    /// File columns of the extra columns, in order, and their names as written.
    extras: Vec<usize>,
    extra_names: Vec<String>,
    /// Header names, as written (trimmed), for messages.
    names: Vec<String>,
}

/// Number of [`Col`] variants.
const N_COLS: usize = 16;

impl Layout {
    fn has(&self, c: Col) -> bool {
        self.at[c as usize].is_some()
    }
    fn col(&self, c: Col) -> Option<usize> {
        self.at[c as usize]
    }
}

pub(super) fn kind_word(kind: ObservationKind) -> &'static str {
    match kind {
        ObservationKind::BallBar => "ballbar",
        ObservationKind::Position => "position",
        ObservationKind::Pose => "pose",
        ObservationKind::Socket => "socket",
        ObservationKind::Distance => "distance",
        ObservationKind::Prior => "prior",
    }
}

/// Columns each kind of row needs.
fn required(kind: ObservationKind) -> &'static [Col] {
    match kind {
        ObservationKind::BallBar => &[Col::Chuck, Col::Sphere, Col::Length],
        ObservationKind::Position => &[Col::X, Col::Y, Col::Z],
        ObservationKind::Pose => &[Col::X, Col::Y, Col::Z, Col::Rx, Col::Ry, Col::Rz],
        ObservationKind::Socket => &[Col::Socket],
        ObservationKind::Distance => &[Col::Socket, Col::SocketB, Col::Length, Col::SigmaMm],
        // Priors come from the set-up, not from data files.
        ObservationKind::Prior => &[],
    }
}

fn col_label(c: Col) -> &'static str {
    match c {
        Col::Kind => "kind",
        Col::Pose => "pose",
        Col::Chuck => "chuck",
        Col::Sphere => "sphere",
        Col::Bar => "bar",
        Col::Length => "length_mm",
        Col::X => "x_mm",
        Col::Y => "y_mm",
        Col::Z => "z_mm",
        Col::Rx => "rx_deg",
        Col::Ry => "ry_deg",
        Col::Rz => "rz_deg",
        Col::Station => "station",
        Col::Socket => "socket",
        Col::SocketB => "socket_b",
        Col::SigmaMm => "sigma_mm",
    }
}

/// Warnings of one kind listed in full in [`Loaded::warnings`]; the rest are only counted, in
/// [`Loaded::warnings_not_listed`] (a random-pose file can warn on every row).
pub const MAX_LISTED_WARNINGS: usize = 1000;

/// Reads a measurement CSV file against a model and fixture, streaming: the text is never held
/// whole, only the readings.
pub fn load_dataset(
    path: &Path,
    model: &Model,
    fixture: &Fixture,
    options: &CsvOptions,
) -> Result<Loaded<Dataset>, IoError> {
    let file = std::fs::File::open(path).map_err(|e| IoError::os(path, "reading", &e))?;
    let size = file.metadata().map_or(0, |m| m.len() as usize);
    read_dataset(file, size, path, model, fixture, options)
}

/// Parses measurement CSV text; `path` names the file in errors and warnings.
pub fn parse_dataset(
    text: &str,
    path: &Path,
    model: &Model,
    fixture: &Fixture,
    options: &CsvOptions,
) -> Result<Loaded<Dataset>, IoError> {
    read_dataset(text.as_bytes(), text.len(), path, model, fixture, options)
}

/// Errors and warnings about one file.
struct Ctx<'a> {
    path: &'a Path,
    warnings: Vec<Warning>,
    /// Warnings listed so far, by kind (duplicate, outside travel, outside limits).
    listed: [usize; 3],
    not_listed: usize,
}

impl Ctx<'_> {
    fn err(&self, kind: IoErrorKind, line: usize, column: Option<&str>, msg: String) -> IoError {
        let mut e = IoError::new(kind, self.path, msg).at_line(line);
        if let Some(c) = column {
            e = e.with_field(Field::Column(c.to_string()));
        }
        e
    }
    /// A warning; its message is only formatted while the kind has room in the list.
    fn warn(
        &mut self,
        kind: WarningKind,
        line: usize,
        column: &str,
        message: impl FnOnce() -> String,
    ) {
        let k = match kind {
            WarningKind::Duplicate => 0,
            WarningKind::OutsideTravel => 1,
            WarningKind::OutsideLimits => 2,
        };
        if self.listed[k] >= MAX_LISTED_WARNINGS {
            self.not_listed += 1;
            return;
        }
        self.listed[k] += 1;
        self.warnings.push(Warning {
            kind,
            path: self.path.to_path_buf(),
            line: Some(line),
            field: Some(Field::Column(column.to_string())),
            message: message(),
        });
    }
}

/// The measurement CSV from any source of bytes; `size` (bytes, 0 if unknown) sizes the
/// readings up front.
fn read_dataset<R: std::io::Read>(
    source: R,
    size: usize,
    path: &Path,
    model: &Model,
    fixture: &Fixture,
    options: &CsvOptions,
) -> Result<Loaded<Dataset>, IoError> {
    let mut ctx = Ctx {
        path,
        warnings: Vec::new(),
        listed: [0; 3],
        not_listed: 0,
    };
    let mut records = Records::new(source, path);
    let Some(header) = records.next_record()? else {
        return Err(IoError::new(
            IoErrorKind::Empty,
            path,
            "the file is empty; expected a header line and one reading per row",
        ));
    };
    let header_line = header.line;
    let layout = parse_header(&ctx, header_line, &header, model)?;
    let Some(first) = records.next_record()? else {
        return Err(ctx.err(
            IoErrorKind::Empty,
            header_line,
            None,
            "the file has a header but no readings".into(),
        ));
    };
    // Without a `kind` column, the columns say what every row is.
    let fixed_kind = if layout.has(Col::Kind) {
        None
    } else {
        Some(implied_kind(&ctx, header_line, &layout)?)
    };
    let mut rows = Rows::new(&layout, fixed_kind, model, fixture, header_line);
    rows.data.reserve(size / (first.bytes() + 1) + 1);
    rows.read(&mut ctx, &first)?;
    while let Some(record) = records.next_record()? {
        rows.read(&mut ctx, &record)?;
    }
    let Rows {
        mut data, units, ..
    } = rows;
    data.shrink_to_fit();
    if options.check_units {
        check_units(&ctx, &layout, &units, model, fixture)?;
    }
    Ok(Loaded {
        value: data,
        warnings: ctx.warnings,
        warnings_not_listed: ctx.not_listed,
    })
}

/// What identifies a repeated reading: (kind, pose id, chuck, sphere).
type Key = (u8, u64, usize, usize);

fn key_of(r: &Reading) -> Key {
    match r.observation {
        Observation::BallBar { chuck, sphere, .. } => (0, r.pose_id, chuck, sphere),
        Observation::Position { sphere, .. } => (1, r.pose_id, 0, sphere),
        Observation::Pose { .. } => (2, r.pose_id, 0, 0),
        Observation::Socket { sphere, socket } => (3, r.pose_id, socket, sphere),
        Observation::Distance { a, b, .. } => (4, r.pose_id, a, b),
        Observation::Prior { unknown, .. } => (5, r.pose_id, unknown, 0),
    }
}

/// Finds repeated readings. While pose ids do not decrease (the usual file), only the current
/// pose id's readings are kept; after that, every reading's key, in a map.
#[derive(Default)]
struct Duplicates {
    run: Vec<(Key, usize)>,
    map: Option<HashMap<Key, usize>>,
    /// Line of every reading so far, to build the map.
    lines: Vec<usize>,
}

/// Readings of one pose id searched one by one before the map takes over.
const MAX_RUN: usize = 64;

impl Duplicates {
    /// The line of an earlier reading with `key`, if any; records this one (reading number
    /// `data.len()`, at `line`).
    fn earlier(&mut self, key: Key, line: usize, data: &Dataset) -> Option<usize> {
        if self.map.is_none() {
            let pose = self.run.first().map(|(k, _)| k.1);
            if pose.is_some_and(|p| key.1 < p) || self.run.len() >= MAX_RUN {
                let mut map = HashMap::with_capacity(2 * data.len());
                for (r, reading) in data.readings().iter().enumerate() {
                    map.entry(key_of(reading)).or_insert(self.lines[r]);
                }
                self.map = Some(map);
            } else if pose.is_some_and(|p| key.1 > p) {
                self.run.clear();
            }
        }
        self.lines.push(line);
        if let Some(map) = &mut self.map {
            return match map.entry(key) {
                std::collections::hash_map::Entry::Occupied(e) => Some(*e.get()),
                std::collections::hash_map::Entry::Vacant(v) => {
                    v.insert(line);
                    None
                }
            };
        }
        match self.run.iter().find(|(k, _)| *k == key) {
            Some(&(_, first)) => Some(first),
            None => {
                self.run.push((key, line));
                None
            }
        }
    }
}

/// What the unit checks need, gathered row by row (see [`check_units`]).
struct UnitEvidence {
    first_row_line: usize,
    rows: usize,
    lengths: usize,
    /// Line and bar of the first ball-bar reading.
    first_length: (usize, usize),
    longest: f64,
    all_lengths_tiny: bool,
    /// 1/100 of the model's reach (mm).
    tiny_position_mm: f64,
    positions: usize,
    first_position_line: usize,
    farthest: f64,
    all_positions_tiny: bool,
    /// The largest |q| of any revolute joint (deg).
    largest_revolute: f64,
}

/// The data rows, read one by one into the dataset.
struct Rows<'a> {
    layout: &'a Layout,
    fixed_kind: Option<ObservationKind>,
    model: &'a Model,
    fixture: &'a Fixture,
    header_line: usize,
    /// Data rows so far (the default pose id is the row's 1-based number).
    row: u64,
    data: Dataset,
    q: Vec<f64>,
    extra: Vec<String>,
    revolute: Vec<usize>,
    duplicates: Duplicates,
    units: UnitEvidence,
}

impl<'a> Rows<'a> {
    fn new(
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
            units: UnitEvidence {
                first_row_line: 0,
                rows: 0,
                lengths: 0,
                first_length: (0, 0),
                longest: 0.0,
                all_lengths_tiny: true,
                tiny_position_mm: 0.01 * reach_mm(model),
                positions: 0,
                first_position_line: 0,
                farthest: 0.0,
                all_positions_tiny: true,
                largest_revolute: 0.0,
            },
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
    fn read(&mut self, ctx: &mut Ctx, rec: &Record) -> Result<(), IoError> {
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
                parse_num(ctx, line, &layout.names[c], rec.get(c))?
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
        let units = &mut self.units;
        if units.rows == 0 {
            units.first_row_line = line;
        }
        units.rows += 1;
        for &j in &self.revolute {
            units.largest_revolute = units.largest_revolute.max(self.q[j].abs());
        }
        self.extra.clear();
        self.extra
            .extend(layout.extras.iter().map(|&c| rec.get(c).to_string()));
        self.data.push_with_extra(&self.q, reading, &self.extra);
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
            parse_num(ctx, line, &layout.names[c], rec.get(c))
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
                if units.lengths == 0 {
                    units.first_length = (line, bar);
                }
                units.lengths += 1;
                units.longest = units.longest.max(length_mm);
                units.all_lengths_tiny &= length_mm < 0.01 * b.reference_length_mm;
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

impl UnitEvidence {
    fn position(&mut self, line: usize, distance_mm: f64) {
        if self.positions == 0 {
            self.first_position_line = line;
        }
        self.positions += 1;
        self.farthest = self.farthest.max(distance_mm);
        self.all_positions_tiny &= distance_mm < self.tiny_position_mm;
    }
}

fn parse_header(ctx: &Ctx, line: usize, header: &Record, model: &Model) -> Result<Layout, IoError> {
    let mut layout = Layout {
        n_cols: header.len(),
        at: [None; N_COLS],
        joints: vec![usize::MAX; model.n_readings()],
        extras: Vec::new(),
        extra_names: Vec::new(),
        names: header.iter().map(|s| s.trim().to_string()).collect(),
    };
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
    let classes: Vec<Class> = header.iter().map(classify).collect();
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
    for (c, class) in classes.into_iter().enumerate() {
        let name = &layout.names[c];
        let dup = |first: usize| {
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
        };
        match class {
            Class::WrongUnit(msg) => {
                return Err(ctx.err(IoErrorKind::Units, line, Some(name), msg));
            }
            Class::Extra => {
                if let Some(first) = layout
                    .extras
                    .iter()
                    .find(|&&e| header_eq_ignore_case(header.get(e), header.get(c)))
                {
                    return Err(dup(*first));
                }
                layout.extras.push(c);
                layout.extra_names.push(header.get(c).to_string());
            }
            Class::Joint(j, unit) => {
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
                if layout.joints[j] != usize::MAX {
                    return Err(dup(layout.joints[j]));
                }
                layout.joints[j] = c;
            }
            Class::Known(col) => {
                if let Some(first) = layout.col(col) {
                    return Err(dup(first));
                }
                layout.at[col as usize] = Some(c);
            }
        }
    }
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
    Ok(layout)
}

/// The kind of every row of a file without a `kind` column.
fn implied_kind(ctx: &Ctx, line: usize, layout: &Layout) -> Result<ObservationKind, IoError> {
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

fn parse_kind(ctx: &Ctx, line: usize, cell: &str) -> Result<ObservationKind, IoError> {
    match cell.trim().to_ascii_lowercase().as_str() {
        "ballbar" | "ball-bar" | "ball_bar" => Ok(ObservationKind::BallBar),
        "position" => Ok(ObservationKind::Position),
        "pose" => Ok(ObservationKind::Pose),
        "socket" => Ok(ObservationKind::Socket),
        "distance" => Ok(ObservationKind::Distance),
        "" => Err(ctx.err(
            IoErrorKind::Missing,
            line,
            Some("kind"),
            "blank; expected ballbar, position or pose".into(),
        )),
        other => Err(ctx.err(
            IoErrorKind::Invalid,
            line,
            Some("kind"),
            format!("{other:?} is not a kind; expected ballbar, position or pose"),
        )),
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
        parse_num(ctx, line, &layout.names[c], cell(c))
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

/// `cell` without surrounding white space; most cells have none, and need no look at Unicode.
fn trim(cell: &str) -> &str {
    match cell.as_bytes() {
        [first, .., last] if (b'!'..0x80).contains(first) && (b'!'..0x80).contains(last) => cell,
        [only] if (b'!'..0x80).contains(only) => cell,
        _ => cell.trim(),
    }
}

/// Decimal text `[+-]digits[.digits]` read exactly when the digits make an integer of at most
/// 2^53 and there are at most 22 decimals: both it and the power of ten are exact doubles and
/// their quotient is correctly rounded, so the result is the one `str::parse` gives. `None`
/// sends everything else (exponents, long mantissas, words) to `str::parse`.
fn parse_plain_decimal(s: &str) -> Option<f64> {
    const POW10: [f64; 23] = [
        1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
        1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
    ];
    let b = s.as_bytes();
    let (negative, digits) = match b.first()? {
        b'-' => (true, &b[1..]),
        b'+' => (false, &b[1..]),
        _ => (false, b),
    };
    let (mut m, mut n_digits, mut decimals, mut dot) = (0u64, 0usize, 0usize, false);
    for &c in digits {
        match c {
            b'0'..=b'9' if n_digits < 19 => {
                m = m * 10 + u64::from(c - b'0');
                n_digits += 1;
                decimals += usize::from(dot);
            }
            b'.' if !dot => dot = true,
            _ => return None,
        }
    }
    if n_digits == 0 || m > 1 << 53 || decimals >= POW10.len() {
        return None;
    }
    let v = m as f64 / POW10[decimals];
    Some(if negative { -v } else { v })
}

fn parse_num(ctx: &Ctx, line: usize, column: &str, cell: &str) -> Result<f64, IoError> {
    let s = trim(cell);
    if let Some(v) = parse_plain_decimal(s) {
        return Ok(v);
    }
    if s.is_empty() {
        return Err(ctx.err(
            IoErrorKind::Missing,
            line,
            Some(column),
            "blank; a number is needed".into(),
        ));
    }
    match s.parse::<f64>() {
        Err(_) => Err(ctx.err(
            IoErrorKind::Type,
            line,
            Some(column),
            format!("{s:?} is not a number"),
        )),
        Ok(v) if !v.is_finite() => Err(ctx.err(
            IoErrorKind::NotFinite,
            line,
            Some(column),
            format!("{s:?} is not a finite number"),
        )),
        Ok(v) if v.abs() > MAX_ABS_VALUE => Err(ctx.err(
            IoErrorKind::Invalid,
            line,
            Some(column),
            format!("{s} is beyond the accepted range (magnitude at most {MAX_ABS_VALUE:e})"),
        )),
        Ok(v) if v == 0.0 && underflowed(s) => Err(ctx.err(
            IoErrorKind::Invalid,
            line,
            Some(column),
            format!("{s} is too small to represent (it would read as 0)"),
        )),
        Ok(v) => Ok(v),
    }
}

fn parse_u64(ctx: &Ctx, line: usize, column: &str, cell: &str) -> Result<u64, IoError> {
    let s = trim(cell);
    if s.is_empty() {
        return Err(ctx.err(
            IoErrorKind::Missing,
            line,
            Some(column),
            "blank; an id is needed".into(),
        ));
    }
    s.parse::<u64>().map_err(|_| {
        ctx.err(
            IoErrorKind::Type,
            line,
            Some(column),
            format!("{s:?} is not a whole number >= 0"),
        )
    })
}

/// A 1-based id in the file, 0-based in the result; `what` is the fixture's list ("chucks").
fn parse_id(
    ctx: &Ctx,
    line: usize,
    column: &str,
    cell: &str,
    available: usize,
    what: &str,
) -> Result<usize, IoError> {
    let id = parse_u64(ctx, line, column, cell)?;
    if id == 0 || id > available as u64 {
        return Err(ctx.err(
            IoErrorKind::UnknownId,
            line,
            Some(column),
            format!("{id} is not in the fixture, which has {available} {what} (ids are 1-based: 1..{available})"),
        ));
    }
    Ok(id as usize - 1)
}

/// A bar cell: a bar's name, else its 1-based index.
pub(super) fn resolve_bar(cell: &str, fixture: &Fixture) -> Option<usize> {
    let s = trim(cell);
    fixture
        .bar_index(cell)
        .or_else(|| fixture.bar_index(s))
        .or_else(|| {
            s.parse::<usize>()
                .ok()
                .filter(|&k| k >= 1 && k <= fixture.bars.len())
                .map(|k| k - 1)
        })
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

/// The largest distance (mm) the end-point can be from the world origin, roughly: every link
/// offset plus every prismatic travel.
fn reach_mm(model: &Model) -> f64 {
    let links: f64 = (0..model.n_links())
        .map(|l| {
            let p = model.link_params(l);
            Vector3::new(p[0], p[1], p[2]).norm()
        })
        .sum();
    let travel: f64 = model
        .reading_joints()
        .filter(|j| j.kind == JointKind::Prismatic)
        .map(|j| j.lower.abs().max(j.upper.abs()))
        .filter(|t| t.is_finite())
        .sum();
    links + travel
}

fn check_units(
    ctx: &Ctx,
    layout: &Layout,
    units: &UnitEvidence,
    model: &Model,
    fixture: &Fixture,
) -> Result<(), IoError> {
    if units.lengths > 0 && units.all_lengths_tiny {
        let (line, bar) = units.first_length;
        let b = &fixture.bars[bar];
        return Err(ctx.err(
            IoErrorKind::Units,
            line,
            Some(&layout.names[layout.col(Col::Length).expect("length")]),
            format!(
                "all {} ball-bar lengths are at most {}, while bar {} reads {}..{} mm: they look like metres; kincal expects mm",
                units.lengths,
                units.longest,
                b.name,
                b.min_length_mm(),
                b.max_length_mm()
            ),
        ));
    }
    let reach = 100.0 * units.tiny_position_mm;
    if units.positions >= 2 && reach >= 100.0 && units.all_positions_tiny {
        return Err(ctx.err(
            IoErrorKind::Units,
            units.first_position_line,
            Some(&layout.names[layout.col(Col::X).expect("x column")]),
            format!(
                "all {} measured positions lie within {} of the origin, while the robot reaches about {reach:.0} mm: they look like metres; kincal expects mm",
                units.positions, units.farthest
            ),
        ));
    }
    let reading_joints: Vec<&crate::model::Joint> = model.reading_joints().collect();
    let widest = (0..reading_joints.len())
        .filter(|&j| reading_joints[j].kind == JointKind::Revolute)
        .map(|j| (j, reading_joints[j].upper - reading_joints[j].lower))
        .filter(|(_, span)| span.is_finite())
        .max_by(|a, b| a.1.total_cmp(&b.1));
    if let Some((j_wide, span)) = widest
        && units.rows >= 2
        && span >= 180.0
    {
        let largest = units.largest_revolute;
        if largest > 0.0 && largest <= std::f64::consts::TAU {
            return Err(ctx.err(
                IoErrorKind::Units,
                units.first_row_line,
                Some(&layout.names[layout.joints[j_wide]]),
                format!(
                    "every revolute joint reading is within ±2π (the largest |q| is {largest:.4}), while joint {}'s limits span {span:.1} deg: they look like radians; kincal expects degrees",
                    reading_joints[j_wide].name
                ),
            ));
        }
    }
    Ok(())
}

/// Whether two header names differ only in case or surrounding spaces (`X_mm` and `x_mm`).
fn header_eq_ignore_case(a: &str, b: &str) -> bool {
    a.trim().eq_ignore_ascii_case(b.trim())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn plain_decimals_read_as_str_parse_reads_them() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut fast = 0;
        for _ in 0..200_000 {
            // Random digit strings around the exactness limits, and printed doubles.
            let text = if rng.random_bool(0.5) {
                let int: String = (0..rng.random_range(0..12))
                    .map(|_| char::from(b'0' + rng.random_range(0..10u8)))
                    .collect();
                let frac: String = (0..rng.random_range(0..24))
                    .map(|_| char::from(b'0' + rng.random_range(0..10u8)))
                    .collect();
                let sign = ["", "-", "+"][rng.random_range(0..3)];
                let dot = if rng.random_bool(0.8) { "." } else { "" };
                format!("{sign}{int}{dot}{frac}")
            } else {
                let v: f64 = rng.random_range(-2000.0..2000.0);
                let digits = rng.random_range(0..8);
                format!("{v:.digits$}")
            };
            let want = text.parse::<f64>().ok();
            // `None` is always right: str::parse reads it.
            if let Some(v) = parse_plain_decimal(&text) {
                fast += 1;
                assert_eq!(Some(v.to_bits()), want.map(f64::to_bits), "{text:?}");
            }
        }
        assert!(fast > 100_000, "only {fast} took the fast path");
    }

    #[test]
    fn trimming_agrees_with_str_trim() {
        for s in [
            "",
            " ",
            "a",
            " a",
            "a ",
            "\u{a0}1\u{a0}",
            "1\t",
            "x y",
            "\r",
            "é",
            "1é",
        ] {
            assert_eq!(trim(s), s.trim(), "{s:?}");
        }
    }
}
