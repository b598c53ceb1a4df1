//! IK branches as candidates: the shells of each pairing planned once from every distinct arm
//! configuration (shoulder, elbow, wrist flip) that reaches the pairing's first grid points.
//! Configurations that bring the sphere to the same place excite the parameters differently, so
//! a pose selection that may pick from several of them has more to choose from. Moving from one
//! branch to another passes through a singularity, so the robot cannot do it with the bar
//! mounted: each branch of a pairing is its own mounting.

use rand::RngExt;

use crate::measure::fixture::Fixture;
use crate::model::{JointKind, Model};
use crate::random::rng_from_seed;

use super::options::{PlanError, PlanOptions};
use super::planner::{PlanStart, Planner, plan_start};
use super::shells::plan_shells;
use super::types::{Pairing, Plan, PlanReport, PointKind};

/// Two configurations are of different branches when some joint differs by more than this (deg,
/// revolute joints modulo 360; mm for prismatic joints).
pub const BRANCH_SEPARATION: f64 = 30.0;
/// Random IK starts per grid point when looking for a pairing's branches.
const BRANCH_STARTS_PER_POINT: usize = 24;
/// Grid points (spread evenly over the grid) searched for branches.
const BRANCH_SEARCH_POINTS: usize = 9;

/// Largest joint difference of `a` and `b`, revolute joints modulo 360 deg.
fn joint_distance(model: &Model, a: &[f64], b: &[f64]) -> f64 {
    model
        .reading_joints()
        .zip(a.iter().zip(b))
        .map(|(j, (x, y))| {
            let d = (x - y).abs();
            match j.kind {
                JointKind::Revolute => {
                    let d = d % 360.0;
                    d.min(360.0 - d)
                }
                JointKind::Prismatic => d,
            }
        })
        .fold(0.0, f64::max)
}

/// Joint readings of up to `max_branches` distinct configurations at the first grid points of
/// `pairing` (each passing the point checks), found from seeded random IK starts; the first is
/// the one nearest `start_q`.
fn branch_starts(
    planner: &mut Planner,
    pairing: &Pairing,
    start_q: &[f64],
    max_branches: usize,
    seed: u64,
) -> Vec<Vec<f64>> {
    let opts = planner.opts;
    planner.chuck = planner.fixture.chucks_mm[pairing.chuck];
    planner.sphere = planner.fixture.spheres_mm[pairing.sphere];
    planner.branch = None;
    let limits: Vec<(f64, f64)> = planner
        .reading_joints
        .iter()
        .map(|j| (j.lower, j.upper))
        .collect();
    let mut rng = rng_from_seed(seed);
    let mut found: Vec<Vec<f64>> = Vec::new();
    let grid: Vec<(f64, f64)> = opts
        .latitudes_deg
        .iter()
        .flat_map(|&lat| opts.longitudes_deg.iter().map(move |&lon| (lat, lon)))
        .collect();
    let stride = grid.len().div_ceil(BRANCH_SEARCH_POINTS).max(1);
    for &(lat, lon) in grid.iter().skip(stride / 2).step_by(stride) {
        let dir = Planner::shell_dir(lat, lon);
        let candidate = opts.orientation.candidates(0)[0];
        let mut starts = vec![start_q.to_vec()];
        starts.extend((0..BRANCH_STARTS_PER_POINT).map(|_| {
            limits
                .iter()
                .map(|&(lo, hi)| rng.random_range(lo..=hi))
                .collect::<Vec<f64>>()
        }));
        for s in &starts {
            let Ok(node) = planner.solve_point(&dir, Some(candidate), &[s], 0) else {
                continue;
            };
            if found
                .iter()
                .all(|f| joint_distance(planner.model, f, &node.q) > BRANCH_SEPARATION)
            {
                found.push(node.q);
                if found.len() >= max_branches {
                    return found;
                }
            }
        }
    }
    found
}

/// Whether `b` repeats a branch of `a` (plans of one pairing): some grid point planned in both
/// with nearly the same joint readings.
fn same_branch(model: &Model, a: &Plan, b: &Plan) -> bool {
    let data = |p: &Plan| {
        p.points
            .iter()
            .filter(|x| x.kind == PointKind::Data)
            .cloned()
            .collect::<Vec<_>>()
    };
    let (da, db) = (data(a), data(b));
    db.iter().any(|y| {
        da.iter().any(|x| {
            x.latitude_deg == y.latitude_deg
                && x.longitude_deg == y.longitude_deg
                && joint_distance(model, &x.q, &y.q) <= BRANCH_SEPARATION
        })
    })
}

/// Plans the shells of every pairing of `opts` (all pairings if empty) once per distinct IK
/// branch, up to `max_branches` a pairing: branch-major (every pairing's first branch, then every
/// pairing's second, ...), each pairing's shells as [`plan_shells`] plans them from that branch's
/// configuration. With `max_branches` 1 this is `plan_shells`'s plan. Also returns each planned
/// (pairing, branch)'s report, in the plan's order.
pub fn plan_shell_branches(
    model: &Model,
    fixture: &Fixture,
    opts: &PlanOptions,
    max_branches: usize,
) -> Result<(Plan, Vec<PlanReport>), PlanError> {
    opts.validate(model, fixture)?;
    if max_branches <= 1 {
        let (plan, report) = plan_shells(model, fixture, opts)?;
        return Ok((plan, vec![report]));
    }
    let PlanStart {
        narrowed,
        relaxed,
        pairings,
        start_q,
    } = plan_start(model, fixture, opts)?;
    let mut planner = Planner::new(&narrowed, relaxed, fixture, opts);
    planner.radius_mm = fixture.bars[opts.bar].reference_length_mm;
    // Per pairing: the plans of its distinct branches.
    let mut per_pairing: Vec<Vec<(Plan, PlanReport)>> = Vec::new();
    for (k, pairing) in pairings.iter().enumerate() {
        let starts = branch_starts(
            &mut planner,
            pairing,
            &start_q,
            max_branches,
            opts.ik.seed ^ (k as u64 + 1),
        );
        let mut plans: Vec<(Plan, PlanReport)> = Vec::new();
        for q in starts {
            let one = PlanOptions {
                pairings: vec![*pairing],
                start_q: Some(q),
                ..opts.clone()
            };
            let (plan, report) = plan_shells(model, fixture, &one)?;
            if plan.n_data() > 0 && plans.iter().all(|(p, _)| !same_branch(model, p, &plan)) {
                plans.push((plan, report));
            }
        }
        per_pairing.push(plans);
    }
    let mut plan = Plan::default();
    let mut reports = Vec::new();
    for b in 0..max_branches {
        for plans in &per_pairing {
            if let Some((p, r)) = plans.get(b) {
                plan.points.extend(p.points.iter().cloned());
                reports.push(r.clone());
            }
        }
    }
    Ok((plan, reports))
}
