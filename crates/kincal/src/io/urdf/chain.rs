//! The serial path between a base and a tip link, as a [`Model`].

use std::collections::HashMap;

use nalgebra::{Matrix3, Vector3};

use super::mimic::path_mimics;
use super::options::{ImportOptions, MM_PER_M, UrdfError, UrdfImport};
use super::xml::{UrdfJoint, UrdfJointType, UrdfTree, read_tree};
use crate::model::kinematics::{DEG, Pose};
use crate::model::{JointKind, Model};

/// An import with the URDF joints of its path (fixed ones included), base to tip.
pub(crate) struct ParsedChain {
    pub(crate) import: UrdfImport,
    pub(crate) path: Vec<UrdfJoint>,
}

/// [`super::parse_urdf`], keeping the URDF joints of the path.
pub(crate) fn parse_chain(
    text: &str,
    file: &str,
    options: &ImportOptions,
) -> Result<ParsedChain, UrdfError> {
    options.validate()?;
    let tree = read_tree(text, file)?;
    let base = base_link(file, options, &tree)?;
    let tip = match &options.tip_link {
        Some(t) => {
            if !tree.links.contains_key(t) {
                return Err(UrdfError::MissingLink {
                    file: file.into(),
                    link: t.clone(),
                    role: "tip link",
                });
            }
            t.clone()
        }
        None => unique_leaf_below(file, &base, &tree.link_order, &tree.joints)?,
    };
    let path = path_between(file, &base, &tip, &tree)?;
    let path: Vec<UrdfJoint> = path.iter().map(|&j| tree.joints[j].clone()).collect();
    let import = build_model(file, &tree, &base, &tip, &path, options)?;
    Ok(ParsedChain { import, path })
}

/// The base link: the one asked for, or the one root.
fn base_link(file: &str, options: &ImportOptions, tree: &UrdfTree) -> Result<String, UrdfError> {
    match &options.base_link {
        Some(b) => {
            if !tree.links.contains_key(b) {
                return Err(UrdfError::MissingLink {
                    file: file.into(),
                    link: b.clone(),
                    role: "base link",
                });
            }
            Ok(b.clone())
        }
        None => {
            let roots: Vec<&String> = tree
                .link_order
                .iter()
                .filter(|l| !tree.parent_joint_of.contains_key(*l))
                .collect();
            match roots.as_slice() {
                [one] => Ok((*one).clone()),
                [] if tree.link_order.is_empty() => Err(UrdfError::Ambiguous {
                    file: file.into(),
                    message: "no <link> in this file".into(),
                }),
                [] => Err(UrdfError::Ambiguous {
                    file: file.into(),
                    message: "no root link (every link is some joint's child); name the base link"
                        .into(),
                }),
                many => Err(UrdfError::Ambiguous {
                    file: file.into(),
                    message: format!("several root links {many:?}; name the base link"),
                }),
            }
        }
    }
}

/// Indices of the joints from `base` down to `tip`.
fn path_between(
    file: &str,
    base: &str,
    tip: &str,
    tree: &UrdfTree,
) -> Result<Vec<usize>, UrdfError> {
    let (joints, parent_joint_of) = (&tree.joints, &tree.parent_joint_of);
    // Walk up from the tip: each link has at most one parent joint, so the path is unique.
    let mut path = Vec::new();
    let mut on_path = std::collections::HashSet::new();
    let mut link = tip.to_string();
    while link != base {
        let Some(&j) = parent_joint_of.get(&link) else {
            let hint = if path_exists(tip, base, parent_joint_of, joints) {
                format!("; {tip:?} is above {base:?}: swap base and tip")
            } else {
                String::new()
            };
            return Err(UrdfError::NotConnected {
                file: file.into(),
                base: base.into(),
                tip: tip.into(),
                hint,
            });
        };
        if path.len() > joints.len() || !on_path.insert(j) {
            return Err(UrdfError::Cycle {
                file: file.into(),
                line: joints[j].line,
                joint: joints[j].name.clone(),
            });
        }
        path.push(j);
        link = joints[j].parent.clone();
    }
    path.reverse();
    Ok(path)
}

/// Whether `to` is reachable going up from `from`.
fn path_exists(
    to: &str,
    from: &str,
    parent_joint_of: &HashMap<String, usize>,
    joints: &[UrdfJoint],
) -> bool {
    let mut link = from;
    for _ in 0..=joints.len() {
        if link == to {
            return true;
        }
        match parent_joint_of.get(link) {
            Some(&j) => link = &joints[j].parent,
            None => return false,
        }
    }
    false
}

fn unique_leaf_below(
    file: &str,
    base: &str,
    link_order: &[String],
    joints: &[UrdfJoint],
) -> Result<String, UrdfError> {
    // Breadth-first over children (a map, so linear in the joints), bounded so that a cycle
    // cannot loop forever.
    let mut children: HashMap<&str, Vec<&str>> = HashMap::new();
    for j in joints {
        children
            .entry(j.parent.as_str())
            .or_default()
            .push(&j.child);
    }
    let mut below: Vec<&str> = vec![base];
    let mut seen: std::collections::HashSet<&str> = below.iter().copied().collect();
    let mut i = 0;
    while i < below.len() && below.len() <= link_order.len() {
        for &child in children.get(below[i]).map(Vec::as_slice).unwrap_or(&[]) {
            if seen.insert(child) {
                below.push(child);
            }
        }
        i += 1;
    }
    let leaves: Vec<&str> = below
        .iter()
        .copied()
        .filter(|l| !children.contains_key(l))
        .collect();
    match leaves.as_slice() {
        [one] if *one != base => Ok((*one).to_string()),
        [_] | [] => Err(UrdfError::Ambiguous {
            file: file.into(),
            message: format!("no link below base link {base:?}; name the tip link"),
        }),
        many => Err(UrdfError::Ambiguous {
            file: file.into(),
            message: format!("several leaf links below {base:?} {many:?}; name the tip link"),
        }),
    }
}

fn build_model(
    file: &str,
    tree: &UrdfTree,
    base: &str,
    tip: &str,
    path: &[UrdfJoint],
    options: &ImportOptions,
) -> Result<UrdfImport, UrdfError> {
    let root = Pose::from_link_params(&options.root_in_world);
    let mut link_names = vec![if options.root_in_world == [0.0; 6] {
        base.to_string()
    } else {
        "world".to_string()
    }];
    let mut folded = Vec::new();
    let mut joints = Vec::new();
    let mut params = Vec::new();
    // The constant transform accumulated since the last moving joint's frame.
    let mut pending = root;
    for j in path {
        let (kind, to_model_unit) = match j.kind {
            UrdfJointType::Fixed => {
                pending = pending.compose(&j.parent_from_joint);
                folded.push(j.name.clone());
                continue;
            }
            UrdfJointType::Revolute | UrdfJointType::Continuous => (JointKind::Revolute, 1.0 / DEG),
            UrdfJointType::Prismatic => (JointKind::Prismatic, MM_PER_M),
            UrdfJointType::Floating | UrdfJointType::Planar => {
                return Err(UrdfError::UnsupportedJoint {
                    file: file.into(),
                    line: j.line,
                    joint: j.name.clone(),
                    kind: j.type_name.clone(),
                });
            }
        };
        if j.axis == Vector3::zeros() {
            return Err(UrdfError::Element {
                file: file.into(),
                line: j.axis_line,
                element: format!("joint {:?} <axis> attribute xyz", j.name),
                message: "the axis is zero".into(),
            });
        }
        let (lower, upper) = match (j.kind, j.limit) {
            (UrdfJointType::Continuous, _) => {
                (-options.continuous_limit_deg, options.continuous_limit_deg)
            }
            (_, Some((lo, hi))) => (lo * to_model_unit, hi * to_model_unit),
            // `joint()` already required a <limit> for revolute and prismatic joints.
            (_, None) => unreachable!("limit checked at parse time"),
        };
        let z_onto_axis = Pose {
            rotation: rotation_z_onto(&j.axis),
            translation_mm: Vector3::zeros(),
        };
        let link = pending.compose(&j.parent_from_joint).compose(&z_onto_axis);
        params.extend_from_slice(&Pose::to_link_params(&link));
        params.extend_from_slice(&[0.0, 1.0]);
        joints.push(crate::model::Joint {
            name: j.name.clone(),
            kind,
            lower,
            upper,
        });
        link_names.push(j.child.clone());
        pending = z_onto_axis.inverse();
    }
    if joints.is_empty() {
        return Err(UrdfError::NoMovingJoint {
            file: file.into(),
            base: base.into(),
            tip: tip.into(),
        });
    }
    params.extend_from_slice(&Pose::to_link_params(&pending));
    let tool_name = if link_names.last().map(String::as_str) == Some(tip) {
        format!("{tip}_tip")
    } else {
        tip.to_string()
    };
    link_names.push(tool_name);
    let (mimics, mimic_masters_off_chain) = path_mimics(file, tree, path)?;
    let model_error = |source| UrdfError::Model {
        file: file.into(),
        source,
    };
    let mut model = Model::try_new(&tree.robot_name, joints, params).map_err(model_error)?;
    model.set_mimics(mimics).map_err(model_error)?;
    Ok(UrdfImport {
        model,
        link_names,
        folded_fixed_joints: folded,
        base_link: base.to_string(),
        mimic_masters_off_chain,
    })
}

/// The shortest rotation taking `+z` onto the unit vector `axis` (the identity for `+z`, a half
/// turn about x for `-z`).
pub(crate) fn rotation_z_onto(axis: &Vector3<f64>) -> Matrix3<f64> {
    // For axes in the lower half, go through -z (a half turn about x) so that 1 + cos never
    // loses digits: R = flip * R'(flip * axis).
    if axis.z < 0.0 {
        let flip = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
        return flip * rotation_z_onto(&(flip * axis));
    }
    // Rodrigues with v = z x axis, |v| = sin, axis.z = cos: R = I + [v] + [v]^2 / (1 + cos).
    let v = Vector3::z().cross(axis);
    let k = v.cross_matrix();
    Matrix3::identity() + k + k * k / (1.0 + axis.z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::{rotation_vector, rotation_zyx_deg};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            if v.norm() > 0.1 && v.norm() < 1.0 {
                return v.normalize();
            }
        }
    }

    #[test]
    fn rotation_z_onto_takes_z_to_the_axis() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut axes = vec![Vector3::z(), -Vector3::z(), Vector3::x(), -Vector3::y()];
        axes.extend((0..200).map(|_| random_unit(&mut rng)));
        axes.push(Vector3::new(1e-9, 0.0, -1.0).normalize());
        for a in axes {
            let r = rotation_z_onto(&a);
            assert!((r * Vector3::z() - a).norm() < 1e-15, "{a:?}");
            assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-15);
            assert!((r.determinant() - 1.0).abs() < 1e-15);
        }
    }

    #[test]
    fn euler_extraction_is_exact_near_gimbal_lock() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for k in 0..400 {
            // Half of them within 1e-14 .. 1e-6 rad of beta = ±90.
            let beta = if k % 2 == 0 {
                let eps = 10f64.powf(rng.random_range(-14.0..-6.0));
                (90.0 - eps / DEG) * if k % 4 == 0 { 1.0 } else { -1.0 }
            } else {
                rng.random_range(-89.0..89.0)
            };
            let r = rotation_zyx_deg(
                rng.random_range(-180.0..180.0),
                beta,
                rng.random_range(-180.0..180.0),
            );
            // The same rotation through a detour, so it carries the round-off of a product.
            let m = rotation_z_onto(&random_unit(&mut rng));
            let r = (r * m) * m.transpose();
            let (a, b, g) = crate::model::kinematics::zyx_deg_from_rotation(&r);
            let back = rotation_zyx_deg(a, b, g);
            let err = rotation_vector(&(back.transpose() * r)).norm();
            assert!(err < 1e-14, "beta {beta}: error {err} rad");
        }
    }
}
