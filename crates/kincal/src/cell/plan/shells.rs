//! Planning the shells of a set of pairings: the serpentine over the grid, each point's
//! orientation candidates, and the report of what was planned and rejected.

use crate::measure::fixture::Fixture;
use crate::model::Model;
use crate::model::kinematics::Chain;

use super::interference::table_height_mm;
use super::options::{PlanError, PlanOptions};
use super::planner::{Node, PlanStart, Planner, Stage, lat_lon_deg, plan_start};
use super::types::{Pairing, PairingReport, Plan, PlanPoint, PlanReport, PointKind, Rejections};

/// Plans the shells of `opts.pairings` (all pairings if empty) on `model` (the nominal robot).
pub fn plan_shells(
    model: &Model,
    fixture: &Fixture,
    opts: &PlanOptions,
) -> Result<(Plan, PlanReport), PlanError> {
    opts.validate(model, fixture)?;
    let PlanStart {
        narrowed,
        relaxed,
        pairings,
        start_q,
    } = plan_start(model, fixture, opts)?;
    let bar = &fixture.bars[opts.bar];
    let mut planner = Planner::new(&narrowed, relaxed, fixture, opts);
    planner.radius_mm = bar.reference_length_mm;
    let mut plan = Plan::default();
    let reports: Vec<PairingReport> = pairings
        .iter()
        .map(|pairing| plan_pairing(&mut planner, pairing, &start_q, &mut plan))
        .collect();
    let mut total = Rejections::default();
    for r in &reports {
        total.unreachable += r.rejected.unreachable;
        total.joint_limit += r.rejected.joint_limit;
        total.singular += r.rejected.singular;
        total.interference += r.rejected.interference;
        total.arm_interference += r.rejected.arm_interference;
        total.no_path += r.rejected.no_path;
    }
    let (plan, approach) = super::approach::approach(model, fixture, opts, &plan)?;
    let report = PlanReport {
        bar: bar.name.clone(),
        shell_radius_mm: bar.reference_length_mm,
        table_height_mm: table_height_mm(fixture),
        link_radius_mm: opts.link_radius_mm,
        base: fixture.base_placement(&Chain::new(model).base_world_mm()),
        grid_points: reports.iter().map(|r| r.grid_points).sum(),
        planned: reports.iter().map(|r| r.planned).sum(),
        via_points: reports.iter().map(|r| r.via_points).sum(),
        rejected: total,
        pairings: reports,
        approach,
    };
    Ok((plan, report))
}

/// What one pairing's serpentine has planned so far.
struct PairingState {
    rejected: Rejections,
    planned: usize,
    vias: usize,
    min_manipulability: f64,
    /// The last data point planned.
    prev: Option<Node>,
    /// Data points planned so far: the orientation cycle's position.
    k: usize,
}

/// Plans one pairing's grid, appending its points to `plan`.
fn plan_pairing(
    planner: &mut Planner,
    pairing: &Pairing,
    start_q: &[f64],
    plan: &mut Plan,
) -> PairingReport {
    let opts = planner.opts;
    planner.chuck = planner.fixture.chucks_mm[pairing.chuck];
    planner.sphere = planner.fixture.spheres_mm[pairing.sphere];
    planner.branch = None;
    planner.max_dev_mm = 0.0;
    let mut state = PairingState {
        rejected: Rejections::default(),
        planned: 0,
        vias: 0,
        min_manipulability: f64::INFINITY,
        prev: None,
        k: 0,
    };
    // Serpentine: longitudes forwards on even latitude rows, backwards on odd ones.
    for (row, &lat) in opts.latitudes_deg.iter().enumerate() {
        let lons: Vec<f64> = if row % 2 == 0 {
            opts.longitudes_deg.clone()
        } else {
            opts.longitudes_deg.iter().rev().copied().collect()
        };
        for lon in lons {
            plan_grid_point(planner, pairing, start_q, lat, lon, &mut state, plan);
        }
    }
    PairingReport {
        chuck: pairing.chuck + 1,
        sphere: pairing.sphere + 1,
        grid_points: opts.latitudes_deg.len() * opts.longitudes_deg.len(),
        planned: state.planned,
        via_points: state.vias,
        rejected: state.rejected,
        min_manipulability: if state.planned > 0 {
            state.min_manipulability
        } else {
            0.0
        },
        max_bar_deviation_mm: planner.max_dev_mm,
    }
}

/// Plans the data points of grid point (`lat`, `lon`): up to `orientations_per_point` of the
/// orientation candidates, else the cone fallback; counts a rejection by the furthest check
/// passed when none works.
fn plan_grid_point(
    planner: &mut Planner,
    pairing: &Pairing,
    start_q: &[f64],
    lat: f64,
    lon: f64,
    state: &mut PairingState,
    plan: &mut Plan,
) {
    let opts = planner.opts;
    let dir = Planner::shell_dir(lat, lon);
    let mut furthest = Stage::Unreachable;
    let per_point = opts.orientations_per_point.max(1);
    let tries = if per_point > 1 {
        usize::MAX
    } else {
        opts.orientation_tries
    };
    let mut candidates: Vec<Option<(f64, f64)>> = opts
        .orientation
        .candidates(state.k)
        .into_iter()
        .take(tries)
        .map(Some)
        .collect();
    candidates.push(None);
    let mut planned_here = 0;
    let first_k = state.k;
    for candidate in candidates {
        // The cone fallback only when no listed orientation worked.
        if planned_here >= per_point || (candidate.is_none() && planned_here > 0) {
            break;
        }
        let result = match &state.prev {
            None => planner.solve_point(&dir, candidate, &[start_q], 8),
            Some(p) => planner.solve_point(&dir, candidate, &[&p.q], 0),
        };
        let node = match result {
            Ok(n) => n,
            Err(stage) => {
                furthest = furthest.max(stage);
                continue;
            }
        };
        let vias = match &state.prev {
            None => Some(Vec::new()),
            Some(p) => planner.connect(p, &node, opts.max_via_depth),
        };
        let Some(vias) = vias else {
            furthest = Stage::NoPath;
            continue;
        };
        state.k += 1;
        planned_here += 1;
        let m = planner.manipulability(&node.q);
        if planner.branch.is_none() {
            planner.branch = Some(m.signum());
        }
        state.min_manipulability = state.min_manipulability.min(m.abs());
        let point = |kind, n: &Node| {
            let (lat, lon) = lat_lon_deg(&n.dir);
            PlanPoint {
                kind,
                chuck: pairing.chuck,
                sphere: pairing.sphere,
                bar: opts.bar,
                shell_radius_mm: planner.radius_mm,
                latitude_deg: lat,
                longitude_deg: lon,
                q: n.q.clone(),
            }
        };
        state.vias += vias.len();
        for v in &vias {
            plan.points.push(point(PointKind::Via, v));
        }
        let mut data = point(PointKind::Data, &node);
        // Keep the grid's own numbers for data points (no round trip through atan2).
        data.latitude_deg = lat;
        data.longitude_deg = lon;
        plan.points.push(data);
        state.planned += 1;
        state.prev = Some(node);
    }
    if planned_here > 0 {
        return;
    }
    if furthest == Stage::Unreachable {
        let (tilt, roll) = opts.orientation.candidates(first_k)[0];
        let seed = state.prev.as_ref().map_or(start_q, |p| &p.q).to_vec();
        if planner.reachable_ignoring_limits(&dir, tilt, roll, &seed) {
            furthest = Stage::JointLimit;
        }
    }
    let r = &mut state.rejected;
    match furthest {
        Stage::Unreachable => r.unreachable += 1,
        Stage::JointLimit => r.joint_limit += 1,
        Stage::Singular => r.singular += 1,
        Stage::Interference => r.interference += 1,
        Stage::ArmInterference => r.arm_interference += 1,
        Stage::NoPath => r.no_path += 1,
    }
}
