//! The arm against the table and the chucks: every link as a capsule about the segment between
//! consecutive joint frame origins.
//!
//! The links are the segments from the top of the pedestal (the foot of joint 2's origin on joint
//! 1's axis) to joint 2's origin, from each joint's origin to the next one's, and from the last
//! joint's origin to the end-point frame origin (the flange and tool), each the axis of a capsule
//! of radius [`super::PlanOptions::link_radius_mm`]. The pedestal below that foot stands where it
//! stands whatever the joints do; where the base stands is the placement's report
//! ([`Fixture::base_placement`]). The table is the plane through the lowest chuck, taken as
//! unbounded: a link that dips below its height beside the table is flagged too.
//!
//! A pose interferes when a capsule comes nearer the table plane, or a chuck's centre, than the
//! planner's clearance margin ([`super::PlanOptions::min_endpoint_height_mm`], the same the plate
//! keeps).

use nalgebra::Vector3;
use serde::Serialize;

use crate::measure::fixture::{BasePlacement, Fixture};
use crate::model::Model;
use crate::model::kinematics::{Chain, Workspace, forward_kinematics};

use super::types::{Plan, PointKind};

/// Default radius of every link's capsule (mm). Thin: with the 20 mm margin it keeps every link's
/// centre line 35 mm above the table, which the paper's simulated PUMA 560 cell just meets (its
/// forearm comes down to 35.5 mm at the near side's lowest points). A real forearm is thicker (a
/// UR5's about 40 mm in radius): set the radius for the robot at hand.
pub const DEFAULT_LINK_RADIUS_MM: f64 = 15.0;

/// The table's height in the world frame (mm): the lowest chuck, 0 without chucks.
pub fn table_height_mm(fixture: &Fixture) -> f64 {
    let z = fixture
        .chucks_mm
        .iter()
        .map(|c| c.z)
        .fold(f64::INFINITY, f64::min);
    if z.is_finite() { z } else { 0.0 }
}

/// What a link comes nearest to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Obstacle {
    Table,
    /// A chuck (1-based, as in files and reports).
    Chuck(usize),
}

/// The smallest clearance of the arm at one pose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ArmClearance {
    /// Distance (mm) from the nearest capsule's surface to the table plane or a chuck's centre;
    /// negative when the obstacle is inside the capsule.
    pub clearance_mm: f64,
    /// The link (1-based): 1 from the pedestal's top to joint 2, k from joint k to joint k + 1,
    /// the last from the last joint to the end point.
    pub link: usize,
    pub obstacle: Obstacle,
}

/// The obstacles and the capsules' radius.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmCheck {
    pub table_height_mm: f64,
    pub chucks_mm: Vec<Vector3<f64>>,
    pub link_radius_mm: f64,
}

impl ArmCheck {
    pub fn new(fixture: &Fixture, link_radius_mm: f64) -> ArmCheck {
        ArmCheck {
            table_height_mm: table_height_mm(fixture),
            chucks_mm: fixture.chucks_mm.clone(),
            link_radius_mm,
        }
    }

    /// The smallest clearance at the last [`forward_kinematics`] in `ws`, of a chain of
    /// `n_joints` joints.
    pub fn clearance_at_last_fk(&self, ws: &Workspace, n_joints: usize) -> ArmClearance {
        let mut best = ArmClearance {
            clearance_mm: f64::INFINITY,
            link: 1,
            obstacle: Obstacle::Table,
        };
        for (k, (a, b)) in link_segments(ws, n_joints).into_iter().enumerate() {
            let mut consider = |clearance_mm: f64, obstacle| {
                if clearance_mm < best.clearance_mm {
                    best = ArmClearance {
                        clearance_mm,
                        link: k + 1,
                        obstacle,
                    };
                }
            };
            // Height is linear along the segment: its lowest point is an end.
            consider(
                a.z.min(b.z) - self.table_height_mm - self.link_radius_mm,
                Obstacle::Table,
            );
            for (c, chuck) in self.chucks_mm.iter().enumerate() {
                consider(
                    segment_point_distance(&a, &b, chuck) - self.link_radius_mm,
                    Obstacle::Chuck(c + 1),
                );
            }
        }
        best
    }
}

/// The links' segments (world, mm) at the last forward kinematics, in chain order.
pub fn link_segments(ws: &Workspace, n_joints: usize) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let end = ws.world_from_endpoint().translation_mm;
    let mut points: Vec<Vector3<f64>> =
        (1..n_joints).map(|j| ws.joint_origin_world_mm(j)).collect();
    points.push(end);
    let (origin, axis) = (ws.joint_origin_world_mm(0), ws.joint_axis_world(0));
    let foot = origin + axis * axis.dot(&(points[0] - origin));
    let mut out = Vec::with_capacity(points.len());
    let mut prev = foot;
    for p in points {
        out.push((prev, p));
        prev = p;
    }
    out
}

/// Distance (mm) from `p` to the segment `a`-`b`.
fn segment_point_distance(a: &Vector3<f64>, b: &Vector3<f64>, p: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - p).norm()
}

/// A plan point or move where the arm interferes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Interfering {
    /// Index of the plan point (0-based, every point counted); for a move, the point it ends at.
    pub index: usize,
    pub kind: PointKind,
    /// Whether the pose is a sample of the move into the point rather than the point itself.
    pub on_move: bool,
    pub clearance: ArmClearance,
}

/// The arm against the table and the chucks along a plan ([`check_plan`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanInterference {
    pub table_height_mm: f64,
    pub link_radius_mm: f64,
    pub margin_mm: f64,
    /// Plan points checked (data and via).
    pub points: usize,
    /// Points whose pose interferes, and moves (within one pairing, sampled every
    /// `sample_step` deg or mm) with a sample that does.
    pub interfering_points: usize,
    pub interfering_moves: usize,
    /// The first few of them, in plan order.
    pub first: Vec<Interfering>,
    /// The smallest clearance over every point and sample.
    pub min_clearance: Option<ArmClearance>,
    /// Where the base stands relative to the chucks.
    pub base: Option<BasePlacement>,
}

/// How many interfering poses [`PlanInterference::first`] lists.
pub const INTERFERING_LISTED: usize = 5;

/// Checks every point of `plan` on `model`, and every straight joint move between consecutive
/// points of one pairing (sampled every `sample_step` deg or mm), against the table and the
/// chucks: capsules of `link_radius_mm`, clearance `margin_mm`. Moves between pairings (a bar
/// re-mount) are not checked: the operator moves the robot there.
pub fn check_plan(
    model: &Model,
    fixture: &Fixture,
    plan: &Plan,
    link_radius_mm: f64,
    margin_mm: f64,
    sample_step: f64,
) -> PlanInterference {
    let check = ArmCheck::new(fixture, link_radius_mm);
    let chain = Chain::new(model);
    let mut ws = Workspace::new(&chain);
    let n = model.n_readings();
    let mut out = PlanInterference {
        table_height_mm: check.table_height_mm,
        link_radius_mm,
        margin_mm,
        points: plan.points.len(),
        interfering_points: 0,
        interfering_moves: 0,
        first: Vec::new(),
        min_clearance: None,
        base: fixture.base_placement(&chain.base_world_mm()),
    };
    let record = |out: &mut PlanInterference, c: ArmClearance| {
        if out
            .min_clearance
            .is_none_or(|m| c.clearance_mm < m.clearance_mm)
        {
            out.min_clearance = Some(c);
        }
    };
    let step = sample_step.max(1e-3);
    for (index, p) in plan.points.iter().enumerate() {
        if p.q.len() != n {
            continue;
        }
        if index > 0 {
            let a = &plan.points[index - 1];
            if a.q.len() == n && (a.chuck, a.sphere, a.bar) == (p.chuck, p.sphere, p.bar) {
                let span =
                    a.q.iter()
                        .zip(&p.q)
                        .map(|(x, y)| (x - y).abs())
                        .fold(0.0, f64::max);
                let samples = ((span / step).ceil() as usize).clamp(1, 100_000);
                let mut worst: Option<ArmClearance> = None;
                let mut q = vec![0.0; n];
                for s in 1..samples {
                    let t = s as f64 / samples as f64;
                    for j in 0..n {
                        q[j] = a.q[j] + (p.q[j] - a.q[j]) * t;
                    }
                    forward_kinematics(&chain, &mut ws, &q);
                    let c = check.clearance_at_last_fk(&ws, model.n_joints());
                    record(&mut out, c);
                    if worst.is_none_or(|w| c.clearance_mm < w.clearance_mm) {
                        worst = Some(c);
                    }
                }
                if let Some(w) = worst.filter(|w| w.clearance_mm < margin_mm) {
                    out.interfering_moves += 1;
                    if out.first.len() < INTERFERING_LISTED {
                        out.first.push(Interfering {
                            index,
                            kind: p.kind,
                            on_move: true,
                            clearance: w,
                        });
                    }
                }
            }
        }
        forward_kinematics(&chain, &mut ws, &p.q);
        let c = check.clearance_at_last_fk(&ws, n);
        record(&mut out, c);
        if c.clearance_mm < margin_mm {
            out.interfering_points += 1;
            if out.first.len() < INTERFERING_LISTED {
                out.first.push(Interfering {
                    index,
                    kind: p.kind,
                    on_move: false,
                    clearance: c,
                });
            }
        }
    }
    out
}
