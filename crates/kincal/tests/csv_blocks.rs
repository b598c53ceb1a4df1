//! The measurement CSV read on several threads (blocks parsed in parallel) gives what one thread
//! gives: the same dataset, warnings in file order, counts, and the first error in file order.

use std::path::Path;

use kincal::cell::simulate::{NoiseModel, perturb, random_ballbar_dataset};
use kincal::io::{self, CsvOptions, IoError, IoErrorKind, Loaded, WarningKind};
use kincal::measure::measurement::Dataset;
use kincal::paper::paper_tolerances;
use kincal::samples::{paper_fixture, puma560};

/// What the test changed in the writer's file, to check the reader against.
struct Edits {
    text: String,
    /// 1-based lines of joint readings outside their limits (a line per joint), of repeated
    /// rows; the number of data rows.
    outside_limits: Vec<usize>,
    repeats: Vec<usize>,
    rows: usize,
    /// Data rows whose length is outside the bar's travel.
    outside_travel: usize,
}

/// A file of `n` random-configuration rows (several blocks of the reader) with extra and station
/// columns, comments, blank lines, CRLF lines, rows repeated from far back and joints outside
/// their limits, all spread over the whole file.
fn edited_file(n: usize) -> Edits {
    let (model, fixture) = (puma560(), paper_fixture());
    let truth = perturb(&model, &paper_tolerances(), 3);
    let data = random_ballbar_dataset(&truth, &fixture, 0, n, &NoiseModel::default(), 3).unwrap();
    let written = io::write_dataset(&data, &model, &fixture).unwrap();
    let mut lines = written.lines();
    let header = lines.next().unwrap();
    assert!(
        header.starts_with("pose,chuck,sphere,bar,q1_deg"),
        "{header}"
    );
    let q1_upper = model.reading_joints().next().unwrap().upper;
    let bar = &fixture.bars[0];
    let mut out = Edits {
        text: format!("{header},note,station\n"),
        outside_limits: Vec::new(),
        repeats: Vec::new(),
        rows: 0,
        outside_travel: 0,
    };
    let mut line = 1;
    let body: Vec<&str> = lines.collect();
    let joints: Vec<(f64, f64)> = model.reading_joints().map(|j| (j.lower, j.upper)).collect();
    let push = |out: &mut Edits, row: &str, line: &mut usize| {
        let cells: Vec<f64> = row.split(',').skip(4).map(|c| c.parse().unwrap()).collect();
        out.outside_travel += usize::from(!bar.in_travel(cells[6]));
        out.rows += 1;
        *line += 1;
        for (&(lower, upper), &q) in joints.iter().zip(&cells) {
            if !(lower..=upper).contains(&q) {
                out.outside_limits.push(*line);
            }
        }
        let station = if out.rows.is_multiple_of(7) { "s2" } else { "" };
        let end = if out.rows.is_multiple_of(5) {
            "\r\n"
        } else {
            "\n"
        };
        out.text
            .push_str(&format!("{row},note {},{station}{end}", out.rows));
    };
    for (i, &row) in body.iter().enumerate() {
        if i % 1234 == 17 {
            out.text.push_str("# a comment, with a comma\n\n , ,\n");
            line += 3;
        }
        // A quote late on: the blocks end there, the rest is read row by row.
        if i == body.len() - 3000 {
            out.text.push_str("# \"quoted\"\n");
            line += 1;
        }
        if i % 1500 == 99 {
            let mut cells: Vec<&str> = row.split(',').collect();
            let q1 = format!("{}", q1_upper + 1.0);
            cells[4] = &q1;
            push(&mut out, &cells.join(","), &mut line);
        } else {
            push(&mut out, row, &mut line);
        }
        if i % 997 == 600 {
            push(&mut out, body[i - 500], &mut line);
            out.repeats.push(line);
        }
    }
    out
}

/// Reads `text` on a pool of `threads` threads, from memory and from a file.
fn read_on(threads: usize, text: &str, path: &Path) -> Result<Loaded<Dataset>, IoError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let (model, fixture) = (puma560(), paper_fixture());
    let options = CsvOptions {
        parallel: true,
        ..CsvOptions::default()
    };
    pool.install(|| {
        let parsed = io::parse_dataset(text, path, &model, &fixture, &options);
        std::fs::write(path, text).unwrap();
        let loaded = io::load_dataset(path, &model, &fixture, &options);
        assert_eq!(parsed, loaded, "{threads} threads: text and file");
        parsed
    })
}

fn temp_path(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!(
        "kincal-csv-blocks-{}-{name}.csv",
        std::process::id()
    ))
}

#[test]
fn threads_read_a_large_file_as_one_thread_does() {
    let edits = edited_file(30_000);
    assert!(edits.text.len() > 2_000_000, "{} bytes", edits.text.len());
    let path = temp_path("good");
    let one = read_on(1, &edits.text, &path).unwrap();
    for threads in [2, 3] {
        assert_eq!(
            read_on(threads, &edits.text, &path).unwrap(),
            one,
            "{threads} threads"
        );
    }
    let _ = std::fs::remove_file(&path);

    // Against the edits: every row, its line, station and extra cell.
    let data = &one.value;
    assert_eq!(data.len(), edits.rows);
    assert_eq!(data.extra_names, ["note"]);
    assert_eq!(
        data.extra_values[edits.rows - 1],
        format!("note {}", edits.rows)
    );
    assert_eq!(data.station_names, ["s2"]);
    assert_eq!(data.station(6), 0);
    let last_line = edits.text.lines().count();
    assert_eq!(data.reading_ref(edits.rows - 1).line, Some(last_line));

    // Warnings in file order (within a line: travel, repeat, limits), and their counts.
    let lines: Vec<usize> = one.warnings.iter().map(|w| w.line.unwrap()).collect();
    assert!(
        lines.windows(2).all(|w| w[0] <= w[1]),
        "warnings out of order"
    );
    let count = |kind| one.warnings.iter().filter(|w| w.kind == kind).count();
    let listed = [
        WarningKind::Duplicate,
        WarningKind::OutsideTravel,
        WarningKind::OutsideLimits,
    ]
    .map(count);
    assert_eq!(listed[0], edits.repeats.len());
    assert_eq!(listed[2], edits.outside_limits.len());
    assert_eq!(
        listed[1],
        edits.outside_travel.min(io::csv_data::MAX_LISTED_WARNINGS)
    );
    assert_eq!(
        one.warnings_not_listed,
        edits.outside_travel - listed[1],
        "travel warnings beyond the list are counted"
    );
    let at = |kind| -> Vec<usize> {
        (one.warnings.iter())
            .filter(|w| w.kind == kind)
            .map(|w| w.line.unwrap())
            .collect()
    };
    assert_eq!(at(WarningKind::Duplicate), edits.repeats);
    assert_eq!(at(WarningKind::OutsideLimits), edits.outside_limits);
}

#[test]
fn threads_report_the_first_error_in_file_order() {
    let edits = edited_file(30_000);
    let lines: Vec<&str> = edits.text.lines().collect();
    // Errors late in the file, in different blocks: a word for a number, then a short row.
    let row_at = |from: usize| (from..).find(|&i| lines[i].contains("bar460")).unwrap();
    let (first, second) = (
        row_at(lines.len() * 85 / 100),
        row_at(lines.len() * 95 / 100),
    );
    let mut cells: Vec<String> = lines[first].split(',').map(String::from).collect();
    cells[6] = "12.5x".into();
    let mut edited: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    edited[first] = cells.join(",");
    edited[second] = "1,1,1".into();
    let text = edited.join("\n");
    let path = temp_path("bad");
    let one = read_on(1, &text, &path).unwrap_err();
    assert_eq!(one.kind, IoErrorKind::Type);
    assert_eq!(one.line, Some(first + 1));
    assert!(one.to_string().contains("q3_deg"), "{one}");
    assert!(one.message.contains("\"12.5x\" is not a number"), "{one}");
    for threads in [2, 3] {
        assert_eq!(
            read_on(threads, &text, &path).unwrap_err(),
            one,
            "{threads} threads"
        );
    }
    // Without the first error, the second is the first.
    edited[first] = lines[first].to_string();
    let text = edited.join("\n");
    let one = read_on(1, &text, &path).unwrap_err();
    assert_eq!(
        (one.kind, one.line),
        (IoErrorKind::ColumnCount, Some(second + 1))
    );
    assert_eq!(read_on(2, &text, &path).unwrap_err(), one);
    // A byte that is not UTF-8 after both: still the row errors first; alone, its own.
    let mut bytes = text.clone().into_bytes();
    let late = bytes.len() - 10;
    bytes[late] = 0xff;
    let path_bytes = temp_path("bytes");
    std::fs::write(&path_bytes, &bytes).unwrap();
    let (model, fixture) = (puma560(), paper_fixture());
    let on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let options = CsvOptions {
            parallel: true,
            ..CsvOptions::default()
        };
        pool.install(|| io::load_dataset(&path_bytes, &model, &fixture, &options))
    };
    let serial = on(1).unwrap_err();
    assert!(
        serial.line == Some(second + 1) || serial.kind == IoErrorKind::Encoding,
        "{serial}"
    );
    assert_eq!(on(2).unwrap_err(), serial);
    edited[second] = lines[second].to_string();
    let mut bytes = edited.join("\n").into_bytes();
    bytes[late] = 0xff;
    std::fs::write(&path_bytes, &bytes).unwrap();
    let serial = on(1).unwrap_err();
    assert_eq!(serial.kind, IoErrorKind::Encoding);
    assert_eq!(on(2).unwrap_err(), serial);
    let _ = std::fs::remove_file(&path);
    let _ = std::fs::remove_file(&path_bytes);
}
