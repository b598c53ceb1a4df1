#![doc = include_str!("../README.md")]

pub mod fixture;
pub mod io;
pub mod kinematics;
pub mod measurement;
pub mod model;
pub mod problem;
pub mod residual;
pub mod samples;

pub use fixture::{BallBar, Fixture};
pub use kinematics::{Chain, Pose, Workspace, forward_kinematics};
pub use measurement::{Dataset, Observation, ObservationKind, Reading};
pub use model::{Joint, JointKind, Model, ModelError, ParamKind, Unit};
pub use problem::Problem;
pub use residual::NoiseSigmas;
