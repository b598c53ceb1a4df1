//! One module per subcommand.

pub mod benchmark;
pub mod calibrate;
pub mod demo;
pub mod fixture;
pub mod identifiability;
pub mod inputs;
pub mod model;
pub mod model_view;
pub mod plan;
pub mod simulate;
pub mod urdf;
pub mod validate;
