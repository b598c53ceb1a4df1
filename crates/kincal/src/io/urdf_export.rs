//! URDF export: a model as a complete URDF ([`urdf_string`], [`write_urdf`]), or a source URDF
//! with the chain's joint origins replaced (see [`super::urdf_patch`]).
//!
//! The written URDF's forward kinematics equals the model's with every encoder scale 1. Encoder
//! offsets are folded into the joint origins (`origin = L_i * Rz(offset_i)`, or
//! `* Trans(0, 0, offset_i)` for a prismatic joint), so that the URDF joint at position `q` sits
//! where our joint is at reading `q`.
//!
//! **Encoder scales have no URDF field.** They are written twice: in an XML comment at the top of
//! the URDF (for people) and in a side file `<stem>.scales.toml` next to it
//! ([`super::scales_toml`]; for machines). A consumer that ignores them gets the robot with
//! every scale 1; [`check_export`] says how far that robot is from the model.
//!
//! **Mimic joints** are written with `<mimic joint multiplier offset>` in rad or m. A URDF mimic
//! follows its master's position, which is the master's joint value less its encoder offset
//! (folded into the master's origin) and, for a reader that applies the side file, `scale *
//! q`: so the multiplier is `scale_mimic * multiplier` and the offset
//! `scale_mimic * (multiplier * offset_master + offset)` (unit-converted), and the mimic's own
//! encoder offset goes into its
//! origin as for any joint. This is exact: a mimic joint's scale is carried by the URDF itself
//! and is not in the side file.
//!
//! Joint limits are written on the URDF joint position, i.e. on the reading `q` (in rad or m);
//! `effort` and `velocity` are placeholders ([`DEFAULT_EFFORT`], [`DEFAULT_VELOCITY`]), for
//! kincal knows no dynamics. Links carry no geometry or inertia.
//!
//! Export names: the model's joint names for the moving joints; links `link_0 .. link_n` and
//! `tool` (joined to `link_n` by the fixed joint `tool_joint`), or the names an import recorded
//! ([`UrdfImport::link_names`]). `link_0` is the model's world frame.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use rand::RngExt;
use serde::Serialize;

use super::scales_toml::{joint_scales, scales_path, scales_toml_string};
use super::urdf::{MM_PER_M, UrdfError, UrdfImport};
use crate::model::kinematics::{Chain, DEG, Pose, Workspace, forward_kinematics, rot_z};
use crate::model::{JointKind, JointParam, Model, ParamKind};

/// How to write a URDF.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExportOptions {
    /// `<robot name>`. Default `None`: the model's name.
    pub robot_name: Option<String>,
    /// `n + 2` link names: the world frame, the frame after each joint, the tool. Default `None`:
    /// `link_0 .. link_n`, `tool`.
    pub link_names: Option<Vec<String>>,
    /// `<limit effort>` of every joint (N m or N), for consumers that need one; kincal knows no
    /// dynamics. Default `None`: [`DEFAULT_EFFORT`].
    pub effort: Option<f64>,
    /// `<limit velocity>` of every joint (rad/s or m/s). Default `None`: [`DEFAULT_VELOCITY`].
    pub velocity: Option<f64>,
}

/// The `<limit effort>` written when none is given: a placeholder, large enough that no planner
/// or controller clips on it.
pub const DEFAULT_EFFORT: f64 = 1000.0;
/// The `<limit velocity>` written when none is given (rad/s or m/s): a placeholder of 180 deg/s.
pub const DEFAULT_VELOCITY: f64 = std::f64::consts::PI;

impl ExportOptions {
    /// The options that give an imported robot its URDF names back.
    pub fn from_import(import: &UrdfImport) -> ExportOptions {
        ExportOptions {
            robot_name: Some(import.model.name().to_string()),
            link_names: Some(import.link_names.clone()),
            ..ExportOptions::default()
        }
    }

    /// The link names [`urdf_string`] writes for `model`.
    pub fn names(&self, model: &Model) -> Vec<String> {
        match &self.link_names {
            Some(names) => names.clone(),
            None => (0..=model.n_joints())
                .map(|i| format!("link_{i}"))
                .chain(["tool".to_string()])
                .collect(),
        }
    }

    /// How to read the written chain back: from the first link to the tool link.
    pub fn read_back(&self, model: &Model) -> super::urdf::ImportOptions {
        let names = self.names(model);
        super::urdf::ImportOptions::between(&names[0], &names[names.len() - 1])
    }

    /// Checks the names against `model`: `n + 2`, non-empty and distinct.
    pub fn validate(&self, model: &Model) -> Result<(), UrdfError> {
        if let Some(names) = &self.link_names {
            let want = model.n_joints() + 2;
            if names.len() != want {
                return Err(UrdfError::Options(format!(
                    "link_names: expected {want} names for {} joints, got {}",
                    model.n_joints(),
                    names.len()
                )));
            }
            for (i, name) in names.iter().enumerate() {
                if name.is_empty() || names[..i].contains(name) {
                    return Err(UrdfError::Options(format!(
                        "link_names: name {i} ({name:?}) is empty or repeated"
                    )));
                }
            }
        }
        for (what, v) in [("effort", self.effort), ("velocity", self.velocity)] {
            if v.is_some_and(|v| !(v.is_finite() && v > 0.0)) {
                return Err(UrdfError::Options(format!(
                    "{what} must be positive and finite"
                )));
            }
        }
        if self.robot_name.as_deref() == Some("") {
            return Err(UrdfError::Options("robot_name is empty".into()));
        }
        Ok(())
    }
}

/// The URDF text of `model` (see the module docs for what is folded where).
pub fn urdf_string(model: &Model, options: &ExportOptions) -> Result<String, UrdfError> {
    options.validate(model)?;
    let n = model.n_joints();
    let names = options.names(model);
    let robot = options.robot_name.as_deref().unwrap_or(model.name());
    let robot = if robot.is_empty() { "robot" } else { robot };
    // XML 1.0 cannot carry control characters, escaped or not.
    let joint_names = model.joints().iter().map(|j| &j.name);
    for name in names.iter().chain(joint_names).chain([&robot.to_string()]) {
        if name.chars().any(char::is_control) {
            return Err(UrdfError::Options(format!(
                "name {name:?} has control characters, which XML cannot hold"
            )));
        }
    }

    let mut out = String::new();
    out.push_str("<?xml version=\"1.0\" encoding=\"utf-8\"?>\n");
    out.push_str("<!-- Written by kincal. Lengths in metres, angles in radians. -->\n");
    out.push_str(
        "<!-- kincal encoder scales (no URDF field): the true joint value is scale * (URDF joint\n     \
         position). A consumer that ignores them gets the robot with every scale 1. Machine-readable\n     \
         copy: the .scales.toml file next to this one.\n",
    );
    for s in joint_scales(model) {
        let _ = writeln!(out, "     {} scale = {}", comment_safe(&s.name), s.scale);
    }
    out.push_str("-->\n");
    let _ = writeln!(out, "<robot name=\"{}\">", xml_escape(robot));
    for name in &names {
        let _ = writeln!(out, "  <link name=\"{}\"/>", xml_escape(name));
    }
    for (j, joint) in model.joints().iter().enumerate() {
        // The encoder offset is folded: the URDF joint at position q is our joint at reading q.
        let origin = joint_origin(model, j);
        let (type_name, to_urdf) = match joint.kind {
            JointKind::Revolute => ("revolute", DEG),
            JointKind::Prismatic => ("prismatic", 1.0 / MM_PER_M),
        };
        let _ = writeln!(
            out,
            "  <joint name=\"{}\" type=\"{type_name}\">",
            xml_escape(&joint.name)
        );
        let _ = writeln!(out, "    <parent link=\"{}\"/>", xml_escape(&names[j]));
        let _ = writeln!(out, "    <child link=\"{}\"/>", xml_escape(&names[j + 1]));
        let _ = writeln!(out, "    {}", origin_element(&origin));
        out.push_str("    <axis xyz=\"0 0 1\"/>\n");
        // kincal knows no dynamics: effort and velocity are placeholders.
        let (mut lower, mut upper) = joint.finite_limits();
        if let Some(m) = urdf_mimic(model, j) {
            let _ = writeln!(
                out,
                "    <mimic joint=\"{}\" multiplier=\"{}\" offset=\"{}\"/>",
                xml_escape(&model.joints()[m.master].name),
                m.multiplier,
                m.offset
            );
            // The URDF position is the reading times the folded scale.
            let scale = joint_scale(model, j);
            (lower, upper) = (lower * scale, upper * scale);
            if lower > upper {
                (lower, upper) = (upper, lower);
            }
        }
        let _ = writeln!(
            out,
            "    <limit lower=\"{}\" upper=\"{}\" effort=\"{}\" velocity=\"{}\"/>",
            lower * to_urdf,
            upper * to_urdf,
            options.effort.unwrap_or(DEFAULT_EFFORT),
            options.velocity.unwrap_or(DEFAULT_VELOCITY)
        );
        out.push_str("  </joint>\n");
    }
    let tool = Pose::from_link_params(&model.link_params(n));
    out.push_str("  <joint name=\"tool_joint\" type=\"fixed\">\n");
    let _ = writeln!(out, "    <parent link=\"{}\"/>", xml_escape(&names[n]));
    let _ = writeln!(out, "    <child link=\"{}\"/>", xml_escape(&names[n + 1]));
    let _ = writeln!(out, "    {}", origin_element(&tool));
    out.push_str("  </joint>\n</robot>\n");
    Ok(out)
}

/// `<origin xyz rpy>` of a pose: metres, radians, shortest round-trip decimals.
pub(crate) fn origin_element(pose: &Pose) -> String {
    let (xyz, rpy) = origin_attributes(pose);
    format!("<origin xyz=\"{xyz}\" rpy=\"{rpy}\"/>")
}

/// The `xyz` (m) and `rpy` (rad) attribute values of a pose, shortest round-trip decimals.
pub(crate) fn origin_attributes(pose: &Pose) -> (String, String) {
    let (a, b, g) = crate::model::kinematics::zyx_deg_from_rotation(&pose.rotation);
    let (alpha, beta, gamma) = (a * DEG, b * DEG, g * DEG);
    let t = pose.translation_mm / MM_PER_M;
    (
        format!("{} {} {}", t.x, t.y, t.z),
        format!("{gamma} {beta} {alpha}"),
    )
}

/// The files [`write_urdf`] wrote.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ExportedFiles {
    pub urdf: PathBuf,
    pub scales: PathBuf,
}

/// Writes `model` as URDF to `urdf_path` and its encoder scales to [`scales_path`]`(urdf_path)`,
/// each atomically (a temporary file in the same directory, then a rename).
pub fn write_urdf(
    model: &Model,
    urdf_path: &Path,
    options: &ExportOptions,
) -> Result<ExportedFiles, UrdfError> {
    let text = urdf_string(model, options)?;
    let scales = scales_path(urdf_path);
    let scales_text = scales_toml_string(model);
    crate::io::write_all_atomic(&[
        (urdf_path, text.as_bytes()),
        (scales.as_path(), scales_text.as_bytes()),
    ])?;
    Ok(ExportedFiles {
        urdf: urdf_path.to_path_buf(),
        scales,
    })
}

pub(crate) fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// XML comments may not contain `--`.
pub(crate) fn comment_safe(s: &str) -> String {
    s.replace("--", "- -")
}

/// End-point position difference of two models of one chain over the first one's joint ranges.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FkDifference {
    /// Random configurations inside the joint limits (uniform, seeded).
    pub samples: usize,
    pub rms_mm: f64,
    pub max_mm: f64,
}

/// The [`FkDifference`] of `a` and `b` (same joints) over `samples` readings drawn with `seed`.
pub fn fk_difference(a: &Model, b: &Model, samples: usize, seed: u64) -> FkDifference {
    let (chain_a, chain_b) = (Chain::new(a), Chain::new(b));
    let (mut ws_a, mut ws_b) = (Workspace::new(&chain_a), Workspace::new(&chain_b));
    let mut rng = crate::random::rng_from_seed(seed);
    let (mut sum_sq, mut max_mm) = (0.0, 0.0f64);
    let mut q = vec![0.0; a.n_readings()];
    for _ in 0..samples {
        for (qj, joint) in q.iter_mut().zip(a.reading_joints()) {
            let (lo, hi) = joint.finite_limits();
            *qj = if hi > lo {
                rng.random_range(lo..=hi)
            } else {
                lo
            };
        }
        let pa = forward_kinematics(&chain_a, &mut ws_a, &q).translation_mm;
        let pb = forward_kinematics(&chain_b, &mut ws_b, &q).translation_mm;
        let e = (pa - pb).norm();
        sum_sq += e * e;
        max_mm = max_mm.max(e);
    }
    FkDifference {
        samples,
        rms_mm: if samples == 0 {
            0.0
        } else {
            (sum_sq / samples as f64).sqrt()
        },
        max_mm,
    }
}

/// `model` with every actuated joint's encoder scale 1: what a reader that ignores the scales
/// sees (a mimic joint's scale is in its URDF multiplier, so it stays).
pub fn with_unit_scales(model: &Model) -> Model {
    let mut unit = model.clone();
    for j in model.actuated().iter().copied() {
        unit.set_param(
            ParamKind::Joint {
                joint: j,
                which: JointParam::Scale,
            },
            1.0,
        );
    }
    unit
}

/// What an exported file does to the model: its FK read back the way a standard URDF reader
/// reads it (scales ignored), against the model's.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ExportCheck {
    pub read_back: FkDifference,
    /// Whether every encoder scale is 1 (then only rounding separates the two).
    pub scales_all_one: bool,
}

/// Reads the exported URDF `text` back (the chain `options` selects, without scales) and
/// compares its FK with `model`'s over 2000 seeded configurations.
pub fn check_export(
    model: &Model,
    text: &str,
    file: &str,
    options: &super::urdf::ImportOptions,
) -> Result<ExportCheck, UrdfError> {
    let back = super::urdf::parse_urdf(text, file, options)?.model;
    Ok(ExportCheck {
        read_back: fk_difference(model, &back, 2000, 1),
        scales_all_one: with_unit_scales(model).params() == model.params(),
    })
}

fn joint_scale(model: &Model, j: usize) -> f64 {
    model.param(ParamKind::Joint {
        joint: j,
        which: JointParam::Scale,
    })
}

/// URDF units (rad or m) per reading unit of a joint kind.
fn to_urdf_unit(kind: JointKind) -> f64 {
    match kind {
        JointKind::Revolute => DEG,
        JointKind::Prismatic => 1.0 / MM_PER_M,
    }
}

/// Joint `j`'s `<mimic>` in URDF units (multiplier rad or m per rad or m, offset rad or m), its
/// encoder scale and its master's encoder offset folded in; `None` for an actuated joint.
pub(crate) fn urdf_mimic(model: &Model, j: usize) -> Option<crate::model::Mimic> {
    let m = model.mimic(j)?;
    let scale = joint_scale(model, j);
    let master_offset = model.param(ParamKind::Joint {
        joint: m.master,
        which: JointParam::Offset,
    });
    let to_mimic = to_urdf_unit(model.joints()[j].kind);
    let to_master = to_urdf_unit(model.joints()[m.master].kind);
    Some(crate::model::Mimic {
        master: m.master,
        multiplier: scale * m.multiplier * to_mimic / to_master,
        offset: scale * (m.multiplier * master_offset + m.offset) * to_mimic,
    })
}

/// The URDF origin of moving joint `j`: its link with the encoder offset folded in.
pub(crate) fn joint_origin(model: &Model, j: usize) -> Pose {
    let offset = model.param(ParamKind::Joint {
        joint: j,
        which: JointParam::Offset,
    });
    let link = Pose::from_link_params(&model.link_params(j));
    match model.joints()[j].kind {
        JointKind::Revolute => Pose {
            rotation: link.rotation * rot_z(offset * DEG),
            translation_mm: link.translation_mm,
        },
        JointKind::Prismatic => Pose {
            rotation: link.rotation,
            translation_mm: link.translation_mm + link.rotation * Vector3::z() * offset,
        },
    }
}
