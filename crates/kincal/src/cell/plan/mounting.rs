//! The bar mountings of a plan: where the bar comes off and goes on again.

use crate::measure::fixture::Fixture;
use crate::model::Model;

use super::options::{PlanError, PlanOptions};
use super::planner::{Planner, narrowed_models};
use super::types::{Plan, PlanPoint, PointKind};

/// The bar mounting of each data point of `plan` (0, 1, ... in the plan's order): a new one where
/// the pairing changes, and where two consecutive data points of one pairing with nothing
/// between them fail the planner's move checks, which only happens between IK branches
/// ([`super::plan_shell_branches`]; changing branch passes a singularity, so the bar comes off).
/// `opts` are the options the plan was made with.
pub fn mountings(
    model: &Model,
    fixture: &Fixture,
    opts: &PlanOptions,
    plan: &Plan,
) -> Result<Vec<usize>, PlanError> {
    opts.validate(model, fixture)?;
    let (narrowed, relaxed) = narrowed_models(model, opts)?;
    let mut planner = Planner::new(&narrowed, relaxed, fixture, opts);
    let mut out = Vec::with_capacity(plan.n_data());
    let mut last: Option<usize> = None;
    for (index, p) in plan.points.iter().enumerate() {
        if p.kind != PointKind::Data {
            continue;
        }
        check_point(fixture, opts, index, p)?;
        let same = last.is_some_and(|li| {
            let a = &plan.points[li];
            (a.chuck, a.sphere, a.bar) == (p.chuck, p.sphere, p.bar)
                && (li + 1 < index || planner.move_ok(&a.q, &p.q))
        });
        if !same {
            planner.chuck = fixture.chucks_mm[p.chuck];
            planner.sphere = fixture.spheres_mm[p.sphere];
            planner.branch = Some(planner.manipulability(&p.q).signum());
        }
        let previous = out.last().copied();
        out.push(match previous {
            None => 0,
            Some(m) if same => m,
            Some(m) => m + 1,
        });
        last = Some(index);
    }
    Ok(out)
}

/// Point `index` of a plan against the fixture and the options' bar.
fn check_point(
    fixture: &Fixture,
    opts: &PlanOptions,
    index: usize,
    p: &PlanPoint,
) -> Result<(), PlanError> {
    if p.bar >= fixture.bars.len()
        || p.chuck >= fixture.chucks_mm.len()
        || p.sphere >= fixture.spheres_mm.len()
    {
        return Err(PlanError::InvalidOptions(format!(
            "plan point {index}: chuck, sphere or bar outside the fixture"
        )));
    }
    if p.bar != opts.bar {
        return Err(PlanError::InvalidOptions(format!(
            "plan point {index} is on bar {}, the options on bar {}",
            p.bar + 1,
            opts.bar + 1
        )));
    }
    Ok(())
}
