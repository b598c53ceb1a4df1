#![doc = include_str!("../README.md")]

pub mod fixture;
pub mod identifiability;
pub mod ik;
pub mod io;
pub mod kinematics;
pub mod loss;
pub mod measurement;
pub mod model;
pub mod normal;
pub mod paper;
pub mod plan;
pub mod problem;
pub mod qr;
pub mod random;
pub mod residual;
pub mod samples;
pub mod simulate;
pub mod solver;
pub mod stewart;
pub mod uncertainty;
pub mod urdf;
pub mod validate;

pub use fixture::{BallBar, Fixture};
pub use identifiability::{Identifiability, IdentifiabilityError, IdentifiabilityOptions};
pub use kinematics::{Chain, Pose, Workspace, forward_kinematics};
pub use measurement::{Dataset, Observation, ObservationKind, Reading};
pub use model::{Joint, JointKind, Model, ModelError, ParamKind, Unit};
pub use problem::Problem;
pub use residual::NoiseSigmas;
pub use solver::{CalibrationOptions, CalibrationSummary, calibrate};
