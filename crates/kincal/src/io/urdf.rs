//! URDF import and export of serial chains.
//!
//! # Import
//! [`parse_urdf`] (text) and [`read_urdf`] (file) read the serial path between a base link and a
//! tip link of a URDF tree into a [`Model`], exactly:
//! - A joint `<origin xyz rpy>` is `Trans(xyz) * Rz(yaw) * Ry(pitch) * Rx(roll)`, which is our
//!   link with `(x, y, z) = 1000 xyz` (URDF is in metres, kincal in mm) and
//!   `(alpha, beta, gamma) = (yaw, pitch, roll)` in degrees.
//! - A joint axis other than `+z` is re-parameterised: the constant rotation `A` that takes `+z`
//!   onto the axis (the shortest one) is appended to the preceding link and undone (`A^T`) at the
//!   front of the following one, so the joint turns (or slides) about our local z. This is exact:
//!   `Rot(axis, q) = A * Rz(q) * A^T`.
//! - Fixed joints are folded into the neighbouring link (exact). The last link `L(n+1)` is the
//!   transform from the last moving joint to the tip link.
//! - `revolute` and `continuous` become revolute joints (readings in degrees; a continuous joint
//!   gets the limits `±ImportOptions::continuous_limit_deg`), `prismatic` becomes prismatic
//!   (readings and limits in mm). Encoder offsets are 0 and scales 1.
//! - `floating` and `planar` joints on the path are errors; so are `<mimic>` joints on the path
//!   (kincal needs one independent reading per moving joint). Joints off the path are not
//!   checked beyond being well-formed.
//! - [`ImportOptions::root_in_world`] places the URDF base link in the measurement world frame;
//!   it is composed in front of `L1`.
//!
//! # Export
//! In `io::urdf_export` (a complete URDF) and `io::urdf_patch` (a source URDF with the chain's
//! origins replaced), which build on this module.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Matrix3, Vector3};

use crate::model::kinematics::{DEG, Pose, rot_z};
use crate::model::{JointKind, Model, ModelError};

/// Millimetres per metre (URDF lengths are metres).
pub(crate) const MM_PER_M: f64 = 1000.0;

/// How to read a URDF.
#[derive(Clone, Debug, PartialEq)]
pub struct ImportOptions {
    /// The link the chain starts from. Default `None`: the URDF's root link (the one link that is
    /// no joint's child).
    pub base_link: Option<String>,
    /// The link the chain ends at (its frame is the end-point frame). Default `None`: the one
    /// leaf link below the base (an error if there are several).
    pub tip_link: Option<String>,
    /// Pose of the URDF base link in the measurement world frame, as a link:
    /// `(x, y, z)` in mm then `(alpha, beta, gamma)` in degrees, `Trans * Rz * Ry * Rx`.
    /// Default: all zero (the base link is the world frame).
    pub root_in_world: [f64; 6],
    /// Limits `±continuous_limit_deg` given to `continuous` joints (degrees). Default 360: two
    /// full turns, wide enough that readings which do not wrap at ±180 stay inside.
    pub continuous_limit_deg: f64,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            base_link: None,
            tip_link: None,
            root_in_world: [0.0; 6],
            continuous_limit_deg: 360.0,
        }
    }
}

impl ImportOptions {
    /// Options for the chain from `base_link` to `tip_link`, other fields at their defaults.
    pub fn between(base_link: &str, tip_link: &str) -> ImportOptions {
        ImportOptions {
            base_link: Some(base_link.to_string()),
            tip_link: Some(tip_link.to_string()),
            ..ImportOptions::default()
        }
    }

    /// Checks that the numbers are finite and the continuous range positive.
    pub fn validate(&self) -> Result<(), UrdfError> {
        if self.root_in_world.iter().any(|v| !v.is_finite()) {
            return Err(UrdfError::Options(format!(
                "root_in_world must be finite, got {:?}",
                self.root_in_world
            )));
        }
        if !(self.continuous_limit_deg.is_finite() && self.continuous_limit_deg > 0.0) {
            return Err(UrdfError::Options(format!(
                "continuous_limit_deg must be positive and finite, got {}",
                self.continuous_limit_deg
            )));
        }
        for (what, name) in [("base_link", &self.base_link), ("tip_link", &self.tip_link)] {
            if name.as_deref() == Some("") {
                return Err(UrdfError::Options(format!("{what} is empty")));
            }
        }
        Ok(())
    }
}

/// An imported chain and the URDF names it came with.
#[derive(Clone, Debug)]
pub struct UrdfImport {
    /// The model, named after the URDF's `<robot name>`; joints keep their URDF names.
    pub model: Model,
    /// `n + 2` link names for [`ExportOptions::link_names`]: the base link (or `world` when
    /// `root_in_world` is not zero, for then the first frame is the world, not the base link),
    /// the child link of each moving joint, and the tip link (suffixed `_tip` if it is the last
    /// moving joint's child itself).
    pub link_names: Vec<String>,
    /// Fixed joints folded into link transforms, in chain order.
    pub folded_fixed_joints: Vec<String>,
    /// The URDF link the chain starts from (the root, or `base_link`), whatever `link_names[0]`.
    pub base_link: String,
}

/// Why a URDF (or its scales side file) could not be read or written. Every variant names the
/// file; those about an element carry its 1-based line.
#[derive(Debug, thiserror::Error)]
pub enum UrdfError {
    /// The OS refused the read (the message is in the text; no separate cause, so it is not
    /// printed twice).
    #[error("{file}: cannot read: {message}")]
    Read { file: String, message: String },
    #[error(transparent)]
    Write(#[from] crate::io::IoError),
    #[error("{file}:{line}:{column}: not well-formed XML: {message}")]
    Xml {
        file: String,
        line: u32,
        column: u32,
        message: String,
    },
    /// An element or attribute is missing, not a number, or out of range.
    #[error("{file}:{line}: {element}: {message}")]
    Element {
        file: String,
        line: u32,
        /// Which element and attribute, e.g. `joint "elbow" <origin rpy>`.
        element: String,
        message: String,
    },
    #[error("{file}: no <link name={link:?}> (asked for as the {role})")]
    MissingLink {
        file: String,
        link: String,
        role: &'static str,
    },
    #[error(
        "{file}: tip link {tip:?} is not below base link {base:?} (no serial path from one to the other{hint})"
    )]
    NotConnected {
        file: String,
        base: String,
        tip: String,
        /// Extra advice, e.g. that the two are swapped.
        hint: String,
    },
    #[error("{file}:{line}: joint {joint:?} is part of a cycle of links")]
    Cycle {
        file: String,
        line: u32,
        joint: String,
    },
    #[error(
        "{file}:{line}: joint {joint:?} has type {kind:?}, which kincal does not support in a serial chain (use revolute, continuous, prismatic or fixed)"
    )]
    UnsupportedJoint {
        file: String,
        line: u32,
        joint: String,
        kind: String,
    },
    #[error(
        "{file}:{line}: joint {joint:?} mimics joint {mimicked:?}; kincal needs one independent reading per moving joint, so mimic joints cannot be on the chain"
    )]
    Mimic {
        file: String,
        line: u32,
        joint: String,
        mimicked: String,
    },
    #[error("{file}: no moving joint between {base:?} and {tip:?}")]
    NoMovingJoint {
        file: String,
        base: String,
        tip: String,
    },
    /// Base or tip not given and not unique.
    #[error("{file}: {message}")]
    Ambiguous { file: String, message: String },
    #[error("invalid options: {0}")]
    Options(String),
    #[error("{file}: {source}")]
    Model { file: String, source: ModelError },
    /// A source URDF whose chain is not the model's.
    #[error("{file}: {message}")]
    Mismatch { file: String, message: String },
}

// ---------------------------------------------------------------------------------------------
// Import

#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum UrdfJointType {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
    Floating,
    Planar,
}

/// One `<joint>` as written, lengths already in mm.
#[derive(Clone, Debug)]
pub(crate) struct UrdfJoint {
    pub(crate) name: String,
    type_name: String,
    pub(crate) kind: UrdfJointType,
    line: u32,
    parent: String,
    child: String,
    pub(crate) parent_from_joint: Pose,
    /// Unit axis in the joint frame.
    pub(crate) axis: Vector3<f64>,
    /// `(lower, upper)` in URDF units (rad or m).
    limit: Option<(f64, f64)>,
    mimic: Option<String>,
}

/// A file's text: an OS error as [`UrdfError::Read`], text that is not UTF-8 as the shared
/// decoder's error naming the line ([`crate::io::decode_text`]).
fn read_urdf_text(path: &Path) -> Result<String, UrdfError> {
    let bytes = std::fs::read(path).map_err(|e| UrdfError::Read {
        file: path.display().to_string(),
        message: e.to_string(),
    })?;
    Ok(crate::io::decode_text(&bytes, path)?)
}

/// An import with the URDF joints of its path (fixed ones included), base to tip.
pub(crate) struct ParsedChain {
    pub(crate) import: UrdfImport,
    pub(crate) path: Vec<UrdfJoint>,
}

/// Reads a URDF file; see [`parse_urdf`].
pub fn read_urdf(path: &Path, options: &ImportOptions) -> Result<UrdfImport, UrdfError> {
    let file = path.display().to_string();
    let text = read_urdf_text(path)?;
    parse_urdf(&text, &file, options)
}

/// Parses URDF `text` (`file` names it in errors) and imports the chain `options` selects.
pub fn parse_urdf(
    text: &str,
    file: &str,
    options: &ImportOptions,
) -> Result<UrdfImport, UrdfError> {
    parse_chain(text, file, options).map(|c| c.import)
}

/// [`parse_urdf`], keeping the URDF joints of the path.
pub(crate) fn parse_chain(
    text: &str,
    file: &str,
    options: &ImportOptions,
) -> Result<ParsedChain, UrdfError> {
    options.validate()?;
    let doc = roxmltree::Document::parse(text).map_err(|e| {
        let pos = e.pos();
        UrdfError::Xml {
            file: file.to_string(),
            line: pos.row,
            column: pos.col,
            message: e.to_string(),
        }
    })?;
    let p = Parser::new(file, &doc);
    let robot = doc.root_element();
    if robot.tag_name().name() != "robot" {
        return Err(p.element_error(
            robot,
            format!("<{}>", robot.tag_name().name()),
            "the root element must be <robot>".into(),
        ));
    }
    let robot_name = robot.attribute("name").unwrap_or("robot").to_string();

    // Links: name -> line, in file order.
    let mut links: HashMap<String, u32> = HashMap::new();
    let mut link_order = Vec::new();
    for node in robot.children().filter(|n| n.has_tag_name("link")) {
        let name = p.required_attr(node, "name", "<link>")?;
        if let Some(first) = links.insert(name.to_string(), p.line(node)) {
            return Err(p.element_error(
                node,
                format!("<link name={name:?}>"),
                format!("a link of this name is already defined on line {first}"),
            ));
        }
        link_order.push(name.to_string());
    }

    let mut joints: Vec<UrdfJoint> = Vec::new();
    let mut joint_lines: HashMap<String, u32> = HashMap::new();
    // child link -> index of the joint it hangs from.
    let mut parent_joint_of: HashMap<String, usize> = HashMap::new();
    for node in robot.children().filter(|n| n.has_tag_name("joint")) {
        let joint = p.joint(node, &links)?;
        if let Some(first) = joint_lines.insert(joint.name.clone(), joint.line) {
            return Err(p.element_error(
                node,
                format!("<joint name={:?}>", joint.name),
                format!("a joint of this name is already defined on line {first}"),
            ));
        }
        if let Some(&other) = parent_joint_of.get(&joint.child) {
            let child_node = node.children().find(|c| c.has_tag_name("child"));
            return Err(p.element_error(
                child_node.unwrap_or(node),
                format!("joint {:?} <child link>", joint.name),
                format!(
                    "link {:?} is already the child of joint {:?} (line {}); a URDF is a tree",
                    joint.child, joints[other].name, joints[other].line
                ),
            ));
        }
        parent_joint_of.insert(joint.child.clone(), joints.len());
        joints.push(joint);
    }

    let base = match &options.base_link {
        Some(b) => {
            if !links.contains_key(b) {
                return Err(UrdfError::MissingLink {
                    file: file.into(),
                    link: b.clone(),
                    role: "base link",
                });
            }
            b.clone()
        }
        None => {
            let roots: Vec<&String> = link_order
                .iter()
                .filter(|l| !parent_joint_of.contains_key(*l))
                .collect();
            match roots.as_slice() {
                [one] => (*one).clone(),
                [] => {
                    return Err(UrdfError::Ambiguous {
                        file: file.into(),
                        message:
                            "no root link (every link is some joint's child); name the base link"
                                .into(),
                    });
                }
                many => {
                    return Err(UrdfError::Ambiguous {
                        file: file.into(),
                        message: format!("several root links {many:?}; name the base link"),
                    });
                }
            }
        }
    };
    let tip = match &options.tip_link {
        Some(t) => {
            if !links.contains_key(t) {
                return Err(UrdfError::MissingLink {
                    file: file.into(),
                    link: t.clone(),
                    role: "tip link",
                });
            }
            t.clone()
        }
        None => unique_leaf_below(file, &base, &link_order, &joints)?,
    };

    // Walk up from the tip: each link has at most one parent joint, so the path is unique.
    let mut path = Vec::new();
    let mut on_path = std::collections::HashSet::new();
    let mut link = tip.clone();
    while link != base {
        let Some(&j) = parent_joint_of.get(&link) else {
            let hint = if path_exists(&tip, &base, &parent_joint_of, &joints) {
                format!("; {tip:?} is above {base:?}: swap base and tip")
            } else {
                String::new()
            };
            return Err(UrdfError::NotConnected {
                file: file.into(),
                base,
                tip,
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

    let import = build_model(
        file,
        &robot_name,
        &base,
        &tip,
        path.iter().map(|&j| &joints[j]),
        options,
    )?;
    Ok(ParsedChain {
        import,
        path: path.iter().map(|&j| joints[j].clone()).collect(),
    })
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

fn build_model<'j>(
    file: &str,
    robot_name: &str,
    base: &str,
    tip: &str,
    path: impl Iterator<Item = &'j UrdfJoint>,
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
        if let Some(m) = &j.mimic {
            return Err(UrdfError::Mimic {
                file: file.into(),
                line: j.line,
                joint: j.name.clone(),
                mimicked: m.clone(),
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
    let model = Model::try_new(robot_name, joints, params).map_err(|source| UrdfError::Model {
        file: file.into(),
        source,
    })?;
    Ok(UrdfImport {
        model,
        link_names,
        folded_fixed_joints: folded,
        base_link: base.to_string(),
    })
}

struct Parser<'a> {
    file: &'a str,
    /// Byte offsets of the line starts: a line number is a binary search, not a scan from the
    /// top of the file (which made the import quadratic in the number of elements).
    line_starts: Vec<usize>,
}

impl<'a> Parser<'a> {
    fn new(file: &'a str, doc: &roxmltree::Document) -> Self {
        let text = doc.input_text();
        let line_starts = std::iter::once(0)
            .chain(text.match_indices('\n').map(|(i, _)| i + 1))
            .collect();
        Parser { file, line_starts }
    }

    /// The 1-based line of byte offset `pos`.
    fn line_at(&self, pos: usize) -> u32 {
        self.line_starts.partition_point(|&start| start <= pos) as u32
    }

    fn line(&self, node: roxmltree::Node) -> u32 {
        self.line_at(node.range().start)
    }

    fn element_error(&self, node: roxmltree::Node, element: String, message: String) -> UrdfError {
        UrdfError::Element {
            file: self.file.to_string(),
            line: self.line(node),
            element,
            message,
        }
    }

    fn attr_error(
        &self,
        node: roxmltree::Node,
        attr: &str,
        element: String,
        message: String,
    ) -> UrdfError {
        let line = node
            .attribute_node(attr)
            .map(|a| self.line_at(a.range().start))
            .unwrap_or_else(|| self.line(node));
        UrdfError::Element {
            file: self.file.to_string(),
            line,
            element,
            message,
        }
    }

    fn required_attr<'n, 'input>(
        &self,
        node: roxmltree::Node<'n, 'input>,
        attr: &str,
        context: &str,
    ) -> Result<&'n str, UrdfError> {
        match node.attribute(attr) {
            Some(v) if !v.trim().is_empty() => Ok(v),
            _ => Err(self.element_error(
                node,
                format!("{context} attribute {attr}"),
                "missing or empty".into(),
            )),
        }
    }

    /// Numbers of attribute `attr` (whitespace separated, exactly `N`), or `default` if absent.
    fn numbers<const N: usize>(
        &self,
        node: roxmltree::Node,
        attr: &str,
        context: &str,
        default: Option<[f64; N]>,
    ) -> Result<[f64; N], UrdfError> {
        let what = || format!("{context} attribute {attr}");
        let Some(text) = node.attribute(attr) else {
            return default.ok_or_else(|| self.element_error(node, what(), "missing".into()));
        };
        let mut out = [0.0; N];
        let mut count = 0;
        for token in text.split_whitespace() {
            if count == N {
                return Err(self.attr_error(
                    node,
                    attr,
                    what(),
                    format!("{text:?}: expected {N} number(s), got more"),
                ));
            }
            let v: f64 = token.parse().map_err(|_| {
                self.attr_error(node, attr, what(), format!("{token:?} is not a number"))
            })?;
            if !v.is_finite() {
                return Err(self.attr_error(
                    node,
                    attr,
                    what(),
                    format!("{token:?} is not finite"),
                ));
            }
            out[count] = v;
            count += 1;
        }
        if count != N {
            return Err(self.attr_error(
                node,
                attr,
                what(),
                format!("{text:?}: expected {N} number(s), got {count}"),
            ));
        }
        Ok(out)
    }

    fn child<'n, 'input>(
        &self,
        node: roxmltree::Node<'n, 'input>,
        tag: &str,
    ) -> Option<roxmltree::Node<'n, 'input>> {
        node.children().find(|c| c.has_tag_name(tag))
    }

    fn joint(
        &self,
        node: roxmltree::Node,
        links: &HashMap<String, u32>,
    ) -> Result<UrdfJoint, UrdfError> {
        let name = self.required_attr(node, "name", "<joint>")?.to_string();
        let ctx = |tag: &str| format!("joint {name:?} <{tag}>");
        let type_name = self.required_attr(node, "type", &ctx("joint"))?.to_string();
        let kind = match type_name.as_str() {
            "revolute" => UrdfJointType::Revolute,
            "continuous" => UrdfJointType::Continuous,
            "prismatic" => UrdfJointType::Prismatic,
            "fixed" => UrdfJointType::Fixed,
            "floating" => UrdfJointType::Floating,
            "planar" => UrdfJointType::Planar,
            other => {
                return Err(self.attr_error(
                    node,
                    "type",
                    format!("{} attribute type", ctx("joint")),
                    format!("unknown joint type {other:?} (URDF has revolute, continuous, prismatic, fixed, floating, planar)"),
                ));
            }
        };
        let mut ends = [String::new(), String::new()];
        for (end, tag) in ends.iter_mut().zip(["parent", "child"]) {
            let Some(n) = self.child(node, tag) else {
                return Err(self.element_error(node, ctx(tag), "missing".into()));
            };
            let link = self.required_attr(n, "link", &ctx(tag))?;
            if !links.contains_key(link) {
                return Err(self.attr_error(
                    n,
                    "link",
                    format!("{} attribute link", ctx(tag)),
                    format!("no <link name={link:?}> in this file"),
                ));
            }
            *end = link.to_string();
        }
        let [parent, child] = ends;
        let (xyz_m, rpy) = match self.child(node, "origin") {
            Some(o) => (
                self.numbers::<3>(o, "xyz", &ctx("origin"), Some([0.0; 3]))?,
                self.numbers::<3>(o, "rpy", &ctx("origin"), Some([0.0; 3]))?,
            ),
            None => ([0.0; 3], [0.0; 3]),
        };
        let parent_from_joint = Pose {
            rotation: rot_z(rpy[2])
                * crate::model::kinematics::rot_y(rpy[1])
                * crate::model::kinematics::rot_x(rpy[0]),
            translation_mm: Vector3::from(xyz_m) * MM_PER_M,
        };
        let axis = match self.child(node, "axis") {
            Some(a) => {
                let v = Vector3::from(self.numbers::<3>(
                    a,
                    "xyz",
                    &ctx("axis"),
                    Some([1.0, 0.0, 0.0]),
                )?);
                let norm = v.norm();
                if norm <= 1e-9 {
                    return Err(self.attr_error(
                        a,
                        "xyz",
                        format!("{} attribute xyz", ctx("axis")),
                        "the axis is zero".into(),
                    ));
                }
                v / norm
            }
            // URDF's default axis.
            None => Vector3::x(),
        };
        let limit = match self.child(node, "limit") {
            Some(l) => {
                let [lower] = self.numbers::<1>(l, "lower", &ctx("limit"), Some([0.0]))?;
                let [upper] = self.numbers::<1>(l, "upper", &ctx("limit"), Some([0.0]))?;
                if lower > upper && kind != UrdfJointType::Continuous {
                    return Err(self.element_error(
                        l,
                        ctx("limit"),
                        format!("lower {lower} is above upper {upper}"),
                    ));
                }
                Some((lower, upper))
            }
            None => None,
        };
        if limit.is_none() && matches!(kind, UrdfJointType::Revolute | UrdfJointType::Prismatic) {
            return Err(self.element_error(
                node,
                ctx("limit"),
                format!("a {type_name} joint needs a <limit> element (URDF requires it)"),
            ));
        }
        let mimic = match self.child(node, "mimic") {
            Some(m) => Some(self.required_attr(m, "joint", &ctx("mimic"))?.to_string()),
            None => None,
        };
        Ok(UrdfJoint {
            name,
            type_name,
            kind,
            line: self.line(node),
            parent,
            child,
            parent_from_joint,
            axis,
            limit,
            mimic,
        })
    }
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
