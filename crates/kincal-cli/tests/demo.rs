//! `kincal demo` end to end: the paper's figures from summary.json (issue: the main job).

mod support;

use std::path::Path;

use serde_json::Value;
use support::kincal;

fn run_demo(dir: &Path, seed: u64) -> Value {
    let out = kincal()
        .args(["demo", "--quick", "--seed", &seed.to_string(), "--out"])
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "demo failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("summary.json has no number {key}"))
}

fn u(v: &Value, key: &str) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("summary.json has no count {key}"))
}

#[test]
fn demo_reproduces_the_papers_figures() {
    let tmp = std::env::temp_dir().join(format!("kincal-demo-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let s = run_demo(&tmp.join("a"), 7);

    // Table I and the counts do not depend on noise: exact.
    let table: Vec<Vec<u64>> = s["table1"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| {
            row.as_array()
                .unwrap()
                .iter()
                .map(|c| c.as_u64().unwrap())
                .collect()
        })
        .collect();
    assert_eq!(
        table,
        vec![vec![30, 32, 33], vec![32, 34, 35], vec![33, 35, 36]]
    );
    assert_eq!(u(&s, "identified"), 36);
    assert_eq!(u(&s, "n_parameters"), 54);
    assert_eq!(u(&s, "position_only_identified"), 33);
    // paper.md says 32; the rank is 30 (joint 6's scale is lost with its offset, and the axis
    // tilt couples with the wrist position): see report.md and the identifiability tests.
    assert_eq!(u(&s, "position_only_on_axis_identified"), 30);

    // Noise-dependent figures: close to the paper's (within 30%).
    assert!(u(&s, "iterations") <= 10, "{}", s["iterations"]);
    let fit = f(&s, "fit_rms_mm");
    let cv = f(&s, "crossval_rms_mm");
    assert!(
        (fit / 0.084 - 1.0).abs() < 0.3,
        "fit RMS {fit} mm vs the paper's 0.084"
    );
    assert!(
        (cv / 0.110 - 1.0).abs() < 0.3,
        "cross-validation RMS {cv} mm vs 0.110"
    );
    assert!(f(&s, "fit_mean_mm").abs() < 0.01);
    let factor = f(&s, "cartesian_factor");
    assert!((3.0..=5.0).contains(&factor), "Stewart factor {factor}");
    let before = f(&s, "position_error_before_mm");
    let after = f(&s, "position_error_after_mm");
    assert!(
        before >= 10.0 * after,
        "before {before} mm, after {after} mm"
    );
    assert_eq!(u(&s, "seed"), 7);

    // Table II: 54 rows, 18 held fixed, every free one with a standard deviation.
    let params = s["parameters"].as_array().unwrap();
    assert_eq!(params.len(), 54);
    let fixed = params
        .iter()
        .filter(|p| p["held_fixed"] == Value::Bool(true))
        .count();
    assert_eq!(fixed, 18);
    assert!(
        params
            .iter()
            .filter(|p| p["held_fixed"] == Value::Bool(false))
            .all(|p| p["std_dev"].as_f64().is_some_and(|v| v > 0.0))
    );

    // The report, models, data and figures are there and not empty.
    for name in [
        "report.md",
        "calibrated.toml",
        "truth.toml",
        "data_460mm.csv",
        "data_610mm.csv",
        "fig4_residual_histogram.png",
        "fig4_residual_histogram.svg",
        "fig3_residual_vs_longitude.png",
        "fig3_residual_vs_longitude.svg",
        "position_error_before_after.png",
    ] {
        let len = std::fs::metadata(tmp.join("a").join(name)).unwrap().len();
        assert!(len > 500, "{name} has {len} bytes");
    }

    // Same seed, same bytes; another seed, another robot.
    run_demo(&tmp.join("b"), 7);
    for name in [
        "summary.json",
        "data_460mm.csv",
        "calibrated.toml",
        "report.md",
    ] {
        let a = std::fs::read(tmp.join("a").join(name)).unwrap();
        let b = std::fs::read(tmp.join("b").join(name)).unwrap();
        assert!(a == b, "{name} differs between two runs with the same seed");
    }
    let c = run_demo(&tmp.join("c"), 8);
    assert_ne!(c["parameters"], s["parameters"]);
    std::fs::remove_dir_all(&tmp).unwrap();
}

#[test]
fn demo_refuses_a_non_empty_output_folder() {
    let tmp = std::env::temp_dir().join(format!("kincal-demo-busy-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    std::fs::write(tmp.join("keep.txt"), "mine").unwrap();
    let out = kincal()
        .args(["demo", "--quick", "--out"])
        .arg(&tmp)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not empty"));
    assert_eq!(
        std::fs::read_to_string(tmp.join("keep.txt")).unwrap(),
        "mine"
    );
    std::fs::remove_dir_all(&tmp).unwrap();
}
