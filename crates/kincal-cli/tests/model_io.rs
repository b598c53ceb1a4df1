//! `kincal model show/convert` with model TOML files, as a black box.

mod support;

use std::path::Path;

use support::{Scratch, kincal, ok_stdout};

const SCRATCH: Scratch = Scratch("kincal-cli-model-io");

#[test]
fn convert_then_show_gives_the_built_in_model_back() {
    let first = SCRATCH.path("puma.toml");
    let second = SCRATCH.path("puma-again.toml");
    kincal()
        .args(["model", "convert", "puma560", "-o"])
        .arg(&first)
        .assert()
        .success();
    // The file shows exactly as the built-in model does.
    let builtin = ok_stdout(&["model", "show", "puma560", "--json"]);
    let from_file = ok_stdout(&["model", "show", first.to_str().unwrap(), "--json"]);
    assert_eq!(builtin, from_file);
    assert!(builtin.contains("\"L1.x\""));
    // Converting the file again writes the same bytes.
    kincal()
        .args(["model", "convert", first.to_str().unwrap(), "-o"])
        .arg(&second)
        .assert()
        .success();
    assert_eq!(
        std::fs::read(&first).unwrap(),
        std::fs::read(&second).unwrap()
    );
    // Never over the input, even spelled differently.
    let dir = first.parent().unwrap();
    let other_spelling = dir.join(".").join("puma.toml");
    let out = kincal()
        .args(["model", "convert", first.to_str().unwrap(), "-o"])
        .arg(&other_spelling)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("refusing to overwrite input file"));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn show_reports_where_a_bad_model_file_is_wrong() {
    let bad = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../kincal/tests/data/bad/model_not_a_number.toml");
    let out = kincal().args(["model", "show"]).arg(&bad).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("model_not_a_number.toml:13: link 3: field alpha_deg: expected a number"),
        "{err}"
    );
    let out = kincal().args(["model", "show", "nosuch"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("built-in model (puma560)"));
}
