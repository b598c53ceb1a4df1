//! Errors and warnings about one measurement CSV: each names the file, the line and the column.

use std::path::Path;

use crate::io::{Field, IoError, IoErrorKind, Warning, WarningKind};

/// Warnings of one kind listed in full in
/// [`Loaded::warnings`](crate::io::Loaded::warnings); the rest are only counted, in
/// [`Loaded::warnings_not_listed`](crate::io::Loaded::warnings_not_listed) (a random-pose file
/// can warn on every row).
pub const MAX_LISTED_WARNINGS: usize = 1000;

/// Errors and warnings about one file.
pub(super) struct Ctx<'a> {
    pub path: &'a Path,
    pub warnings: Vec<Warning>,
    /// Warnings listed so far, by kind (duplicate, outside travel, outside limits).
    pub listed: [usize; 3],
    pub not_listed: usize,
}

impl<'a> Ctx<'a> {
    pub fn new(path: &'a Path) -> Self {
        Ctx {
            path,
            warnings: Vec::new(),
            listed: [0; 3],
            not_listed: 0,
        }
    }
    pub fn err(
        &self,
        kind: IoErrorKind,
        line: usize,
        column: Option<&str>,
        msg: String,
    ) -> IoError {
        let mut e = IoError::new(kind, self.path, msg).at_line(line);
        if let Some(c) = column {
            e = e.with_field(Field::Column(c.to_string()));
        }
        e
    }
    /// A warning; its message is only formatted while the kind has room in the list.
    pub fn warn(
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
