//! The README's real-data workflow, run command by command as written, on a simulated cell: the
//! test plays the robot (it logs `data.csv` by simulation and writes the program to compensate)
//! and then checks that applying the result works: the URDF parses (and passes `check_urdf` when
//! installed) and the compensated program reaches the nominal poses on the true robot.

mod support;

use std::path::{Path, PathBuf};

use kincal::io;
use kincal::model::kinematics::{Chain, Workspace, forward_kinematics};
use kincal::samples::puma560;
use support::kincal;

/// The commands of the README block that follows "A calibration from real readings:", comments
/// dropped.
fn readme_commands() -> Vec<Vec<String>> {
    let readme =
        std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../README.md"))
            .unwrap();
    let start = readme
        .find("A calibration from real readings:")
        .expect("the README has the real-data workflow");
    let block = &readme[start..];
    let open = block.find("```").unwrap();
    let body = &block[open + 3..];
    let body = &body[body.find('\n').unwrap() + 1..];
    let body = &body[..body.find("```").unwrap()];
    body.lines()
        .map(|l| l.split('#').next().unwrap().trim())
        .filter(|l| !l.is_empty())
        .map(|l| l.split_whitespace().map(str::to_string).collect())
        .collect()
}

fn run(dir: &Path, args: &[String]) -> String {
    let out = kincal().current_dir(dir).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "`{}` failed:\n{}\n{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The program the README compensates: joint targets taught on the nominal robot.
const PROGRAM: &str = "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg
-40,-20,150,-30,60,10
-60,-35,160,20,-45,-20
-20,-10,140,45,70,30
-50,-25,155,-60,50,0
";

#[test]
fn every_command_of_the_readme_workflow_runs_as_written() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("readme-workflow");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let commands = readme_commands();
    assert!(commands.len() >= 6, "{commands:?}");
    let mut ran = Vec::new();
    for args in &commands {
        assert_eq!(args[0], "kincal", "{args:?}");
        let args = &args[1..];
        // The robot's part: log data.csv, and the program to correct.
        if args.iter().any(|a| a == "data.csv") && !dir.join("data.csv").exists() {
            let sim = "simulate --fixture cell.toml --plan plan.csv --seed 1 --out data.csv \
                       --truth-out truth.toml";
            run(&dir, &sim.split(' ').map(String::from).collect::<Vec<_>>());
        }
        if args.iter().any(|a| a == "program.csv") {
            std::fs::write(dir.join("program.csv"), PROGRAM).unwrap();
        }
        run(&dir, args);
        ran.push(args[0].clone());
    }
    assert_eq!(
        ran,
        [
            "fixture",
            "plan",
            "identifiability",
            "calibrate",
            "model",
            "compensate"
        ]
    );

    // The URDF is the calibrated model and a valid URDF.
    let calibrated = io::load_model(&dir.join("puma-cal.toml")).unwrap();
    let urdf = dir.join("puma-cal.urdf");
    let back = kincal::io::urdf::read_urdf(&urdf, &Default::default()).unwrap();
    assert_eq!(back.model.n_joints(), 6);
    match std::process::Command::new("check_urdf").arg(&urdf).output() {
        Ok(out) => assert!(
            out.status.success(),
            "check_urdf refuses {}",
            urdf.display()
        ),
        Err(_) if std::env::var("CI").is_ok_and(|v| v == "true") => {
            panic!("check_urdf is missing in CI")
        }
        Err(_) => println!("notice: check_urdf not installed; URDF check skipped"),
    }

    // The compensated program brings the true robot to the poses the program meant.
    let truth = io::load_model(&dir.join("truth.toml")).unwrap();
    let nominal = puma560();
    let text = std::fs::read_to_string(dir.join("program-cal.csv")).unwrap();
    let pos = |m: &kincal::Model, q: &[f64]| {
        let c = Chain::new(m);
        forward_kinematics(&c, &mut Workspace::new(&c), q).translation_mm
    };
    let mut lines = text.lines();
    assert!(lines.next().unwrap().starts_with("q1_deg,"));
    for (line, program) in lines.zip(PROGRAM.lines().skip(1)) {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells[6], "ok", "{line}");
        let q_new: Vec<f64> = cells[..6].iter().map(|c| c.parse().unwrap()).collect();
        let q: Vec<f64> = program.split(',').map(|c| c.parse().unwrap()).collect();
        let intended = pos(&nominal, &q);
        let before = (pos(&truth, &q) - intended).norm();
        let after = (pos(&truth, &q_new) - intended).norm();
        let model_error = (pos(&truth, &q) - pos(&calibrated, &q)).norm();
        assert!(after < 0.2 * before, "{before} mm -> {after} mm");
        assert!(
            after < 3.0 * model_error + 0.05,
            "{after} mm vs {model_error} mm"
        );
    }
}
