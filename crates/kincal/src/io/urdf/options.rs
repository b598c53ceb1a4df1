//! What a URDF import takes and gives: options, the imported chain, the errors.

use crate::model::{Model, ModelError};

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
    /// Mimic joints on the chain whose master is off it, as `(joint, master)`: each was imported
    /// as an actuated joint with a reading of its own (`multiplier * q_master + offset`, which
    /// the user supplies).
    pub mimic_masters_off_chain: Vec<(String, String)>,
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
    #[error("{file}:{line}: joint {joint:?} mimics joint {mimicked:?}: {message}")]
    Mimic {
        file: String,
        line: u32,
        joint: String,
        mimicked: String,
        message: String,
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
