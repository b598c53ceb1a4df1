//! The kinematics parameters file of the Universal Robots ROS 2 description
//! (`ur_description`, `config/<type>/default_kinematics.yaml`), which the UR driver takes as
//! `kinematics_params`.
//!
//! The file gives, for each of the six segments `shoulder`, `upper_arm`, `forearm`, `wrist_1`,
//! `wrist_2`, `wrist_3`, the `<origin>` of the joint that moves it: `x y z` (m) and
//! `roll pitch yaw` (rad, `Rz(yaw) Ry(pitch) Rx(roll)`), plus a `hash` the driver compares with
//! the controller's. The description's chain around them is fixed:
//! `base_link -> Rz(pi) -> shoulder Rz(q1) -> upper_arm Rz(q2) -> ... -> wrist_3 Rz(q6) ->
//! flange [rpy 0 -pi/2 -pi/2] -> tool0 [rpy pi/2 0 pi/2]`, every axis `+z`.
//!
//! The export folds the encoder offsets into the origins (like the URDF export), puts the
//! model's world frame at `world_from_base_link` (the URDF `base_link` in the world) and reports
//! what the file cannot hold: the model's end-point in `tool0` (a TCP to set on the controller)
//! and the encoder scales (see [`super::urdf_export::with_unit_scales`]).

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::Vector3;
use serde::Serialize;

use super::urdf::MM_PER_M;
use super::urdf_export::joint_origin;
use crate::model::kinematics::{Pose, rot_x, rot_y, rot_z};
use crate::model::{JointKind, Model};

/// The segments of the file, in chain order.
pub const UR_SEGMENTS: [&str; 6] = [
    "shoulder",
    "upper_arm",
    "forearm",
    "wrist_1",
    "wrist_2",
    "wrist_3",
];

/// One segment's joint origin as the file writes it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct UrSegment {
    pub name: &'static str,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
}

/// The file's content and what it cannot carry.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct UrKinematics {
    pub segments: Vec<UrSegment>,
    /// `calib_<number>`, from the parameter values (the same values, the same hash).
    pub hash: String,
    /// The model's end-point frame in `tool0`: `x, y, z` (mm), `alpha, beta, gamma` (deg,
    /// `Rz Ry Rx`). Set it as the TCP; all zero when the model's end-point is `tool0`.
    pub endpoint_in_tool0: [f64; 6],
}

/// Why a model cannot be written as UR kinematics.
#[derive(Debug, thiserror::Error)]
pub enum UrKinematicsError {
    #[error("a UR kinematics file has 6 revolute joints; model {model:?} has {joints}")]
    NotSixRevolute { model: String, joints: String },
    #[error(transparent)]
    Write(#[from] crate::io::IoError),
}

/// `Rz(yaw) Ry(pitch) Rx(roll)` with the translation `xyz_m` (m), as a pose in mm.
fn urdf_origin(xyz_m: [f64; 3], rpy: [f64; 3]) -> Pose {
    Pose {
        rotation: rot_z(rpy[2]) * rot_y(rpy[1]) * rot_x(rpy[0]),
        translation_mm: Vector3::from(xyz_m) * MM_PER_M,
    }
}

/// `wrist_3_link -> tool0` of the description: the `flange` and `tool0` fixed joints.
pub fn wrist_3_to_tool0() -> Pose {
    use std::f64::consts::FRAC_PI_2;
    urdf_origin([0.0; 3], [0.0, -FRAC_PI_2, -FRAC_PI_2])
        .compose(&urdf_origin([0.0; 3], [FRAC_PI_2, 0.0, FRAC_PI_2]))
}

/// The UR kinematics of `model` whose world frame sees the description's `base_link` at
/// `world_from_base_link` (encoder scales are taken as 1; see the module docs).
pub fn ur_kinematics(
    model: &Model,
    world_from_base_link: &Pose,
) -> Result<UrKinematics, UrKinematicsError> {
    if model.n_joints() != 6 || model.n_prismatic() != 0 {
        return Err(UrKinematicsError::NotSixRevolute {
            model: model.name().to_string(),
            joints: model
                .joints()
                .iter()
                .map(|j| match j.kind {
                    JointKind::Revolute => "R",
                    JointKind::Prismatic => "P",
                })
                .collect::<String>(),
        });
    }
    // base_link -> base_link_inertia: Rz(pi).
    let inertia = urdf_origin([0.0; 3], [0.0, 0.0, std::f64::consts::PI]);
    let segments = (0..6)
        .map(|j| {
            let origin = if j == 0 {
                world_from_base_link
                    .compose(&inertia)
                    .inverse()
                    .compose(&joint_origin(model, 0))
            } else {
                joint_origin(model, j)
            };
            let [x, y, z, alpha, beta, gamma] = origin.to_link_params();
            let rad = std::f64::consts::PI / 180.0;
            UrSegment {
                name: UR_SEGMENTS[j],
                x_m: x / MM_PER_M,
                y_m: y / MM_PER_M,
                z_m: z / MM_PER_M,
                roll_rad: gamma * rad,
                pitch_rad: beta * rad,
                yaw_rad: alpha * rad,
            }
        })
        .collect::<Vec<_>>();
    let tool = Pose::from_link_params(&model.link_params(6));
    let endpoint_in_tool0 = wrist_3_to_tool0().inverse().compose(&tool).to_link_params();
    let mut k = UrKinematics {
        segments,
        hash: String::new(),
        endpoint_in_tool0,
    };
    k.hash = format!("calib_{}", fnv1a(segments_yaml(&k).as_bytes()));
    Ok(k)
}

/// 64-bit FNV-1a: a stable hash of the values, not a secret.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The segment lines of the file. Numbers in plain decimal (Rust's shortest round-trip
/// `Display`, never an exponent, which YAML 1.1 readers would take for a string).
fn segments_yaml(k: &UrKinematics) -> String {
    let mut s = String::new();
    for seg in &k.segments {
        let _ = writeln!(s, "  {}:", seg.name);
        for (key, v) in [
            ("x", seg.x_m),
            ("y", seg.y_m),
            ("z", seg.z_m),
            ("roll", seg.roll_rad),
            ("pitch", seg.pitch_rad),
            ("yaw", seg.yaw_rad),
        ] {
            // `+ 0.0`: never `-0` in the file.
            let _ = writeln!(s, "    {key}: {}", v + 0.0);
        }
    }
    s
}

/// The YAML text of the file.
pub fn ur_kinematics_yaml(k: &UrKinematics, model_name: &str) -> String {
    format!(
        "# UR kinematics parameters (ur_description format) written by kincal from model {}.\n\
         # Lengths in m, angles in rad. Encoder scales are not carried; the model's end-point in\n\
         # tool0 (set as TCP): {:?} (mm, deg; Rz Ry Rx).\nkinematics:\n{}  hash: {}\n",
        model_name.replace('\n', " "),
        k.endpoint_in_tool0,
        segments_yaml(k),
        k.hash
    )
}

/// Writes the file atomically.
pub fn write_ur_kinematics(
    path: &Path,
    k: &UrKinematics,
    model_name: &str,
) -> Result<(), UrKinematicsError> {
    crate::io::write_atomic(path, ur_kinematics_yaml(k, model_name).as_bytes())?;
    Ok(())
}
