//! Reading TOML with positions: every value keeps its byte span, so that an error can name the
//! line. The typed readers walk the parsed document with [`Section`].

use std::ops::Range;
use std::path::Path;

use toml::Spanned;
use toml::de::{DeTable, DeValue};

use super::{Field, IoError, IoErrorKind, MAX_ABS_VALUE, underflowed};

/// A TOML document and what is needed to turn byte offsets into lines.
pub(crate) struct Doc<'a> {
    pub path: &'a Path,
    line_starts: Vec<usize>,
}

impl<'a> Doc<'a> {
    /// Parses `text` (a leading byte order mark is skipped; it holds no newline, so lines
    /// count the same).
    pub fn parse<'i>(
        text: &'i str,
        path: &'a Path,
    ) -> Result<(Doc<'a>, Spanned<DeTable<'i>>), IoError> {
        let text = text.strip_prefix('\u{FEFF}').unwrap_or(text);
        let line_starts = std::iter::once(0)
            .chain(text.match_indices('\n').map(|(i, _)| i + 1))
            .collect();
        let doc = Doc { path, line_starts };
        if text.trim().is_empty() {
            return Err(IoError::new(IoErrorKind::Empty, path, "the file is empty"));
        }
        match DeTable::parse(text) {
            Ok(table) => Ok((doc, table)),
            Err(e) => {
                let mut err = IoError::new(
                    IoErrorKind::Syntax,
                    path,
                    format!("TOML syntax: {}", e.message().trim()),
                );
                if let Some(span) = e.span() {
                    err = err.at_line(doc.line(span.start));
                }
                Err(err)
            }
        }
    }

    /// 1-based line of byte `offset`.
    pub fn line(&self, offset: usize) -> usize {
        self.line_starts.partition_point(|&s| s <= offset)
    }
}

/// One TOML table being read: it remembers its name for messages (`link 3`).
pub(crate) struct Section<'d, 'a, 'i> {
    pub doc: &'d Doc<'a>,
    pub table: &'d DeTable<'i>,
    /// Byte offset of the table's start (its header, for `[[link]]` tables).
    pub start: usize,
    pub name: Option<String>,
}

impl<'d, 'a, 'i> Section<'d, 'a, 'i> {
    pub fn new(
        doc: &'d Doc<'a>,
        (table, start): (&'d DeTable<'i>, usize),
        name: Option<String>,
    ) -> Section<'d, 'a, 'i> {
        Section {
            doc,
            table,
            start,
            name,
        }
    }

    /// An error at byte `offset` about `key`.
    pub fn err(
        &self,
        kind: IoErrorKind,
        offset: usize,
        key: &str,
        message: impl Into<String>,
    ) -> IoError {
        IoError::new(kind, self.doc.path, message)
            .at_line(self.doc.line(offset))
            .in_section(self.name.as_deref())
            .with_field(Field::Key(key.to_string()))
    }

    pub fn get(&self, key: &str) -> Option<&'d Spanned<DeValue<'i>>> {
        self.table.get(key)
    }

    /// Rejects keys outside `allowed` (the first one in the file); `hint` may explain a
    /// near-miss such as a `_mm` key on a revolute joint.
    pub fn check_keys(
        &self,
        allowed: &[&str],
        hint: impl Fn(&str) -> Option<String>,
    ) -> Result<(), IoError> {
        let unknown = self
            .table
            .iter()
            .filter(|(k, _)| !allowed.contains(&k.get_ref().as_ref()))
            .min_by_key(|(k, _)| k.span().start);
        if let Some((k, _)) = unknown {
            let key: &str = k.get_ref();
            let message = hint(key)
                .unwrap_or_else(|| format!("unknown key; expected one of: {}", allowed.join(", ")));
            return Err(self.err(IoErrorKind::Unknown, k.span().start, key, message));
        }
        Ok(())
    }

    /// A number (TOML integer or float), or `None` if the key is absent. NaN and infinity are
    /// errors unless `allow_infinite` (then only NaN is).
    pub fn f64_opt_ext(
        &self,
        key: &str,
        allow_infinite: bool,
    ) -> Result<Option<(f64, Range<usize>)>, IoError> {
        let Some(v) = self.get(key) else {
            return Ok(None);
        };
        let span = v.span();
        let value = match v.get_ref() {
            DeValue::Float(x) if underflowed(x.as_str()) && x.as_str().parse() == Ok(0.0) => {
                return Err(self.err(
                    IoErrorKind::Invalid,
                    span.start,
                    key,
                    format!(
                        "{} is too small to represent (it would read as 0)",
                        x.as_str()
                    ),
                ));
            }
            DeValue::Float(x) => x.as_str().parse::<f64>().ok(),
            DeValue::Integer(i) if i.radix() == 10 => i.as_str().parse::<f64>().ok(),
            DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix())
                .ok()
                .map(|n| n as f64),
            other => {
                return Err(self.err(
                    IoErrorKind::Type,
                    span.start,
                    key,
                    format!("expected a number, found {}", other.type_str()),
                ));
            }
        };
        let Some(value) = value else {
            return Err(self.err(IoErrorKind::Type, span.start, key, "not a valid number"));
        };
        if value.is_nan() || (!allow_infinite && value.is_infinite()) {
            return Err(self.err(
                IoErrorKind::NotFinite,
                span.start,
                key,
                format!("expected a finite number, found {value}"),
            ));
        }
        if value.is_finite() && value.abs() > MAX_ABS_VALUE {
            return Err(self.err(
                IoErrorKind::Invalid,
                span.start,
                key,
                format!(
                    "{value:e} is beyond the accepted range (magnitude at most {MAX_ABS_VALUE:e})"
                ),
            ));
        }
        Ok(Some((value, span)))
    }

    /// A finite number, or `None` if absent.
    pub fn f64_opt(&self, key: &str) -> Result<Option<(f64, Range<usize>)>, IoError> {
        self.f64_opt_ext(key, false)
    }

    /// A finite number that must be present.
    pub fn f64_req(&self, key: &str) -> Result<(f64, Range<usize>), IoError> {
        self.f64_opt(key)?.ok_or_else(|| self.missing(key))
    }

    /// A finite number, `default` if absent.
    pub fn f64_or(&self, key: &str, default: f64) -> Result<f64, IoError> {
        Ok(self.f64_opt(key)?.map_or(default, |(v, _)| v))
    }

    pub fn missing(&self, key: &str) -> IoError {
        IoError::new(IoErrorKind::Missing, self.doc.path, "missing (required)")
            .at_line(self.doc.line(self.start))
            .in_section(self.name.as_deref())
            .with_field(Field::Key(key.to_string()))
    }

    /// A string, or `None` if absent.
    pub fn str_opt(&self, key: &str) -> Result<Option<(&'d str, Range<usize>)>, IoError> {
        let Some(v) = self.get(key) else {
            return Ok(None);
        };
        match v.get_ref() {
            DeValue::String(s) => Ok(Some((s.as_ref(), v.span()))),
            other => Err(self.err(
                IoErrorKind::Type,
                v.span().start,
                key,
                format!("expected a string, found {}", other.type_str()),
            )),
        }
    }

    /// A list of strings (with each item's span); empty if absent.
    pub fn str_list(&self, key: &str) -> Result<Vec<(&'d str, Range<usize>)>, IoError> {
        let Some(v) = self.get(key) else {
            return Ok(Vec::new());
        };
        let DeValue::Array(items) = v.get_ref() else {
            return Err(self.err(
                IoErrorKind::Type,
                v.span().start,
                key,
                format!(
                    "expected a list of strings, found {}",
                    v.get_ref().type_str()
                ),
            ));
        };
        items
            .iter()
            .map(|item| match item.get_ref() {
                DeValue::String(s) => Ok((s.as_ref(), item.span())),
                other => Err(self.err(
                    IoErrorKind::Type,
                    item.span().start,
                    key,
                    format!("expected a string in the list, found {}", other.type_str()),
                )),
            })
            .collect()
    }

    /// An array of tables (`[[key]]`); empty if absent.
    pub fn tables(&self, key: &str) -> Result<Vec<(&'d DeTable<'i>, usize)>, IoError> {
        let Some(v) = self.get(key) else {
            return Ok(Vec::new());
        };
        let type_err = |found: &str, at: usize| {
            self.err(
                IoErrorKind::Type,
                at,
                key,
                format!("expected [[{key}]] tables, found {found}"),
            )
        };
        let DeValue::Array(items) = v.get_ref() else {
            return Err(type_err(v.get_ref().type_str(), v.span().start));
        };
        items
            .iter()
            .map(|item| match item.get_ref() {
                DeValue::Table(t) => Ok((t, item.span().start)),
                other => Err(type_err(other.type_str(), item.span().start)),
            })
            .collect()
    }

    /// A sub-table (`[key]`), or `None` if absent.
    pub fn table_opt(&self, key: &str) -> Result<Option<(&'d DeTable<'i>, usize)>, IoError> {
        let Some(v) = self.get(key) else {
            return Ok(None);
        };
        match v.get_ref() {
            DeValue::Table(t) => Ok(Some((t, v.span().start))),
            other => Err(self.err(
                IoErrorKind::Type,
                v.span().start,
                key,
                format!("expected a [{key}] table, found {}", other.type_str()),
            )),
        }
    }
}
