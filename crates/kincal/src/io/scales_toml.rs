//! The encoder scales side file of an exported URDF (`robot.urdf` -> `robot.scales.toml`): URDF
//! has no field for an encoder scale, so kincal writes them here, one `[[joint]]` table each:
//!
//! ```toml
//! [[joint]]
//! name = "shoulder_pan_joint"
//! scale = 1.0002
//! ```
//!
//! The true joint value is `scale * q` (the URDF joint position). Documented in
//! `docs/formats.md`.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::toml_doc::{Doc, Section};
use super::{IoError, IoErrorKind, fmt_f64, read_text};
use crate::model::{JointParam, Model, ParamKind};

/// One joint's encoder scale, as the side file stores it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JointScale {
    pub name: String,
    pub scale: f64,
}

/// Every actuated joint's encoder scale, in chain order. A mimic joint's scale is not listed:
/// the URDF carries it exactly, in its `<mimic multiplier offset>` ([`super::urdf_export`]).
pub fn joint_scales(model: &Model) -> Vec<JointScale> {
    model
        .joints()
        .iter()
        .enumerate()
        .filter(|(j, _)| model.mimic(*j).is_none())
        .map(|(j, joint)| JointScale {
            name: joint.name.clone(),
            scale: model.param(ParamKind::Joint {
                joint: j,
                which: JointParam::Scale,
            }),
        })
        .collect()
}

/// The side file's text for `model` (shortest round-trip numbers).
pub fn scales_toml_string(model: &Model) -> String {
    let mut out = String::from(
        "# kincal encoder scales for the URDF next to this file (URDF has no field for them).\n\
         # The true joint value is scale * (URDF joint position).\n",
    );
    for s in joint_scales(model) {
        out.push_str(&format!(
            "\n[[joint]]\nname = {}\nscale = {}\n",
            super::model_toml::quote(&s.name),
            fmt_f64(s.scale)
        ));
    }
    out
}

/// The side file that goes with URDF file `urdf_path`: `robot.urdf` -> `robot.scales.toml`.
pub fn scales_path(urdf_path: &Path) -> PathBuf {
    let stem = urdf_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "robot".into());
    urdf_path.with_file_name(format!("{stem}.scales.toml"))
}

/// Parses a scales side file (`path` names it in errors).
pub fn parse_scales(text: &str, path: &Path) -> Result<Vec<JointScale>, IoError> {
    let (doc, root) = Doc::parse(text, path)?;
    let top = Section::new(&doc, (root.get_ref(), 0), None);
    top.check_keys(&["joint"], |_| None)?;
    let mut out = Vec::new();
    for (k, &table) in top.tables("joint")?.iter().enumerate() {
        let sec = Section::new(&doc, table, Some(format!("joint {}", k + 1)));
        sec.check_keys(&["name", "scale"], |_| None)?;
        let name = match sec.str_opt("name")? {
            None => return Err(sec.missing("name")),
            Some((s, _)) => s.to_string(),
        };
        let (scale, span) = sec.f64_req("scale")?;
        if scale == 0.0 {
            return Err(sec.err(
                IoErrorKind::Invalid,
                span.start,
                "scale",
                format!("joint {name:?}: a scale must be non-zero"),
            ));
        }
        out.push(JointScale { name, scale });
    }
    Ok(out)
}

/// Reads a scales side file; see [`parse_scales`].
pub fn read_scales(path: &Path) -> Result<Vec<JointScale>, IoError> {
    parse_scales(&read_text(path)?, path)
}

/// Sets the encoder scale of each named joint (`path` names the source in errors). Joints the
/// list does not name keep their scale; a name the model lacks is an error.
pub fn apply_scales(model: &mut Model, scales: &[JointScale], path: &Path) -> Result<(), IoError> {
    let mut params = model.params().to_vec();
    for s in scales {
        let Some(j) = model.joints().iter().position(|jt| jt.name == s.name) else {
            return Err(IoError::new(
                IoErrorKind::Invalid,
                path,
                format!("joint {:?} is not in model {:?}", s.name, model.name()),
            ));
        };
        params[model.index(ParamKind::Joint {
            joint: j,
            which: JointParam::Scale,
        })] = s.scale;
    }
    model
        .set_params(&params)
        .map_err(|e| IoError::new(IoErrorKind::Invalid, path, e.to_string()))
}
