//! The bad-input corpus (tests/data/bad/): every error a measurement CSV, a model TOML or a
//! fixture TOML can have names the file, the line and the column or key, in the documented
//! form; the reader's warnings likewise.

use std::path::{Path, PathBuf};

use kincal::io::{self, CsvOptions, Field, IoError, IoErrorKind, WarningKind};
use kincal::samples::{paper_fixture, puma560};

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

fn bad(name: &str) -> PathBuf {
    data_dir().join("bad").join(name)
}

/// What a corpus case must report: the error kind, line and column/key.
struct Expect {
    file: &'static str,
    kind: IoErrorKind,
    line: Option<usize>,
    field: Option<&'static str>,
    /// A phrase the message must contain.
    says: &'static str,
}

const fn e(
    file: &'static str,
    kind: IoErrorKind,
    line: usize,
    field: Option<&'static str>,
    says: &'static str,
) -> Expect {
    Expect {
        file,
        kind,
        line: Some(line),
        field,
        says,
    }
}

fn check_error(err: &IoError, ex: &Expect) {
    let shown = err.to_string();
    assert_eq!(err.kind, ex.kind, "{}: {shown}", ex.file);
    assert_eq!(err.line, ex.line, "{}: {shown}", ex.file);
    assert_eq!(
        err.field.as_ref().map(Field::name),
        ex.field,
        "{}: {shown}",
        ex.file
    );
    assert!(
        shown.contains(ex.says),
        "{}: {shown:?} should say {:?}",
        ex.file,
        ex.says
    );
    // The display names the file, the line and the field.
    assert!(shown.contains(ex.file), "{shown}");
    if let Some(line) = ex.line {
        assert!(shown.contains(&format!("{}:{line}: ", ex.file)), "{shown}");
    }
    if let Some(field) = ex.field {
        assert!(shown.contains(&format!(" {field}: ")), "{shown}");
    }
}

#[test]
fn csv_corpus_errors_name_file_line_and_column() {
    use IoErrorKind::*;
    let cases = [
        e(
            "columns_short.csv",
            ColumnCount,
            4,
            None,
            "10 columns, but the header (line 1) has 11",
        ),
        e("columns_long.csv", ColumnCount, 3, None, "12 columns"),
        e("missing_header.csv", MissingHeader, 1, None, "not a header"),
        e(
            "nan.csv",
            NotFinite,
            3,
            Some("length_mm"),
            "\"NaN\" is not a finite number",
        ),
        e(
            "inf.csv",
            NotFinite,
            2,
            Some("q2_deg"),
            "\"inf\" is not a finite number",
        ),
        e(
            "not_a_number.csv",
            Type,
            5,
            Some("length_mm"),
            "\"abc\" is not a number",
        ),
        e("blank_cell.csv", Missing, 4, Some("q3_deg"), "blank"),
        e("header_only.csv", Empty, 1, None, "no readings"),
        e(
            "unknown_chuck.csv",
            UnknownId,
            3,
            Some("chuck"),
            "4 is not in the fixture, which has 3 chucks",
        ),
        e(
            "unknown_sphere.csv",
            UnknownId,
            2,
            Some("sphere"),
            "0 is not in the fixture",
        ),
        e(
            "unknown_bar.csv",
            UnknownId,
            3,
            Some("bar"),
            "\"bar999\" is not a bar",
        ),
        e(
            "joints_fewer.csv",
            JointCount,
            1,
            None,
            "no column for joint 6",
        ),
        e(
            "joints_more.csv",
            JointCount,
            1,
            Some("q7_deg"),
            "has 6 joints",
        ),
        e(
            "metres.csv",
            Units,
            2,
            Some("length_mm"),
            "look like metres; kincal expects mm",
        ),
        e(
            "radians.csv",
            Units,
            2,
            Some("q6_deg"),
            "look like radians; kincal expects degrees",
        ),
        e(
            "radians_header.csv",
            Units,
            1,
            Some("q1_rad"),
            "expects revolute joint readings in degrees",
        ),
        e(
            "metres_header.csv",
            Units,
            1,
            Some("length_m"),
            "kincal expects mm",
        ),
        e(
            "positions_metres.csv",
            Units,
            2,
            Some("x_mm"),
            "look like metres",
        ),
        e(
            "wrong_joint_unit.csv",
            Units,
            1,
            Some("q2_mm"),
            "is revolute",
        ),
        e(
            "bad_kind.csv",
            Invalid,
            3,
            Some("kind"),
            "\"laser\" is not a kind",
        ),
        e(
            "kind_missing_column.csv",
            Missing,
            3,
            Some("kind"),
            "a pose row needs a rx_deg column",
        ),
        e("ambiguous_kind.csv", Missing, 1, None, "add a kind column"),
        e(
            "duplicate_column.csv",
            Invalid,
            1,
            Some("length_mm"),
            "appears twice",
        ),
        e(
            "negative_pose.csv",
            Type,
            2,
            Some("pose"),
            "\"-1\" is not a whole number",
        ),
        e(
            "negative_length.csv",
            Invalid,
            2,
            Some("length_mm"),
            "is positive",
        ),
        e("not_utf8.csv", Encoding, 3, None, "not UTF-8"),
        e(
            "huge.csv",
            Invalid,
            3,
            Some("q2_deg"),
            "beyond the accepted range",
        ),
        e(
            "underflow.csv",
            Invalid,
            4,
            Some("length_mm"),
            "too small to represent",
        ),
        e("utf16le.csv", Encoding, 1, None, "UTF-16 little-endian"),
        e("semicolon.csv", Syntax, 1, None, "';'-delimited"),
        e("extra_case.csv", Invalid, 1, Some("note"), "appears twice"),
    ];
    let model = puma560();
    let fixture = paper_fixture();
    for ex in &cases {
        let err = io::load_dataset(&bad(ex.file), &model, &fixture, &CsvOptions::default())
            .err()
            .unwrap_or_else(|| panic!("{} loaded", ex.file));
        check_error(&err, ex);
    }
    // An empty file and a file of blank lines say so (no line to point at).
    for file in ["empty.csv", "blank_lines.csv"] {
        let err =
            io::load_dataset(&bad(file), &model, &fixture, &CsvOptions::default()).unwrap_err();
        assert_eq!(err.kind, Empty, "{err}");
        assert!(err.to_string().contains(file) && err.to_string().contains("empty"));
    }
}

#[test]
fn csv_error_display_matches_the_documented_form() {
    let err = io::parse_dataset(
        "pose,chuck,sphere,q1,q2,q3,q4,q5,q6,length_mm\n1,1,1,0,0,0,0,0,0,abc\n",
        Path::new("data.csv"),
        &puma560(),
        &paper_fixture(),
        &CsvOptions::default(),
    )
    .unwrap_err();
    assert_eq!(
        err.to_string(),
        "data.csv:2: column length_mm: \"abc\" is not a number"
    );
}

#[test]
fn csv_unit_checks_can_be_turned_off() {
    let model = puma560();
    let fixture = paper_fixture();
    let off = CsvOptions {
        check_units: false,
        ..CsvOptions::default()
    };
    for file in ["metres.csv", "radians.csv"] {
        let got = io::load_dataset(&bad(file), &model, &fixture, &off)
            .unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(got.value.len(), 4, "{file}");
    }
}

#[test]
fn a_repeat_after_pose_ids_go_back_names_the_first_line() {
    // Pose ids that decrease switch the repeat check from the current pose's readings to a map
    // of every reading, seeded with their lines (a comment shifts lines from row numbers).
    let text = "pose,chuck,sphere,bar,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,length_mm\n\
                # first shell\n\
                5,1,1,bar460,10,-40,160,20,-50,30,460\n\
                6,1,2,bar460,11,-41,161,21,-51,31,460\n\
                1,2,1,bar460,12,-42,162,22,-52,32,460\n\
                5,1,1,bar460,13,-43,163,23,-53,33,460\n";
    let got = io::parse_dataset(
        text,
        Path::new("back.csv"),
        &puma560(),
        &paper_fixture(),
        &CsvOptions::default(),
    )
    .unwrap();
    assert_eq!(got.value.len(), 4);
    let repeats: Vec<_> = got
        .warnings
        .iter()
        .filter(|w| w.kind == WarningKind::Duplicate)
        .collect();
    assert_eq!(repeats.len(), 1, "{:?}", got.warnings);
    assert_eq!(repeats[0].line, Some(6));
    assert!(
        repeats[0].to_string().contains("repeats line 3"),
        "{}",
        repeats[0]
    );
}

#[test]
fn csv_corpus_warnings_name_line_and_column() {
    let model = puma560();
    let fixture = paper_fixture();
    let cases = [
        (
            "duplicate_pairing.csv",
            WarningKind::Duplicate,
            4,
            "pose",
            "repeats line 2",
        ),
        (
            "outside_travel.csv",
            WarningKind::OutsideTravel,
            3,
            "length_mm",
            "outside the travel of bar bar460 (422.5..497.5 mm)",
        ),
        (
            "outside_limits.csv",
            WarningKind::OutsideLimits,
            5,
            "q5_deg",
            "outside joint J5's limits [-100, 100]",
        ),
    ];
    for (file, kind, line, column, says) in cases {
        let got = io::load_dataset(&bad(file), &model, &fixture, &CsvOptions::default())
            .unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(got.warnings.len(), 1, "{file}: {:?}", got.warnings);
        let w = &got.warnings[0];
        let shown = w.to_string();
        assert_eq!((w.kind, w.line), (kind, Some(line)), "{shown}");
        assert_eq!(w.field.as_ref().map(Field::name), Some(column), "{shown}");
        assert!(shown.contains(says), "{shown}");
        assert!(
            shown.contains(&format!("{file}:{line}: column {column}: ")),
            "{shown}"
        );
    }
}

#[test]
fn toml_corpus_errors_name_file_line_and_field() {
    use IoErrorKind::*;
    let models = [
        e(
            "model_not_a_number.toml",
            Type,
            13,
            Some("alpha_deg"),
            "link 3: field alpha_deg: expected a number, found string",
        ),
        e("model_syntax.toml", Syntax, 4, None, "TOML syntax"),
        e(
            "model_nan.toml",
            NotFinite,
            8,
            Some("offset_deg"),
            "joint 1: field offset_deg: expected a finite number",
        ),
        e(
            "model_unknown_key.toml",
            Unknown,
            4,
            Some("alpha_dg"),
            "unknown key",
        ),
        e(
            "model_link_count.toml",
            Invalid,
            11,
            Some("link"),
            "has 2 links, but the file has 3 [[link]] tables",
        ),
        e(
            "model_limits.toml",
            Invalid,
            7,
            Some("upper_deg"),
            "is below lower_deg",
        ),
        e(
            "model_huge_link.toml",
            Invalid,
            10,
            Some("z_mm"),
            "beyond the accepted range",
        ),
        e(
            "model_tiny_value.toml",
            Invalid,
            3,
            Some("x_mm"),
            "too small to represent",
        ),
        e(
            "model_zero_scale.toml",
            Invalid,
            8,
            Some("scale"),
            "must not be zero",
        ),
        e(
            "model_wrong_suffix.toml",
            Unknown,
            6,
            Some("lower_deg"),
            "is prismatic: its keys end in _mm",
        ),
        e(
            "model_missing_kind.toml",
            Missing,
            4,
            Some("kind"),
            "missing",
        ),
        e(
            "model_bad_kind.toml",
            Invalid,
            5,
            Some("kind"),
            "\"rotary\" is not a joint kind",
        ),
        e(
            "model_duplicate_joint.toml",
            Invalid,
            16,
            Some("name"),
            "joint 3: field name: joint 2 is already named \"J2\"",
        ),
        e(
            "model_bad_fixed.toml",
            Unknown,
            4,
            Some("fixed"),
            "\"w_mm\" is not a link parameter",
        ),
        e(
            "model_bad_param_name.toml",
            Unknown,
            2,
            Some("fixed"),
            "unknown parameter \"L9.x\"",
        ),
        e(
            "model_no_joints.toml",
            Missing,
            1,
            Some("joint"),
            "no [[joint]] tables",
        ),
    ];
    for ex in &models {
        let err = io::load_model(&bad(ex.file))
            .err()
            .unwrap_or_else(|| panic!("{} loaded", ex.file));
        check_error(&err, ex);
    }
    let fixtures = [
        e(
            "fixture_not_a_number.toml",
            Type,
            3,
            Some("y_mm"),
            "chuck 1: field y_mm: expected a number",
        ),
        e(
            "fixture_missing_z.toml",
            Missing,
            5,
            Some("z_mm"),
            "sphere 1: field z_mm: missing",
        ),
        e(
            "fixture_negative_sigma.toml",
            Invalid,
            14,
            Some("ballbar_mm"),
            "must be positive",
        ),
        e(
            "fixture_tiny_sigma.toml",
            Invalid,
            14,
            Some("ballbar_mm"),
            "from 1e-6 to 1e3",
        ),
        e(
            "fixture_duplicate_bar.toml",
            Invalid,
            14,
            Some("name"),
            "bar 2: field name: bar 1 is already named",
        ),
        e(
            "fixture_id_order.toml",
            Invalid,
            2,
            Some("id"),
            "ids are 1-based and in file order",
        ),
        e(
            "fixture_unknown_key.toml",
            Unknown,
            2,
            Some("radius_mm"),
            "unknown key",
        ),
        e(
            "fixture_zero_travel.toml",
            Invalid,
            12,
            Some("travel_mm"),
            "must be positive",
        ),
        e("fixture_inf.toml", NotFinite, 4, Some("z_mm"), "finite"),
    ];
    for ex in &fixtures {
        let err = io::load_fixture(&bad(ex.file))
            .err()
            .unwrap_or_else(|| panic!("{} loaded", ex.file));
        check_error(&err, ex);
    }
    for file in ["model_empty.toml", "fixture_empty.toml"] {
        let err = if file.starts_with("model") {
            io::load_model(&bad(file)).unwrap_err()
        } else {
            io::load_fixture(&bad(file)).unwrap_err()
        };
        assert_eq!(err.kind, Empty, "{err}");
    }
}
