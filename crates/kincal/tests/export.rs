//! Exports that put a calibration into the robot: the patched source URDF (every element but the
//! chain's origins kept, byte for byte), the complete URDF, what a reader that ignores encoder
//! scales gets, the UR kinematics file against an independent FK of its documented semantics,
//! and urdfdom's `check_urdf` on every exported URDF.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::urdf_fk::{iso, reference_fk, reference_path};
use common::{fk, pose_gap, random_q_inset};
use kincal::cell::simulate::{ToleranceModel, perturb};
use kincal::io::scales_toml::{apply_scales, joint_scales};
use kincal::io::ur_kinematics::{UR_SEGMENTS, ur_kinematics, ur_kinematics_yaml};
use kincal::io::urdf::{ImportOptions, parse_urdf};
use kincal::io::urdf_export::{ExportOptions, check_export, urdf_string};
use kincal::io::urdf_patch::patch_urdf;
use kincal::model::kinematics::Pose;
use kincal::model::{JointKind, Model};
use kincal::samples::puma560;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/urdf")
        .join(name)
}

fn scratch_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("export-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The calibration a test exports: every parameter perturbed, scales included.
fn calibrated(model: &Model, seed: u64) -> Model {
    let tol = ToleranceModel {
        scale: 2e-3,
        ..ToleranceModel::default()
    };
    perturb(model, &tol, seed)
}

// ---------------------------------------------------------------------------------------------
// The independent URDF forward kinematics is in `common::urdf_fk`.

/// URDF joint positions for readings `q`: the true joint value `scale * q` when `with_scales`,
/// else `q` (what a reader that ignores the scales uses), in rad or m.
fn urdf_positions(model: &Model, q: &[f64], with_scales: bool) -> Vec<f64> {
    let scales = joint_scales(model);
    model
        .joints()
        .iter()
        .zip(q)
        .zip(&scales)
        .map(|((j, &qi), s)| {
            let v = if with_scales { s.scale * qi } else { qi };
            match j.kind {
                JointKind::Revolute => v.to_radians(),
                JointKind::Prismatic => v / 1000.0,
            }
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// XML trees compared node by node

/// Walks `a` and `b` together: the same nodes, names, texts and attributes, except the `xyz` and
/// `rpy` of the `<origin>` of the joints in `free`. Returns the number of differing origins and
/// the byte ranges of the differing attribute values in each text.
fn compare_trees(
    a: roxmltree::Node,
    b: roxmltree::Node,
    free: &[String],
    spans: &mut (Vec<std::ops::Range<usize>>, Vec<std::ops::Range<usize>>),
) -> usize {
    assert_eq!(a.node_type(), b.node_type(), "node type at {:?}", a.range());
    assert_eq!(a.tag_name(), b.tag_name(), "tag at {:?}", a.range());
    assert_eq!(a.text(), b.text(), "text at {:?}", a.range());
    let in_free_origin = a.has_tag_name("origin")
        && a.parent().is_some_and(|p| {
            p.has_tag_name("joint")
                && p.parent().is_some_and(|r| r.has_tag_name("robot"))
                && free.iter().any(|f| Some(f.as_str()) == p.attribute("name"))
        });
    let (aa, ba): (Vec<_>, Vec<_>) = (a.attributes().collect(), b.attributes().collect());
    assert_eq!(aa.len(), ba.len(), "attributes at {:?}", a.range());
    let mut differs = 0;
    for (x, y) in aa.iter().zip(&ba) {
        assert_eq!(x.name(), y.name());
        if x.value() != y.value() {
            assert!(
                in_free_origin && (x.name() == "xyz" || x.name() == "rpy"),
                "{} changed at {:?}",
                x.name(),
                a.range()
            );
            spans.0.push(x.range_value());
            spans.1.push(y.range_value());
            differs = 1;
        }
    }
    let (ac, bc): (Vec<_>, Vec<_>) = (a.children().collect(), b.children().collect());
    assert_eq!(ac.len(), bc.len(), "children at {:?}", a.range());
    differs
        + ac.iter()
            .zip(&bc)
            .map(|(x, y)| compare_trees(*x, *y, free, spans))
            .sum::<usize>()
}

/// `text` with each range replaced by `#`.
fn masked(text: &str, mut ranges: Vec<std::ops::Range<usize>>) -> String {
    ranges.sort_by_key(|r| r.start);
    let mut out = String::new();
    let mut at = 0;
    for r in ranges {
        out.push_str(&text[at..r.start]);
        out.push('#');
        at = r.end;
    }
    out + &text[at..]
}

/// Patches `file`'s chain `base`..`tip` with a calibration and checks everything: the trees, the
/// bytes outside the changed values, and the FK of the file against the calibration.
fn check_patch(file: &str, base: &str, tip: &str, seed: u64) -> String {
    let text = std::fs::read_to_string(data(file)).unwrap();
    let options = ImportOptions::between(base, tip);
    let nominal = parse_urdf(&text, file, &options).unwrap().model;
    // The model imported from the file patches nothing.
    assert_eq!(
        patch_urdf(&text, file, &options, &nominal).unwrap().text,
        text
    );

    let cal = calibrated(&nominal, seed);
    let patched = patch_urdf(&text, file, &options, &cal).unwrap();
    assert_eq!(patched.added_link, None);
    let (da, db) = (
        roxmltree::Document::parse(&text).unwrap(),
        roxmltree::Document::parse(&patched.text).unwrap(),
    );
    let mut spans = (Vec::new(), Vec::new());
    let differing = compare_trees(da.root(), db.root(), &patched.changed_joints, &mut spans);
    // Every moving joint and the tool joint change; nothing else does.
    assert_eq!(
        differing,
        cal.n_joints() + 1,
        "{:?}",
        patched.changed_joints
    );
    assert_eq!(patched.changed_joints.len(), cal.n_joints() + 1);
    assert_eq!(masked(&text, spans.0), masked(&patched.text, spans.1));

    // FK of the file (independent reader, true joint values scale * q) equals the calibration's.
    let path = reference_path(&patched.text, base, tip);
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
    for _ in 0..300 {
        let q = random_q_inset(&cal, &mut rng, 0.0);
        let theirs = reference_fk(&path, &urdf_positions(&cal, &q, true));
        let (dp, dr) = pose_gap(&fk(&cal, &q), &theirs);
        assert!(
            dp < 1e-9 && dr < 1e-12,
            "{file} at {q:?}: {dp:e} mm {dr:e} rad"
        );
    }
    patched.text
}

#[test]
fn patch_export_of_the_ur5_keeps_every_other_element() {
    check_patch("ur5_robot.urdf", "base_link", "tool0", 1);
}

#[test]
fn patch_export_of_the_panda_keeps_every_other_element() {
    check_patch("panda.urdf", "panda_link0", "panda_hand_tcp", 2);
}

const SMALL: &str = r#"<?xml version="1.0"?>
<!-- a comment that must survive -->
<robot name="small">
  <link name="base"><visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>
  <link name="a"/>
  <link name="b"/>
  <link name="side"/>
  <joint name="j1" type="revolute">
    <parent link="base"/>
    <child link="a"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="1"/>
  </joint>
  <joint name="j2" type="prismatic">
    <parent link="a"/>
    <child link="b"/>
    <origin xyz="0.3 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.2" effort="10" velocity="1"/>
  </joint>
  <joint name="side_joint" type="fixed">
    <parent link="a"/>
    <child link="side"/>
    <origin xyz="0 0.1 0" rpy="0 0 0"/>
  </joint>
</robot>
"#;

#[test]
fn patch_export_fills_missing_origins_and_adds_a_tool_link_where_needed() {
    let options = ImportOptions {
        root_in_world: [100.0, -50.0, 20.0, 30.0, 5.0, -10.0],
        ..ImportOptions::between("base", "b")
    };
    let nominal = parse_urdf(SMALL, "small.urdf", &options).unwrap().model;
    let cal = calibrated(&nominal, 3);
    let patched = patch_urdf(SMALL, "small.urdf", &options, &cal).unwrap();
    assert_eq!(patched.added_link.as_deref(), Some("b_tip"));
    assert!(patched.text.starts_with(
        "<?xml version=\"1.0\"?>\n<!-- a comment that must survive -->\n<robot name=\"small\">\n  \
         <link name=\"base\"><visual><geometry><box size=\"0.1 0.1 0.1\"/></geometry></visual></link>"
    ));
    assert!(
        patched
            .text
            .contains("<origin xyz=\"0 0.1 0\" rpy=\"0 0 0\"/>")
    );
    let back = ImportOptions {
        tip_link: Some("b_tip".into()),
        ..options.clone()
    };
    let mut read = parse_urdf(&patched.text, "patched.urdf", &back)
        .unwrap()
        .model;
    apply_scales(&mut read, &joint_scales(&cal), Path::new("scales")).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..200 {
        let q = random_q_inset(&cal, &mut rng, 0.0);
        let (dp, dr) = pose_gap(&fk(&cal, &q), &fk(&read, &q));
        assert!(dp < 1e-9 && dr < 1e-12, "{dp:e} mm {dr:e} rad");
    }
    // A model of another chain is refused, naming the file.
    let err = patch_urdf(SMALL, "small.urdf", &options, &puma560()).unwrap_err();
    assert!(err.to_string().contains("small.urdf"), "{err}");
}

#[test]
fn the_scales_warning_figures_match_an_independent_reader() {
    let text = std::fs::read_to_string(data("ur5_robot.urdf")).unwrap();
    let options = ImportOptions::between("base_link", "tool0");
    let nominal = parse_urdf(&text, "ur5", &options).unwrap().model;
    let cal = calibrated(&nominal, 5);
    let patched = patch_urdf(&text, "ur5", &options, &cal).unwrap();
    let check = check_export(&cal, &patched.text, "ur5", &options).unwrap();
    assert!(!check.scales_all_one);

    // The same figure from the reference reader, scales ignored, on other random readings.
    let path = reference_path(&patched.text, "base_link", "tool0");
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let (mut sq, mut max_mm, n) = (0.0, 0.0f64, 20000);
    for _ in 0..n {
        let q = random_q_inset(&cal, &mut rng, 0.0);
        let theirs = reference_fk(&path, &urdf_positions(&cal, &q, false));
        let e = (fk(&cal, &q).translation_mm - theirs.translation_mm).norm();
        sq += e * e;
        max_mm = max_mm.max(e);
    }
    let rms = (sq / n as f64).sqrt();
    let d = &check.read_back;
    println!(
        "UR5, scales within 2e-3: export check RMS {:.4} mm, max {:.4} mm; reference RMS \
         {rms:.4} mm, max {max_mm:.4} mm",
        d.rms_mm, d.max_mm
    );
    assert!(rms > 0.1, "the scales should matter: {rms} mm");
    assert!((d.rms_mm - rms).abs() < 0.05 * rms, "{} vs {rms}", d.rms_mm);
    assert!(d.max_mm <= max_mm * 1.05 && d.max_mm > 0.7 * max_mm);

    // With every scale 1 only rounding remains.
    let unit = kincal::io::urdf_export::with_unit_scales(&cal);
    let patched = patch_urdf(&text, "ur5", &options, &unit).unwrap();
    let check = check_export(&unit, &patched.text, "ur5", &options).unwrap();
    assert!(check.scales_all_one && check.read_back.max_mm < 1e-9);
}

// ---------------------------------------------------------------------------------------------
// UR kinematics

/// Reads the `kinematics:` map of a UR kinematics YAML: segment -> [x y z roll pitch yaw], and
/// the hash. A reader of just this format, written here.
fn read_ur_yaml(text: &str) -> (Vec<(String, [f64; 6])>, String) {
    let mut segments: Vec<(String, [f64; 6])> = Vec::new();
    let mut hash = String::new();
    for line in text.lines().filter(|l| !l.trim_start().starts_with('#')) {
        let indent = line.len() - line.trim_start().len();
        let Some((key, value)) = line.trim().split_once(':') else {
            continue;
        };
        let value = value.trim();
        match (indent, key) {
            (0, "kinematics") => {}
            (2, "hash") => hash = value.to_string(),
            (2, name) => segments.push((name.to_string(), [f64::NAN; 6])),
            (4, k) => {
                let slot = ["x", "y", "z", "roll", "pitch", "yaw"]
                    .iter()
                    .position(|s| *s == k)
                    .unwrap();
                segments.last_mut().unwrap().1[slot] = value.parse().unwrap();
            }
            _ => panic!("unexpected line {line:?}"),
        }
    }
    (segments, hash)
}

#[test]
fn ur_kinematics_file_has_the_models_fk_under_the_descriptions_semantics() {
    let text = std::fs::read_to_string(data("ur5_robot.urdf")).unwrap();
    let base_in_world = [400.0, -250.0, 30.0, 20.0, 1.0, -2.0];
    let options = ImportOptions {
        root_in_world: base_in_world,
        ..ImportOptions::between("base_link", "tool0")
    };
    let nominal = parse_urdf(&text, "ur5", &options).unwrap().model;
    let cal = calibrated(&nominal, 7);
    let k = ur_kinematics(&cal, &Pose::from_link_params(&base_in_world)).unwrap();
    let yaml = ur_kinematics_yaml(&k, cal.name());
    let (segments, hash) = read_ur_yaml(&yaml);
    let names: Vec<&str> = segments.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, UR_SEGMENTS);
    assert!(
        hash.starts_with("calib_") && hash[6..].parse::<u64>().is_ok(),
        "{hash}"
    );
    let again = ur_kinematics(&cal, &Pose::from_link_params(&base_in_world)).unwrap();
    assert_eq!(again.hash, k.hash);
    assert_ne!(
        ur_kinematics(&nominal, &Pose::identity()).unwrap().hash,
        k.hash
    );

    // ur_description: base_link -> [rpy 0 0 pi] -> each segment's origin then Rz(q) ->
    // flange [rpy 0 -pi/2 -pi/2] -> tool0 [rpy pi/2 0 pi/2]; then the TCP the export reports.
    use std::f64::consts::{FRAC_PI_2, PI};
    let world_from_base = {
        let p = Pose::from_link_params(&base_in_world);
        Isometry3::from_parts(
            Translation3::from(p.translation_mm / 1000.0),
            UnitQuaternion::from_matrix(&p.rotation),
        )
    };
    let tcp = Pose::from_link_params(&k.endpoint_in_tool0);
    let tcp = Isometry3::from_parts(
        Translation3::from(tcp.translation_mm / 1000.0),
        UnitQuaternion::from_matrix(&tcp.rotation),
    );
    let unit = kincal::io::urdf_export::with_unit_scales(&cal);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    for _ in 0..300 {
        let q = random_q_inset(&cal, &mut rng, 0.0);
        let mut t = world_from_base * iso([0.0; 3], [0.0, 0.0, PI]);
        for ((_, s), qi) in segments.iter().zip(&q) {
            t *= iso([s[0], s[1], s[2]], [s[3], s[4], s[5]]);
            t *= UnitQuaternion::from_axis_angle(&Vector3::z_axis(), qi.to_radians());
        }
        t = t
            * iso([0.0; 3], [0.0, -FRAC_PI_2, -FRAC_PI_2])
            * iso([0.0; 3], [FRAC_PI_2, 0.0, FRAC_PI_2])
            * tcp;
        let theirs = Pose {
            rotation: t.rotation.to_rotation_matrix().into_inner(),
            translation_mm: t.translation.vector * 1000.0,
        };
        let (dp, dr) = pose_gap(&fk(&unit, &q), &theirs);
        assert!(dp < 1e-9 && dr < 1e-12, "{dp:e} mm {dr:e} rad");
    }
    // This (ROS 1) UR5 file puts d6 = 82.3 mm between wrist_3_link and tool0, which the
    // description's fixed flange and tool0 joints do not have: it comes out as the TCP.
    let plain = parse_urdf(&text, "ur5", &ImportOptions::between("base_link", "tool0"));
    let k0 = ur_kinematics(&plain.unwrap().model, &Pose::identity()).unwrap();
    let want = [0.0, 0.0, 82.3, 0.0, 0.0, 0.0];
    let gap = k0
        .endpoint_in_tool0
        .iter()
        .zip(want)
        .map(|(a, b)| (a - b).abs());
    assert!(gap.fold(0.0, f64::max) < 1e-6, "{:?}", k0.endpoint_in_tool0);

    let panda = parse_urdf(
        &std::fs::read_to_string(data("panda.urdf")).unwrap(),
        "panda",
        &ImportOptions::between("panda_link0", "panda_hand_tcp"),
    )
    .unwrap()
    .model;
    let err = ur_kinematics(&panda, &Pose::identity()).unwrap_err();
    assert!(err.to_string().contains("6 revolute joints"), "{err}");
}

// ---------------------------------------------------------------------------------------------
// urdfdom's check_urdf, the parser ROS uses

/// Runs `check_urdf` on `file`; `None` when the tool is missing outside CI (a notice is printed).
/// In CI (`CI=true`) a missing tool is a failure: `.ci/run` installs it.
fn check_urdf(file: &Path) -> Option<()> {
    let out = match Command::new("check_urdf").arg(file).output() {
        Ok(out) => out,
        Err(e) => {
            if std::env::var("CI").is_ok_and(|v| v == "true") {
                panic!("check_urdf not found in CI ({e}); .ci/run installs liburdfdom-tools");
            }
            println!(
                "notice: check_urdf not found ({e}); skipped (apt-get install liburdfdom-tools)"
            );
            return None;
        }
    };
    assert!(
        out.status.success(),
        "check_urdf refuses {}:\n{}\n{}",
        file.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    Some(())
}

#[test]
fn check_urdf_accepts_every_exported_urdf() {
    let dir = scratch_dir("check-urdf");
    let mut files: Vec<(PathBuf, String)> = vec![
        (
            dir.join("ur5.urdf"),
            check_patch("ur5_robot.urdf", "base_link", "tool0", 11),
        ),
        (
            dir.join("panda.urdf"),
            check_patch("panda.urdf", "panda_link0", "panda_hand_tcp", 12),
        ),
    ];
    let puma = calibrated(&puma560(), 13);
    files.push((
        dir.join("puma.urdf"),
        urdf_string(&puma, &ExportOptions::default()).unwrap(),
    ));
    let options = ImportOptions::between("base", "b");
    let small = calibrated(&parse_urdf(SMALL, "small", &options).unwrap().model, 14);
    files.push((
        dir.join("small.urdf"),
        patch_urdf(SMALL, "small", &options, &small).unwrap().text,
    ));
    files.push((
        dir.join("small-complete.urdf"),
        urdf_string(&small, &ExportOptions::default()).unwrap(),
    ));
    for (path, text) in &files {
        std::fs::write(path, text).unwrap();
        if check_urdf(path).is_none() {
            return;
        }
    }
    // The complete export has limits a robot_description can use.
    assert!(
        files[2]
            .1
            .contains("effort=\"1000\" velocity=\"3.141592653589793\"")
    );
}
