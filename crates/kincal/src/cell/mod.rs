//! The robot cell off-line: inverse kinematics ([`ik`]), measurement planning ([`plan`]), the
//! simulated robot and its noise ([`simulate`], seeded by [`random`]) and the paper's
//! Stewart-platform comparison ([`stewart`]).

pub mod align;
pub mod ik;
pub mod plan;
pub mod random;
pub mod simulate;
pub mod stewart;
