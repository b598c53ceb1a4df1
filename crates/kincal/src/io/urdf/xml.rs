//! Reading a URDF document: its links and joints as written, with file lines for errors.

use std::collections::HashMap;

use nalgebra::Vector3;

use super::options::{MM_PER_M, UrdfError};
use crate::model::kinematics::{Pose, rot_z};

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

/// A URDF's links and joints as written.
pub(crate) struct UrdfTree {
    pub(crate) robot_name: String,
    /// Link name -> line.
    pub(crate) links: HashMap<String, u32>,
    /// Link names in file order.
    pub(crate) link_order: Vec<String>,
    pub(crate) joints: Vec<UrdfJoint>,
    /// Child link -> index of the joint it hangs from.
    pub(crate) parent_joint_of: HashMap<String, usize>,
}

/// Parses the document and reads every link and joint (well-formed, names unique, a tree).
pub(crate) fn read_tree(text: &str, file: &str) -> Result<UrdfTree, UrdfError> {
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

    Ok(UrdfTree {
        robot_name,
        links,
        link_order,
        joints,
        parent_joint_of,
    })
}

/// One `<joint>` as written, lengths already in mm.
#[derive(Clone, Debug)]
pub(crate) struct UrdfJoint {
    pub(crate) name: String,
    pub(crate) type_name: String,
    pub(crate) kind: UrdfJointType,
    pub(crate) line: u32,
    pub(crate) parent: String,
    pub(crate) child: String,
    pub(crate) parent_from_joint: Pose,
    /// Unit axis in the joint frame; zero where the file's is (URDF's fixed and floating joints
    /// do not use theirs, so only a moving joint of the chain is refused for it).
    pub(crate) axis: Vector3<f64>,
    /// The line of the axis' `xyz` (of the joint without one).
    pub(crate) axis_line: u32,
    /// `(lower, upper)` in URDF units (rad or m).
    pub(crate) limit: Option<(f64, f64)>,
    pub(crate) mimic: Option<UrdfMimic>,
}

/// A `<mimic joint multiplier offset>` as written (offset in rad or m).
#[derive(Clone, Debug)]
pub(crate) struct UrdfMimic {
    pub(crate) joint: String,
    pub(crate) multiplier: f64,
    pub(crate) offset: f64,
    pub(crate) line: u32,
}

/// Reads elements, naming the file and line in its errors.
pub(crate) struct Parser<'a> {
    file: &'a str,
    /// Byte offsets of the line starts: a line number is a binary search, not a scan from the
    /// top of the file (which made the import quadratic in the number of elements).
    line_starts: Vec<usize>,
}

impl<'a> Parser<'a> {
    pub(crate) fn new(file: &'a str, doc: &roxmltree::Document) -> Self {
        let text = doc.input_text();
        let line_starts = std::iter::once(0)
            .chain(text.match_indices('\n').map(|(i, _)| i + 1))
            .collect();
        Parser { file, line_starts }
    }

    /// The 1-based line of byte offset `pos`.
    pub(crate) fn line_at(&self, pos: usize) -> u32 {
        self.line_starts.partition_point(|&start| start <= pos) as u32
    }

    pub(crate) fn line(&self, node: roxmltree::Node) -> u32 {
        self.line_at(node.range().start)
    }

    pub(crate) fn element_error(
        &self,
        node: roxmltree::Node,
        element: String,
        message: String,
    ) -> UrdfError {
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
        UrdfError::Element {
            file: self.file.to_string(),
            line: self.attr_line(node, attr),
            element,
            message,
        }
    }

    /// The line of `node`'s attribute `attr`, or of `node` without it.
    fn attr_line(&self, node: roxmltree::Node, attr: &str) -> u32 {
        node.attribute_node(attr)
            .map_or_else(|| self.line(node), |a| self.line_at(a.range().start))
    }

    pub(crate) fn required_attr<'n, 'input>(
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

    /// A `<mimic joint multiplier offset>` element (URDF's defaults 1 and 0).
    fn mimic(&self, m: roxmltree::Node, context: &str) -> Result<UrdfMimic, UrdfError> {
        let [multiplier] = self.numbers::<1>(m, "multiplier", context, Some([1.0]))?;
        let [offset] = self.numbers::<1>(m, "offset", context, Some([0.0]))?;
        Ok(UrdfMimic {
            joint: self.required_attr(m, "joint", context)?.to_string(),
            multiplier,
            offset,
            line: self.line(m),
        })
    }

    pub(crate) fn joint(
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
        let (axis, axis_line) = match self.child(node, "axis") {
            Some(a) => {
                let v = Vector3::from(self.numbers::<3>(
                    a,
                    "xyz",
                    &ctx("axis"),
                    Some([1.0, 0.0, 0.0]),
                )?);
                let norm = v.norm();
                let unit = if norm > 1e-9 {
                    v / norm
                } else {
                    Vector3::zeros()
                };
                (unit, self.attr_line(a, "xyz"))
            }
            // URDF's default axis.
            None => (Vector3::x(), self.line(node)),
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
            Some(m) => Some(self.mimic(m, &ctx("mimic"))?),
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
            axis_line,
            limit,
            mimic,
        })
    }
}
