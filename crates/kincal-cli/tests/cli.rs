//! The data commands as a black box: `plan -> simulate -> identifiability -> calibrate ->
//! validate` in a temporary directory, and the errors a user meets on the way.

mod support;

use std::path::PathBuf;
use std::process::Stdio;
use std::sync::OnceLock;

use serde_json::Value;
use support::{Scratch, json, kincal, ok, run, s, stderr};

const SCRATCH: Scratch = Scratch("kincal-cli-data");

/// Ball-bar sigma (mm) the calibrations weigh by: the simulated default noise (LVDT 0.02 mm,
/// joint repeatability 0.02 deg) gives about 0.03 mm RMS, which the built-in fixture's 0.01 mm
/// would call "far above the noise".
const SIGMA: &str = "ballbar_mm=0.03";

/// The shared data set: a small plan (15 grid points on each of the 9 pairings), simulated
/// once per test run with seed 1. Returns (plan, data, truth).
fn dataset() -> &'static (PathBuf, PathBuf, PathBuf) {
    static DATA: OnceLock<(PathBuf, PathBuf, PathBuf)> = OnceLock::new();
    DATA.get_or_init(|| {
        let (plan, data, truth) = (
            SCRATCH.path("plan.csv"),
            SCRATCH.path("data.csv"),
            SCRATCH.path("truth.toml"),
        );
        ok(&[
            "plan",
            "--out",
            s(&plan),
            "--latitudes",
            "20,70,3",
            "--longitudes",
            "130,230,5",
        ]);
        ok(&[
            "simulate",
            "--plan",
            s(&plan),
            "--seed",
            "1",
            "--out",
            s(&data),
            "--truth-out",
            s(&truth),
        ]);
        (plan, data, truth)
    })
}

/// RMS of the ball-bar residuals in a `validate --json` statistics list.
fn ballbar_rms(stats: &Value) -> f64 {
    let list = stats.as_array().expect("a list of statistics");
    let bb = list
        .iter()
        .find(|s| s["kind"] == "ball_bar")
        .expect("ball-bar statistics");
    assert_eq!(bb["unit"], "mm");
    bb["rms"].as_f64().unwrap()
}

#[test]
fn round_trip_plan_simulate_identify_calibrate_validate() {
    let (plan, data, truth) = dataset();
    let cal = SCRATCH.path("calibrated.toml");
    let report = SCRATCH.path("report.md");

    // The simulated run reports what it kept; its file holds as many readings.
    let sim = ok(&[
        "simulate",
        "--plan",
        s(plan),
        "--seed",
        "1",
        "--out",
        s(&SCRATCH.path("data-again.csv")),
        "--json",
    ]);
    let sim = json(&sim);
    let kept = sim["readings_kept"].as_u64().unwrap() as usize;
    let lines = std::fs::read_to_string(data).unwrap().lines().count();
    assert_eq!(kept + 1, lines, "header plus one line per reading");
    assert!(kept > 60, "the small plan gives {kept} readings");
    // Same seed, same bytes.
    assert_eq!(
        std::fs::read(data).unwrap(),
        std::fs::read(SCRATCH.path("data-again.csv")).unwrap()
    );

    // All nine pairings identify the 36 parameters of eq. 1.
    let id = json(&ok(&[
        "identifiability",
        "--data",
        s(data),
        "--json",
        "--pairings",
    ]));
    assert_eq!(id["analysis"]["rank"], 36);
    assert_eq!(id["analysis"]["max_identifiable"], 36);
    assert_eq!(id["analysis"]["fixed"].as_array().unwrap().len(), 54 - 36);
    assert_eq!(id["pairings"]["counts"][2][2], 36);
    // One chuck with one sphere is a single distance: far fewer.
    assert!(id["pairings"]["counts"][0][0].as_u64().unwrap() < 36);
    let text = String::from_utf8(ok(&["identifiability", "--data", s(data)]).stdout).unwrap();
    assert!(text.contains("identified: 36 parameters"), "{text}");
    assert!(
        text.contains("J1.offset ~"),
        "combinations in words: {text}"
    );

    // Calibrate: usable, writes the model and the report.
    let out = ok(&[
        "calibrate",
        "--data",
        s(data),
        "--sigma",
        SIGMA,
        "--out",
        s(&cal),
        "--report",
        s(&report),
        "--json",
    ]);
    let c = json(&out);
    assert_eq!(
        c["summary"]["usable"], true,
        "{}",
        c["summary"]["usable_reason"]
    );
    assert_eq!(c["held_fixed"].as_array().unwrap().len(), 18);
    assert_eq!(c["summary"]["n_free"], 36);
    assert!(cal.is_file() && report.is_file());
    let md = std::fs::read_to_string(&report).unwrap();
    assert!(md.contains("## Parameters") && md.contains("L3.x"), "{md}");

    // Validate: the calibrated model fits the data far better than the design, and at least as
    // well as the truth (least squares over a family that holds the truth's equivalent).
    let v = json(&ok(&[
        "validate",
        "--model",
        s(&cal),
        "--data",
        s(data),
        "--reference",
        "puma560",
        "--truth",
        s(truth),
        "--json",
    ]));
    let (before, after) = (ballbar_rms(&v["before"]), ballbar_rms(&v["after"]));
    assert!(after < before / 10.0, "RMS {before} mm -> {after} mm");
    // Against the truth, at the data's poses: the design's millimetres become tenths or less.
    let e = v["truth_errors"].as_array().unwrap();
    assert_eq!(e.len(), 2, "reference and model");
    let (e_design, e_cal) = (
        e[0]["rms_mm"].as_f64().unwrap(),
        e[1]["rms_mm"].as_f64().unwrap(),
    );
    assert!(
        e_cal < e_design / 10.0,
        "end-point error {e_design} mm -> {e_cal} mm"
    );
    let t = json(&ok(&[
        "validate",
        "--model",
        s(truth),
        "--data",
        s(data),
        "--json",
    ]));
    let truth_rms = ballbar_rms(&t["after"]);
    assert!(
        after <= truth_rms * 1.01,
        "calibrated {after} mm vs truth {truth_rms} mm"
    );
    // The noise is what remains: about 0.03 mm, not the millimetres of the design.
    assert!(
        (0.01..0.06).contains(&truth_rms),
        "truth RMS {truth_rms} mm"
    );
}

#[test]
fn random_configurations_simulate_and_calibrate() {
    let data = SCRATCH.path("random.csv");
    let out = ok(&[
        "simulate",
        "--random",
        "150",
        "--seed",
        "7",
        "--noise",
        "none",
        "--out",
        s(&data),
        "--json",
    ]);
    assert_eq!(json(&out)["readings_kept"], 150);
    // Noise-free readings: the calibration reaches the noise floor of nothing.
    let c = json(&ok(&[
        "calibrate",
        "--data",
        s(&data),
        "--out",
        s(&SCRATCH.path("random-cal.toml")),
        "--json",
    ]));
    assert_eq!(c["summary"]["usable"], true);
    let rms = c["summary"]["residuals"][0]["rms"].as_f64().unwrap();
    assert!(rms < 1e-4, "noise-free fit RMS {rms} mm");
}

#[test]
fn an_unusable_result_exits_2_and_writes_no_model_unless_allowed() {
    let (_, data, _) = dataset();
    let cal = SCRATCH.path("unusable.toml");
    let out = run(&[
        "calibrate",
        "--data",
        s(data),
        "--sigma",
        SIGMA,
        "--max-iterations",
        "1",
        "--out",
        s(&cal),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("not usable"), "{}", stderr(&out));
    assert!(!cal.exists(), "no model is written for an unusable result");
    // Nor is the model staged beside it while the figures were computed left behind.
    let staged: Vec<_> = std::fs::read_dir(cal.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".unusable.toml"))
        .collect();
    assert!(staged.is_empty(), "{staged:?}");

    let out = ok(&[
        "calibrate",
        "--data",
        s(data),
        "--sigma",
        SIGMA,
        "--max-iterations",
        "1",
        "--allow-unusable",
        "--out",
        s(&cal),
    ]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("NOT USABLE"));
    assert!(cal.is_file());
}

#[test]
fn a_missing_file_is_named() {
    let out = run(&[
        "calibrate",
        "--data",
        s(&SCRATCH.path("no-such-data.csv")),
        "--out",
        s(&SCRATCH.path("x.toml")),
    ]);
    assert!(!out.status.success());
    let e = stderr(&out);
    assert!(
        e.contains("no-such-data.csv") && !e.contains("panicked"),
        "{e}"
    );

    let out = run(&[
        "validate",
        "--model",
        s(&SCRATCH.path("no-such-model.toml")),
        "--data",
        s(&SCRATCH.path("x.csv")),
    ]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("no-such-model.toml"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_bad_csv_cell_names_the_line_and_the_column() {
    let (_, data, _) = dataset();
    let text = std::fs::read_to_string(data).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = header.iter().position(|h| *h == "length_mm").unwrap();
    let mut cells: Vec<String> = lines[2].split(',').map(str::to_string).collect();
    cells[col] = "4x0.5".into();
    lines[2] = cells.join(",");
    let bad = SCRATCH.path("bad.csv");
    std::fs::write(&bad, lines.join("\n")).unwrap();
    for cmd in ["calibrate", "identifiability", "validate"] {
        let mut args = vec![cmd, "--data", s(&bad)];
        let out_path = SCRATCH.path("bad-out.toml");
        if cmd == "calibrate" {
            args.extend(["--out", s(&out_path)]);
        }
        let out = run(&args);
        assert!(!out.status.success());
        let e = stderr(&out);
        assert!(
            e.contains("bad.csv:3") && e.contains("column length_mm") && e.contains("4x0.5"),
            "{cmd}: {e}"
        );
    }
}

#[test]
fn outputs_never_overwrite_inputs() {
    let (plan, data, _) = dataset();
    let before = std::fs::read(data).unwrap();
    let out = run(&["calibrate", "--data", s(data), "--out", s(data)]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("refusing to overwrite"),
        "{}",
        stderr(&out)
    );
    let out = run(&[
        "calibrate",
        "--data",
        s(data),
        "--out",
        s(&SCRATCH.path("ok.toml")),
        "--report",
        s(data),
    ]);
    assert!(!out.status.success());
    assert_eq!(std::fs::read(data).unwrap(), before);

    let plan_bytes = std::fs::read(plan).unwrap();
    let out = run(&["simulate", "--plan", s(plan), "--out", s(plan)]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("refusing to overwrite"),
        "{}",
        stderr(&out)
    );
    assert_eq!(std::fs::read(plan).unwrap(), plan_bytes);
}

#[test]
fn unknown_parameter_names_are_refused() {
    let (_, data, _) = dataset();
    for option in ["--fix", "--free"] {
        let out = run(&[
            "calibrate",
            "--data",
            s(data),
            "--out",
            s(&SCRATCH.path("never.toml")),
            option,
            "L2.x,L9.x",
        ]);
        assert!(!out.status.success());
        let e = stderr(&out);
        assert!(e.contains(option) && e.contains("\"L9.x\""), "{e}");
        assert!(!SCRATCH.path("never.toml").exists());
    }
    // A known name is taken: --fix L2.x holds it at the design value.
    let c = json(&ok(&[
        "calibrate",
        "--data",
        s(data),
        "--sigma",
        SIGMA,
        "--out",
        s(&SCRATCH.path("fixed-l2x.toml")),
        "--fix",
        "L2.x",
        "--json",
    ]));
    let row = c["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "L2.x")
        .unwrap()
        .clone();
    assert_eq!(row["fixed"], true);
    assert_eq!(row["before"], row["after"]);
}

#[test]
fn bad_option_values_are_errors_not_panics() {
    let cases: &[&[&str]] = &[
        &[
            "simulate",
            "--random",
            "5",
            "--noise",
            "lvdt_mm=-1",
            "--out",
            "x.csv",
        ],
        &[
            "simulate", "--random", "5", "--noise", "colour=3", "--out", "x.csv",
        ],
        &[
            "simulate",
            "--random",
            "5",
            "--tolerance",
            "length_mm=abc",
            "--out",
            "x.csv",
        ],
        &[
            "simulate", "--random", "5", "--bar", "bar999", "--out", "x.csv",
        ],
        &[
            "calibrate",
            "--data",
            "x.csv",
            "--out",
            "y.toml",
            "--loss",
            "huber:-1",
        ],
        &[
            "calibrate",
            "--data",
            "x.csv",
            "--out",
            "y.toml",
            "--loss",
            "tukey:3",
        ],
        &[
            "calibrate",
            "--data",
            "x.csv",
            "--out",
            "y.toml",
            "--sigma",
            "ballbar_mm=0",
        ],
        &[
            "calibrate",
            "--data",
            "x.csv",
            "--out",
            "y.toml",
            "--fixture",
            "nope",
        ],
        &["validate", "--data", "x.csv", "--model", "nope"],
    ];
    for args in cases {
        let out = kincal()
            .current_dir(SCRATCH.dir())
            .args(*args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1), "{args:?}: {}", stderr(&out));
        let e = stderr(&out);
        assert!(
            e.starts_with("error: ") && !e.contains("panicked"),
            "{args:?}: {e}"
        );
    }
    assert!(!SCRATCH.path("x.csv").exists());
}

/// Output to a reader that has gone (`kincal ... | head`) ends quietly, not with a panic.
#[test]
fn a_closed_stdout_is_a_quiet_exit() {
    let (_, data, _) = dataset();
    let cases: &[&[&str]] = &[
        &["model", "show", "puma560"],
        &["identifiability", "--data", s(data), "--pairings"],
        &["validate", "--data", s(data)],
    ];
    for args in cases {
        let mut child = std::process::Command::new(assert_cmd::cargo::cargo_bin("kincal"))
            .args(*args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Close the read end before the child writes: every write then fails with EPIPE.
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let e = stderr(&out);
        assert!(!e.contains("panicked"), "{args:?}: {e}");
        assert_eq!(out.status.code(), Some(0), "{args:?}: {e}");
    }
}

#[test]
fn the_built_in_fixture_converts_to_a_file_that_loads_the_same() {
    let file = SCRATCH.path("cell.toml");
    let _ = std::fs::remove_file(&file);
    ok(&["fixture", "convert", "-o", s(&file)]);
    let shown_builtin = ok(&["fixture", "show"]).stdout;
    let shown_file = ok(&["fixture", "show", "--fixture", s(&file)]).stdout;
    assert_eq!(shown_builtin, shown_file);
    assert_eq!(std::fs::read(&file).unwrap(), shown_builtin);
    // The file is an input now: converting it onto itself is refused and leaves it alone.
    let out = run(&["fixture", "convert", "--fixture", s(&file), "-o", s(&file)]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("refusing to overwrite"),
        "{}",
        stderr(&out)
    );
    assert_eq!(std::fs::read(&file).unwrap(), shown_builtin);
}
