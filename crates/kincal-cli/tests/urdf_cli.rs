//! `kincal model import-urdf` / `export-urdf` as a black box.

mod support;

use std::path::PathBuf;

use support::{kincal, ur5};

#[test]
fn import_urdf_prints_the_chain_as_json() {
    let out = kincal()
        .args(["model", "import-urdf", "--tip", "tool0", "--json"])
        .arg(ur5())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["name"], "ur5");
    assert_eq!(json["joints"].as_array().unwrap().len(), 6);
    assert_eq!(json["params"].as_array().unwrap().len(), 6 * 7 + 2 * 6);
    assert_eq!(json["link_names"][7], "tool0");
}

#[test]
fn import_urdf_errors_name_the_file() {
    let out = kincal()
        .args(["model", "import-urdf", "--tip", "gripper"])
        .arg(ur5())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("ur5_robot.urdf") && err.contains("gripper"),
        "{err}"
    );
    let out = kincal()
        .args([
            "model",
            "import-urdf",
            "--tip",
            "tool0",
            "--root-in-world",
            "1,2,3",
        ])
        .arg(ur5())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected 6 numbers"));
}

#[test]
fn export_urdf_writes_the_urdf_and_its_scales_and_imports_back() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cli-export-urdf");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("puma.urdf");
    kincal()
        .args(["model", "export-urdf", "puma560"])
        .arg(&out)
        .assert()
        .success();
    assert!(dir.join("puma.scales.toml").exists());
    let back = kincal()
        .args(["model", "import-urdf", "--json", "--scales"])
        .arg(dir.join("puma.scales.toml"))
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        back.status.success(),
        "{}",
        String::from_utf8_lossy(&back.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&back.stdout).unwrap();
    assert_eq!(json["joints"].as_array().unwrap().len(), 6);
    // Re-exporting onto the input is refused.
    kincal()
        .args(["model", "export-urdf"])
        .arg(&out)
        .arg(&out)
        .assert()
        .failure();
}

#[test]
fn a_mimic_chain_imports_shows_and_exports_its_relations() {
    let column = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../kincal/tests/data/urdf/column_mimic.urdf");
    let show = kincal()
        .args(["model", "show", "--tip", "tool0"])
        .arg(&column)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&show.stdout);
    assert!(
        show.status.success(),
        "{}",
        String::from_utf8_lossy(&show.stderr)
    );
    assert!(
        text.contains("mimic: q = 0.8 mm/mm * theta_J2 (column_prismatic_joint) + 50 mm"),
        "{text}"
    );
    assert!(
        text.contains("readings (q1..q4): the actuated joints slew_joint, column_prismatic_joint, boom_joint, wrist_joint"),
        "{text}"
    );
    let dir = std::env::temp_dir().join(format!("kincal-mimic-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let toml = dir.join("column.toml");
    let out = kincal()
        .args(["model", "import-urdf", "--tip", "tool0", "-o"])
        .arg(&toml)
        .arg(&column)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let written = std::fs::read_to_string(&toml).unwrap();
    assert_eq!(written.matches("mimic_joint = ").count(), 3, "{written}");
    let urdf = dir.join("column.urdf");
    let out = kincal()
        .args(["model", "export-urdf"])
        .arg(&toml)
        .arg(&urdf)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let exported = std::fs::read_to_string(&urdf).unwrap();
    assert!(
        exported.contains("<mimic joint=\"column_prismatic_joint\" multiplier=\"0.8\""),
        "{exported}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
