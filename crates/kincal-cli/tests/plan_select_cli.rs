//! `kincal plan --select`, `kincal predict` and `kincal import urscript-log` as a black box: a
//! selected plan as CSV and URScript, its prediction, a controller log turned back into data.

mod support;

use kincal::Observation;
use kincal::io::{CsvOptions, load_dataset};
use kincal::samples::{paper_fixture, puma560};
use support::{Scratch, ok_stdout, run};

const SCRATCH: Scratch = Scratch("kincal-cli-select");

const GRID: [&str; 6] = [
    "--latitudes",
    "20,60,3",
    "--longitudes",
    "140,220,4",
    "--postures",
    "3",
];

#[test]
fn select_predict_script_and_log() {
    let d = SCRATCH.dir();
    let p = |n: &str| d.join(n).to_str().unwrap().to_string();
    let (csv, script, log, data) = (p("sel.csv"), p("sel.script"), p("log.txt"), p("data.csv"));
    let mut args = vec!["plan", "--select", "40", "--out", &csv];
    args.extend(GRID);
    let text = ok_stdout(&args);
    assert!(text.contains("selected 40 of "), "{text}");
    // By default the readings are weighed by the documented joint repeatability.
    assert!(text.contains("with joint noise 0.02 deg"), "{text}");
    // ... and the starts compared with the documented backlash, whose error the summary says.
    assert!(text.contains("backlash 0.004 deg alone leaves"), "{text}");
    assert!(text.contains("predicted 1-sigma end-point error"), "{text}");
    let first = std::fs::read(&csv).unwrap();
    ok_stdout(&args);
    assert_eq!(first, std::fs::read(&csv).unwrap(), "same seed, same bytes");

    let mut sargs = vec![
        "plan", "--select", "40", "--out", &script, "--wait", "din:1",
    ];
    sargs.extend(GRID);
    ok_stdout(&sargs);
    let program = std::fs::read_to_string(&script).unwrap();
    assert_eq!(program.matches("get_standard_digital_in(1)").count(), 80);

    let fig = p("pred");
    let pred = ok_stdout(&[
        "predict",
        "--plan",
        &csv,
        "--region",
        "random:50",
        "--figure",
        &fig,
    ]);
    assert!(pred.contains("over 50 configurations"), "{pred}");
    assert!(d.join("pred.png").is_file() && d.join("pred.svg").is_file());
    let json = ok_stdout(&["predict", "--plan", &csv, "--json"]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["readings"], 40);
    assert!(v["rms_mm"].as_f64().unwrap() > 0.0);

    // The script's plan, simulated, as a controller would log it (lengths typed in).
    let sim = p("sim.csv");
    ok_stdout(&["simulate", "--plan", &csv, "--seed", "3", "--out", &sim]);
    let (model, fixture) = (puma560(), paper_fixture());
    let simulated = load_dataset(
        std::path::Path::new(&sim),
        &model,
        &fixture,
        &CsvOptions::default(),
    )
    .unwrap()
    .value;
    let mut text = String::new();
    for i in 0..simulated.len() {
        let r = simulated.reading(i);
        let Observation::BallBar { length_mm, .. } = r.observation else {
            unreachable!()
        };
        let q: Vec<String> = simulated
            .q(i)
            .iter()
            .map(|d| ((d.to_radians() * 1e6).round() as i64).to_string())
            .collect();
        text.push_str(&format!(
            "2026-12-15 10:00:00 kincal_reading [{}, {}, {}]\n",
            r.pose_id,
            (length_mm * 1000.0).round() as i64,
            q.join(", ")
        ));
    }
    std::fs::write(&log, &text).unwrap();
    let out = ok_stdout(&[
        "import",
        "urscript-log",
        "--log",
        &log,
        "--plan",
        &csv,
        "--out",
        &data,
    ]);
    assert!(
        out.contains(&format!("{} readings", simulated.len())),
        "{out}"
    );
    let imported = load_dataset(
        std::path::Path::new(&data),
        &model,
        &fixture,
        &CsvOptions::default(),
    )
    .unwrap()
    .value;
    assert_eq!(imported.len(), simulated.len());
    for i in 0..imported.len() {
        assert_eq!(imported.reading(i).pose_id, simulated.reading(i).pose_id);
        for (a, b) in imported.q(i).iter().zip(simulated.q(i)) {
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
        }
    }
    // The log is an input: never overwritten.
    let out = run(&[
        "import",
        "urscript-log",
        "--log",
        &log,
        "--plan",
        &csv,
        "--out",
        &log,
    ]);
    assert!(!out.status.success());
    // A damaged line is named by file and line.
    std::fs::write(&log, format!("{text}kincal_reading [1, 2]\n")).unwrap();
    let out = run(&[
        "import",
        "urscript-log",
        "--log",
        &log,
        "--plan",
        &csv,
        "--out",
        &data,
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("log.txt:{}", simulated.len() + 1)),
        "{err}"
    );
}

#[test]
fn bad_selection_options_are_errors() {
    let out = p_out("bad.csv");
    for (args, want) in [
        (vec!["--select", "10", "--criterion", "x"], "--criterion"),
        (vec!["--select", "0"], "no readings"),
        (vec!["--target-mm=-1"], "positive"),
        (vec!["--select", "10", "--format", "xml"], "--format"),
        (vec!["--select", "10", "--wait", "din:9"], "--wait"),
        (vec!["--select", "10", "--region", "random:x"], "random:N"),
        (
            vec!["--select", "10", "--approach-deg=-1"],
            "--approach-deg",
        ),
        (vec!["--approach-deg", "NaN"], "--approach-deg"),
    ] {
        let mut a = vec!["plan", "--out", &out];
        a.extend(GRID);
        a.extend(args);
        let r = run(&a);
        assert!(!r.status.success(), "{a:?}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains(want), "{a:?}: {err}");
    }
}

/// `--approach-deg`: every reading of a selected plan comes after a via point below it on every
/// joint, and the summary says so; `model convert --centre-backlash-deg` moves each offset.
#[test]
fn approached_selection_and_centred_model() {
    let csv = p_out("approached.csv");
    let mut args = vec![
        "plan",
        "--select",
        "40",
        "--approach-deg",
        "1",
        "--out",
        &csv,
    ];
    args.extend(GRID);
    let text = ok_stdout(&args);
    assert!(
        text.contains("approach: 40 data points approached"),
        "{text}"
    );
    assert!(
        text.contains("its offsets centred on the backlash"),
        "{text}"
    );
    let rows: Vec<Vec<String>> = std::fs::read_to_string(&csv)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    let joints =
        |r: &[String]| -> Vec<f64> { r[8..14].iter().map(|v| v.parse().unwrap()).collect() };
    let mut readings = 0;
    for (k, r) in rows.iter().enumerate() {
        if r[1] == "data" {
            readings += 1;
            let before = &rows[k - 1];
            assert_eq!(before[1], "via", "row {k}");
            let (a, b) = (joints(before), joints(r));
            assert!(
                a.iter().zip(&b).all(|(a, b)| a < b),
                "row {k}: {a:?} -> {b:?}"
            );
        }
    }
    assert_eq!(readings, 40);

    let (plain, centred) = (p_out("plain.toml"), p_out("centred.toml"));
    ok_stdout(&["model", "convert", "puma560", "-o", &plain]);
    ok_stdout(&[
        "model",
        "convert",
        "puma560",
        "-o",
        &centred,
        "--centre-backlash-deg",
        "0.01",
    ]);
    let (a, b) = (
        kincal::io::load_model(std::path::Path::new(&plain)).unwrap(),
        kincal::io::load_model(std::path::Path::new(&centred)).unwrap(),
    );
    for (k, (x, y)) in a.params().iter().zip(b.params()).enumerate() {
        // Offsets are parameter 6 of each joint's 8; scales are 1 in puma560.
        let want = if k % 8 == 6 && k < 48 { x + 0.01 } else { *x };
        assert!(
            (y - want).abs() < 1e-12,
            "parameter {k}: {y} against {want}"
        );
    }
}

fn p_out(name: &str) -> String {
    SCRATCH.dir().join(name).to_str().unwrap().to_string()
}
