//! URDF export that patches the URDF a model came from: only the chain's joint origins change.
//!
//! The `<mimic multiplier offset>` of a mimic joint on the chain is rewritten too (the mimic
//! joint's calibrated encoder scale folded in, as in [`super::urdf_export`]).
//!
//! Meshes, inertials, limits, dynamics, collision, transmissions, other branches and comments
//! stay byte for byte: the new `xyz`/`rpy` values are spliced into the source text at the
//! attribute spans the XML parser reports, nothing is re-serialised. An origin whose value does
//! not change (within 1e-12 rad and 1e-9 mm) keeps its text too, so patching with the model
//! imported from the file gives the file back.
//!
//! Where the calibrated values go:
//! - moving joint `i`: `origin_i = pending^-1 * L_i * Rz(offset_i) * A_i^T`, where `pending` is
//!   what the URDF puts between the previous moving joint and this one (the axis alignment `A^T`
//!   of the previous joint, the fixed joints on the path, and for the first joint
//!   [`ImportOptions::root_in_world`]); the axis elements do not change;
//! - the last link `L(n+1)`: the last fixed joint of the path after the last moving joint (the
//!   tool frame; the fixed joints before it keep their origins). A path that ends at the last
//!   moving joint's child gets a new fixed joint and link `<tip>_tip` (the name the importer
//!   gives that frame) when `L(n+1)` is not the identity.

use nalgebra::Vector3;

use super::scales_toml::{scales_path, scales_toml_string};
use super::urdf::{ImportOptions, UrdfError, UrdfJointType, parse_chain, rotation_z_onto};
use super::urdf_export::{ExportedFiles, joint_origin, origin_attributes, urdf_mimic, xml_escape};
use crate::model::Model;
use crate::model::kinematics::{Pose, rotation_vector};

/// A patched URDF text and what changed.
#[derive(Clone, Debug, PartialEq)]
pub struct PatchedUrdf {
    pub text: String,
    /// Joints whose `<origin>` changed, in chain order.
    pub changed_joints: Vec<String>,
    /// The tool link added after the last moving joint, if one was needed.
    pub added_link: Option<String>,
}

/// Whether two poses are the same to rounding (1e-9 mm, 1e-12 rad).
fn same_pose(a: &Pose, b: &Pose) -> bool {
    (a.translation_mm - b.translation_mm).norm() <= 1e-9
        && rotation_vector(&(a.rotation.transpose() * b.rotation)).norm() <= 1e-12
}

/// Checks that `model` is the chain `options` selects in the source: joint count, kinds, names.
fn check_same_chain(model: &Model, source: &Model, file: &str) -> Result<(), UrdfError> {
    let mismatch = |message: String| UrdfError::Mismatch {
        file: file.into(),
        message,
    };
    if model.n_joints() != source.n_joints() {
        return Err(mismatch(format!(
            "the model has {} joints, the chain in the file {}",
            model.n_joints(),
            source.n_joints()
        )));
    }
    for (j, (a, b)) in model.joints().iter().zip(source.joints()).enumerate() {
        let master = |m: &Model| m.mimic(j).map(|r| r.master);
        if master(model) != master(source) {
            return Err(mismatch(format!(
                "model joint {:?} and the file's differ in their mimic relation (a mimic joint \
                 must mimic the same master in both)",
                a.name
            )));
        }
        if a.name != b.name || a.kind != b.kind {
            return Err(mismatch(format!(
                "model joint {:?} ({:?}) is not the file's {:?} ({:?}); pick the chain with the \
                 base and tip links",
                a.name, a.kind, b.name, b.kind
            )));
        }
    }
    Ok(())
}

/// `source` (URDF text, `file` names it in errors) with the origins of the chain `options`
/// selects replaced by `model`'s (see the module docs). Encoder scales are not written: see
/// [`write_patched_urdf`] for the side file.
pub fn patch_urdf(
    source: &str,
    file: &str,
    options: &ImportOptions,
    model: &Model,
) -> Result<PatchedUrdf, UrdfError> {
    let chain = parse_chain(source, file, options)?;
    check_same_chain(model, &chain.import.model, file)?;
    let n = model.n_joints();
    let tool = Pose::from_link_params(&model.link_params(n));
    let last_moving = chain
        .path
        .iter()
        .rposition(|j| j.kind != UrdfJointType::Fixed)
        .expect("an import has a moving joint");
    let last_fixed = (chain.path.len() - 1 > last_moving).then_some(chain.path.len() - 1);

    // New origins by index into the path.
    let mut new_origins: Vec<(usize, Pose)> = Vec::new();
    let mut pending = Pose::from_link_params(&options.root_in_world);
    let mut joint = 0;
    for (k, uj) in chain.path.iter().enumerate() {
        if uj.kind == UrdfJointType::Fixed {
            if Some(k) == last_fixed {
                new_origins.push((k, pending.inverse().compose(&tool)));
            } else {
                pending = pending.compose(&uj.parent_from_joint);
            }
            continue;
        }
        let undo_axis = Pose {
            rotation: rotation_z_onto(&uj.axis).transpose(),
            translation_mm: Vector3::zeros(),
        };
        let origin = pending
            .inverse()
            .compose(&joint_origin(model, joint))
            .compose(&undo_axis);
        new_origins.push((k, origin));
        pending = undo_axis;
        joint += 1;
    }
    // With no fixed joint after the last moving one, the tool frame must be the joint's own.
    let add_tool = last_fixed.is_none() && !same_pose(&pending, &tool);

    let doc = roxmltree::Document::parse(source).map_err(|e| UrdfError::Xml {
        file: file.into(),
        line: e.pos().row,
        column: e.pos().col,
        message: e.to_string(),
    })?;
    let robot = doc.root_element();
    let mut edits: Vec<(std::ops::Range<usize>, String)> = Vec::new();
    let mut changed_joints = Vec::new();
    for (k, origin) in &new_origins {
        let uj = &chain.path[*k];
        if same_pose(origin, &uj.parent_from_joint) {
            continue;
        }
        let node = robot
            .children()
            .find(|c| c.has_tag_name("joint") && c.attribute("name") == Some(uj.name.as_str()))
            .expect("the parser found this joint");
        edits.extend(origin_edits(source, node, origin));
        changed_joints.push(uj.name.clone());
    }
    for (edit, name) in mimic_edits(model, &chain.path, robot) {
        edits.extend(edit);
        if !changed_joints.contains(&name) {
            changed_joints.push(name);
        }
    }
    let mut added_link = None;
    if add_tool {
        let names = &chain.import.link_names;
        let (parent, link) = (&names[n], &names[n + 1]);
        let taken = |name: &str| {
            robot
                .children()
                .any(|c| c.attribute("name") == Some(name) && c.is_element())
        };
        let joint_name = format!("{link}_joint");
        if taken(link) || taken(&joint_name) {
            return Err(UrdfError::Mismatch {
                file: file.into(),
                message: format!(
                    "the tool frame needs a new link {link:?} and joint {joint_name:?}, but the \
                     file already uses one of these names"
                ),
            });
        }
        let (xyz, rpy) = origin_attributes(&pending.inverse().compose(&tool));
        let text = format!(
            "  <link name=\"{}\"/>\n  <joint name=\"{}\" type=\"fixed\">\n    <parent link=\"{}\"/>\n    \
             <child link=\"{}\"/>\n    <origin xyz=\"{xyz}\" rpy=\"{rpy}\"/>\n  </joint>\n",
            xml_escape(link),
            xml_escape(&joint_name),
            xml_escape(parent),
            xml_escape(link)
        );
        let end = robot.range().end;
        let close = source[..end].rfind("</").unwrap_or(end);
        edits.push((close..close, text));
        added_link = Some(link.clone());
    }
    Ok(PatchedUrdf {
        text: splice(source, edits),
        changed_joints,
        added_link,
    })
}

/// The text edits that give joint element `joint` the origin `origin`: new attribute values in
/// place, missing attributes appended to the `<origin>` tag, a missing `<origin>` inserted before
/// the joint's first child element with that child's indentation.
fn origin_edits(
    source: &str,
    joint: roxmltree::Node,
    origin: &Pose,
) -> Vec<(std::ops::Range<usize>, String)> {
    let (xyz, rpy) = origin_attributes(origin);
    let Some(element) = joint.children().find(|c| c.has_tag_name("origin")) else {
        let first = joint
            .children()
            .find(|c| c.is_element())
            .expect("a joint has <parent> and <child>");
        let at = first.range().start;
        let line_start = source[..at].rfind('\n').map_or(0, |i| i + 1);
        let indent = &source[line_start..at];
        let indent = if indent.trim().is_empty() {
            indent
        } else {
            " "
        };
        return vec![(
            at..at,
            format!("<origin xyz=\"{xyz}\" rpy=\"{rpy}\"/>\n{indent}"),
        )];
    };
    attribute_edits(element, &[("xyz", xyz), ("rpy", rpy)], "<origin".len())
}

/// New values of `element`'s attributes in place, missing ones appended to its tag (whose name
/// and `<` take `tag_len` bytes).
fn attribute_edits(
    element: roxmltree::Node,
    values: &[(&str, String)],
    tag_len: usize,
) -> Vec<(std::ops::Range<usize>, String)> {
    let mut edits = Vec::new();
    let mut append = String::new();
    for (name, value) in values {
        match element.attribute_node(*name) {
            Some(a) => edits.push((a.range_value(), value.clone())),
            None => append.push_str(&format!(" {name}=\"{value}\"")),
        }
    }
    if !append.is_empty() {
        let at = element
            .attributes()
            .map(|a| a.range().end)
            .max()
            .unwrap_or(element.range().start + tag_len);
        edits.push((at..at, append));
    }
    edits
}

/// A byte range of the source and its replacement.
type TextEdit = (std::ops::Range<usize>, String);

/// The edits of the `<mimic>` elements whose values change, with their joint's name.
fn mimic_edits(
    model: &Model,
    path: &[super::urdf::UrdfJoint],
    robot: roxmltree::Node,
) -> Vec<(Vec<TextEdit>, String)> {
    let mut out = Vec::new();
    for (j, k) in moving_path_indices(path).into_iter().enumerate() {
        let (Some(new), Some(old)) = (urdf_mimic(model, j), &path[k].mimic) else {
            continue;
        };
        let same = |a: f64, b: f64| (a - b).abs() <= 1e-15 * a.abs().max(b.abs()).max(1.0);
        if same(new.multiplier, old.multiplier) && same(new.offset, old.offset) {
            continue;
        }
        let name = &path[k].name;
        let node = robot
            .children()
            .find(|c| c.has_tag_name("joint") && c.attribute("name") == Some(name.as_str()))
            .and_then(|c| c.children().find(|m| m.has_tag_name("mimic")))
            .expect("the parser found this mimic");
        let values = [
            ("multiplier", new.multiplier.to_string()),
            ("offset", new.offset.to_string()),
        ];
        out.push((attribute_edits(node, &values, "<mimic".len()), name.clone()));
    }
    out
}

/// Indices into `path` of its moving joints, in order.
fn moving_path_indices(path: &[super::urdf::UrdfJoint]) -> Vec<usize> {
    (0..path.len())
        .filter(|&k| path[k].kind != UrdfJointType::Fixed)
        .collect()
}

/// `source` with each range replaced by its text (ranges do not overlap).
fn splice(source: &str, mut edits: Vec<(std::ops::Range<usize>, String)>) -> String {
    edits.sort_by_key(|(r, _)| (r.start, r.end));
    let mut out = String::with_capacity(source.len() + 256);
    let mut at = 0;
    for (range, text) in edits {
        out.push_str(&source[at..range.start]);
        out.push_str(&text);
        at = range.end;
    }
    out.push_str(&source[at..]);
    out
}

/// Patches the URDF file `source_path` with `model` (see [`patch_urdf`]) and writes it to
/// `out`, its encoder scales to the side file next to it, each atomically.
pub fn write_patched_urdf(
    source_path: &std::path::Path,
    options: &ImportOptions,
    model: &Model,
    out: &std::path::Path,
) -> Result<(ExportedFiles, PatchedUrdf), UrdfError> {
    let file = source_path.display().to_string();
    let text = std::fs::read_to_string(source_path).map_err(|e| UrdfError::Read {
        file: file.clone(),
        message: e.to_string(),
    })?;
    let patched = patch_urdf(&text, &file, options, model)?;
    let scales = scales_path(out);
    let scales_text = scales_toml_string(model);
    crate::io::write_all_atomic(&[
        (out, patched.text.as_bytes()),
        (scales.as_path(), scales_text.as_bytes()),
    ])?;
    Ok((
        ExportedFiles {
            urdf: out.to_path_buf(),
            scales,
        },
        patched,
    ))
}
