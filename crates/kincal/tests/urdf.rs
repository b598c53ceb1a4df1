//! URDF import and export: exact round trips, real third-party URDFs against an independent
//! forward kinematics written here from the URDF joint origins and axes, and error reports.

mod common;

use std::path::{Path, PathBuf};

use common::urdf_fk::{reference_fk, reference_path};
use kincal::io::scales_toml::{apply_scales, parse_scales, read_scales, scales_path};
use kincal::io::urdf::{ImportOptions, UrdfError, parse_urdf, read_urdf};
use kincal::io::urdf_export::{ExportOptions, urdf_string, write_urdf};
use kincal::model::kinematics::{Chain, Pose, Workspace, forward_kinematics, rotation_vector};
use kincal::model::{Joint, JointKind, JointParam, Model, ParamKind};
use kincal::samples::puma560;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const POSITION_TOL_MM: f64 = 1e-9;
const ORIENTATION_TOL_RAD: f64 = 1e-12;

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/urdf")
        .join(name)
}

/// A fresh empty directory under the target dir (no tempfile crate).
fn scratch_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("urdf-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Readings drawn uniformly inside each joint's limits (a continuous joint's ±360 included).
fn random_readings(model: &Model, rng: &mut ChaCha8Rng) -> Vec<f64> {
    model
        .joints()
        .iter()
        .map(|j| rng.random_range(j.lower..=j.upper))
        .collect()
}

fn pose_error(a: &Pose, b: &Pose) -> (f64, f64) {
    (
        (a.translation_mm - b.translation_mm).norm(),
        rotation_vector(&(a.rotation.transpose() * b.rotation)).norm(),
    )
}

/// Largest position (mm) and orientation (rad) differences of two models' end-point poses over
/// `n` random readings of `a`'s limits.
fn max_fk_difference(a: &Model, b: &Model, n: usize, seed: u64) -> (f64, f64) {
    assert_eq!(a.n_joints(), b.n_joints());
    let (ca, cb) = (Chain::new(a), Chain::new(b));
    let (mut wa, mut wb) = (Workspace::new(&ca), Workspace::new(&cb));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut worst = (0.0f64, 0.0f64);
    for _ in 0..n {
        let q = random_readings(a, &mut rng);
        let e = pose_error(
            &forward_kinematics(&ca, &mut wa, &q),
            &forward_kinematics(&cb, &mut wb, &q),
        );
        worst = (worst.0.max(e.0), worst.1.max(e.1));
    }
    worst
}

fn assert_same_fk(a: &Model, b: &Model, seed: u64, what: &str) {
    let (dp, dr) = max_fk_difference(a, b, 200, seed);
    assert!(
        dp < POSITION_TOL_MM && dr < ORIENTATION_TOL_RAD,
        "{what}: FK differs by {dp:e} mm, {dr:e} rad"
    );
}

fn set_joint(model: &mut Model, joint: usize, which: JointParam, value: f64) {
    model.set_param(ParamKind::Joint { joint, which }, value);
}

fn round_trip(model: &Model) -> Model {
    let text = urdf_string(model, &ExportOptions::default()).unwrap();
    parse_urdf(&text, "exported.urdf", &ImportOptions::default())
        .unwrap()
        .model
}

// ---------------------------------------------------------------------------------------------
// The independent URDF forward kinematics is in `common::urdf_fk`.

/// Our readings (deg, mm) in URDF units (rad, m).
fn to_urdf_units(model: &Model, q: &[f64]) -> Vec<f64> {
    model
        .joints()
        .iter()
        .zip(q)
        .map(|(j, &qi)| match j.kind {
            JointKind::Revolute => qi.to_radians(),
            JointKind::Prismatic => qi / 1000.0,
        })
        .collect()
}

/// Imports `base`..`tip` of `text` and checks the FK against the reference at random readings;
/// returns the model.
fn import_and_check(text: &str, base: &str, tip: &str, seed: u64) -> Model {
    let import = parse_urdf(text, "test.urdf", &ImportOptions::between(base, tip)).unwrap();
    let model = import.model;
    let path = reference_path(text, base, tip);
    let chain = Chain::new(&model);
    let mut ws = Workspace::new(&chain);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..200 {
        let q = random_readings(&model, &mut rng);
        let ours = forward_kinematics(&chain, &mut ws, &q);
        let theirs = reference_fk(&path, &to_urdf_units(&model, &q));
        let (dp, dr) = pose_error(&ours, &theirs);
        assert!(
            dp < POSITION_TOL_MM && dr < ORIENTATION_TOL_RAD,
            "{base}..{tip} at {q:?}: {dp:e} mm, {dr:e} rad"
        );
    }
    model
}

// ---------------------------------------------------------------------------------------------
// Round trips

#[test]
fn puma_with_offsets_round_trips_exactly() {
    let mut model = puma560();
    let offsets = [12.5, -33.0, -90.0 + 7.25, 170.0, -0.5, 45.0];
    for (j, &o) in offsets.iter().enumerate() {
        set_joint(&mut model, j, JointParam::Offset, o);
    }
    let back = round_trip(&model);
    assert_eq!(back.n_joints(), 6);
    for (a, b) in model.joints().iter().zip(back.joints()) {
        assert_eq!(a.name, b.name);
        assert_eq!(a.kind, b.kind);
        assert!((a.lower - b.lower).abs() < 1e-12 && (a.upper - b.upper).abs() < 1e-12);
    }
    // The offsets are folded into the origins: the URDF joint at q sits where ours is at q.
    for j in 0..6 {
        let p = ParamKind::Joint {
            joint: j,
            which: JointParam::Offset,
        };
        assert_eq!(back.param(p), 0.0);
    }
    assert_same_fk(&model, &back, 1, "PUMA 560 with offsets");

    // The export alone, read by the independent FK rather than our importer.
    let text = urdf_string(&model, &ExportOptions::default()).unwrap();
    let path = reference_path(&text, "link_0", "tool");
    let chain = Chain::new(&model);
    let mut ws = Workspace::new(&chain);
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    for _ in 0..200 {
        let q = random_readings(&model, &mut rng);
        let (dp, dr) = pose_error(
            &forward_kinematics(&chain, &mut ws, &q),
            &reference_fk(&path, &to_urdf_units(&model, &q)),
        );
        assert!(
            dp < POSITION_TOL_MM && dr < ORIENTATION_TOL_RAD,
            "{dp:e} mm, {dr:e} rad"
        );
    }
}

#[test]
fn scales_survive_through_the_side_file_and_are_one_without_it() {
    let mut model = puma560();
    let scales = [1.001, 0.998, 1.0005, 0.99, 1.02, 1.0];
    for (j, &k) in scales.iter().enumerate() {
        set_joint(&mut model, j, JointParam::Scale, k);
        set_joint(&mut model, j, JointParam::Offset, 3.0 * j as f64 - 4.0);
    }
    let dir = scratch_dir("scales");
    let urdf_path = dir.join("puma.urdf");
    let files = write_urdf(&model, &urdf_path, &ExportOptions::default()).unwrap();
    assert_eq!(files.scales, dir.join("puma.scales.toml"));
    assert_eq!(scales_path(&urdf_path), files.scales);

    // The comment carries the scales for people.
    let text = std::fs::read_to_string(&urdf_path).unwrap();
    assert!(text.contains("J5 scale = 1.02"), "{text}");

    let mut back = read_urdf(&urdf_path, &ImportOptions::default())
        .unwrap()
        .model;
    // A consumer that ignores the side file gets the scale = 1 robot.
    let mut unit_scales = model.clone();
    for j in 0..6 {
        set_joint(&mut unit_scales, j, JointParam::Scale, 1.0);
    }
    assert_same_fk(&unit_scales, &back, 2, "PUMA, side file ignored");
    let (dp, _) = max_fk_difference(&model, &back, 50, 3);
    assert!(dp > 1e-3, "scales != 1 must matter ({dp} mm)");

    let side = read_scales(&files.scales).unwrap();
    assert_eq!(side.len(), 6);
    apply_scales(&mut back, &side, Path::new("puma.scales.toml")).unwrap();
    assert_same_fk(&model, &back, 4, "PUMA with scales via the side file");
    // No temporary files left behind.
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(names, ["puma.scales.toml", "puma.urdf"]);
}

fn random_model(rng: &mut ChaCha8Rng, n: usize) -> Model {
    let joints: Vec<Joint> = (0..n)
        .map(|j| {
            let prismatic = rng.random_range(0.0..1.0) < 0.4;
            let (lower, upper) = if prismatic {
                (-200.0, 300.0)
            } else {
                (-170.0, 170.0)
            };
            Joint {
                name: format!("axis{j}"),
                kind: if prismatic {
                    JointKind::Prismatic
                } else {
                    JointKind::Revolute
                },
                lower,
                upper,
            }
        })
        .collect();
    let mut params = Vec::new();
    for l in 0..=n {
        for _ in 0..3 {
            params.push(rng.random_range(-500.0..500.0));
        }
        params.push(rng.random_range(-180.0..180.0));
        // Some links exactly at gimbal lock (beta = ±90), as axis changes produce.
        params.push(match l % 3 {
            0 => 90.0,
            1 => -90.0,
            _ => rng.random_range(-90.0..90.0),
        });
        params.push(rng.random_range(-180.0..180.0));
        if let Some(joint) = joints.get(l) {
            params.push(match joint.kind {
                JointKind::Revolute => rng.random_range(-180.0..180.0),
                JointKind::Prismatic => rng.random_range(-100.0..100.0),
            });
            params.push(rng.random_range(0.9..1.1));
        }
    }
    Model::try_new("random", joints, params).unwrap()
}

#[test]
fn random_chains_round_trip_with_scales() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for case in 0..20 {
        let n = 1 + case % 8;
        let model = random_model(&mut rng, n);
        let text = urdf_string(&model, &ExportOptions::default()).unwrap();
        let mut back = parse_urdf(&text, "random.urdf", &ImportOptions::default())
            .unwrap()
            .model;
        assert_eq!(
            back.joints().iter().map(|j| j.kind).collect::<Vec<_>>(),
            model.joints().iter().map(|j| j.kind).collect::<Vec<_>>()
        );
        let side = parse_scales(
            &kincal::io::scales_toml::scales_toml_string(&model),
            Path::new("random.scales.toml"),
        )
        .unwrap();
        apply_scales(&mut back, &side, Path::new("random.scales.toml")).unwrap();
        assert_same_fk(&model, &back, case as u64, &format!("random chain {case}"));
    }
}

/// A random URDF: moving joints with arbitrary axes (some exactly ±z, ±x, ±y), fixed joints in
/// between, continuous and prismatic joints, and a dead-end branch that must be ignored.
fn random_urdf(rng: &mut ChaCha8Rng, n_moving: usize) -> String {
    let mut s = String::from("<?xml version=\"1.0\"?>\n<robot name=\"rnd\">\n");
    let mut links = vec!["base".to_string()];
    let mut joints = String::new();
    let mut k = 0;
    let mut moving = 0;
    let r = |rng: &mut ChaCha8Rng, a: f64| rng.random_range(-a..a);
    // A third of the pitches lie within 1e-12 .. 1e-6 rad of ±pi/2, where a naive Euler
    // extraction of the re-parameterised link loses digits.
    let pitch = |rng: &mut ChaCha8Rng| match rng.random_range(0..3usize) {
        0 => {
            let eps = 10f64.powf(rng.random_range(-12.0..-6.0));
            (std::f64::consts::FRAC_PI_2 - eps) * if rng.random_bool(0.5) { 1.0 } else { -1.0 }
        }
        _ => rng.random_range(-1.6..1.6),
    };
    while moving < n_moving {
        let fixed = rng.random_range(0.0..1.0) < 0.3;
        let kind = if fixed {
            "fixed"
        } else {
            moving += 1;
            ["revolute", "continuous", "prismatic"][rng.random_range(0..3usize)]
        };
        let axis = match rng.random_range(0..5usize) {
            0 => "0 0 1".to_string(),
            1 => "0 0 -1".to_string(),
            2 => "1 0 0".to_string(),
            3 => "0 -1 0".to_string(),
            _ => format!("{} {} {}", r(rng, 1.0), r(rng, 1.0), r(rng, 1.0)),
        };
        let child = format!("l{k}");
        joints.push_str(&format!(
            "  <joint name=\"j{k}\" type=\"{kind}\">\n    <parent link=\"{}\"/>\n    <child link=\"{child}\"/>\n    <origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/>\n    <axis xyz=\"{axis}\"/>\n    <limit lower=\"-1.5\" upper=\"2.5\" effort=\"1\" velocity=\"1\"/>\n  </joint>\n",
            links.last().unwrap(),
            r(rng, 0.5),
            r(rng, 0.5),
            r(rng, 0.5),
            r(rng, 3.2),
            pitch(rng),
            r(rng, 3.2),
        ));
        links.push(child);
        k += 1;
    }
    // A branch off the middle of the chain.
    joints.push_str(&format!(
        "  <joint name=\"branch\" type=\"floating\">\n    <parent link=\"{}\"/>\n    <child link=\"spur\"/>\n  </joint>\n",
        links[links.len() / 2]
    ));
    links.push("spur".into());
    for l in &links {
        s.push_str(&format!("  <link name=\"{l}\"/>\n"));
    }
    s.push_str(&joints);
    s.push_str("</robot>\n");
    s
}

#[test]
fn random_urdfs_with_arbitrary_axes_import_exactly_and_round_trip() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for case in 0..20 {
        let n = 1 + case % 7;
        let text = random_urdf(&mut rng, n);
        let tip = {
            let doc = roxmltree::Document::parse(&text).unwrap();
            // The last chain link (the one before "spur").
            let links: Vec<String> = doc
                .root_element()
                .children()
                .filter(|c| c.has_tag_name("link"))
                .map(|c| c.attribute("name").unwrap().to_string())
                .collect();
            links[links.len() - 2].clone()
        };
        let model = import_and_check(&text, "base", &tip, case as u64);
        assert_eq!(model.n_joints(), n, "{text}");
        assert_same_fk(&model, &round_trip(&model), 100 + case as u64, "re-export");
    }
}

// ---------------------------------------------------------------------------------------------
// Real third-party URDFs

#[test]
fn ur5_imports_exactly() {
    let text = std::fs::read_to_string(data("ur5_robot.urdf")).unwrap();
    let model = import_and_check(&text, "base_link", "tool0", 7);
    assert_eq!(model.n_joints(), 6);
    assert_eq!(model.name(), "ur5");
    assert_eq!(model.joints()[1].name, "shoulder_lift_joint");
    assert!((model.joints()[0].upper - 360.0).abs() < 1e-6);
    assert!((model.joints()[2].lower + 180.0).abs() < 1e-6);
    // Also to ee_link, through a different fixed joint.
    assert_eq!(
        import_and_check(&text, "base_link", "ee_link", 8).n_joints(),
        6
    );

    // Export with the URDF names and import again: FK unchanged.
    let import = read_urdf(
        &data("ur5_robot.urdf"),
        &ImportOptions::between("base_link", "tool0"),
    )
    .unwrap();
    assert_eq!(
        import.folded_fixed_joints,
        ["wrist_3_link-tool0_fixed_joint"]
    );
    assert_eq!(import.link_names.first().unwrap(), "base_link");
    assert_eq!(import.link_names.last().unwrap(), "tool0");
    let out = urdf_string(&import.model, &ExportOptions::from_import(&import)).unwrap();
    assert!(out.contains("<link name=\"wrist_3_link\"/>"));
    let again = parse_urdf(
        &out,
        "ur5-out.urdf",
        &ImportOptions::between("base_link", "tool0"),
    )
    .unwrap()
    .model;
    assert_same_fk(&import.model, &again, 9, "UR5 export and re-import");
}

#[test]
fn ur5_root_in_world_is_composed_in_front() {
    let root = [100.0, -250.0, 30.0, 30.0, -10.0, 5.0];
    let options = ImportOptions {
        root_in_world: root,
        ..ImportOptions::between("base_link", "tool0")
    };
    let placed = read_urdf(&data("ur5_robot.urdf"), &options).unwrap();
    assert_eq!(placed.link_names[0], "world");
    let plain = read_urdf(
        &data("ur5_robot.urdf"),
        &ImportOptions::between("base_link", "tool0"),
    )
    .unwrap()
    .model;
    let world_from_base = Pose::from_link_params(&root);
    let (cp, cw) = (Chain::new(&plain), Chain::new(&placed.model));
    let (mut wp, mut ww) = (Workspace::new(&cp), Workspace::new(&cw));
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    for _ in 0..100 {
        let q = random_readings(&plain, &mut rng);
        let expected = world_from_base.compose(&forward_kinematics(&cp, &mut wp, &q));
        let (dp, dr) = pose_error(&expected, &forward_kinematics(&cw, &mut ww, &q));
        assert!(
            dp < POSITION_TOL_MM && dr < ORIENTATION_TOL_RAD,
            "{dp} {dr}"
        );
    }
}

#[test]
fn panda_imports_exactly() {
    let text = std::fs::read_to_string(data("panda.urdf")).unwrap();
    let model = import_and_check(&text, "panda_link0", "panda_hand_tcp", 11);
    assert_eq!(model.n_joints(), 7);
    assert!(model.joints().iter().all(|j| j.kind == JointKind::Revolute));
    // Limits in degrees: joint 4 is [-3.0718, -0.0698] rad.
    assert!((model.joints()[3].lower - (-3.0718f64).to_degrees()).abs() < 1e-9);
    assert!((model.joints()[3].upper - (-0.0698f64).to_degrees()).abs() < 1e-9);
    // The tip at the last joint's own child link works too.
    assert_eq!(
        import_and_check(&text, "panda_link0", "panda_link7", 12).n_joints(),
        7
    );
    // Into the left finger: a prismatic joint along y, 8 joints.
    let finger = import_and_check(&text, "panda_link0", "panda_leftfinger", 13);
    assert_eq!(finger.n_joints(), 8);
    assert_eq!(finger.joints()[7].kind, JointKind::Prismatic);
    assert!((finger.joints()[7].upper - 40.0).abs() < 1e-9, "mm");
    // From a link in the middle.
    assert_eq!(
        import_and_check(&text, "panda_link3", "panda_link8", 14).n_joints(),
        4
    );

    let import = read_urdf(
        &data("panda.urdf"),
        &ImportOptions::between("panda_link0", "panda_hand_tcp"),
    )
    .unwrap();
    assert_eq!(
        import.folded_fixed_joints,
        ["panda_joint8", "panda_hand_joint", "panda_hand_tcp_joint"]
    );
    let out = urdf_string(&import.model, &ExportOptions::from_import(&import)).unwrap();
    let again = parse_urdf(&out, "panda-out.urdf", &ImportOptions::default())
        .unwrap()
        .model;
    assert_same_fk(&import.model, &again, 15, "Panda export and re-import");
}

/// Published URDFs whose fixed joints carry `<axis xyz="0 0 0"/>` (URDF's fixed joints use no
/// axis; exporters write one anyway): Kinova's Jaco 2 at its mounting block, the SO-101 at its
/// gripper frame. Their chains import with the reference's forward kinematics.
#[test]
fn fixed_joints_with_zero_axes_import_exactly() {
    let kinova = std::fs::read_to_string(data("kinova.urdf")).unwrap();
    let jaco = import_and_check(&kinova, "base", "j2s6s200_end_effector", 21);
    assert_eq!(jaco.n_joints(), 6);
    let import = read_urdf(
        &data("kinova.urdf"),
        &ImportOptions::between("base", "j2s6s200_end_effector"),
    )
    .unwrap();
    assert_eq!(
        import.folded_fixed_joints.first().unwrap(),
        "jaco_mounting_block_to_j2s6s200_link_base"
    );
    let so101 = std::fs::read_to_string(data("so101.urdf")).unwrap();
    let arm = import_and_check(&so101, "base_link", "gripper_frame_link", 22);
    assert_eq!(arm.n_joints(), 5);
    // The tip's link is past the fixed joint: the tool frame is that joint's origin.
    let import = read_urdf(
        &data("so101.urdf"),
        &ImportOptions::between("base_link", "gripper_frame_link"),
    )
    .unwrap();
    assert_eq!(import.folded_fixed_joints, ["gripper_frame_joint"]);
}

// ---------------------------------------------------------------------------------------------
// Errors: they name the file, and the line where there is one.

fn import_err(text: &str, options: &ImportOptions) -> UrdfError {
    parse_urdf(text, "bad.urdf", options).unwrap_err()
}

const SMALL: &str = r#"<robot name="small">
  <link name="a"/>
  <link name="b"/>
  <link name="c"/>
  <joint name="j1" type="revolute">
    <parent link="a"/>
    <child link="b"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="prismatic">
    <parent link="b"/>
    <child link="c"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <limit lower="0" upper="0.5" effort="1" velocity="1"/>
  </joint>
</robot>
"#;

#[test]
fn small_urdf_defaults_find_root_and_tip() {
    let import = parse_urdf(SMALL, "small.urdf", &ImportOptions::default()).unwrap();
    assert_eq!(import.model.n_joints(), 2);
    assert_eq!(import.link_names, ["a", "b", "c", "c_tip"]);
    assert_eq!(import.model.joints()[1].kind, JointKind::Prismatic);
    assert_eq!(import.model.joints()[1].upper, 500.0);
}

#[test]
fn missing_tip_link_is_named() {
    let e = import_err(SMALL, &ImportOptions::between("a", "gripper"));
    assert!(
        matches!(&e, UrdfError::MissingLink { link, role: "tip link", .. } if link == "gripper"),
        "{e:?}"
    );
    assert!(e.to_string().starts_with("bad.urdf: "), "{e}");
    let e = import_err(SMALL, &ImportOptions::between("nowhere", "c"));
    assert!(
        matches!(
            e,
            UrdfError::MissingLink {
                role: "base link",
                ..
            }
        ),
        "{e:?}"
    );
}

#[test]
fn bad_number_reports_line_and_attribute() {
    let text = SMALL.replace("xyz=\"0 0 0.2\"", "xyz=\"0 0 0.2m\"");
    let e = import_err(&text, &ImportOptions::default());
    match &e {
        UrdfError::Element {
            file,
            line,
            element,
            message,
        } => {
            assert_eq!(file, "bad.urdf");
            assert_eq!(*line, 15);
            assert!(
                element.contains("j2") && element.contains("xyz"),
                "{element}"
            );
            assert!(message.contains("0.2m"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    assert!(e.to_string().starts_with("bad.urdf:15: "), "{e}");
    // Too few numbers, and a non-finite one.
    let text = SMALL.replace("rpy=\"0 0 0\"/>\n    <axis", "rpy=\"0 0\"/>\n    <axis");
    assert!(matches!(
        import_err(&text, &ImportOptions::default()),
        UrdfError::Element { line: 8, .. }
    ));
    let text = SMALL.replace("lower=\"-1\"", "lower=\"-inf\"");
    assert!(matches!(
        import_err(&text, &ImportOptions::default()),
        UrdfError::Element { line: 10, .. }
    ));
}

#[test]
fn a_zero_axis_is_refused_on_a_moving_joint_of_the_chain_only() {
    let text = SMALL.replace(r#"<axis xyz="0 1 0"/>"#, r#"<axis xyz="0 0 0"/>"#);
    let e = import_err(&text, &ImportOptions::default());
    assert!(matches!(e, UrdfError::Element { line: 9, .. }), "{e:?}");
    assert!(
        e.to_string()
            .contains(r#"bad.urdf:9: joint "j1" <axis> attribute xyz: the axis is zero"#),
        "{e}"
    );
    // The chain below it does not hold it.
    let below = parse_urdf(&text, "bad.urdf", &ImportOptions::between("b", "c")).unwrap();
    assert_eq!(below.model.n_joints(), 1);
    // On a fixed joint it is not read.
    let fixed = SMALL
        .replace(r#"type="revolute""#, r#"type="fixed""#)
        .replace(r#"<axis xyz="0 1 0"/>"#, r#"<axis xyz="0 0 0"/>"#);
    let import = parse_urdf(&fixed, "fixed.urdf", &ImportOptions::default()).unwrap();
    assert_eq!(import.model.n_joints(), 1);
    assert_eq!(import.folded_fixed_joints, ["j1"]);
}

#[test]
fn unsupported_joint_types_report_line() {
    for kind in ["floating", "planar"] {
        let text = SMALL.replace("type=\"prismatic\"", &format!("type=\"{kind}\""));
        let e = import_err(&text, &ImportOptions::default());
        assert!(
            matches!(&e, UrdfError::UnsupportedJoint { line: 12, joint, kind: k, .. } if joint == "j2" && k == kind),
            "{e:?}"
        );
        assert!(e.to_string().contains("bad.urdf:12:"), "{e}");
    }
    let text = SMALL.replace("type=\"prismatic\"", "type=\"hinge\"");
    let e = import_err(&text, &ImportOptions::default());
    assert!(matches!(e, UrdfError::Element { line: 12, .. }), "{e:?}");
}

#[test]
fn a_mimic_joint_whose_master_is_off_the_chain_keeps_a_reading() {
    // Panda's finger joint2 mimics joint1, which is on the other finger's branch.
    let path = data("panda.urdf");
    let options = ImportOptions::between("panda_link0", "panda_rightfinger");
    let import = read_urdf(&path, &options).unwrap();
    assert_eq!(
        import.mimic_masters_off_chain,
        vec![(
            "panda_finger_joint2".to_string(),
            "panda_finger_joint1".to_string()
        )]
    );
    assert!(!import.model.has_mimic());
    assert_eq!(import.model.n_readings(), 8);
    let text = std::fs::read_to_string(&path).unwrap();
    import_and_check(&text, "panda_link0", "panda_rightfinger", 11);
}

#[test]
fn structural_errors_are_reported() {
    // Swapped base and tip.
    let e = import_err(SMALL, &ImportOptions::between("c", "a"));
    assert!(
        matches!(&e, UrdfError::NotConnected { hint, .. } if hint.contains("swap")),
        "{e:?}"
    );
    // Two leaves without a tip; a second root without a base.
    let two_leaves = SMALL.replace(
        "</robot>",
        "  <link name=\"d\"/>\n  <joint name=\"j3\" type=\"fixed\"><parent link=\"a\"/><child link=\"d\"/></joint>\n</robot>",
    );
    assert!(matches!(
        import_err(&two_leaves, &ImportOptions::default()),
        UrdfError::Ambiguous { .. }
    ));
    // Not on a common branch.
    let e = import_err(&two_leaves, &ImportOptions::between("d", "c"));
    assert!(matches!(e, UrdfError::NotConnected { .. }), "{e:?}");
    // A link that is the child of two joints.
    let text = SMALL.replace("<child link=\"c\"/>", "<child link=\"b\"/>");
    assert!(matches!(
        import_err(&text, &ImportOptions::default()),
        UrdfError::Element { line: 14, .. }
    ));
    // A cycle: x -> y -> x, reached from a tip inside it.
    let cycle = SMALL.replace(
        "</robot>",
        "  <link name=\"x\"/>\n  <link name=\"y\"/>\n  <joint name=\"k1\" type=\"fixed\"><parent link=\"x\"/><child link=\"y\"/></joint>\n  <joint name=\"k2\" type=\"fixed\"><parent link=\"y\"/><child link=\"x\"/></joint>\n</robot>",
    );
    let e = import_err(&cycle, &ImportOptions::between("a", "x"));
    assert!(matches!(e, UrdfError::Cycle { .. }), "{e:?}");
    // A reference to an undefined link, a revolute joint without limits, malformed XML.
    let text = SMALL.replace("<parent link=\"b\"/>", "<parent link=\"q\"/>");
    assert!(matches!(
        import_err(&text, &ImportOptions::default()),
        UrdfError::Element { line: 13, .. }
    ));
    let text = SMALL.replace(
        "    <limit lower=\"-1\" upper=\"1\" effort=\"1\" velocity=\"1\"/>\n",
        "",
    );
    assert!(matches!(
        import_err(&text, &ImportOptions::default()),
        UrdfError::Element { line: 5, .. }
    ));
    let e = import_err(
        &SMALL.replace("</joint>\n</robot>", "</robot>"),
        &ImportOptions::default(),
    );
    assert!(matches!(e, UrdfError::Xml { .. }), "{e:?}");
    // Only fixed joints between base and tip.
    let e = import_err(&two_leaves, &ImportOptions::between("a", "d"));
    assert!(matches!(e, UrdfError::NoMovingJoint { .. }), "{e:?}");
    // No link at all (as example-robot-data's ur3.urdf, a xacro stub), and every link a child.
    let e = import_err("<robot name=\"stub\"/>", &ImportOptions::default());
    assert_eq!(e.to_string(), "bad.urdf: no <link> in this file");
    let rootless = r#"<robot name="loop"><link name="x"/><link name="y"/>
  <joint name="k1" type="fixed"><parent link="x"/><child link="y"/></joint>
  <joint name="k2" type="fixed"><parent link="y"/><child link="x"/></joint></robot>"#;
    let e = import_err(rootless, &ImportOptions::default());
    assert!(e.to_string().contains("no root link"), "{e}");
    // Options.
    let bad = ImportOptions {
        continuous_limit_deg: -1.0,
        ..ImportOptions::default()
    };
    assert!(matches!(import_err(SMALL, &bad), UrdfError::Options(_)));
}

#[test]
fn bad_scales_files_report_line() {
    let text = "[[joint]]\nname = \"J1\"\nscale = 1.0\n[[joint]]\nname = \"J2\"\nscale = \"x\"\n";
    let s_toml = Path::new("s.toml");
    let e = parse_scales(text, s_toml).unwrap_err();
    assert_eq!(e.line, Some(6), "{e}");
    assert!(e.to_string().contains("s.toml:6"), "{e}");
    let text = "[[joint]]\nname = \"J1\"\nscale = 0.0\n";
    let e = parse_scales(text, s_toml).unwrap_err();
    assert_eq!(e.line, Some(3), "{e}");
    let mut model = puma560();
    let unknown = parse_scales("[[joint]]\nname = \"J9\"\nscale = 1.0\n", s_toml).unwrap();
    let e = apply_scales(&mut model, &unknown, s_toml).unwrap_err();
    assert!(
        e.to_string().contains("joint \"J9\" is not in model"),
        "{e}"
    );
    // A control character cannot go into XML.
    let mut joints = model.joints().to_vec();
    joints[0].name = "J\u{1}".into();
    let odd = Model::try_new("odd", joints, model.params().to_vec()).unwrap();
    let e = urdf_string(&odd, &ExportOptions::default()).unwrap_err();
    assert!(matches!(e, UrdfError::Options(_)), "{e:?}");
}

/// A chain of many fixed joints: every one is folded, the end point is where the offsets add up
/// to, and an error at the end of the long file names its line (the import is linear in the
/// file: line numbers come from a table, children from a map).
#[test]
fn long_chains_of_fixed_joints_fold_and_errors_keep_their_lines() {
    let n = 20_000;
    let mut lines = vec![
        "<?xml version=\"1.0\"?>".to_string(),
        "<robot name=\"long\">".to_string(),
        "<link name=\"l0\"/>".to_string(),
    ];
    for i in 0..n {
        let (parent, child) = (format!("l{i}"), format!("l{}", i + 1));
        lines.push(format!("<link name=\"{child}\"/>"));
        let (kind, axis) = if i == n / 2 {
            (
                "revolute",
                "<axis xyz=\"0 0 1\"/><limit lower=\"-1\" upper=\"1\"/>",
            )
        } else {
            ("fixed", "")
        };
        lines.push(format!(
            "<joint name=\"j{i}\" type=\"{kind}\"><parent link=\"{parent}\"/><child link=\"{child}\"/><origin xyz=\"0 0 0.0001\"/>{axis}</joint>"
        ));
    }
    lines.push("</robot>".to_string());
    let text = lines.join("\n");
    let import = parse_urdf(&text, "long.urdf", &ImportOptions::default()).unwrap();
    assert_eq!(import.folded_fixed_joints.len(), n - 1);
    assert_eq!(import.model.n_joints(), 1);
    // Independent reference: n offsets of 0.1 mm along z, joint at zero.
    let chain = Chain::new(&import.model);
    let mut ws = Workspace::new(&chain);
    let tip = forward_kinematics(&chain, &mut ws, &[0.0]);
    let z = tip.translation_mm.z;
    assert!((z - 0.1 * n as f64).abs() < 1e-6, "{z}");
    // A bad joint type on the last joint line: the error names that line.
    let last = lines.len() - 1;
    lines[last - 1] = lines[last - 1].replace("type=\"fixed\"", "type=\"screw\"");
    let err = parse_urdf(&lines.join("\n"), "long.urdf", &ImportOptions::default()).unwrap_err();
    assert!(
        err.to_string().contains(&format!("long.urdf:{last}")),
        "{err}"
    );
}
