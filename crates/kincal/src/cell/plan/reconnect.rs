//! Reconnecting a selection of a plan's data points into a plan the robot can run.

use serde::Serialize;

use crate::measure::fixture::Fixture;
use crate::model::Model;

use super::approach::approach;
use super::mounting::mountings;
use super::options::{PlanError, PlanOptions};
use super::planner::{Node, Planner, narrowed_models};
use super::types::{ApproachReport, Plan, PlanPoint, PointKind};

/// What [`reconnect`] did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ReconnectReport {
    /// Moves between kept data points planned afresh (straight, or through new via points).
    pub replanned_moves: usize,
    /// Moves for which no fresh path passed the checks, so the candidate plan's own path was
    /// kept (its dropped data points become via points).
    pub kept_paths: usize,
    pub via_points: usize,
    /// The unidirectional approach, applied afresh ([`mod@super::approach`]): its via points are
    /// not in `via_points`.
    pub approach: ApproachReport,
}

/// The data points of `plan` with `keep[k]` set (`k` counting data points), in the plan's order,
/// connected afresh: between consecutive kept points of one pairing the planner's move checks
/// (travel, limits, clearance, singularity, branch) and via-point bisection run again; where they
/// find no path, the plan's own path between the two points is kept, which passed them when the
/// plan was made. Then, with `opts.approach_deg` set, every data point not yet approached gets
/// its approach point ([`super::approach()`]). `opts` are the options the plan was made with.
pub fn reconnect(
    model: &Model,
    fixture: &Fixture,
    opts: &PlanOptions,
    plan: &Plan,
    keep: &[bool],
) -> Result<(Plan, ReconnectReport), PlanError> {
    if keep.len() != plan.n_data() {
        return Err(PlanError::InvalidOptions(format!(
            "{} keep flags for {} data points",
            keep.len(),
            plan.n_data()
        )));
    }
    let mounting = mountings(model, fixture, opts, plan)?;
    let data_index = super::types::data_indices(plan);
    let (narrowed, relaxed) = narrowed_models(model, opts)?;
    let mut planner = Planner::new(&narrowed, relaxed, fixture, opts);
    let mut out = Plan::default();
    let mut report = ReconnectReport::default();
    // Index into plan.points of the last kept data point, and its node.
    let mut last: Option<(usize, Node)> = None;
    let mut k = 0;
    for (index, p) in plan.points.iter().enumerate() {
        if p.kind != PointKind::Data {
            continue;
        }
        let kept = keep[k];
        k += 1;
        if !kept {
            continue;
        }
        let node = Node {
            dir: Planner::shell_dir(p.latitude_deg, p.longitude_deg),
            q: p.q.clone(),
        };
        let same_mounting = last
            .as_ref()
            .is_some_and(|(i, _)| mounting[data_index[*i]] == mounting[k - 1]);
        if same_mounting {
            let (li, lnode) = last.as_ref().expect("checked");
            match planner.connect(lnode, &node, opts.max_via_depth) {
                Some(vias) => {
                    report.replanned_moves += 1;
                    report.via_points += vias.len();
                    out.points.extend(vias.into_iter().map(|v| v.via_point(p)));
                }
                None => {
                    report.kept_paths += 1;
                    for between in &plan.points[li + 1..index] {
                        report.via_points += 1;
                        out.points.push(PlanPoint {
                            kind: PointKind::Via,
                            ..between.clone()
                        });
                    }
                }
            }
        } else {
            planner.chuck = fixture.chucks_mm[p.chuck];
            planner.sphere = fixture.spheres_mm[p.sphere];
            planner.radius_mm = p.shell_radius_mm;
            planner.branch = None;
            let m = planner.manipulability(&p.q);
            planner.branch = Some(m.signum());
        }
        out.points.push(p.clone());
        last = Some((index, node));
    }
    let (out, approached) = approach(model, fixture, opts, &out)?;
    report.approach = approached;
    Ok((out, report))
}
