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
