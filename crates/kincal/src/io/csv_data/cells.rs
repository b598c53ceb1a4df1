//! One cell of a measurement CSV read as a number (mm or deg), an id, a row kind or a bar.

use super::number::{parse_decimal, parse_short_decimal};
use super::report::Ctx;
use crate::io::{IoError, IoErrorKind, MAX_ABS_VALUE, underflowed};
use crate::measure::fixture::Fixture;
use crate::measure::measurement::ObservationKind;

pub(super) fn parse_kind(ctx: &Ctx, line: usize, cell: &str) -> Result<ObservationKind, IoError> {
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

/// `cell` without surrounding white space; most cells have none, and need no look at Unicode.
#[inline]
pub(super) fn trim(cell: &str) -> &str {
    match cell.as_bytes() {
        [first, .., last] if (b'!'..0x80).contains(first) && (b'!'..0x80).contains(last) => cell,
        [only] if (b'!'..0x80).contains(only) => cell,
        _ => cell.trim(),
    }
}

/// A number cell; `window` is the cell and the text after it (or just the cell), for the
/// fast path.
#[inline]
pub(super) fn parse_num(
    ctx: &Ctx,
    line: usize,
    column: &str,
    cell: &str,
    window: &[u8],
) -> Result<f64, IoError> {
    if let Some(v) = parse_short_decimal(window, cell.len(), MAX_ABS_VALUE as u64) {
        return Ok(v);
    }
    let s = trim(cell);
    if let Some(v) = parse_decimal(s.as_bytes())
        && v.abs() <= MAX_ABS_VALUE
    {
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

#[inline]
pub(super) fn parse_u64(ctx: &Ctx, line: usize, column: &str, cell: &str) -> Result<u64, IoError> {
    let s = trim(cell);
    if s.is_empty() {
        return Err(ctx.err(
            IoErrorKind::Missing,
            line,
            Some(column),
            "blank; an id is needed".into(),
        ));
    }
    // Up to 19 digits cannot overflow; anything else (a sign, a word) goes to `str::parse`.
    let b = s.as_bytes();
    if b.len() <= 19 && b.iter().all(u8::is_ascii_digit) {
        return Ok(b.iter().fold(0, |m, &c| m * 10 + u64::from(c - b'0')));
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
#[inline]
pub(super) fn parse_id(
    ctx: &Ctx,
    line: usize,
    column: &str,
    cell: &str,
    available: usize,
    what: &str,
) -> Result<usize, IoError> {
    let id = parse_u64(ctx, line, column, cell)?;
    let Some(index) = id_index(id, available) else {
        return Err(ctx.err(
            IoErrorKind::UnknownId,
            line,
            Some(column),
            format!("{id} is not in the fixture, which has {available} {what} (ids are 1-based: 1..{available})"),
        ));
    };
    Ok(index)
}

/// The 0-based index of 1-based id `id` among `available`; `None` outside `1..=available`.
#[inline]
pub(super) fn id_index(id: u64, available: usize) -> Option<usize> {
    (id >= 1 && id <= available as u64).then(|| id as usize - 1)
}

/// [`resolve_bar`] on a cell's bytes: a bar's name matched byte for byte first (no UTF-8 check
/// for the usual cell), then as `resolve_bar` reads it.
#[inline]
pub(super) fn resolve_bar_bytes(cell: &[u8], fixture: &Fixture) -> Option<usize> {
    match fixture.bars.iter().position(|b| b.name.as_bytes() == cell) {
        Some(k) => Some(k),
        None => resolve_bar(std::str::from_utf8(cell).ok()?, fixture),
    }
}

/// A bar cell: a bar's name, else its 1-based index.
pub(in crate::io) fn resolve_bar(cell: &str, fixture: &Fixture) -> Option<usize> {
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

#[cfg(test)]
mod tests {
    use super::*;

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
