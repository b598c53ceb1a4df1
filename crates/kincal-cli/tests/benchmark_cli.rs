//! `kincal benchmark` as a black box: the JSON report's figures are those of a working solve
//! (no timing is checked).

mod support;

use support::kincal;

#[test]
fn benchmark_json_reports_an_accurate_calibration() {
    let out = kincal()
        .args([
            "benchmark",
            "--readings",
            "2000",
            "--repeat",
            "2",
            "--threads",
            "1",
        ])
        .args(["--held-out", "200", "--seed", "3", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["readings"], 2000);
    assert_eq!(v["free_params"], 54);
    assert_eq!(v["threads_used"], 1);
    assert_eq!(
        v["rank"], 36,
        "ball-bar data identify 36 of the 54 parameters"
    );
    assert_eq!(v["times_s"].as_array().unwrap().len(), 2);
    assert!(v["usable"].as_bool().unwrap());
    let (min, med, max) = (
        v["min_s"].as_f64().unwrap(),
        v["median_s"].as_f64().unwrap(),
        v["max_s"].as_f64().unwrap(),
    );
    assert!(0.0 < min && min <= med && med <= max);
    // The fit reaches the simulated 0.02 mm noise, and the held-out error falls from the
    // design model's millimetres to hundredths.
    let fit = v["fit_rms_mm"].as_f64().unwrap();
    assert!((0.017..0.023).contains(&fit), "fit RMS {fit}");
    let before = v["held_out_position_rms_before_mm"].as_f64().unwrap();
    let after = v["held_out_position_rms_mm"].as_f64().unwrap();
    assert!(
        before > 1.0 && after < 0.05,
        "held-out {before} -> {after} mm"
    );
    let dist = v["held_out_distance_rms_mm"].as_f64().unwrap();
    assert!(dist < 0.02, "held-out distance RMS {dist}");
}

#[test]
fn benchmark_refuses_bad_arguments() {
    for args in [
        &["benchmark", "--readings", "10"][..],
        &["benchmark", "--repeat", "0"],
        &["benchmark", "--threads", "0"],
    ] {
        let out = kincal().args(args).output().unwrap();
        assert!(!out.status.success(), "{args:?} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("must be at least"), "{args:?}: {err}");
    }
}
