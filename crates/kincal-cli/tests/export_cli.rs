//! Every command takes every model (same chain flags everywhere), outputs refuse a suffix that
//! is not what they write, and the export and compensation commands report as they should.

use std::path::{Path, PathBuf};

use assert_cmd::Command;

fn ur5() -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../kincal/tests/data/urdf/ur5_robot.urdf")
        .display()
        .to_string()
}

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("export-cli-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs kincal in `dir`; returns (exit code, stdout, stderr).
fn kincal(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let out = Command::cargo_bin("kincal")
        .unwrap()
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn ok(dir: &Path, args: &[&str]) -> String {
    let (code, out, err) = kincal(dir, args);
    assert_eq!(code, 0, "{args:?}:\n{out}\n{err}");
    out
}

#[test]
fn outputs_refuse_a_suffix_that_is_not_what_they_write() {
    let dir = scratch("suffix");
    ok(
        &dir,
        &[
            "plan",
            "--out",
            "plan.csv",
            "--latitudes",
            "30,60,2",
            "--longitudes",
            "150,210,3",
        ],
    );
    ok(
        &dir,
        &["simulate", "--plan", "plan.csv", "--out", "data.csv"],
    );
    let cases: [&[&str]; 5] = [
        &["calibrate", "--data", "data.csv", "--out", "cal.urdf"],
        &["model", "convert", "puma560", "-o", "p.urdf"],
        &["model", "export-urdf", "puma560", "p.toml"],
        &["model", "export-ur-kinematics", "puma560", "p.txt"],
        &[
            "compensate",
            "--nominal",
            "puma560",
            "--targets",
            "plan.csv",
            "--out",
            "c.toml",
        ],
    ];
    for args in cases {
        let (code, _, err) = kincal(&dir, args);
        assert_ne!(code, 0, "{args:?}");
        assert!(err.contains("name the file ."), "{args:?}: {err}");
        let out = args
            .iter()
            .find(|a| a.contains('.') && !a.ends_with(".csv"))
            .unwrap();
        assert!(!dir.join(out).exists(), "{args:?} wrote {out}");
    }
}

#[test]
fn every_command_takes_a_urdf_with_the_same_chain_flags() {
    let dir = scratch("chain-flags");
    let u = ur5();
    // The UR5 file has several leaves: without --tip-link the chain is ambiguous.
    let (code, _, err) = kincal(&dir, &["model", "show", &u]);
    assert_ne!(code, 0);
    assert!(err.contains("name the tip link"), "{err}");
    let shown = ok(&dir, &["model", "show", &u, "--tip-link", "tool0"]);
    assert!(shown.contains("6 joints"), "{shown}");
    ok(
        &dir,
        &[
            "model",
            "convert",
            &u,
            "--tip-link",
            "tool0",
            "-o",
            "ur5.toml",
        ],
    );
    ok(
        &dir,
        &[
            "model",
            "import-urdf",
            &u,
            "--base-link",
            "base_link",
            "--tip-link",
            "tool0",
            "-o",
            "imported.toml",
        ],
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("ur5.toml")).unwrap(),
        std::fs::read_to_string(dir.join("imported.toml")).unwrap()
    );
    // The chain flags apply to a URDF given as --reference while --model is TOML.
    ok(
        &dir,
        &[
            "simulate",
            "--model",
            "ur5.toml",
            "--random",
            "300",
            "--out",
            "data.csv",
            "--truth-out",
            "truth.toml",
        ],
    );
    let out = ok(
        &dir,
        &[
            "validate",
            "--model",
            "truth.toml",
            "--data",
            "data.csv",
            "--reference",
            &u,
            "--tip-link",
            "tool0",
        ],
    );
    assert!(out.contains("reference"), "{out}");
    // ... and are refused when no model is a URDF.
    let (code, _, err) = kincal(&dir, &["model", "show", "ur5.toml", "--tip-link", "tool0"]);
    assert_ne!(code, 0);
    assert!(err.contains("--tip-link apply to a .urdf"), "{err}");

    // Export of a TOML model, with and without the source URDF.
    let complete = ok(
        &dir,
        &["model", "export-urdf", "truth.toml", "complete.urdf"],
    );
    assert!(complete.contains("placeholders"), "{complete}");
    let patched = ok(
        &dir,
        &[
            "model",
            "export-urdf",
            "truth.toml",
            "patched.urdf",
            "--source",
            &u,
            "--tip-link",
            "tool0",
        ],
    );
    assert!(patched.contains("7 joint origins changed"), "{patched}");
    assert!(patched.contains("calibrate --fix-scales"), "{patched}");
    let source = std::fs::read_to_string(&u).unwrap();
    let written = std::fs::read_to_string(dir.join("patched.urdf")).unwrap();
    assert_eq!(source.lines().count(), written.lines().count());
    let yaml = ok(
        &dir,
        &[
            "model",
            "export-ur-kinematics",
            "truth.toml",
            "ur5.yaml",
            "--json",
        ],
    );
    let json: serde_json::Value = serde_json::from_str(&yaml).unwrap();
    assert_eq!(json["kinematics"]["segments"].as_array().unwrap().len(), 6);
    assert!(json["check"]["read_back"]["rms_mm"].as_f64().unwrap() > 0.0);
    assert!(
        std::fs::read_to_string(dir.join("ur5.yaml"))
            .unwrap()
            .contains("  wrist_3:\n")
    );
}

#[test]
fn compensate_reports_every_failed_row_by_number() {
    let dir = scratch("compensate");
    ok(
        &dir,
        &[
            "simulate",
            "--random",
            "200",
            "--out",
            "data.csv",
            "--truth-out",
            "truth.toml",
        ],
    );
    std::fs::write(
        dir.join("program.csv"),
        "name,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n\
         a,-40,-20,150,-30,60,10\n\
         b,-40,-20,150,-30,60,10000\n\
         c,-60,-35,160,20,-45,-20\n",
    )
    .unwrap();
    let (code, out, err) = kincal(
        &dir,
        &[
            "compensate",
            "--model",
            "truth.toml",
            "--nominal",
            "puma560",
            "--targets",
            "program.csv",
            "--out",
            "out.csv",
        ],
    );
    assert_eq!(code, 2, "{out}\n{err}");
    assert!(out.contains("program.csv:3: row 2: limit"), "{out}");
    assert!(err.contains("1 of 3 targets"), "{err}");
    let text = std::fs::read_to_string(dir.join("out.csv")).unwrap();
    let rows: Vec<&str> = text.lines().collect();
    assert_eq!(rows.len(), 4);
    assert!(rows[0].starts_with("name,q1_deg,") && rows[0].contains(",status,"));
    assert!(rows[1].starts_with("a,") && rows[1].contains(",ok,"));
    assert!(rows[2].starts_with("b,,,,,,,limit,"), "{}", rows[2]);
    assert!(rows[3].starts_with("c,") && rows[3].contains(",ok,"));

    // Pose targets: the pose columns are compensated, the joint hints become the joints.
    std::fs::write(
        dir.join("poses.csv"),
        "x_mm,y_mm,z_mm,alpha_deg,beta_deg,gamma_deg\n100,200,300,0,0,0\n",
    )
    .unwrap();
    let (code, _, err) = kincal(
        &dir,
        &[
            "compensate",
            "--model",
            "truth.toml",
            "--nominal",
            "puma560",
            "--targets",
            "poses.csv",
            "--out",
            "poses-out.csv",
            "--json",
        ],
    );
    assert!(code == 0 || code == 2, "{err}");
    assert!(
        std::fs::read_to_string(dir.join("poses-out.csv"))
            .unwrap()
            .lines()
            .count()
            == 2
    );
}
