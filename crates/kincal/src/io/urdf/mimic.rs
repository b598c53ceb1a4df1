//! `<mimic>` joints of the path as [`Mimic`] relations of the model.
//!
//! URDF's `position = multiplier * master_position + offset` is in rad or m; the model's is in
//! its reading units (deg or mm), so `multiplier` takes the ratio of the two joints' unit
//! factors and `offset` the mimic's. A master off the path leaves the mimic joint actuated (its
//! own reading); a master that is itself a mimic joint, or no moving joint, is an error.

use super::options::{MM_PER_M, UrdfError};
use super::xml::{UrdfJoint, UrdfJointType, UrdfTree};
use crate::model::Mimic;
use crate::model::kinematics::DEG;

/// Interface units per URDF unit of a moving joint: deg per rad, mm per m.
fn to_model_unit(kind: UrdfJointType) -> f64 {
    match kind {
        UrdfJointType::Prismatic => MM_PER_M,
        _ => 1.0 / DEG,
    }
}

/// The mimic relations of the moving joints of `path` (one entry each, in order) and the mimic
/// joints whose master is off the path, `(joint, master)`.
pub(crate) type PathMimics = (Vec<Option<Mimic>>, Vec<(String, String)>);

pub(crate) fn path_mimics(
    file: &str,
    tree: &UrdfTree,
    path: &[UrdfJoint],
) -> Result<PathMimics, UrdfError> {
    let moving: Vec<&UrdfJoint> = path
        .iter()
        .filter(|j| j.kind != UrdfJointType::Fixed)
        .collect();
    let mut relations = Vec::with_capacity(moving.len());
    let mut off_chain = Vec::new();
    for (j, joint) in moving.iter().enumerate() {
        let Some(m) = &joint.mimic else {
            relations.push(None);
            continue;
        };
        let error = |message: &str| UrdfError::Mimic {
            file: file.into(),
            line: m.line,
            joint: joint.name.clone(),
            mimicked: m.joint.clone(),
            message: message.into(),
        };
        let Some(named) = tree.joints.iter().find(|o| o.name == m.joint) else {
            return Err(error("there is no joint of that name in this file"));
        };
        if matches!(named.kind, UrdfJointType::Fixed) {
            return Err(error("a fixed joint cannot be a master"));
        }
        let Some(k) = moving.iter().position(|o| o.name == m.joint) else {
            off_chain.push((joint.name.clone(), m.joint.clone()));
            relations.push(None);
            continue;
        };
        if k == j {
            return Err(error("a joint cannot mimic itself"));
        }
        if moving[k].mimic.is_some() {
            return Err(error(
                "the master is itself a mimic joint; kincal needs the master to be an actuated \
                 joint (make this joint mimic that one's master directly)",
            ));
        }
        let (to_mimic, to_master) = (to_model_unit(joint.kind), to_model_unit(moving[k].kind));
        relations.push(Some(Mimic {
            master: k,
            multiplier: m.multiplier * to_mimic / to_master,
            offset: m.offset * to_mimic,
        }));
    }
    Ok((relations, off_chain))
}
