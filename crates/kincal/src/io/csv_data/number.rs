//! Decimal numbers of a measurement CSV read exactly, without `str::parse` for the usual cells.
//!
//! [`parse_decimal`] reads `[+-]digits[.digits]` with at most 19 digits and 22 decimals, the
//! text the writer and most instruments print, and gives the same `f64` as `str::parse` (the
//! correctly rounded one, ties to even); anything else is `None`, for `str::parse` to read.

/// 10^k, k = 0..=22: every one an exact double.
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// Digits read from `b[i..]` into `m` (wrapping past 19 digits: the caller counts them), and
/// the index after the last one.
#[inline(always)]
fn digits(b: &[u8], mut i: usize, m: &mut u64) -> usize {
    // Eight digits at a time while eight bytes are left (Lemire's SWAR digit check).
    while let Some(chunk) = b.get(i..i + 8) {
        let w = u64::from_le_bytes(chunk.try_into().expect("eight bytes"));
        let low = w.wrapping_sub(0x3030_3030_3030_3030);
        let high = w.wrapping_add(0x4646_4646_4646_4646);
        if (low | high) & 0x8080_8080_8080_8080 != 0 {
            break;
        }
        // The eight digits as a number, in three multiply steps.
        let v = low.wrapping_mul(10) + (low >> 8);
        let v = ((v & 0x0000_00ff_0000_00ff).wrapping_mul(0x000f_4240_0000_0064)
            + ((v >> 16) & 0x0000_00ff_0000_00ff).wrapping_mul(0x0000_2710_0000_0001))
            >> 32;
        *m = m.wrapping_mul(100_000_000).wrapping_add(v);
        i += 8;
    }
    while let Some(&c) = b.get(i) {
        let d = c.wrapping_sub(b'0');
        if d > 9 {
            break;
        }
        *m = m.wrapping_mul(10).wrapping_add(u64::from(d));
        i += 1;
    }
    i
}

/// Decimal text `[+-]digits[.digits]` as the `f64` `str::parse` gives, when it has at most 19
/// digits and 22 decimals; `None` sends everything else (exponents, long mantissas, words,
/// blanks) to `str::parse`.
#[inline]
pub(super) fn parse_decimal(s: &[u8]) -> Option<f64> {
    let (negative, start) = match s.first()? {
        b'-' => (true, 1),
        b'+' => (false, 1),
        _ => (false, 0),
    };
    let mut m = 0u64;
    let mut i = digits(s, start, &mut m);
    let int_digits = i - start;
    let mut decimals = 0;
    if s.get(i) == Some(&b'.') {
        let from = i + 1;
        i = digits(s, from, &mut m);
        decimals = i - from;
    }
    let n_digits = int_digits + decimals;
    if i != s.len() || n_digits == 0 || n_digits > 19 || decimals >= POW10.len() {
        return None;
    }
    Some(decimal(m, decimals, negative))
}

/// High bit set in the first byte of `w` (in memory order) that is not an ASCII digit, and
/// maybe in later ones (a borrow or carry only runs from a byte that is not a digit).
#[inline(always)]
fn non_digits(w: u64) -> u64 {
    (w.wrapping_sub(0x3030_3030_3030_3030) | w.wrapping_add(0x4646_4646_4646_4646))
        & 0x8080_8080_8080_8080
}

/// The value of the `n` <= 8 first bytes of `w` (all digits, in memory order).
#[inline(always)]
fn leading_digits(w: u64, n: u32) -> u64 {
    const ZEROS: u64 = 0x3030_3030_3030_3030;
    if n == 0 {
        return 0;
    }
    // The digits moved to the end of the word behind '0's: "00044.18" for "44".
    let x = (w << (64 - 8 * n)) | ZEROS.checked_shr(8 * n).unwrap_or(0);
    let low = x.wrapping_sub(ZEROS);
    let v = low.wrapping_mul(10) + (low >> 8);
    ((v & 0x0000_00ff_0000_00ff).wrapping_mul(0x000f_4240_0000_0064)
        + ((v >> 16) & 0x0000_00ff_0000_00ff).wrapping_mul(0x0000_2710_0000_0001))
        >> 32
}

/// The cell of `len` bytes at the start of `window` (the cell and whatever text follows it) read
/// as [`parse_decimal`] reads it, when it has at most 7 digits before the point, 15 after and 19
/// in all: without a loop over its bytes, eight of them at a time. `None` for anything else,
/// also when it is beyond `max_abs`; then `parse_decimal` or `str::parse` reads it.
#[inline]
pub(super) fn parse_short_decimal(window: &[u8], len: usize, max_abs: u64) -> Option<f64> {
    short_decimal(window, Some(len), max_abs).map(|(v, _)| v)
}

/// The decimal at the start of `window` read as [`parse_short_decimal`] reads a cell, the cell
/// being its digits (and point): the value and the cell's length, for a caller that checks the
/// separator after it.
#[inline]
pub(super) fn parse_short_decimal_end(window: &[u8], max_abs: u64) -> Option<(f64, usize)> {
    short_decimal(window, None, max_abs)
}

/// [`parse_short_decimal`] on a cell of `len` bytes, or (`None`) on the decimal the window
/// starts with; the value and the cell's length.
#[inline(always)]
fn short_decimal(window: &[u8], len: Option<usize>, max_abs: u64) -> Option<(f64, usize)> {
    let word = |at: usize| -> Option<u64> {
        Some(u64::from_le_bytes(window.get(at..at + 8)?.try_into().ok()?))
    };
    let negative = window.first()? == &b'-';
    let start = usize::from(negative || window[0] == b'+');
    let w = word(start)?;
    let int_digits = non_digits(w).trailing_zeros() / 8;
    if int_digits == 8 {
        return None;
    }
    let point = start + int_digits as usize;
    let int = leading_digits(w, int_digits);
    let (m, decimals, end) = if len == Some(point) || window[point] != b'.' {
        if len.is_some_and(|l| l != point) {
            return None;
        }
        (int, 0, point)
    } else {
        let f = word(point + 1)?;
        let first = non_digits(f).trailing_zeros() / 8;
        let (frac, decimals) = if first < 8 {
            (leading_digits(f, first), first as usize)
        } else {
            // Eight decimals and more: the next word, up to seven of them.
            let g = word(point + 9)?;
            let more = non_digits(g).trailing_zeros() / 8;
            if more == 8 {
                return None;
            }
            let high = leading_digits(f, 8) * POW10_INT[more as usize];
            (high + leading_digits(g, more), 8 + more as usize)
        };
        if len.is_some_and(|l| l != point + 1 + decimals) || int_digits as usize + decimals > 19 {
            return None;
        }
        // At most 19 digits: no overflow.
        (
            int * POW10_INT[decimals] + frac,
            decimals,
            point + 1 + decimals,
        )
    };
    if int_digits as usize + decimals == 0 || m > max_abs.saturating_mul(POW10_INT[decimals]) {
        return None;
    }
    Some((decimal(m, decimals, negative), end))
}

/// The whole number of 1 to 7 digits at the start of `window` (which has 8 bytes or more) and
/// its length; `None` otherwise.
#[inline]
pub(super) fn parse_short_digits(window: &[u8]) -> Option<(u64, usize)> {
    let w = u64::from_le_bytes(window.get(..8)?.try_into().ok()?);
    let n = non_digits(w).trailing_zeros() / 8;
    (1..8)
        .contains(&n)
        .then(|| (leading_digits(w, n), n as usize))
}

/// `m / 10^decimals`, correctly rounded, negated when `negative`.
#[inline(always)]
fn decimal(m: u64, decimals: usize, negative: bool) -> f64 {
    let v = if m <= 1 << 53 {
        // Both exact: their quotient is the correctly rounded value.
        m as f64 / POW10[decimals]
    } else {
        divide_exactly(m, decimals)
    };
    with_sign(v, negative)
}

/// `v` (not negative), negated when `negative`: without a branch, as signs are random.
#[inline(always)]
fn with_sign(v: f64, negative: bool) -> f64 {
    f64::from_bits(v.to_bits() | (u64::from(negative) << 63))
}

/// 10^k as integers, k = 0..=19.
const POW10_INT: [u64; 20] = {
    let mut p = [1u64; 20];
    let mut k = 1;
    while k < 20 {
        p[k] = p[k - 1] * 10;
        k += 1;
    }
    p
};

/// `m / 10^decimals` correctly rounded (ties to even), for `m` beyond 2^53 (so not zero) and
/// `decimals` <= 22, by integer division: 10^d = 5^d 2^d, 5^22 < 2^52.
fn divide_exactly(m: u64, decimals: usize) -> f64 {
    let five = 5u128.pow(decimals as u32);
    // m moved to the top of 128 bits: the quotient has 75 bits or more.
    let shift = m.leading_zeros() + 64;
    let n = u128::from(m) << shift;
    let (q, r) = (n / five, n % five);
    // Keep 53 bits of q; round on the bits dropped and on the remainder (sticky).
    let drop = 128 - q.leading_zeros() - 53;
    let mut sig = (q >> drop) as u64;
    let half = 1u128 << (drop - 1);
    let rest = q & ((1u128 << drop) - 1);
    if rest > half || (rest == half && (r != 0 || sig & 1 == 1)) {
        sig += 1;
    }
    // The value is sig 2^(drop - shift - decimals); sig <= 2^53, so sig as f64 is exact.
    let exp = drop as i32 - shift as i32 - decimals as i32;
    sig as f64 * f64::from_bits(((exp + 1023) as u64) << 52)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, TestRunner};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// `parse_decimal` agrees with `str::parse` whenever it answers, and answers on `text`
    /// when `fast` says it must.
    fn check(text: &str) -> bool {
        let want = text.parse::<f64>().ok().map(f64::to_bits);
        // The eight-bytes path, with the text a reader finds after a cell, and with digits or
        // a point after it (the fields of a quoted record are run together).
        for after in [
            ",1.5,-3\n",
            "\r\n",
            "12345678.12345678",
            ".5,,,,,,,,",
            "e5,,,,,,,,",
        ] {
            let window = format!("{text}{after}");
            if let Some(v) = parse_short_decimal(window.as_bytes(), text.len(), 1_000_000_000) {
                assert_eq!(Some(v.to_bits()), want, "{text:?} then {after:?}");
                assert!(v.abs() <= 1e9, "{text:?}");
            }
            // Read up to where the number ends: the value of that prefix.
            if let Some((v, end)) = parse_short_decimal_end(window.as_bytes(), 1_000_000_000) {
                let prefix = window[..end].parse::<f64>().ok().map(f64::to_bits);
                assert_eq!(Some(v.to_bits()), prefix, "{text:?} then {after:?}: {end}");
                if end == text.len() {
                    assert_eq!(Some(v.to_bits()), want, "{text:?} then {after:?}");
                }
            }
        }
        match parse_decimal(text.as_bytes()) {
            Some(v) => {
                assert_eq!(Some(v.to_bits()), want, "{text:?}");
                true
            }
            None => false,
        }
    }

    #[test]
    fn edge_cases_read_as_str_parse_reads_them() {
        let fast = [
            "0",
            "-0",
            "+0",
            "-0.0",
            "0.",
            ".5",
            "-.5",
            "5.",
            "1",
            "+1",
            "007",
            "0.1",
            "0.2",
            "0.3",
            "1.7976931348623157",
            "9007199254740992",
            "9007199254740993",
            "9007199254740995",
            "9007199254740997",
            "18014398509481985",
            "9999999999999999999",
            "1747.9822724749283",
            "0.000000000000000001",
            "1.234567890123456789",
            "123456789012345678.9",
            ".0000000000000000001",
            "4503599627370496.5",
            "4503599627370497.5",
            "2.2250738585072014",
            "-156.82",
            "460.0132",
        ];
        for text in fast {
            assert!(check(text), "{text:?} took str::parse");
        }
        // The joint readings and short lengths of a usual file take the eight-bytes path.
        for text in [
            "44.18",
            "-88.505",
            "0",
            "+0.5",
            "460.0132",
            "-1234567.1234567",
            "5.",
            ".5",
            "1747.9822724749283",
            "-0.123456789012345",
            "1.12345678",
            "9999.999999999999999",
        ] {
            let window = format!("{text},1,2,3,4,5,6\n");
            let v = parse_short_decimal(window.as_bytes(), text.len(), 1_000_000_000);
            assert_eq!(v, text.parse().ok(), "{text:?}");
        }
        for text in [
            "12345678",
            "1.1234567812345678",
            "1234567.1234567812345",
            "1e5",
            "-",
            ".",
            "1.2.3",
            " 1",
            "1 ",
            "2000000000",
        ] {
            let window = format!("{text},1,2,3,4,5,6,7\n");
            let v = parse_short_decimal(window.as_bytes(), text.len(), 1_000_000_000);
            assert_eq!(v, None, "{text:?}");
        }
        let slow = [
            "",
            "-",
            "+",
            ".",
            "-.",
            "1e3",
            "1E-3",
            "1.5e+2",
            "inf",
            "-inf",
            "NaN",
            "nan",
            "infinity",
            "1..2",
            "1.2.3",
            "--1",
            "+-1",
            "1-",
            " 1",
            "1 ",
            "0x10",
            "1,5",
            "12345678901234567890",
            "0.12345678901234567890",
            "1.00000000000000000000000",
            "é",
            "1_000",
            "0.0000000000000000000001",
            "0.000000000000000000001",
        ];
        for text in slow {
            assert!(!check(text), "{text:?} took the fast path");
        }
    }

    #[test]
    fn random_decimals_read_as_str_parse_reads_them() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut fast = 0;
        for _ in 0..200_000 {
            // Digit strings around the exactness limits, printed doubles, and halfway cases.
            let text = match rng.random_range(0..3) {
                0 => {
                    let digit = |rng: &mut ChaCha8Rng| char::from(b'0' + rng.random_range(0..10u8));
                    let int: String = (0..rng.random_range(0..20))
                        .map(|_| digit(&mut rng))
                        .collect();
                    let frac: String = (0..rng.random_range(0..24))
                        .map(|_| digit(&mut rng))
                        .collect();
                    let sign = ["", "-", "+"][rng.random_range(0..3)];
                    let dot = if rng.random_bool(0.8) { "." } else { "" };
                    format!("{sign}{int}{dot}{frac}")
                }
                1 => {
                    let v: f64 = rng.random_range(-2000.0..2000.0);
                    if rng.random_bool(0.5) {
                        format!("{v:?}")
                    } else {
                        let digits = rng.random_range(0..8);
                        format!("{v:.digits$}")
                    }
                }
                _ => {
                    // An integer halfway between two doubles (ties go to even), or next to it.
                    let sig: u64 = rng.random_range(1 << 52..1 << 53);
                    let k = rng.random_range(1..12);
                    let mid = ((2 * sig + 1) << (k - 1)) as i128 + rng.random_range(-1..=1);
                    format!("{mid}")
                }
            };
            fast += usize::from(check(&text));
        }
        assert!(fast > 100_000, "only {fast} took the fast path");
    }

    #[test]
    fn proptest_decimals_read_as_str_parse_reads_them() {
        let mut runner = TestRunner::new(Config {
            cases: 4000,
            ..Config::default()
        });
        let text = "[+-]?[0-9]{0,20}(\\.[0-9]{0,24})?";
        runner
            .run(&text, |t| {
                check(&t);
                Ok(())
            })
            .unwrap();
        // Any double printed in full, with few digits, or with a long mantissa.
        runner
            .run(&(any::<u64>(), 0usize..20), |(bits, digits)| {
                let v = f64::from_bits(bits);
                if v.is_finite() && v.abs() < 1e19 {
                    check(&format!("{v:?}"));
                    check(&format!("{v:.digits$}"));
                }
                Ok(())
            })
            .unwrap();
        runner
            .run(&(1u64..u64::MAX, 0usize..23), |(m, d)| {
                let s = m.to_string();
                let text = if d < s.len() {
                    format!("{}.{}", &s[..s.len() - d], &s[s.len() - d..])
                } else {
                    format!("0.{}{s}", "0".repeat(d - s.len()))
                };
                check(&text);
                Ok(())
            })
            .unwrap();
    }
}
