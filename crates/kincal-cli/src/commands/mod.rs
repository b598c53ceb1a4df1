//! One module per subcommand.

pub mod benchmark;
pub mod demo;
pub mod model;
pub mod plan;
pub mod urdf;
