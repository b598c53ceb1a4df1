//! An independent URDF forward kinematics for the tests: the file's text read with roxmltree,
//! nalgebra isometries and quaternions, metres and radians as URDF has them. It shares no code
//! with kincal's importer.

use kincal::model::kinematics::Pose;
use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

/// One `<joint>` as written.
#[derive(Clone, Debug)]
pub struct RefJoint {
    pub name: String,
    pub kind: String,
    pub parent: String,
    pub child: String,
    pub origin: Isometry3<f64>,
    pub axis: Vector3<f64>,
    /// `<mimic joint multiplier offset>`: (master, multiplier, offset), URDF's defaults 1 and 0.
    pub mimic: Option<(String, f64, f64)>,
}

fn three(node: Option<roxmltree::Node>, attr: &str, default: [f64; 3]) -> [f64; 3] {
    match node.and_then(|n| n.attribute(attr)) {
        Some(text) => {
            let v: Vec<f64> = text
                .split_whitespace()
                .map(|t| t.parse().unwrap())
                .collect();
            [v[0], v[1], v[2]]
        }
        None => default,
    }
}

/// `Trans(xyz) * Rz(yaw) Ry(pitch) Rx(roll)` (URDF's `<origin>`), metres.
pub fn iso(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// Every `<joint>` of the file, in file order.
pub fn all_joints(text: &str) -> Vec<RefJoint> {
    let doc = roxmltree::Document::parse(text).unwrap();
    doc.root_element()
        .children()
        .filter(|n| n.has_tag_name("joint"))
        .map(|n| {
            let child = |tag: &str| n.children().find(|c| c.has_tag_name(tag));
            let number = |node: roxmltree::Node, attr: &str, default: f64| {
                node.attribute(attr)
                    .map_or(default, |t| t.trim().parse().unwrap())
            };
            RefJoint {
                name: n.attribute("name").unwrap().to_string(),
                kind: n.attribute("type").unwrap().to_string(),
                parent: child("parent").unwrap().attribute("link").unwrap().into(),
                child: child("child").unwrap().attribute("link").unwrap().into(),
                origin: iso(
                    three(child("origin"), "xyz", [0.0; 3]),
                    three(child("origin"), "rpy", [0.0; 3]),
                ),
                axis: Vector3::from(three(child("axis"), "xyz", [1.0, 0.0, 0.0])),
                mimic: child("mimic").map(|m| {
                    (
                        m.attribute("joint").unwrap().to_string(),
                        number(m, "multiplier", 1.0),
                        number(m, "offset", 0.0),
                    )
                }),
            }
        })
        .collect()
}

/// The moving and fixed joints from `base` to `tip`, in order.
pub fn reference_path(text: &str, base: &str, tip: &str) -> Vec<RefJoint> {
    let joints = all_joints(text);
    let mut path = Vec::new();
    let mut link = tip.to_string();
    while link != base {
        let j = joints.iter().position(|j| j.child == link).unwrap();
        link = joints[j].parent.clone();
        path.push(joints[j].clone());
    }
    path.reverse();
    path
}

/// Whether joint `k` of `path` has a position of its own: moving, and not the mimic of another
/// joint of the path.
pub fn is_driven(path: &[RefJoint], k: usize) -> bool {
    let j = &path[k];
    j.kind != "fixed"
        && !j
            .mimic
            .as_ref()
            .is_some_and(|(master, _, _)| path.iter().any(|o| &o.name == master))
}

/// `base_from_tip` (mm) with the driven joints ([`is_driven`]) at the URDF positions `q_urdf`
/// (rad or m), in path order; a mimic joint sits at `multiplier * position(master) + offset`.
pub fn reference_fk(path: &[RefJoint], q_urdf: &[f64]) -> Pose {
    let mut position = vec![None; path.len()];
    let mut q = q_urdf.iter();
    for k in 0..path.len() {
        if is_driven(path, k) {
            position[k] = Some(*q.next().expect("a position per driven joint"));
        }
    }
    assert!(q.next().is_none(), "reading count");
    for k in 0..path.len() {
        if let (Some((master, m, o)), "revolute" | "continuous" | "prismatic") =
            (&path[k].mimic, path[k].kind.as_str())
            && position[k].is_none()
        {
            let i = path.iter().position(|j| &j.name == master).unwrap();
            position[k] = Some(m * position[i].unwrap() + o);
        }
    }
    let mut t = Isometry3::identity();
    for (j, p) in path.iter().zip(&position) {
        t *= j.origin;
        // A fixed joint's axis is not used (and may be written as zero).
        let axis = || Unit::new_normalize(j.axis);
        match j.kind.as_str() {
            "fixed" => {}
            "prismatic" => t *= Translation3::from(axis().into_inner() * p.unwrap()),
            _ => t *= UnitQuaternion::from_axis_angle(&axis(), p.unwrap()),
        }
    }
    Pose {
        rotation: t.rotation.to_rotation_matrix().into_inner(),
        translation_mm: t.translation.vector * 1000.0,
    }
}
