//! `kincal plan` and `kincal simulate --plan` on where the robot stands and what its links touch:
//! a URDF robot on the paper fixture with and without `[root_in_world]`, and a plan whose
//! forearm goes through the table.

use std::path::PathBuf;
use std::process::Output;

use assert_cmd::Command;
use kincal::cell::plan::{Plan, PlanPoint, PointKind};
use kincal::io::plan_csv::write_plan_csv;
use kincal::model::kinematics::{Chain, Workspace, forward_kinematics};
use kincal::samples::puma560;

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("kincal-cli-arm-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(args: &[&str]) -> Output {
    Command::cargo_bin("kincal")
        .unwrap()
        .args(args)
        .output()
        .unwrap()
}

fn ok(args: &[&str]) -> (String, String) {
    let out = run(args);
    assert!(
        out.status.success(),
        "kincal {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    (
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

fn data(file: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../kincal/tests/data")
        .join(file)
        .to_str()
        .unwrap()
        .to_string()
}

const GRID: [&str; 4] = ["--latitudes", "12,72,3", "--longitudes", "120,240,4"];

#[test]
fn a_urdf_robot_is_reported_on_chuck_1_until_placed() {
    let d = dir();
    let out = d.join("ur5.csv");
    let ur5 = data("urdf/ur5_robot.urdf");
    let mut args = vec![
        "plan",
        "--model",
        &ur5,
        "--tip",
        "tool0",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(GRID);
    let (text, _) = ok(&args);
    assert!(text.contains("INSIDE the fixture"), "{text}");
    assert!(text.contains("from chuck 1"), "{text}");
    assert!(text.contains(" arm "), "the table's arm column: {text}");

    let fixture = d.join("placed.toml");
    let mut toml = std::fs::read_to_string(data("paper_fixture.toml")).unwrap();
    toml.push_str("\n[root_in_world]\nx_mm = -500.0\n");
    std::fs::write(&fixture, toml).unwrap();
    let mut args = vec![
        "plan",
        "--model",
        &ur5,
        "--tip",
        "tool0",
        "--fixture",
        fixture.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(GRID);
    let (text, _) = ok(&args);
    assert!(!text.contains("INSIDE"), "{text}");
    assert!(text.contains("robot base (joint 1) at x -500.0"), "{text}");

    args.push("--link-radius-mm=-1");
    let bad = run(&args);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("--link-radius-mm -1"), "{err}");
}

#[test]
fn simulate_warns_of_a_plan_whose_forearm_goes_through_the_table() {
    let model = puma560();
    let chain = Chain::new(&model);
    let mut ws = Workspace::new(&chain);
    // The elbow turned until the wrist is lowest: with the shoulder 460 mm up, the forearm
    // hangs down to the table, its centre line nearer than the default 15 mm radius and 20 mm
    // margin allow.
    let wrist_z = |ws: &mut Workspace, q: &[f64]| {
        forward_kinematics(&chain, ws, q);
        ws.joint_origin_world_mm(3).z
    };
    let mut q = vec![0.0; 6];
    q[2] = (-4..=22)
        .map(|k| 10.0 * k as f64)
        .min_by(|a, b| {
            let za = wrist_z(&mut ws, &[0.0, 0.0, *a, 0.0, 0.0, 0.0]);
            let zb = wrist_z(&mut ws, &[0.0, 0.0, *b, 0.0, 0.0, 0.0]);
            za.total_cmp(&zb)
        })
        .unwrap();
    let z = wrist_z(&mut ws, &q);
    assert!(z < 35.0, "q {q:?}: wrist at z {z} mm");
    let point = |q: &Vec<f64>| PlanPoint {
        kind: PointKind::Data,
        chuck: 0,
        sphere: 0,
        bar: 0,
        shell_radius_mm: 460.0,
        latitude_deg: 30.0,
        longitude_deg: 180.0,
        q: q.clone(),
    };
    let mut plan = Plan {
        points: vec![point(&q)],
    };
    q[3] = 10.0;
    plan.points.push(point(&q));
    let d = dir();
    let path = d.join("low.csv");
    let mut bytes = Vec::new();
    write_plan_csv(&plan, &model, &mut bytes).unwrap();
    std::fs::write(&path, bytes).unwrap();
    let out = d.join("low-data.csv");
    let o = run(&[
        "simulate",
        "--plan",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("the arm comes within 20.0 mm of the table or a chuck at 2 of 2 points"),
        "{err}"
    );
}
