//! The robot cell off-line: inverse kinematics ([`ik`]), measurement planning ([`plan`]), the
//! simulated robot and its noise ([`simulate`], seeded by [`crate::random`]) and the paper's
//! Stewart-platform comparison ([`stewart`]), and compensated robot programs ([`compensate`]).

pub mod compensate;
pub mod exchange;
pub mod exchange_bound;
pub mod ik;
pub mod plan;
pub mod predict;
pub mod select;
pub mod simulate;
pub mod stewart;
