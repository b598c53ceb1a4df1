//! What a plan is (points in the robot's order), what the planner reports, and the JSON plan
//! file.

use serde::Serialize;

use crate::measure::fixture::{BasePlacement, Fixture};
use crate::model::Model;

/// A chuck/sphere pairing (0-based indices into the fixture).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Pairing {
    pub chuck: usize,
    pub sphere: usize,
}

/// Every chuck with every sphere, chuck-major: (1,1), (1,2), ... in 1-based terms.
pub fn all_pairings(fixture: &Fixture) -> Vec<Pairing> {
    let mut v = Vec::new();
    for chuck in 0..fixture.chucks_mm.len() {
        for sphere in 0..fixture.spheres_mm.len() {
            v.push(Pairing { chuck, sphere });
        }
    }
    v
}

/// Data point (a reading is taken) or via point (passed through).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PointKind {
    Data,
    Via,
}

/// One point of a plan.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanPoint {
    pub kind: PointKind,
    /// Chuck index (0-based).
    pub chuck: usize,
    /// Sphere index (0-based).
    pub sphere: usize,
    /// Bar index into `fixture.bars` (0-based).
    pub bar: usize,
    pub shell_radius_mm: f64,
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    /// Commanded joint readings (deg for revolute, mm for prismatic joints).
    pub q: Vec<f64>,
}

/// A plan: points in the order the robot visits them.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Plan {
    pub points: Vec<PlanPoint>,
}

impl Plan {
    pub fn n_data(&self) -> usize {
        self.points
            .iter()
            .filter(|p| p.kind == PointKind::Data)
            .count()
    }
    pub fn n_via(&self) -> usize {
        self.points.len() - self.n_data()
    }
}

/// For each point of `plan`, its index among the data points (`usize::MAX` for a via point).
pub fn data_indices(plan: &Plan) -> Vec<usize> {
    let mut k = 0;
    plan.points
        .iter()
        .map(|p| {
            if p.kind == PointKind::Data {
                k += 1;
                k - 1
            } else {
                usize::MAX
            }
        })
        .collect()
}

/// What [`super::approach()`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ApproachReport {
    /// The approach angle asked for (deg on every revolute joint; 0: off).
    pub approach_deg: f64,
    /// Data points whose last move turns every revolute joint positively.
    pub approached: usize,
    /// Data points for which no approach point passed the checks: their last move is the
    /// plan's own, and a backlash there has the sign that move gives it.
    pub unapproached: usize,
    /// Via points added: the approach points and those connecting them.
    pub via_points: usize,
}

/// Grid points rejected, by the furthest check any orientation candidate passed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Rejections {
    /// IK found no configuration, even ignoring the joint limits.
    pub unreachable: usize,
    /// IK found configurations, but only outside the joint limits.
    pub joint_limit: usize,
    /// Inside the limits, but too close to a singularity.
    pub singular: usize,
    /// The bar leans too far from the plate normal, or the plate comes too near the table.
    pub interference: usize,
    /// A link of the arm comes too near the table or a chuck ([`super::interference`]).
    pub arm_interference: usize,
    /// No move from the previous point stays in travel, in branch and clear, even with vias.
    pub no_path: usize,
}

impl Rejections {
    pub fn total(&self) -> usize {
        self.unreachable
            + self.joint_limit
            + self.singular
            + self.interference
            + self.arm_interference
            + self.no_path
    }
}

/// What happened to one pairing.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairingReport {
    /// Chuck (1-based, as in files and reports).
    pub chuck: usize,
    /// Sphere (1-based).
    pub sphere: usize,
    pub grid_points: usize,
    /// Data points planned.
    pub planned: usize,
    pub via_points: usize,
    pub rejected: Rejections,
    /// Smallest `|det J_n|` over the data points (`sqrt(det(J_n J_n^T))` for a redundant arm).
    pub min_manipulability: f64,
    /// Largest |bar length - reference| (mm, nominal model) over all dense move samples.
    pub max_bar_deviation_mm: f64,
}

/// What the planner did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanReport {
    pub bar: String,
    pub shell_radius_mm: f64,
    /// The table plane's height (mm, world): the lowest chuck.
    pub table_height_mm: f64,
    /// Radius of the links' capsules checked against the table and the chucks (mm).
    pub link_radius_mm: f64,
    /// Where the robot's base (joint 1's origin) stands relative to the chucks; `None` without
    /// chucks.
    pub base: Option<BasePlacement>,
    pub pairings: Vec<PairingReport>,
    pub grid_points: usize,
    pub planned: usize,
    pub via_points: usize,
    pub rejected: Rejections,
    /// The unidirectional approach ([`mod@super::approach`]): its via points are not in
    /// `via_points`.
    pub approach: ApproachReport,
}

/// One point of a plan as the neutral JSON plan file writes it (ids 1-based, as in every file).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanRecord {
    pub index: usize,
    pub kind: PointKind,
    pub chuck: usize,
    pub sphere: usize,
    pub bar: String,
    pub shell_radius_mm: f64,
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    /// Joint readings: deg for revolute, mm for prismatic joints (see `joint_units`).
    pub q: Vec<f64>,
}

/// A plan as the neutral JSON file: the joint units and the points in order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanFile {
    pub model: String,
    /// `deg` or `mm` per joint.
    pub joint_units: Vec<String>,
    pub points: Vec<PlanRecord>,
}

/// The JSON view of `plan` ([`PlanFile`]).
pub fn plan_file(plan: &Plan, model: &Model, fixture: &Fixture) -> PlanFile {
    PlanFile {
        model: model.name().to_string(),
        joint_units: model
            .reading_joints()
            .map(|j| j.kind.unit().to_string())
            .collect(),
        points: plan
            .points
            .iter()
            .enumerate()
            .map(|(index, p)| PlanRecord {
                index,
                kind: p.kind,
                chuck: p.chuck + 1,
                sphere: p.sphere + 1,
                bar: fixture
                    .bars
                    .get(p.bar)
                    .map_or_else(|| (p.bar + 1).to_string(), |b| b.name.clone()),
                shell_radius_mm: p.shell_radius_mm,
                latitude_deg: p.latitude_deg,
                longitude_deg: p.longitude_deg,
                q: p.q.clone(),
            })
            .collect(),
    }
}
