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
//!
//! The reader's pieces: `columns` (what a header name means), `header` (the file column of each),
//! `cells` (one cell as a number, id, kind or bar), `rows` (one row into the dataset),
//! `duplicates`, `units` (the metres and radians checks) and `report` (errors and warnings
//! naming file, line and column); records come from `io::csv_records`.

mod blocks;
mod cells;
mod columns;
mod duplicates;
mod header;
mod number;
mod report;
mod rows;
mod units;

use std::path::Path;

use super::csv_records::Records;
use super::{IoError, IoErrorKind, Loaded};
use crate::measure::fixture::Fixture;
use crate::measure::measurement::Dataset;
use crate::model::Model;
use blocks::read_blocks;
use columns::Col;
use header::{implied_kind, parse_header};
use report::Ctx;
use rows::{RowParser, Rows};
use units::check_units;

pub(in crate::io) use cells::resolve_bar;
pub(in crate::io) use columns::{Class, classify, kind_word};
pub use report::MAX_LISTED_WARNINGS;

/// Files of at least this many bytes have their rows parsed in blocks on the rayon pool, with
/// [`CsvOptions::parallel`].
const PARALLEL_BYTES: usize = 128 * 1024;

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
    /// Parse files of 1 MB or more in blocks on the current rayon pool (default `false`): the
    /// same dataset, warnings and first error as one thread. It pays only with idle cores; on a
    /// loaded machine the fork-join costs more than it saves.
    pub parallel: bool,
}

impl Default for CsvOptions {
    fn default() -> Self {
        CsvOptions {
            check_units: true,
            parallel: false,
        }
    }
}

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

/// The measurement CSV from any source of bytes; `size` (bytes, 0 if unknown) sizes the
/// readings up front.
fn read_dataset<R: std::io::Read + Send>(
    source: R,
    size: usize,
    path: &Path,
    model: &Model,
    fixture: &Fixture,
    options: &CsvOptions,
) -> Result<Loaded<Dataset>, IoError> {
    let mut ctx = Ctx::new(path);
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
    let parser = RowParser::new(&layout, fixed_kind, fixture, header_line);
    let mut rows = Rows::new(&layout, model, fixture);
    rows.data.reserve(size / (first.bytes() + 1) + 1);
    rows.read(&parser, &mut ctx, &first)?;
    // Large files in blocks on the thread pool, then what is left (all of it on one thread)
    // record by record.
    if options.parallel && size >= PARALLEL_BYTES {
        read_blocks(&mut records, &parser, &mut rows, &mut ctx, path)?;
    }
    // Rows read in place when they can be; any other, and every error, record by record.
    loop {
        if let Some(parsed) = parser.next_plain(&mut records, &mut rows.q)? {
            rows.accept(&mut ctx, &parsed, "", std::iter::empty());
            continue;
        }
        let Some(record) = records.next_record()? else {
            break;
        };
        rows.read(&parser, &mut ctx, &record)?;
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
