#![doc = include_str!("../README.md")]

pub mod cell;
pub mod io;
pub mod measure;
pub mod model;
pub mod paper;
pub mod random;
pub mod samples;
pub mod solve;

pub use measure::fixture::{BallBar, Fixture};
pub use measure::measurement::{Dataset, Observation, ObservationKind, Reading};
pub use measure::problem::Problem;
pub use measure::residual::NoiseSigmas;
pub use model::kinematics::{Chain, Pose, Workspace, forward_kinematics};
pub use model::{Joint, JointKind, Model, ModelError, ParamKind, Unit};
pub use solve::identifiability::{Identifiability, IdentifiabilityError, IdentifiabilityOptions};
pub use solve::lm::{CalibrationOptions, CalibrationSummary, calibrate};
