//! Unidirectional approach (ISO 9283's pose measurement): a via point shortly before each data
//! point, at the reading's joints minus [`PlanOptions::approach_deg`] on every revolute joint,
//! so that every revolute joint comes to every reading turning positively. A gear backlash then
//! has the same sign at every reading: a constant joint offset, which the fit takes in whole.
//! The calibrated offsets are then those of the links approached from below: right for a robot
//! program that approaches its targets the same way, and [`centred_on_backlash`] by the half-play
//! for one that does not.

use crate::measure::fixture::Fixture;
use crate::model::kinematics::forward_kinematics;
use crate::model::{JointKind, JointParam, Model, ParamKind, param_index};

use super::mounting::mountings;
use super::options::{PlanError, PlanOptions};
use super::planner::{Node, Planner, narrowed_models};
use super::types::{ApproachReport, Plan, PointKind};

/// Approach angles tried, as fractions of [`PlanOptions::approach_deg`], largest first: a
/// smaller one keeps the sign where the full one leaves the limits or the bar's travel.
const APPROACH_FRACTIONS: [f64; 4] = [1.0, 0.5, 0.25, 0.125];

/// Whether the move `from -> to` turns every revolute joint of `model` positively.
pub fn turns_positively(model: &Model, from: &[f64], to: &[f64]) -> bool {
    model
        .reading_joints()
        .zip(from.iter().zip(to))
        .all(|(j, (a, b))| j.kind != JointKind::Revolute || b > a)
}

/// `plan` with an approach point before every data point that its last move does not already
/// reach with every revolute joint turning positively (the first point of the plan always gets
/// one). An approach point keeps half the joint-limit margin at least (a joint near its lower
/// limit turns by what that leaves, less than the angle), and the move from it to the reading
/// passes the planner's move checks (bar travel, clearance, singularity, branch); within a bar
/// mounting the move into it does too, through via points where a straight move fails. Where no
/// approach angle passes (`A`, `A/2`, `A/4`, `A/8` for the option's `A`), the point keeps its
/// path and counts as unapproached. `opts` are the options the plan was made with;
/// `approach_deg` 0 returns the plan as it is.
pub fn approach(
    model: &Model,
    fixture: &Fixture,
    opts: &PlanOptions,
    plan: &Plan,
) -> Result<(Plan, ApproachReport), PlanError> {
    let mut report = ApproachReport {
        approach_deg: opts.approach_deg,
        ..ApproachReport::default()
    };
    if opts.approach_deg <= 0.0 {
        return Ok((plan.clone(), report));
    }
    let data_mounting = mountings(model, fixture, opts, plan)?;
    // Each point's mounting: a via point belongs to the data point it leads to.
    let mut mounting = vec![usize::MAX; plan.points.len()];
    let mut next = usize::MAX;
    let mut k = plan.n_data();
    for (i, p) in plan.points.iter().enumerate().rev() {
        if p.kind == PointKind::Data {
            k -= 1;
            next = data_mounting[k];
        }
        mounting[i] = next;
    }
    let (narrowed, relaxed) = narrowed_models(model, opts)?;
    let revolute: Vec<bool> = narrowed
        .reading_joints()
        .map(|j| j.kind == JointKind::Revolute)
        .collect();
    // An approach point may use half the joint-limit margin: a reading at the narrowed lower
    // limit (where IK often puts one) is then still approached from below.
    let floor: Vec<f64> = narrowed
        .reading_joints()
        .map(|j| j.lower - 0.5 * opts.joint_limit_margin)
        .collect();
    let mut planner = Planner::new(&narrowed, relaxed, fixture, opts);
    let mut out = Plan::default();
    // The mounting of the last point in `out`.
    let mut last_mounting = usize::MAX;
    let mut set_up = usize::MAX;
    for (i, p) in plan.points.iter().enumerate() {
        if p.kind != PointKind::Data {
            out.points.push(p.clone());
            last_mounting = mounting[i];
            continue;
        }
        let previous = out.points.last();
        if previous.is_some_and(|prev| turns_positively(model, &prev.q, &p.q)) {
            report.approached += 1;
            out.points.push(p.clone());
            last_mounting = mounting[i];
            continue;
        }
        if set_up != mounting[i] {
            planner.chuck = fixture.chucks_mm[p.chuck];
            planner.sphere = fixture.spheres_mm[p.sphere];
            planner.radius_mm = p.shell_radius_mm;
            planner.branch = Some(planner.manipulability(&p.q).signum());
            set_up = mounting[i];
        }
        // Within a mounting the bar stays on: the move into the approach point is checked too.
        let from = previous
            .filter(|_| last_mounting == mounting[i])
            .map(|prev| Node {
                dir: Planner::shell_dir(prev.latitude_deg, prev.longitude_deg),
                q: prev.q.clone(),
            });
        let mut added = None;
        for fraction in APPROACH_FRACTIONS {
            let angle = opts.approach_deg * fraction;
            // Each revolute joint turns by the angle, or by what its floor leaves.
            let q: Vec<f64> =
                p.q.iter()
                    .zip(&revolute)
                    .zip(&floor)
                    .map(|((v, &r), lo)| if r { v - angle.min(v - lo) } else { *v })
                    .collect();
            if !turns_positively(model, &q, &p.q) || !planner.move_ok(&q, &p.q) {
                continue;
            }
            let world = forward_kinematics(&planner.chain, &mut planner.ws, &q);
            let dir = (world.transform_point(&planner.sphere) - planner.chuck)
                .try_normalize(1e-12)
                .unwrap_or_else(|| Planner::shell_dir(p.latitude_deg, p.longitude_deg));
            let node = Node { dir, q };
            let vias = match &from {
                Some(a) => planner.connect(a, &node, opts.max_via_depth),
                None => Some(Vec::new()),
            };
            if let Some(mut vias) = vias {
                vias.push(node);
                added = Some(vias);
                break;
            }
        }
        match added {
            Some(vias) => {
                report.approached += 1;
                report.via_points += vias.len();
                out.points.extend(vias.into_iter().map(|v| v.via_point(p)));
            }
            None => report.unapproached += 1,
        }
        out.points.push(p.clone());
        last_mounting = mounting[i];
    }
    Ok((out, report))
}

/// A model calibrated from an approached plan, moved to the middle of each revolute joint's
/// backlash: every actuated revolute joint's offset plus its scale times `backlash_deg` (the
/// half-play, deg). The links of the approached readings lagged their encoders by the half-play,
/// so the fit's offsets sit that far below the ones of a joint approached from either side at
/// random. `None` when the moved parameters make no valid model (a non-finite half-play).
pub fn centred_on_backlash(model: &Model, backlash_deg: f64) -> Option<Model> {
    let mut params = model.params().to_vec();
    for &joint in model.actuated() {
        if model.joints()[joint].kind != JointKind::Revolute {
            continue;
        }
        let at = |which| param_index(ParamKind::Joint { joint, which });
        params[at(JointParam::Offset)] += params[at(JointParam::Scale)] * backlash_deg;
    }
    model.with_params(&params).ok()
}
