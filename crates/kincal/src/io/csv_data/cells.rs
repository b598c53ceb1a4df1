//! One cell of a measurement CSV read as a number (mm or deg), an id, a row kind or a bar.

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

/// Decimal text `[+-]digits[.digits]` read exactly when the digits make an integer of at most
/// 2^53 and there are at most 22 decimals: both it and the power of ten are exact doubles and
/// their quotient is correctly rounded, so the result is the one `str::parse` gives. `None`
/// sends everything else (exponents, long mantissas, words) to `str::parse`.
#[inline]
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

#[inline]
pub(super) fn parse_num(ctx: &Ctx, line: usize, column: &str, cell: &str) -> Result<f64, IoError> {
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
