//! CSV records read block by block from any `Read`, without an allocation per record: the
//! measurement reader's tokenizer.
//!
//! What it accepts is what the `csv` crate accepts with `comment(b'#')`: fields separated by
//! commas, records by `\n` or `\r\n`; a field in double quotes may hold commas, doubled quotes
//! and line ends; a record starting with `#` is a comment; empty lines are skipped, and so are
//! lines of blank fields only. A UTF-8 byte order mark at the start is dropped, and text that is
//! not UTF-8 is an error naming the line and the byte, as [`super::decode_text`] words it.

use std::borrow::Cow;
use std::io::Read;
use std::path::Path;

use super::{IoError, IoErrorKind};

/// Bytes read from the source at a time (a line longer than this grows the buffer).
const BLOCK_BYTES: usize = 256 * 1024;

/// Bytes of the first read: the header and the first rows are read and checked before any
/// parallel parsing starts, so that read is short.
const FIRST_BLOCK_BYTES: usize = 32 * 1024;

/// Complete lines of UTF-8 text, a block at a time.
struct Lines<'p, R> {
    reader: R,
    path: &'p Path,
    /// Bytes read but not yet validated (a partial last line at most, between refills).
    raw: Vec<u8>,
    /// Validated whole lines of the current block (borrowed for [`Records::over_text`]), and
    /// where the next one starts.
    text: Cow<'p, str>,
    pos: usize,
    eof: bool,
    at_start: bool,
    /// 1-based number of the next line handed out.
    line: usize,
    /// Bytes of the file (after a byte order mark) before `raw`.
    offset: usize,
    /// Buffers of blocks handed out and given back ([`Records::give_back`]), for the next reads:
    /// fresh memory costs a page fault every 4 kB.
    spare: Vec<Vec<u8>>,
}

impl<R: Read> Lines<'_, R> {
    /// The next line without its line end, as its 1-based number and its range in `text`;
    /// `None` at the end.
    fn next_line(&mut self) -> Result<Option<(usize, usize, usize)>, IoError> {
        if !self.fill()? {
            return Ok(None);
        }
        let rest = &self.text.as_bytes()[self.pos..];
        let len = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
        let (start, mut end) = (self.pos, self.pos + len);
        self.pos = end + 1;
        if end > start && self.text.as_bytes()[end - 1] == b'\r' {
            end -= 1;
        }
        let number = self.line;
        self.line += 1;
        Ok(Some((number, start, end)))
    }

    /// Reads on until a line is left in `text`; `false` at the end.
    fn fill(&mut self) -> Result<bool, IoError> {
        while self.pos >= self.text.len() {
            if self.eof && self.raw.is_empty() {
                return Ok(false);
            }
            self.refill()?;
        }
        Ok(true)
    }

    /// Reads the next block and validates its whole lines into `text`. The block's bytes become
    /// `text` without a copy; only a partial last line is moved, to the next block.
    fn refill(&mut self) -> Result<(), IoError> {
        let complete = loop {
            let have = self.raw.len();
            let block = if self.offset == 0 {
                FIRST_BLOCK_BYTES
            } else {
                BLOCK_BYTES
            };
            let want = have.max(block);
            if !self.eof {
                self.raw.reserve(want);
                let got = (&mut self.reader)
                    .take(want as u64)
                    .read_to_end(&mut self.raw)
                    .map_err(|e| IoError::os(self.path, "reading", &e))?;
                self.eof = got < want;
            }
            if self.at_start && (self.raw.len() >= 3 || self.eof) {
                self.at_start = false;
                if self.raw.starts_with(b"\xEF\xBB\xBF") {
                    self.raw.drain(..3);
                }
                // UTF-16 and binary files pass the UTF-8 check byte by byte: name them.
                if let Some(why) = super::not_utf8_text(&self.raw) {
                    return Err(IoError::new(
                        IoErrorKind::Encoding,
                        self.path,
                        format!("{why}; save the file as UTF-8"),
                    )
                    .at_line(1));
                }
            }
            if self.eof {
                self.at_start = false;
                break self.raw.len();
            }
            if let Some(last) = self.raw.iter().rposition(|&b| b == b'\n') {
                break last + 1;
            }
        };
        let mut next = std::mem::take(&mut self.text).into_owned().into_bytes();
        if next.capacity() == 0
            && let Some(spare) = self.spare.pop()
        {
            next = spare;
        }
        next.clear();
        next.extend_from_slice(&self.raw[complete..]);
        self.raw.truncate(complete);
        let bytes = std::mem::replace(&mut self.raw, next);
        self.text = Cow::Owned(String::from_utf8(bytes).map_err(|e| {
            let good = &e.as_bytes()[..e.utf8_error().valid_up_to()];
            let line = self.line + good.iter().filter(|&&b| b == b'\n').count();
            IoError::new(
                IoErrorKind::Encoding,
                self.path,
                format!(
                    "byte {} is not UTF-8 text; save the file as UTF-8",
                    self.offset + good.len() + 1
                ),
            )
            .at_line(line)
        })?);
        self.pos = 0;
        self.offset += complete;
        Ok(())
    }
}

/// High bit set in exactly the bytes of `x` that are zero (Hacker's Delight 6-1: no false
/// positives, unlike the shorter test).
#[inline(always)]
fn zero_bytes(x: u64) -> u64 {
    const LOW7: u64 = 0x7f7f_7f7f_7f7f_7f7f;
    !(((x & LOW7) + LOW7) | x | LOW7)
}

/// Splits the line at the start of `text` at its commas into `bounds`, eight bytes at a time,
/// stopping at the line end or at a double quote. The line's length, and whether it holds a
/// quote (then `bounds` is incomplete: the caller unquotes the line).
#[inline]
fn scan_line(text: &[u8], bounds: &mut Vec<(usize, usize)>) -> (usize, bool) {
    const COMMAS: u64 = u64::from_ne_bytes([b','; 8]);
    const NEWLINES: u64 = u64::from_ne_bytes([b'\n'; 8]);
    const QUOTES: u64 = u64::from_ne_bytes([b'"'; 8]);
    bounds.clear();
    let mut from = 0;
    let mut base = 0;
    let mut words = text.chunks_exact(8);
    for word in &mut words {
        let w = u64::from_le_bytes(word.try_into().expect("eight bytes"));
        let stop = zero_bytes(w ^ NEWLINES) | zero_bytes(w ^ QUOTES);
        let mut commas = zero_bytes(w ^ COMMAS);
        if stop != 0 {
            // Only the commas before the first stop.
            commas &= (stop & stop.wrapping_neg()) - 1;
        }
        while commas != 0 {
            let i = base + commas.trailing_zeros() as usize / 8;
            bounds.push((from, i));
            from = i + 1;
            commas &= commas - 1;
        }
        if stop != 0 {
            let at = base + stop.trailing_zeros() as usize / 8;
            bounds.push((from, at));
            return (at, text[at] == b'"');
        }
        base += 8;
    }
    for (k, &b) in words.remainder().iter().enumerate() {
        match b {
            b',' => {
                bounds.push((from, base + k));
                from = base + k + 1;
            }
            b'\n' | b'"' => {
                bounds.push((from, base + k));
                return (base + k, b == b'"');
            }
            _ => {}
        }
    }
    bounds.push((from, text.len()));
    (text.len(), false)
}

/// One record: its fields as ranges of `text`.
pub(super) struct Record<'a> {
    /// 1-based line the record starts on.
    pub line: usize,
    text: &'a str,
    /// The record's text and what follows it in the block (a number is read eight bytes at a
    /// time; see [`Record::window`]).
    tail: &'a [u8],
    bounds: &'a [(usize, usize)],
}

impl<'a> Record<'a> {
    pub fn len(&self) -> usize {
        self.bounds.len()
    }
    /// Bytes of the record's text (its fields and separators).
    pub fn bytes(&self) -> usize {
        self.text.len()
    }
    /// Field `i` as written (untrimmed); `""` past the end.
    pub fn get(&self, i: usize) -> &'a str {
        self.bounds.get(i).map_or("", |&(a, b)| &self.text[a..b])
    }
    /// Field `i` and the text after it to the end of the block (`b""` past the end).
    #[inline]
    pub fn window(&self, i: usize) -> &'a [u8] {
        self.bounds.get(i).map_or(b"", |&(a, _)| &self.tail[a..])
    }
    pub fn iter(&self) -> impl Iterator<Item = &'a str> + '_ {
        (0..self.len()).map(|i| self.get(i))
    }
}

/// The records of a CSV source.
pub(super) struct Records<'p, R> {
    lines: Lines<'p, R>,
    bounds: Vec<(usize, usize)>,
    /// A quoted record's fields, unquoted.
    unquoted: Vec<u8>,
}

impl<'p, R: Read> Records<'p, R> {
    pub fn new(reader: R, path: &'p Path) -> Self {
        Records {
            lines: Lines {
                reader,
                path,
                raw: Vec::new(),
                text: Cow::Borrowed(""),
                pos: 0,
                eof: false,
                at_start: true,
                line: 1,
                offset: 0,
                spare: Vec::new(),
            },
            bounds: Vec::new(),
            unquoted: Vec::new(),
        }
    }
}

impl<'p> Records<'p, std::io::Empty> {
    /// Records of whole lines of text already read and checked (a block from
    /// [`Records::take_block`]) that continue a file at line `line`: no byte order mark, no test
    /// for binary text (that was the file's start), and the text is not copied.
    pub fn over_text(text: &'p str, path: &'p Path, line: usize) -> Self {
        let mut records = Records::new(std::io::empty(), path);
        records.lines.at_start = false;
        records.lines.line = line;
        records.lines.text = Cow::Borrowed(text);
        records.lines.eof = true;
        records
    }
}

impl<'p, R: Read> Records<'p, R> {
    /// The rest of the current block (reading the next one if it is done) as whole lines, and
    /// the number of its first line, for [`Records::over_text`]; `None` at the end, and when
    /// the block holds a double quote (a quoted field may run on into the next block: the
    /// caller reads on record by record).
    pub fn take_block(&mut self) -> Result<Option<(String, usize)>, IoError> {
        let lines = &mut self.lines;
        if !lines.fill()? {
            return Ok(None);
        }
        let rest = &lines.text[lines.pos..];
        if rest.contains('"') {
            return Ok(None);
        }
        let first_line = lines.line;
        lines.line += rest.bytes().filter(|&b| b == b'\n').count();
        // A whole block is handed out as it is, without a copy.
        let text = if lines.pos == 0 {
            std::mem::take(&mut lines.text).into_owned()
        } else {
            rest.to_string()
        };
        lines.pos = lines.text.len();
        Ok(Some((text, first_line)))
    }

    /// A block's text from [`Records::take_block`], done with: its memory serves the next reads.
    pub fn give_back(&mut self, text: String) {
        // Two are in use at a time (one parsed, one read); more would only hold memory.
        if self.lines.spare.len() < 2 {
            self.lines.spare.push(text.into_bytes());
        }
    }

    /// The text from the next line's start to the end of its block (whole lines), and the line's
    /// number, for a caller that reads the line in place and then moves past it
    /// ([`Records::skip_line`]) or leaves it to [`Records::next_record`]; `None` at the end.
    #[inline]
    pub fn peek_line(&mut self) -> Result<Option<(usize, &[u8])>, IoError> {
        let lines = &mut self.lines;
        if !lines.fill()? {
            return Ok(None);
        }
        Ok(Some((lines.line, &lines.text.as_bytes()[lines.pos..])))
    }

    /// Moves past the line seen by [`Records::peek_line`], whose line end (`\n`, or the `\r` of
    /// `\r\n`) is `len` bytes after its start.
    #[inline]
    pub fn skip_line(&mut self, len: usize) {
        let lines = &mut self.lines;
        let cr = usize::from(lines.text.as_bytes()[lines.pos + len] == b'\r');
        lines.pos += len + cr + 1;
        lines.line += 1;
    }

    /// The next record with a non-blank field; `None` at the end.
    pub fn next_record(&mut self) -> Result<Option<Record<'_>>, IoError> {
        loop {
            let lines = &mut self.lines;
            if lines.pos >= lines.text.len() {
                if lines.eof && lines.raw.is_empty() {
                    return Ok(None);
                }
                lines.refill()?;
                continue;
            }
            let start = lines.pos;
            let rest = &lines.text.as_bytes()[start..];
            if rest[0] == b'#' {
                // A comment: the whole line, quotes included.
                lines.next_line()?;
                continue;
            }
            // The record's line and its text's range in the block (`None`: in `unquoted`).
            let (line, range) = match scan_line(rest, &mut self.bounds) {
                (_, true) => {
                    let (line, a, b) = lines.next_line()?.expect("a line");
                    let first = lines.text[a..b].to_string();
                    self.unquote(&first)?;
                    if std::str::from_utf8(&self.unquoted).is_err() {
                        return Err(IoError::new(
                            IoErrorKind::Encoding,
                            self.lines.path,
                            "a quoted field is not UTF-8 text",
                        )
                        .at_line(line));
                    }
                    (line, None)
                }
                (len, false) => {
                    let line = lines.line;
                    lines.line += 1;
                    lines.pos = start + len + 1;
                    let mut end = start + len;
                    if len > 0 && rest[len - 1] == b'\r' {
                        end -= 1;
                        let last = self.bounds.last_mut().expect("a field");
                        last.1 = last.1.min(len - 1);
                    }
                    (line, Some((start, end)))
                }
            };
            if self.is_blank(range) {
                continue;
            }
            let tail = match range {
                Some((a, _)) => &self.lines.text.as_bytes()[a..],
                None => &self.unquoted,
            };
            return Ok(Some(Record {
                line,
                text: self.text_of(range),
                tail,
                bounds: &self.bounds,
            }));
        }
    }

    /// The text of a record found by `next_record`.
    fn text_of(&self, range: Option<(usize, usize)>) -> &str {
        match range {
            Some((a, b)) => &self.lines.text[a..b],
            None => std::str::from_utf8(&self.unquoted).unwrap_or_default(),
        }
    }

    /// Whether every field of the record is blank (it is skipped).
    fn is_blank(&self, range: Option<(usize, usize)>) -> bool {
        let text = self.text_of(range);
        // A first byte that is neither blank nor a separator settles it.
        let first = text.as_bytes().first().copied().unwrap_or(b' ');
        (first <= b' ' || first == b',' || first >= 0x80)
            && self
                .bounds
                .iter()
                .all(|&(a, b)| text[a..b].trim().is_empty())
    }

    /// Splits a record holding quotes into `unquoted` and `bounds`, reading on while a quoted
    /// field spans line ends.
    fn unquote(&mut self, first: &str) -> Result<(), IoError> {
        #[derive(PartialEq)]
        enum State {
            Start,
            Plain,
            Quoted,
            QuoteInQuoted,
        }
        self.unquoted.clear();
        self.bounds.clear();
        let mut state = State::Start;
        let mut from = 0;
        let mut owned = String::new();
        let mut line: &str = first;
        loop {
            for &b in line.as_bytes() {
                let out = &mut self.unquoted;
                state = match (state, b) {
                    (State::Start, b'"') => State::Quoted,
                    (State::Quoted, b'"') => State::QuoteInQuoted,
                    (State::QuoteInQuoted, b'"') => {
                        out.push(b'"');
                        State::Quoted
                    }
                    (State::Quoted, _) => {
                        out.push(b);
                        State::Quoted
                    }
                    (_, b',') => {
                        self.bounds.push((from, out.len()));
                        from = out.len();
                        State::Start
                    }
                    _ => {
                        out.push(b);
                        State::Plain
                    }
                };
            }
            if state != State::Quoted {
                break;
            }
            // A line end inside quotes belongs to the field.
            let Some((_, a, b)) = self.lines.next_line()? else {
                break;
            };
            self.unquoted.push(b'\n');
            owned.clear();
            owned.push_str(&self.lines.text[a..b]);
            line = &owned;
        }
        self.bounds.push((from, self.unquoted.len()));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Every record as the `csv` crate reads it with the measurement reader's former settings.
    fn by_csv_crate(text: &str) -> Vec<(usize, Vec<String>)> {
        let text = text.strip_prefix('\u{FEFF}').unwrap_or(text);
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .comment(Some(b'#'))
            .from_reader(text.as_bytes());
        reader
            .records()
            .map(|r| r.expect("valid UTF-8"))
            .filter(|r| !r.iter().all(|f| f.trim().is_empty()))
            .map(|r| {
                let line = r.position().map_or(1, |p| p.line() as usize);
                (line, r.iter().map(str::to_string).collect())
            })
            .collect()
    }

    /// The same through [`Records`], reading `chunk` bytes per `read` call.
    fn by_records(text: &str, chunk: usize) -> Vec<(usize, Vec<String>)> {
        struct Trickle<'a>(&'a [u8], usize);
        impl Read for Trickle<'_> {
            fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
                let n = self.0.len().min(self.1).min(buf.len());
                buf[..n].copy_from_slice(&self.0[..n]);
                self.0 = &self.0[n..];
                Ok(n)
            }
        }
        let mut records = Records::new(Trickle(text.as_bytes(), chunk), Path::new("t.csv"));
        let mut out = Vec::new();
        while let Some(r) = records.next_record().unwrap() {
            out.push((r.line, r.iter().map(str::to_string).collect()));
        }
        out
    }

    #[test]
    fn records_match_the_csv_crate_on_random_text() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        // Pieces that exercise separators, quotes, comments, blank lines and line ends.
        let pieces = [
            "1.5",
            ",",
            ",",
            "\n",
            "\r\n",
            "\"a,b\"",
            "\"q\"\"x\"",
            "#c",
            " ",
            "-20.25",
            "bar460",
            "\"multi\nline\"",
            "é",
            "\n\n",
            ", ,",
            "12345678",
            "x",
        ];
        for case in 0..3000 {
            let n = rng.random_range(0..40);
            let mut text: String = (0..n)
                .map(|_| pieces[rng.random_range(0..pieces.len())])
                .collect();
            if case % 7 == 0 {
                text.insert(0, '\u{FEFF}');
            }
            let want = by_csv_crate(&text);
            for chunk in [1, 3, 1 << 20] {
                // The csv crate keeps the CR of a CRLF inside quotes; lines here drop it.
                if text.contains("\r\n") && text.contains('"') {
                    continue;
                }
                // Fields only: the csv crate does not count the line ends of comments and of
                // some blank lines (see `line_numbers_are_the_files`).
                let fields = |v: Vec<(usize, Vec<String>)>| -> Vec<Vec<String>> {
                    v.into_iter().map(|r| r.1).collect()
                };
                assert_eq!(
                    fields(by_records(&text, chunk)),
                    fields(want.clone()),
                    "case {case}, chunk {chunk}: {text:?}"
                );
            }
        }
    }

    #[test]
    fn line_numbers_are_the_files() {
        let text = "h,i\n# note\n\n1,2\r\n \n\"a\nb\",3\n,\n4,5";
        let got = by_records(text, 2);
        let lines: Vec<usize> = got.iter().map(|r| r.0).collect();
        assert_eq!(lines, [1, 4, 6, 9]);
        assert_eq!(got[2].1, ["a\nb", "3"]);
    }

    #[test]
    fn long_lines_and_bad_bytes_across_blocks() {
        // A line longer than a block, then many short ones crossing block ends.
        let long = "7,".repeat(BLOCK_BYTES);
        let mut text = format!("{long}8\n");
        for i in 0..40_000 {
            text.push_str(&format!("{i},{}\n", i * 3));
        }
        let got = by_records(&text, 1 << 16);
        assert_eq!(got.len(), 40_001);
        assert_eq!(got[0].1.len(), BLOCK_BYTES + 1);
        assert_eq!(
            got[40_000],
            (40_001, vec!["39999".to_string(), "119997".to_string()])
        );
        // A byte that is not UTF-8 far into the file: its byte number and line.
        let mut bytes = text.into_bytes();
        let at = bytes.len() - 5;
        bytes[at] = 0xff;
        let line = 1 + bytes[..at].iter().filter(|&&b| b == b'\n').count();
        let mut records = Records::new(&bytes[..], Path::new("t.csv"));
        let err = loop {
            match records.next_record() {
                Ok(Some(_)) => {}
                Ok(None) => panic!("no error"),
                Err(e) => break e,
            }
        };
        assert_eq!(err.kind, IoErrorKind::Encoding);
        assert_eq!(err.line, Some(line));
        assert!(
            err.message
                .contains(&format!("byte {} is not UTF-8", at + 1)),
            "{err}"
        );
    }
}
