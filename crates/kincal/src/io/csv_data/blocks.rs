//! The data rows of a large file parsed block by block on rayon's pool, then taken in file
//! order: the same dataset, warnings and first error as reading row by row.
//!
//! Parsing (splitting, numbers, ids, one row's errors) is most of the work and needs no other
//! row; what does (repeats, row numbers, the warnings' order and limits, the unit evidence) is
//! done by [`Rows::accept`] in file order. A block holding a double quote ends the blocks: a
//! quoted field may span blocks, so the rest is read record by record.

use std::path::Path;
use std::sync::Mutex;

use rayon::prelude::*;

use super::cells::trim;
use super::columns::Col;
use super::report::Ctx;
use super::rows::{Parsed, RowParser, Rows};
use crate::io::IoError;
use crate::io::csv_records::Records;

/// One block's rows, parsed.
#[derive(Default)]
struct ParsedBlock {
    rows: Vec<Parsed>,
    /// Joint readings, row-major.
    q: Vec<f64>,
    /// Per row, the station (trimmed) then each extra cell, as ranges of `strings`.
    cells: Vec<(usize, usize)>,
    strings: String,
    /// The block's first error; its rows before it are in `rows`.
    error: Option<IoError>,
}

/// Text parsed by one task: a block's lines cut at the first line end after this many bytes, so
/// that a file of a few blocks still feeds every thread.
const PIECE_BYTES: usize = 32 * 1024;

/// Reads the data rows from `records` into `rows` in blocks parsed on the current rayon pool
/// (one thread: nothing is read here). Returns at the end of the data or at a block with a
/// double quote; the caller reads what is left record by record. A block's pieces are parsed
/// while the previous block is taken in and the next one read.
pub(super) fn read_blocks<R: std::io::Read + Send>(
    records: &mut Records<'_, R>,
    parser: &RowParser,
    rows: &mut Rows,
    ctx: &mut Ctx,
    path: &Path,
) -> Result<(), IoError> {
    if rayon::current_num_threads() < 2 {
        return Ok(());
    }
    let n_joints = rows.q.len();
    let mut parsed: Vec<ParsedBlock> = Vec::new();
    // Parsed blocks taken in, emptied, for the next pieces: fresh memory costs a page fault
    // every 4 kB, more than parsing it.
    let spare = Mutex::new(Vec::new());
    let mut block = records.take_block();
    loop {
        let current = match block {
            Ok(Some(b)) => b,
            stop => {
                accept(rows, ctx, parsed, &spare)?;
                return stop.map(|_| ());
            }
        };
        let (text, line) = &current;
        // The previous block is taken in, and the next one read, while this one is parsed.
        let ((taken, next_block), next) = rayon::join(
            || {
                (
                    accept(rows, ctx, std::mem::take(&mut parsed), &spare),
                    records.take_block(),
                )
            },
            || {
                pieces(text, *line)
                    .par_iter()
                    .map(|&(piece, first)| {
                        let reused = spare.lock().ok().and_then(|mut s| s.pop());
                        parse_block(parser, path, piece, first, n_joints, reused)
                    })
                    .collect::<Vec<_>>()
            },
        );
        taken?;
        records.give_back(current.0);
        parsed = next;
        block = next_block;
    }
}

/// `text` (whole lines, the first being line `line` of the file) cut into pieces of about
/// [`PIECE_BYTES`] at line ends, each with the number of its first line.
fn pieces(text: &str, line: usize) -> Vec<(&str, usize)> {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len() / PIECE_BYTES + 1);
    let (mut start, mut line) = (0, line);
    while start < bytes.len() {
        let cut = (start + PIECE_BYTES).min(bytes.len());
        let end = bytes[cut..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |k| cut + k + 1);
        out.push((&text[start..end], line));
        line += bytes[start..end].iter().filter(|&&b| b == b'\n').count();
        start = end;
    }
    out
}

/// Takes parsed blocks in order into `rows`, and gives them back emptied to `spare`; the first
/// error found ends it.
fn accept(
    rows: &mut Rows,
    ctx: &mut Ctx,
    blocks: Vec<ParsedBlock>,
    spare: &Mutex<Vec<ParsedBlock>>,
) -> Result<(), IoError> {
    let n = rows.q.len();
    for mut block in blocks {
        let width = block.cells.len() / block.rows.len().max(1);
        for (i, p) in block.rows.iter().enumerate() {
            rows.q.copy_from_slice(&block.q[i * n..(i + 1) * n]);
            let cells = &block.cells[i * width..(i + 1) * width];
            let text = |&(a, b): &(usize, usize)| &block.strings[a..b];
            rows.accept(ctx, p, text(&cells[0]), cells[1..].iter().map(text));
        }
        if let Some(e) = block.error.take() {
            return Err(e);
        }
        block.rows.clear();
        block.q.clear();
        block.cells.clear();
        block.strings.clear();
        if let Ok(mut s) = spare.lock() {
            s.push(block);
        }
    }
    Ok(())
}

/// Parses the rows of `text`, whose first line is line `line` of the file, into `out` (empty;
/// a new one when `None`).
fn parse_block(
    parser: &RowParser,
    path: &Path,
    text: &str,
    line: usize,
    n_joints: usize,
    out: Option<ParsedBlock>,
) -> ParsedBlock {
    let ctx = Ctx::new(path);
    let layout = parser.layout;
    let mut records = Records::over_text(text, path, line);
    let mut out = out.unwrap_or_default();
    let mut q = vec![0.0; n_joints];
    let cell = |out: &mut ParsedBlock, s: &str| {
        let a = out.strings.len();
        out.strings.push_str(s);
        out.cells.push((a, out.strings.len()));
    };
    loop {
        match parser.next_plain(&mut records, &mut q) {
            Ok(Some(parsed)) => {
                out.rows.push(parsed);
                out.q.extend_from_slice(&q);
                cell(&mut out, "");
                continue;
            }
            Ok(None) => {}
            Err(e) => {
                out.error = Some(e);
                break;
            }
        }
        let rec = match records.next_record() {
            Ok(Some(rec)) => rec,
            Ok(None) => break,
            Err(e) => {
                out.error = Some(e);
                break;
            }
        };
        match parser.parse(&ctx, &rec, &mut q) {
            Ok(p) => {
                out.rows.push(p);
                out.q.extend_from_slice(&q);
                let station = layout.col(Col::Station).map_or("", |c| trim(rec.get(c)));
                cell(&mut out, station);
                for &c in &layout.extras {
                    cell(&mut out, rec.get(c));
                }
            }
            Err(e) => {
                out.error = Some(e);
                break;
            }
        }
    }
    out
}
