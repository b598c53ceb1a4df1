//! Off-line planning of ball-bar shells (paper.md, "path planning"; paper-notes.md, "The
//! measurement set-up").
//!
//! For each chosen chuck/sphere pairing the data points lie where latitude and longitude lines
//! cross on the upper hemisphere about the chuck, of radius the bar's length at mid-travel. At
//! each point the end-point orientation is chosen so that the bar, from the sphere to the chuck,
//! leaves the plate close to the plate normal (the end-point z axis), and it is varied from point
//! to point (tilt of the normal away from the bar, roll about the bar) so that the data excite the
//! wrist parameters. IK on the nominal model gives the joint readings. Between consecutive data
//! points the robot moves in a straight line in joint space; every move is checked on dense
//! samples for the bar's travel, the joint limits, the singularity margin, the IK branch and the
//! bar-plate angle, and when a check fails via points are inserted on the shell (bisecting the
//! great circle between the two points; at a via the plate normal may lie anywhere within
//! [`PlanOptions::fallback_cone_deg`] of the bar, IK choosing the orientation nearest the
//! straight move's midpoint) until every piece
//! passes.
//!
//! Conventions: latitude 0 deg is the table plane through the chuck (world z = chuck z), 90 deg
//! the pole above it; longitude 0 deg is the world +x axis, counter-clockwise about world z.
//! Chucks, spheres and bars are 0-based in the library and 1-based in plan files.
//!
//! The singularity margin is the normalised Yoshikawa measure `|det J_n|` of the 6 x 6 joint
//! Jacobian, with linear rows divided by [`PlanOptions::characteristic_length_mm`] and revolute
//! columns per radian. Its sign tells the IK branch apart: a path that keeps `|det J_n|` above the
//! threshold and its sign fixed cannot have changed branch (elbow, shoulder or wrist flip), for
//! each change passes through `det J = 0`. A redundant arm (7 or 8 joints: a Panda, an xArm 7)
//! has `sqrt(det(J_n J_n^T))` instead, the same measure for a square `J_n` but without a sign:
//! its self-motion joins configurations that a 6-joint arm's singularities separate, so only the
//! margin is checked, and the IK, seeded from the previous point, keeps the path continuous.

pub mod approach;
mod branches;
pub mod interference;
mod mounting;
mod options;
mod planner;
mod reconnect;
mod shells;
mod types;

pub use approach::{approach, centred_on_backlash};
pub use branches::{BRANCH_SEPARATION, plan_shell_branches};
pub use mounting::mountings;
pub use options::{
    MAX_GRID_LINES, MAX_GRID_POINTS, MAX_VIA_DEPTH, MIN_PATH_SAMPLE_STEP, OrientationStrategy,
    PlanError, PlanOptions, linspace,
};
pub use planner::signed_manipulability;
pub use reconnect::{ReconnectReport, reconnect};
pub use shells::plan_shells;
pub use types::{
    ApproachReport, Pairing, PairingReport, Plan, PlanFile, PlanPoint, PlanRecord, PlanReport,
    PointKind, Rejections, all_pairings, data_indices, plan_file,
};
