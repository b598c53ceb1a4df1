//! One module per subcommand.

pub mod benchmark;
pub mod calibrate;
pub mod calibrate_report;
pub mod calibrate_text;
pub mod compensate;
pub mod demo;
pub mod fixture;
pub mod identifiability;
pub mod import;
pub mod inputs;
pub mod model;
pub mod model_view;
pub mod plan;
pub mod predict;
pub mod progress;
pub mod simulate;
pub mod urdf;
pub mod validate;
