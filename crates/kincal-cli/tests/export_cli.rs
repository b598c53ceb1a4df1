//! Every command takes every model (same chain flags everywhere), outputs refuse a suffix that
//! is not what they write, and the export and compensation commands report as they should.

mod support;

use support::{fresh_dir, ok_in, run_in, ur5};

#[test]
fn outputs_refuse_a_suffix_that_is_not_what_they_write() {
    let dir = fresh_dir("export-cli-suffix");
    ok_in(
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
    ok_in(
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
        let (code, _, err) = run_in(&dir, args);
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
    let dir = fresh_dir("export-cli-chain-flags");
    let u = ur5().display().to_string();
    // The UR5 file has several leaves: without --tip-link the chain is ambiguous.
    let (code, _, err) = run_in(&dir, &["model", "show", &u]);
    assert_ne!(code, 0);
    assert!(err.contains("name the tip link"), "{err}");
    let shown = ok_in(&dir, &["model", "show", &u, "--tip-link", "tool0"]);
    assert!(shown.contains("6 joints"), "{shown}");
    ok_in(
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
    ok_in(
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
    ok_in(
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
    let out = ok_in(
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
    let (code, _, err) = run_in(&dir, &["model", "show", "ur5.toml", "--tip-link", "tool0"]);
    assert_ne!(code, 0);
    assert!(err.contains("--tip-link apply to a .urdf"), "{err}");

    // Export of a TOML model, with and without the source URDF.
    let complete = ok_in(
        &dir,
        &["model", "export-urdf", "truth.toml", "complete.urdf"],
    );
    assert!(complete.contains("placeholders"), "{complete}");
    let patched = ok_in(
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
    let yaml = ok_in(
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
    let dir = fresh_dir("export-cli-compensate");
    ok_in(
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
    let (code, out, err) = run_in(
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
    let (code, _, err) = run_in(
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
