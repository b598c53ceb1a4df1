#![doc = include_str!("../README.md")]

pub mod fixture;
pub mod kinematics;
pub mod loss;
pub mod measurement;
pub mod model;
pub mod normal;
pub mod problem;
pub mod residual;
pub mod samples;
pub mod solver;
pub mod uncertainty;
pub mod validate;

pub use fixture::{BallBar, Fixture};
pub use kinematics::{Chain, Pose, Workspace, forward_kinematics};
pub use measurement::{Dataset, Observation, ObservationKind, Reading};
pub use model::{Joint, JointKind, Model, ModelError, ParamKind, Unit};
pub use problem::Problem;
pub use residual::NoiseSigmas;
pub use solver::{CalibrationOptions, CalibrationSummary, calibrate};
