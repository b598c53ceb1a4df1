//! Robustness as a black box, one test per class of failure: outputs that never clobber (links,
//! FIFOs, directories, several outputs of one command), no unbounded work (every range checked
//! before work starts), and diagnoses that say what is wrong (encodings, delimiters, extreme
//! values, duplicates). Everything happens in a temporary directory; no test touches `/dev`.

mod support;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use serde_json::Value;
use support::{Scratch, fails, ok, run, s};

const SCRATCH: Scratch = Scratch("kincal-cli-robust");

/// A small plan and its simulated data (seed 1), made once.
fn dataset() -> &'static (PathBuf, PathBuf) {
    static DATA: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    DATA.get_or_init(|| {
        let (plan, data) = (SCRATCH.path("plan.csv"), SCRATCH.path("data.csv"));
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
        ]);
        (plan, data)
    })
}

#[cfg(unix)]
#[test]
fn outputs_write_through_symlinks_and_refuse_what_is_not_a_regular_file() {
    let sub = SCRATCH.path("links");
    std::fs::create_dir_all(&sub).unwrap();
    // A link to a shared model: the write goes to the target, and the link stays a link.
    let target = sub.join("shared_cal.toml");
    std::fs::write(&target, "old").unwrap();
    let link = sub.join("cal.toml");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&target, &link).unwrap();
    ok(&["model", "convert", "puma560", "-o", s(&link)]);
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink()
    );
    let written = std::fs::read_to_string(&target).unwrap();
    assert!(
        written.contains("L1"),
        "the target holds the model: {written}"
    );

    // A FIFO: refused before anything opens it (opening it would block).
    let fifo = sub.join("pipe.toml");
    let _ = std::fs::remove_file(&fifo);
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    if made.is_ok_and(|st| st.success()) {
        let err = fails(&["model", "convert", "puma560", "-o", s(&fifo)]);
        assert!(err.contains("FIFO"), "{err}");
        use std::os::unix::fs::FileTypeExt;
        assert!(
            std::fs::symlink_metadata(&fifo)
                .unwrap()
                .file_type()
                .is_fifo()
        );
        // The same for a data command, refused before the work.
        let (plan, _) = dataset();
        let csv_fifo = sub.join("pipe.csv");
        let _ = std::fs::remove_file(&csv_fifo);
        std::process::Command::new("mkfifo")
            .arg(&csv_fifo)
            .status()
            .unwrap();
        let err = fails(&["simulate", "--plan", s(plan), "--out", s(&csv_fifo)]);
        assert!(err.contains("FIFO"), "{err}");
    }

    // A directory, a dangling link and "-" are refused too, and left as they were.
    let d = sub.join("adir.toml");
    std::fs::create_dir_all(&d).unwrap();
    let err = fails(&["model", "convert", "puma560", "-o", s(&d)]);
    assert!(err.contains("directory"), "{err}");
    let dangling = sub.join("dangling.toml");
    let _ = std::fs::remove_file(&dangling);
    std::os::unix::fs::symlink(sub.join("nowhere.toml"), &dangling).unwrap();
    let err = fails(&["model", "convert", "puma560", "-o", s(&dangling)]);
    assert!(err.contains("does not exist"), "{err}");
    assert!(!sub.join("nowhere.toml").exists());
    let err = fails(&["plan", "--out", "-"]);
    assert!(err.contains("stdout"), "{err}");
    assert!(!Path::new("-").exists());
}

#[test]
fn a_command_with_several_outputs_writes_all_or_none() {
    let (plan, _) = dataset();
    // simulate: the truth's directory is missing, so the data file must stay as it was.
    let sim = SCRATCH.path("sim.csv");
    std::fs::write(&sim, "old data").unwrap();
    let bad_truth = SCRATCH.path("nodir/t.toml");
    let err = fails(&[
        "simulate",
        "--plan",
        s(plan),
        "--out",
        s(&sim),
        "--truth-out",
        s(&bad_truth),
    ]);
    assert!(err.contains("nodir"), "{err}");
    assert_eq!(std::fs::read_to_string(&sim).unwrap(), "old data");

    // export-urdf: the scales file's name is taken by a directory, so no URDF either.
    let urdf = SCRATCH.path("blocked.urdf");
    let _ = std::fs::remove_file(&urdf);
    std::fs::create_dir_all(SCRATCH.path("blocked.scales.toml")).unwrap();
    fails(&["model", "export-urdf", "puma560", s(&urdf)]);
    assert!(!urdf.exists(), "the URDF must not be written alone");

    // export-urdf onto an input's side file: refused, the side file untouched.
    let h = SCRATCH.path("h.urdf");
    ok(&["model", "export-urdf", "puma560", s(&h)]);
    let side = SCRATCH.path("h.scales.toml");
    let before = std::fs::read(&side).unwrap();
    let err = fails(&["model", "export-urdf", s(&h), s(&side)]);
    assert!(
        err.contains("refusing to overwrite") || err.contains("name the file .urdf"),
        "{err}"
    );
    assert_eq!(std::fs::read(&side).unwrap(), before);
    ok(&["model", "show", s(&h)]);
    // model convert of a URDF cannot overwrite its side file either.
    let err = fails(&["model", "convert", s(&h), "-o", s(&side)]);
    assert!(err.contains("refusing to overwrite"), "{err}");
}

#[test]
fn out_of_range_numbers_are_refused_before_any_work() {
    let (_, data) = dataset();
    for sigma in ["ballbar_mm=1e-160", "ballbar_mm=1e300", "ballbar_mm=1e-7"] {
        let err = fails(&["identifiability", "--data", s(data), "--sigma", sigma]);
        assert!(err.contains("accepted range"), "{sigma}: {err}");
        let err = fails(&[
            "calibrate",
            "--data",
            s(data),
            "--sigma",
            sigma,
            "--out",
            s(&SCRATCH.path("c.toml")),
        ]);
        assert!(err.contains("accepted range"), "{sigma}: {err}");
    }
    let err = fails(&[
        "plan",
        "--out",
        s(&SCRATCH.path("p.csv")),
        "--latitudes",
        "10,20,1000000000",
    ]);
    assert!(err.contains("limit"), "{err}");
    let err = fails(&[
        "plan",
        "--out",
        s(&SCRATCH.path("p.csv")),
        "--latitudes",
        "10,20,500",
        "--longitudes",
        "0,360,500",
    ]);
    assert!(err.contains("too large a grid"), "{err}");
    let err = fails(&[
        "simulate",
        "--random",
        "100000000000",
        "--out",
        s(&SCRATCH.path("r.csv")),
    ]);
    assert!(err.contains("limit"), "{err}");
    let err = fails(&[
        "calibrate",
        "--data",
        s(data),
        "--max-iterations",
        "100000000",
        "--out",
        s(&SCRATCH.path("c.toml")),
    ]);
    assert!(err.contains("max_iterations"), "{err}");
    // A fixture file's sigma is held to the same range, naming the file and key.
    let fx = SCRATCH.path("fixture.toml");
    let text = String::from_utf8(ok(&["fixture", "show"]).stdout).unwrap();
    let text = text.replace("ballbar_mm = 0.03", "ballbar_mm = 1e-300");
    assert!(
        text.contains("1e-300"),
        "the fixture TOML has a ballbar_mm key: {text}"
    );
    std::fs::write(&fx, text).unwrap();
    let err = fails(&["identifiability", "--data", s(data), "--fixture", s(&fx)]);
    assert!(
        err.contains("fixture.toml") && err.contains("ballbar_mm"),
        "{err}"
    );
    // A model value of 1e308 (or 2e6 mm) is refused at load, naming the key or parameter.
    let model = SCRATCH.path("huge.toml");
    let design = String::from_utf8(ok(&["model", "show", "puma560"]).stdout).unwrap();
    assert!(design.contains("L1.z"));
    ok(&["model", "convert", "puma560", "-o", s(&model)]);
    let toml = std::fs::read_to_string(&model).unwrap();
    for (value, says) in [("1e308", "z_mm"), ("2e6", "L1.z")] {
        std::fs::write(&model, replace_first_value(&toml, "z_mm", value)).unwrap();
        let err = fails(&["model", "show", s(&model)]);
        assert!(
            err.contains("accepted range") && err.contains(says),
            "{value}: {err}"
        );
    }
}

/// `toml` with the first `key = value` line's value replaced.
fn replace_first_value(toml: &str, key: &str, value: &str) -> String {
    let mut done = false;
    toml.lines()
        .map(|l| {
            if !done && l.trim_start().starts_with(&format!("{key} =")) {
                done = true;
                format!("{key} = {value}")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn bad_files_are_named_for_what_they_are() {
    let (_, data) = dataset();
    let text = std::fs::read_to_string(data).unwrap();
    let write = |name: &str, bytes: &[u8]| {
        let p = SCRATCH.path(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    // UTF-16LE without a byte order mark.
    let utf16: Vec<u8> = text.encode_utf16().flat_map(u16::to_le_bytes).collect();
    let err = fails(&["validate", "--data", s(&write("utf16.csv", &utf16))]);
    assert!(err.contains("UTF-16"), "{err}");
    // ';'-delimited.
    let semi = text.replace(',', ";");
    let err = fails(&["validate", "--data", s(&write("semi.csv", semi.as_bytes()))]);
    assert!(err.contains("delimited"), "{err}");
    // 1e308 and 1e200 on line 3, and an underflowing 1e-400: the line and column are named.
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let q1 = header.iter().position(|h| h.starts_with("q1")).unwrap();
    for (value, says) in [
        ("1e308", "accepted range"),
        ("1e200", "accepted range"),
        ("1e-400", "too small"),
    ] {
        let mut cells: Vec<String> = lines[2].split(',').map(str::to_string).collect();
        cells[q1] = value.into();
        let saved = std::mem::replace(&mut lines[2], cells.join(","));
        let p = write("extreme.csv", (lines.join("\n") + "\n").as_bytes());
        lines[2] = saved;
        let err = fails(&["validate", "--data", s(&p)]);
        assert!(
            err.contains("extreme.csv:3") && err.contains(says),
            "{value}: {err}"
        );
    }
    // An extra column repeated in another case.
    let dup: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                format!("{l},Note,note")
            } else {
                format!("{l},a,b")
            }
        })
        .collect();
    let err = fails(&[
        "validate",
        "--data",
        s(&write("dup.csv", (dup.join("\n") + "\n").as_bytes())),
    ]);
    assert!(err.contains("appears twice"), "{err}");
    // A Latin-1 URDF: the line of the first bad byte, and the cause said once.
    let urdf = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../kincal/tests/data/urdf/ur5_robot.urdf"),
    )
    .unwrap();
    let mut latin1 = urdf.into_bytes();
    let at = latin1.iter().position(|&b| b == b'\n').unwrap() + 1;
    latin1.splice(at..at, b"<!-- caf\xE9 -->\n".iter().copied());
    let err = fails(&["model", "show", s(&write("latin1.urdf", &latin1))]);
    assert!(
        err.contains("latin1.urdf:2") && err.contains("UTF-8"),
        "{err}"
    );
    assert!(
        !err.contains("caused by") && !err.contains("stream did not"),
        "said once: {err}"
    );
}

#[test]
fn repeated_keys_and_pairings_are_refused() {
    let (_, data) = dataset();
    let err = fails(&[
        "identifiability",
        "--data",
        s(data),
        "--sigma",
        "ballbar_mm=0.03,ballbar_mm=0.05",
    ]);
    assert!(err.contains("given twice"), "{err}");
    let err = fails(&[
        "plan",
        "--out",
        s(&SCRATCH.path("p2.csv")),
        "--pairings",
        "1-1,1-1",
    ]);
    assert!(err.contains("given twice"), "{err}");
}

#[test]
fn a_failed_demo_leaves_no_folder() {
    let out = SCRATCH.path("demo-fails");
    let err = fails(&["demo", "--quick", "--out", s(&out), "--lvdt-mm=-1"]);
    assert!(!err.is_empty());
    assert!(
        !out.exists(),
        "a failed demo must not leave {}",
        out.display()
    );
}

#[test]
fn all_free_drift_along_undetermined_directions_is_projected_back() {
    let (_, data) = dataset();
    let cal = SCRATCH.path("all_free.toml");
    let out = run(&[
        "calibrate",
        "--data",
        s(data),
        "--sigma",
        "ballbar_mm=0.03",
        "--all-free",
        "--fix",
        "L1.x",
        "--max-iterations",
        "500",
        "--out",
        s(&cal),
        "--json",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    let v: Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let summary = &v["summary"];
    // The directions the data do not determine at the start are counted and held.
    let held = summary["held_directions"].as_u64().unwrap();
    assert!(held >= 17, "54 - 36 - 1 fixed: {summary}");
    // Whatever the verdict, the parameters are within tolerance-sized changes of the design.
    let design = puma_params();
    let params = summary["params"].as_array().unwrap();
    for (k, (name, d)) in design.iter().enumerate() {
        let p = params[k].as_f64().unwrap();
        let unit_mm = name.ends_with(".x") || name.ends_with(".y") || name.ends_with(".z");
        let bound = if unit_mm { 20.0 } else { 5.0 };
        assert!((p - d).abs() < bound, "{name}: {d} -> {p}");
    }
    let reason = summary["usable_reason"].as_str().unwrap();
    assert!(reason.contains("held at their start values"), "{reason}");
    // The pair along joint 1's axis keeps its start split: only their sum is determined, and it
    // changes as in the default calibration, which holds L2.z fixed.
    let index = |n: &str| design.iter().position(|(name, _)| name == n).unwrap();
    let (z1, z2) = (index("L1.z"), index("L2.z"));
    let moved = |k: usize| params[k].as_f64().unwrap() - design[k].1;
    assert!(
        (moved(z1) - moved(z2)).abs() < 1e-6,
        "{} vs {}",
        moved(z1),
        moved(z2)
    );
    // All free (nothing fixed): the same fit as the default choice of a minimal free set.
    let summary_of = |extra: &[&str]| -> Value {
        let mut args = vec![
            "calibrate",
            "--data",
            s(data),
            "--sigma",
            "ballbar_mm=0.03",
            "--json",
            "--out",
        ];
        let out = SCRATCH.path("free_or_default.toml");
        args.push(s(&out));
        args.extend_from_slice(extra);
        let v: Value = serde_json::from_slice(&run(&args).stdout).expect("JSON");
        v["summary"].clone()
    };
    let (free, default) = (summary_of(&["--all-free"]), summary_of(&[]));
    let sum = |v: &Value| v["params"][z1].as_f64().unwrap() + v["params"][z2].as_f64().unwrap();
    assert!(
        (sum(&free) - sum(&default)).abs() < 0.01,
        "{} vs {}",
        sum(&free),
        sum(&default)
    );
    let chi = |v: &Value| v["reduced_chi_square"].as_f64().unwrap();
    assert!(
        (chi(&free) / chi(&default) - 1.0).abs() < 1e-3,
        "{} vs {}",
        chi(&free),
        chi(&default)
    );
}

/// The design PUMA 560's (name, value) pairs, from `model show --json`.
fn puma_params() -> Vec<(String, f64)> {
    let v: Value =
        serde_json::from_slice(&ok(&["model", "show", "puma560", "--json"]).stdout).unwrap();
    v["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["name"].as_str().unwrap().to_string(),
                p["value"].as_f64().unwrap(),
            )
        })
        .collect()
}
