//! Diagnoses `kincal calibrate` owes its user, as a black box: residuals that correlate with one
//! bar (its reference length off), a joint that only jitters, and no `-0` in what kincal writes.

mod support;

use std::path::{Path, PathBuf};

use serde_json::Value;
use support::{Scratch, json, ok, run, s};

const SCRATCH: Scratch = Scratch("kincal-cli-diagnosis");

/// A small plan on `bar` (the default grid of the tests), as a CSV path.
fn plan(bar: &str) -> PathBuf {
    let path = SCRATCH.path(&format!("plan-{bar}.csv"));
    ok(&[
        "plan",
        "--bar",
        bar,
        "--out",
        s(&path),
        "--latitudes",
        "20,70,3",
        "--longitudes",
        "130,230,5",
    ]);
    path
}

/// Simulated readings (seed 1: the same robot for every plan) of `plan`, as CSV text.
fn simulate(plan: &Path, tag: &str, extra: &[&str]) -> String {
    let out = SCRATCH.path(&format!("sim-{tag}.csv"));
    let mut args = vec![
        "simulate",
        "--plan",
        s(plan),
        "--seed",
        "1",
        "--out",
        s(&out),
    ];
    args.extend_from_slice(extra);
    ok(&args);
    std::fs::read_to_string(out).unwrap()
}

/// One plan on both bars (bar610's points numbered after bar460's), simulated once: the same
/// robot, independent noise; bar460's lengths then read `shift_mm` off.
fn two_bar_data(shift_mm: f64, noise: &[&str], name: &str) -> PathBuf {
    let (a, b) = (plan("bar460"), plan("bar610"));
    let (a, b) = (
        std::fs::read_to_string(a).unwrap(),
        std::fs::read_to_string(b).unwrap(),
    );
    let points = a.lines().skip(1).filter(|l| !l.is_empty()).count();
    let mut both: Vec<String> = a.lines().map(str::to_string).collect();
    for line in b.lines().skip(1).filter(|l| !l.is_empty()) {
        let (index, rest) = line.split_once(',').unwrap();
        both.push(format!(
            "{},{rest}",
            index.parse::<usize>().unwrap() + points
        ));
    }
    let plan = SCRATCH.path(&format!("plan-both-{name}"));
    std::fs::write(&plan, both.join("\n") + "\n").unwrap();
    let text = simulate(&plan, name, noise);
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (bar, length) = (col("bar"), col("length_mm"));
    let mut out = vec![text.lines().next().unwrap().to_string()];
    for line in text.lines().skip(1).filter(|l| !l.starts_with('#')) {
        let mut cells: Vec<String> = line.split(',').map(str::to_string).collect();
        if cells[bar] == "bar460" {
            let l: f64 = cells[length].parse().unwrap();
            cells[length] = format!("{}", l + shift_mm);
        }
        out.push(cells.join(","));
    }
    let path = SCRATCH.path(name);
    std::fs::write(&path, out.join("\n") + "\n").unwrap();
    path
}

/// `kincal calibrate --json` of `data` with `extra` options (the result may be unusable).
fn calibrate_json(data: &Path, extra: &[&str]) -> Value {
    let out_model = SCRATCH.path("cal.toml");
    let mut args = vec![
        "calibrate",
        "--data",
        s(data),
        "--out",
        s(&out_model),
        "--allow-unusable",
        "--json",
    ];
    args.extend_from_slice(extra);
    let out = run(&args);
    assert!(
        matches!(out.status.code(), Some(0 | 2)),
        "{args:?}: {}",
        support::stderr(&out)
    );
    json(&out)
}

fn hints(report: &Value) -> Vec<String> {
    report["systematic"]["hints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h.as_str().unwrap().to_string())
        .collect()
}

fn parameter<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no parameter {name}"))
}

#[test]
fn a_bar_whose_length_is_off_is_named_and_its_offset_recovered() {
    // The bar is 0.5 mm longer than stated: its readings are 0.5 mm short of the true distance.
    let off = two_bar_data(-0.5, &[], "bar-off.csv");
    let report = calibrate_json(&off, &[]);
    let h = hints(&report);
    assert!(
        h.iter()
            .any(|h| h.contains("bar460") && h.contains("--identify-bar-offsets")),
        "{h:?}"
    );
    let bar460 = report["systematic"]["bars"]
        .as_array()
        .unwrap()
        .iter()
        .find(|b| b["bar"] == "bar460")
        .unwrap();
    assert_eq!(bar460["significant"], true, "{bar460}");

    // The text says it too.
    let out_model = SCRATCH.path("cal-text.toml");
    let text = support::stdout(&run(&[
        "calibrate",
        "--data",
        s(&off),
        "--out",
        s(&out_model),
        "--allow-unusable",
    ]));
    assert!(
        text.contains("hint:") && text.contains("--identify-bar-offsets"),
        "{text}"
    );

    // Freed, the offsets come out at the truth (+0.5 mm and 0) within their sigma; no hint.
    let freed = calibrate_json(&off, &["--identify-bar-offsets"]);
    for (name, truth) in [("bar460.offset", 0.5), ("bar610.offset", 0.0)] {
        let p = parameter(&freed, name);
        let (after, sd) = (p["after"].as_f64().unwrap(), p["std_dev"].as_f64().unwrap());
        assert!((after - truth).abs() <= sd, "{name}: {after} +- {sd}");
    }
    assert!(hints(&freed).is_empty(), "{:?}", hints(&freed));

    // Clean data: no hint, every bar within the threshold.
    // Clean data, and noise-free data (where offset and scatter are rounding): no hint.
    for (noise, name) in [
        (&[][..], "bars-clean.csv"),
        (&["--noise", "none"][..], "bars-exact.csv"),
    ] {
        let clean = calibrate_json(&two_bar_data(0.0, noise, name), &[]);
        assert!(hints(&clean).is_empty(), "{name}: {:?}", hints(&clean));
        for b in clean["systematic"]["bars"].as_array().unwrap() {
            assert_eq!(b["significant"], false, "{name}: {b}");
        }
    }
}

#[test]
fn a_joint_that_only_jitters_is_named_and_its_scale_held() {
    // Joint 6 commanded constant; the joints settle with 0.14 deg of noise about the command.
    let text = std::fs::read_to_string(plan("bar460")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let q6 = header.iter().position(|h| *h == "q6_deg").unwrap();
    let mut lines = vec![text.lines().next().unwrap().to_string()];
    for line in text.lines().skip(1) {
        let mut cells: Vec<&str> = line.split(',').collect();
        if cells.len() == header.len() {
            cells[q6] = "30";
        }
        lines.push(cells.join(","));
    }
    let still = SCRATCH.path("plan-still6.csv");
    std::fs::write(&still, lines.join("\n") + "\n").unwrap();
    simulate(&still, "still6", &["--noise", "repeatability_deg=0.14"]);
    let data = SCRATCH.path("sim-still6.csv");

    let report = calibrate_json(&data, &["--sigma", "ballbar_mm=0.1"]);
    let scale = parameter(&report, "J6.scale");
    assert_eq!(scale["fixed"], true, "{scale}");
    assert_eq!(scale["after"].as_f64(), Some(1.0), "{scale}");
    let reason = report["summary"]["usable_reason"].as_str().unwrap();
    assert!(reason.contains("joint 6 barely moved"), "{reason}");
    assert_eq!(report["unexcited_joints"][0]["joint"], 6);

    // `--free J6.scale` keeps it free, and the report says it is fitted to noise.
    let freed = calibrate_json(&data, &["--sigma", "ballbar_mm=0.1", "--free", "J6.scale"]);
    assert_eq!(parameter(&freed, "J6.scale")["fixed"], false);
    let reason = freed["summary"]["usable_reason"].as_str().unwrap();
    assert!(reason.contains("fitted to noise"), "{reason}");
}

/// The numbers of `text` written as a negative zero (`-0`, `-0.0`, `-0e0`).
fn negative_zeros(text: &str) -> Vec<String> {
    text.split(|c: char| !(c.is_ascii_alphanumeric() || c == '-' || c == '.' || c == '+'))
        .filter(|t| t.starts_with('-') && t.parse::<f64>().is_ok_and(|v| v == 0.0))
        .map(str::to_string)
        .collect()
}

#[test]
fn no_file_kincal_writes_holds_a_negative_zero() {
    assert_eq!(
        negative_zeros("a -0 b -0.000 1e-0 -0e0 -0.1"),
        ["-0", "-0.000", "-0e0"]
    );
    let urdf = SCRATCH.path("puma.urdf");
    let yaml = SCRATCH.path("puma.yaml");
    let toml = SCRATCH.path("puma.toml");
    let exported = support::stdout(&ok(&["model", "export-urdf", "puma560", s(&urdf)]));
    ok(&["model", "export-ur-kinematics", "puma560", s(&yaml)]);
    ok(&["model", "convert", "puma560", "--output", s(&toml)]);
    let scales = urdf.with_extension("scales.toml");
    for path in [&urdf, &scales, &yaml, &toml] {
        let text = std::fs::read_to_string(path).unwrap();
        assert!(
            negative_zeros(&text).is_empty(),
            "{}:\n{text}",
            path.display()
        );
    }
    assert!(negative_zeros(&exported).is_empty(), "{exported}");
}

#[test]
fn readings_are_named_by_their_csv_line_everywhere() {
    // Comments and blank lines count as lines: the 20th reading sits on line 24.
    let text = simulate(&plan("bar460"), "lines", &[]);
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines.insert(1, "# a comment".into());
    lines.insert(2, String::new());
    lines.insert(3, "# another".into());
    let header: Vec<&str> = lines[0].split(',').collect();
    let length = header.iter().position(|h| *h == "length_mm").unwrap();
    let (bumped_line, bumped_number) = (24, 20);
    let mut cells: Vec<String> = lines[bumped_line - 1]
        .split(',')
        .map(str::to_string)
        .collect();
    cells[length] = format!("{}", cells[length].parse::<f64>().unwrap() + 1.0);
    lines[bumped_line - 1] = cells.join(",");
    let data = SCRATCH.path("bumped.csv");
    std::fs::write(&data, lines.join("\n") + "\n").unwrap();

    let report = calibrate_json(&data, &[]);
    let worst = &report["outliers"][0]["reading"];
    assert_eq!(worst["line"], bumped_line, "{worst}");
    assert_eq!(worst["number"], bumped_number, "{worst}");
    let out_model = SCRATCH.path("cal-lines.toml");
    let text = support::stdout(&run(&[
        "calibrate",
        "--data",
        s(&data),
        "--out",
        s(&out_model),
        "--allow-unusable",
    ]));
    let table = &text[text.find("largest first").expect("an outlier table")..];
    let first_row = table.lines().nth(2).unwrap();
    assert!(
        first_row.contains(&format!("line {bumped_line}")),
        "{table}"
    );
}
