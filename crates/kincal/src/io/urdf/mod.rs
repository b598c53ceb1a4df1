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
//!   transform from the last moving joint to the tip link. A fixed joint's `<axis>` is not used
//!   (exporters often write `0 0 0` there); a zero axis is an error on a moving joint of the path
//!   only.
//! - `revolute` and `continuous` become revolute joints (readings in degrees; a continuous joint
//!   gets the limits `±ImportOptions::continuous_limit_deg`), `prismatic` becomes prismatic
//!   (readings and limits in mm). Encoder offsets are 0 and scales 1.
//! - `floating` and `planar` joints on the path are errors naming the file, line and joint.
//!   Joints off the path are not checked beyond being well-formed.
//! - A `<mimic joint multiplier offset>` joint on the path whose master is a moving joint of the
//!   path becomes a mimic joint of the model ([`crate::model::mimic`]): no reading of its own,
//!   `q = multiplier * q_master + offset` converted to deg or mm (defaults 1 and 0). Its master
//!   must be actuated (not itself a mimic). A mimic joint whose master is off the path is
//!   imported as an actuated joint with its own reading and listed in
//!   [`UrdfImport::mimic_masters_off_chain`]: the chain alone cannot follow a joint it does not
//!   contain, and its reading is the one number the controller can still supply.
//! - [`ImportOptions::root_in_world`] places the URDF base link in the measurement world frame;
//!   it is composed in front of `L1`.
//!
//! # Export
//! In `io::urdf_export` (a complete URDF) and `io::urdf_patch` (a source URDF with the chain's
//! origins replaced), which build on this module.

mod chain;
mod mimic;
mod options;
mod xml;

use std::path::Path;

pub(crate) use chain::{parse_chain, rotation_z_onto};
pub(crate) use options::MM_PER_M;
pub use options::{ImportOptions, UrdfError, UrdfImport};
pub(crate) use xml::{UrdfJoint, UrdfJointType};

/// A file's text: an OS error as [`UrdfError::Read`], text that is not UTF-8 as the shared
/// decoder's error naming the line ([`crate::io::decode_text`]).
fn read_urdf_text(path: &Path) -> Result<String, UrdfError> {
    let bytes = std::fs::read(path).map_err(|e| UrdfError::Read {
        file: path.display().to_string(),
        message: e.to_string(),
    })?;
    Ok(crate::io::decode_text(&bytes, path)?)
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
