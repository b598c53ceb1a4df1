//! What the CLI's black-box tests share: running the `kincal` binary (and asserting how it
//! ended), reading its output, scratch folders and the public URDFs. Each test file uses a part.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::Duration;

use assert_cmd::Command;
use serde_json::Value;

/// The `kincal` binary of this build.
pub fn kincal() -> Command {
    Command::cargo_bin("kincal").unwrap()
}

/// How long one command of [`run`] may take: a hang is a failure, not a stuck test run.
pub const TIMEOUT: Duration = Duration::from_secs(60);

/// Runs kincal with `args` (at most [`TIMEOUT`]).
pub fn run(args: &[&str]) -> Output {
    kincal().args(args).timeout(TIMEOUT).output().unwrap()
}

/// Runs kincal in `dir`; returns (exit code, stdout, stderr).
pub fn run_in(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let out = kincal().current_dir(dir).args(args).output().unwrap();
    (out.status.code().unwrap_or(-1), stdout(&out), stderr(&out))
}

/// Asserts `out` (of `kincal args`) succeeded, naming the command and its stderr otherwise.
pub fn assert_success(args: &[&str], out: &Output) {
    assert!(
        out.status.success(),
        "{args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs a prepared kincal command, which must succeed; returns its stdout.
pub fn succeeds(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    stdout(&out)
}

/// Runs kincal, which must succeed.
pub fn ok(args: &[&str]) -> Output {
    let out = run(args);
    assert_success(args, &out);
    out
}

/// Runs kincal, which must succeed; returns its stdout.
pub fn ok_stdout(args: &[&str]) -> String {
    String::from_utf8(ok(args).stdout).unwrap()
}

/// Runs kincal in `dir`, which must succeed; returns its stdout.
pub fn ok_in(dir: &Path, args: &[&str]) -> String {
    let (code, out, err) = run_in(dir, args);
    assert_eq!(code, 0, "{args:?}:\n{out}\n{err}");
    out
}

/// Runs a command that must fail with exit code 1 (and no panic); returns its stderr.
pub fn fails(args: &[&str]) -> String {
    let out = run(args);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    err
}

pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The command's stdout as JSON.
pub fn json(out: &Output) -> Value {
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

/// A path as the `&str` an argument list takes.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A test file's scratch folder, `<temp>/<tag>-<pid>`: one per test run, shared by its tests.
#[derive(Clone, Copy, Debug)]
pub struct Scratch(pub &'static str);

impl Scratch {
    /// The folder (created).
    pub fn dir(&self) -> PathBuf {
        let d = std::env::temp_dir().join(format!("{}-{}", self.0, std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// `name` in the folder.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir().join(name)
    }
}

/// A fresh (emptied) folder `<cargo target tmp>/<name>`.
pub fn fresh_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The public UR5 URDF of the library's test data.
pub fn ur5() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../kincal/tests/data/urdf/ur5_robot.urdf")
}
