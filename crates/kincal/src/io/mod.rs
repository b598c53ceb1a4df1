//! File formats: the model TOML, the fixture TOML, the measurement CSV, the plan CSV, URDF and
//! its scales file (documented for users in `docs/formats.md`), plus atomic writes.
//!
//! Every reader returns a [`IoError`] that names the file, the line and the field or column
//! (`data.csv:17: column length_mm: "abc" is not a number`). Readers that can find suspicious
//! but usable input return the value with [`Warning`]s beside it, in a [`Loaded`].
//!
//! Writers print every `f64` with Rust's shortest round-trip representation, so that reading a
//! written file gives back the same values bit for bit.

pub mod atomic;
pub mod csv_data;
mod csv_records;
pub mod csv_write;
pub mod fixture_toml;
pub mod json;
pub mod model_toml;
pub mod mukca;
pub mod plan_csv;
pub mod scales_toml;
pub mod targets_csv;
mod toml_doc;
pub mod ur_kinematics;
pub mod urdf;
pub mod urdf_export;
pub mod urdf_patch;
pub mod urscript;

use std::fmt;
use std::path::{Path, PathBuf};

pub use atomic::{
    StagedFiles, check_output, ensure_not_input, same_file, stage_all, write_all_atomic,
    write_atomic,
};
pub use csv_data::{CsvOptions, load_dataset, parse_dataset};
pub use csv_write::{save_dataset, write_dataset};
pub use fixture_toml::{
    FixtureFile, PoseMmDeg, fixture_to_toml, load_fixture, parse_fixture, save_fixture,
};
pub use model_toml::{load_model, model_to_toml, parse_model, save_model, stage_model};

/// What kind of problem an [`IoError`] reports, for callers that branch on it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum IoErrorKind {
    /// The file could not be read or written.
    Io,
    /// The file is empty, or has a header but no readings.
    Empty,
    /// The file is not UTF-8 text.
    Encoding,
    /// TOML or CSV syntax.
    Syntax,
    /// The CSV's first line is data, not a header.
    MissingHeader,
    /// A required field or column is absent, or a required cell is blank.
    Missing,
    /// A TOML key this format does not know (CSV keeps unknown columns as extras).
    Unknown,
    /// A value of the wrong type: a string where a number belongs, and so on.
    Type,
    /// NaN or infinity where a finite number belongs.
    NotFinite,
    /// A CSV row whose number of columns differs from the header's.
    ColumnCount,
    /// A chuck, sphere or bar that the fixture does not have.
    UnknownId,
    /// The joint columns do not match the model's joints.
    JointCount,
    /// Values that look like the wrong unit (metres for mm, radians for degrees).
    Units,
    /// A value out of its allowed range, or inconsistent with another (limits, zero scale,
    /// duplicate names, a wrong number of links).
    Invalid,
    /// An output path that is also an input.
    WouldOverwriteInput,
}

/// Where in a file a problem sits: the TOML key or the CSV column.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Field {
    /// A TOML key, e.g. `alpha_deg`.
    Key(String),
    /// A CSV column, by its header name, e.g. `length_mm`.
    Column(String),
}

impl Field {
    /// The bare key or column name.
    pub fn name(&self) -> &str {
        match self {
            Field::Key(s) | Field::Column(s) => s,
        }
    }
}

/// A file that could not be read or written, with where the problem is. It dereferences to its
/// [`IoErrorDetail`] (`err.kind`, `err.line`, ...); the box keeps `Result`s small.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct IoError(Box<IoErrorDetail>);

/// What an [`IoError`] says.
#[derive(Clone, Debug, PartialEq)]
pub struct IoErrorDetail {
    pub kind: IoErrorKind,
    /// The file, as the caller named it.
    pub path: PathBuf,
    /// 1-based line, where the problem has one.
    pub line: Option<usize>,
    /// The record inside the file, such as `link 3` or `chuck 2` (TOML files).
    pub section: Option<String>,
    pub field: Option<Field>,
    pub message: String,
}

impl std::ops::Deref for IoError {
    type Target = IoErrorDetail;
    fn deref(&self) -> &IoErrorDetail {
        &self.0
    }
}

impl std::ops::DerefMut for IoError {
    fn deref_mut(&mut self) -> &mut IoErrorDetail {
        &mut self.0
    }
}

impl fmt::Display for IoErrorDetail {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_located(
            f,
            &self.path,
            self.line,
            self.section.as_deref(),
            self.field.as_ref(),
            &self.message,
        )
    }
}

impl IoError {
    pub(crate) fn new(kind: IoErrorKind, path: &Path, message: impl Into<String>) -> IoError {
        IoError(Box::new(IoErrorDetail {
            kind,
            path: path.to_path_buf(),
            line: None,
            section: None,
            field: None,
            message: message.into(),
        }))
    }
    pub(crate) fn at_line(mut self, line: usize) -> IoError {
        self.line = Some(line);
        self
    }
    pub(crate) fn in_section(mut self, section: Option<&str>) -> IoError {
        self.section = section.map(str::to_string);
        self
    }
    pub(crate) fn with_field(mut self, field: Field) -> IoError {
        self.field = Some(field);
        self
    }
    pub(crate) fn with_message(mut self, message: impl Into<String>) -> IoError {
        self.message = message.into();
        self
    }
    /// An operating-system error on `path` while `doing` (e.g. "reading").
    pub(crate) fn os(path: &Path, doing: &str, err: &std::io::Error) -> IoError {
        IoError::new(IoErrorKind::Io, path, format!("{doing} failed: {err}"))
    }
}

/// What kind of problem a [`Warning`] reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum WarningKind {
    /// The same (pose, chuck, sphere) pairing, (pose, sphere) position or pose appears again.
    Duplicate,
    /// A ball-bar length outside its bar's LVDT travel.
    OutsideTravel,
    /// A joint reading outside its joint's limits.
    OutsideLimits,
}

/// Something suspicious in input that could still be read.
#[derive(Clone, Debug, PartialEq)]
pub struct Warning {
    pub kind: WarningKind,
    pub path: PathBuf,
    pub line: Option<usize>,
    pub field: Option<Field>,
    pub message: String,
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_located(
            f,
            &self.path,
            self.line,
            None,
            self.field.as_ref(),
            &self.message,
        )
    }
}

/// A value read from a file, with the warnings found on the way.
#[derive(Clone, Debug, PartialEq)]
pub struct Loaded<T> {
    pub value: T,
    pub warnings: Vec<Warning>,
    /// Further warnings found but not listed in `warnings` (a reader lists at most
    /// [`csv_data::MAX_LISTED_WARNINGS`] of each kind).
    pub warnings_not_listed: usize,
}

/// `path:line: section: column name: message`, leaving out the parts that are absent.
fn write_located(
    f: &mut fmt::Formatter<'_>,
    path: &Path,
    line: Option<usize>,
    section: Option<&str>,
    field: Option<&Field>,
    message: &str,
) -> fmt::Result {
    write!(f, "{}", path.display())?;
    if let Some(line) = line {
        write!(f, ":{line}")?;
    }
    f.write_str(": ")?;
    if let Some(section) = section {
        write!(f, "{section}: ")?;
    }
    match field {
        Some(Field::Key(k)) => write!(f, "field {k}: ")?,
        Some(Field::Column(c)) => write!(f, "column {c}: ")?,
        None => {}
    }
    f.write_str(message)
}

/// Bytes of a text file as a string: a leading UTF-8 byte order mark is dropped; text that is
/// not UTF-8 is an error naming the line of the first bad byte.
pub fn decode_text(bytes: &[u8], path: &Path) -> Result<String, IoError> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    if let Some(why) = not_utf8_text(bytes) {
        return Err(IoError::new(
            IoErrorKind::Encoding,
            path,
            format!("{why}; save the file as UTF-8"),
        )
        .at_line(1));
    }
    match std::str::from_utf8(bytes) {
        Ok(s) => Ok(s.to_string()),
        Err(e) => {
            let good = &bytes[..e.valid_up_to()];
            let line = 1 + good.iter().filter(|&&b| b == b'\n').count();
            Err(IoError::new(
                IoErrorKind::Encoding,
                path,
                format!(
                    "byte {} is not UTF-8 text; save the file as UTF-8",
                    e.valid_up_to() + 1
                ),
            )
            .at_line(line))
        }
    }
}

/// What a file that is valid UTF-8 byte by byte but not text is: UTF-16 (with or without a byte
/// order mark; ASCII in UTF-16 is full of NUL bytes) or binary.
pub(crate) fn not_utf8_text(bytes: &[u8]) -> Option<&'static str> {
    if bytes.starts_with(b"\xFF\xFE") || bytes.starts_with(b"\xFE\xFF") {
        return Some("the file is UTF-16 (it starts with a UTF-16 byte order mark)");
    }
    // A NUL anywhere, 64 bytes at a time (a minimum the compiler vectorises), then where.
    if !bytes
        .chunks(64)
        .any(|c| c.iter().fold(u8::MAX, |m, &b| m.min(b)) == 0)
    {
        return None;
    }
    let nul = bytes.iter().position(|&b| b == 0)?;
    let head = &bytes[..bytes.len().min(512)];
    let (even, odd) = head.iter().enumerate().fold((0, 0), |(e, o), (i, &b)| {
        if b != 0 {
            (e, o)
        } else if i % 2 == 0 {
            (e + 1, o)
        } else {
            (e, o + 1)
        }
    });
    Some(if odd > head.len() / 4 && even == 0 {
        "the file looks like UTF-16 little-endian text (every other byte is 0)"
    } else if even > head.len() / 4 && odd == 0 {
        "the file looks like UTF-16 big-endian text (every other byte is 0)"
    } else if nul < 512 {
        "the file holds NUL bytes: it is binary, not text"
    } else {
        "the file holds NUL bytes, which text never does"
    })
}

/// Reads a whole text file (see [`decode_text`]).
pub fn read_text(path: &Path) -> Result<String, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::os(path, "reading", &e))?;
    decode_text(&bytes, path)
}

/// Largest magnitude of a finite number in any input file (mm, deg, unitless): far beyond any
/// real cell, far from overflow when squared and summed.
pub const MAX_ABS_VALUE: f64 = 1e9;

/// Whether number text with a non-zero digit in its mantissa parsed to zero (`1e-400`).
pub(crate) fn underflowed(s: &str) -> bool {
    let mantissa = s.split(['e', 'E']).next().unwrap_or(s);
    mantissa.bytes().any(|b| (b'1'..=b'9').contains(&b))
}

/// The shortest decimal text that parses back to exactly `v` (Rust's `{:?}`: `460.0`, `0.1`,
/// `1e-7`, `inf`). Valid both as a TOML float and for Rust's `f64::from_str`.
pub(crate) fn fmt_f64(v: f64) -> String {
    // `{:?}` is the shortest text that reads back to the same bits; -0 is written 0.
    if v == 0.0 {
        "0.0".to_string()
    } else {
        format!("{v:?}")
    }
}
