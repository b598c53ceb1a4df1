//! Planning the shells of a set of pairings: the serpentine over the grid, each point's
//! orientation candidates, and the report of what was planned and rejected.

use nalgebra::Vector3;

use crate::measure::fixture::Fixture;
use crate::model::Model;
use crate::model::kinematics::{Chain, Workspace};

use super::options::{PlanError, PlanOptions};
use super::planner::{Node, Planner, Stage, lat_lon_deg, narrowed_models};
use super::types::{
    PairingReport, Plan, PlanPoint, PlanReport, PointKind, Rejections, all_pairings,
};

/// Plans the shells of `opts.pairings` (all pairings if empty) on `model` (the nominal robot).
pub fn plan_shells(
    model: &Model,
    fixture: &Fixture,
    opts: &PlanOptions,
) -> Result<(Plan, PlanReport), PlanError> {
    opts.validate(model, fixture)?;
    let (narrowed, relaxed) = narrowed_models(model, opts)?;
    let model = &narrowed;
    let pairings = if opts.pairings.is_empty() {
        all_pairings(fixture)
    } else {
        opts.pairings.clone()
    };
    let bar = &fixture.bars[opts.bar];
    let radius_mm = bar.reference_length_mm;
    let chain = Chain::new(model);
    let ws = Workspace::new(&chain);
    let mid_q: Vec<f64> = model
        .joints()
        .iter()
        .map(|j| 0.5 * (j.lower + j.upper))
        .collect();
    let start_q = opts.start_q.clone().unwrap_or(mid_q);

    let mut plan = Plan::default();
    let mut reports = Vec::new();
    let mut planner = Planner {
        model,
        relaxed,
        chain,
        ws,
        fixture,
        opts,
        chuck: Vector3::zeros(),
        sphere: Vector3::zeros(),
        radius_mm,
        branch: None,
        max_dev_mm: 0.0,
    };
    for pairing in &pairings {
        planner.chuck = fixture.chucks_mm[pairing.chuck];
        planner.sphere = fixture.spheres_mm[pairing.sphere];
        planner.branch = None;
        planner.max_dev_mm = 0.0;
        let mut rejected = Rejections::default();
        let mut planned = 0;
        let mut vias_total = 0;
        let mut min_manip = f64::INFINITY;
        let mut prev: Option<Node> = None;
        let mut k = 0usize;
        let grid_points = opts.latitudes_deg.len() * opts.longitudes_deg.len();
        // Serpentine: longitudes forwards on even latitude rows, backwards on odd ones.
        for (row, &lat) in opts.latitudes_deg.iter().enumerate() {
            let lons: Vec<f64> = if row % 2 == 0 {
                opts.longitudes_deg.clone()
            } else {
                opts.longitudes_deg.iter().rev().copied().collect()
            };
            for lon in lons {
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
                    .candidates(k)
                    .into_iter()
                    .take(tries)
                    .map(Some)
                    .collect();
                candidates.push(None);
                let mut planned_here = 0;
                let first_k = k;
                for candidate in candidates {
                    // The cone fallback only when no listed orientation worked.
                    if planned_here >= per_point || (candidate.is_none() && planned_here > 0) {
                        break;
                    }
                    let result = match &prev {
                        None => planner.solve_point(&dir, candidate, &[&start_q], 8),
                        Some(p) => planner.solve_point(&dir, candidate, &[&p.q], 0),
                    };
                    let node = match result {
                        Ok(n) => n,
                        Err(stage) => {
                            furthest = furthest.max(stage);
                            continue;
                        }
                    };
                    let vias = match &prev {
                        None => Some(Vec::new()),
                        Some(p) => planner.connect(p, &node, opts.max_via_depth),
                    };
                    let Some(vias) = vias else {
                        furthest = Stage::NoPath;
                        continue;
                    };
                    k += 1;
                    planned_here += 1;
                    let m = planner.manipulability(&node.q);
                    if planner.branch.is_none() {
                        planner.branch = Some(m.signum());
                    }
                    min_manip = min_manip.min(m.abs());
                    let point = |kind, n: &Node| {
                        let (lat, lon) = lat_lon_deg(&n.dir);
                        PlanPoint {
                            kind,
                            chuck: pairing.chuck,
                            sphere: pairing.sphere,
                            bar: opts.bar,
                            shell_radius_mm: radius_mm,
                            latitude_deg: lat,
                            longitude_deg: lon,
                            q: n.q.clone(),
                        }
                    };
                    vias_total += vias.len();
                    for v in &vias {
                        plan.points.push(point(PointKind::Via, v));
                    }
                    let mut data = point(PointKind::Data, &node);
                    // Keep the grid's own numbers for data points (no round trip through atan2).
                    data.latitude_deg = lat;
                    data.longitude_deg = lon;
                    plan.points.push(data);
                    planned += 1;
                    prev = Some(node);
                }
                if planned_here == 0 {
                    if furthest == Stage::Unreachable {
                        let (tilt, roll) = opts.orientation.candidates(first_k)[0];
                        let seed = prev.as_ref().map_or(&start_q, |p| &p.q).clone();
                        if planner.reachable_ignoring_limits(&dir, tilt, roll, &seed) {
                            furthest = Stage::JointLimit;
                        }
                    }
                    match furthest {
                        Stage::Unreachable => rejected.unreachable += 1,
                        Stage::JointLimit => rejected.joint_limit += 1,
                        Stage::Singular => rejected.singular += 1,
                        Stage::Interference => rejected.interference += 1,
                        Stage::NoPath => rejected.no_path += 1,
                    }
                }
            }
        }
        reports.push(PairingReport {
            chuck: pairing.chuck + 1,
            sphere: pairing.sphere + 1,
            grid_points,
            planned,
            via_points: vias_total,
            rejected,
            min_manipulability: if planned > 0 { min_manip } else { 0.0 },
            max_bar_deviation_mm: planner.max_dev_mm,
        });
    }
    let mut total = Rejections::default();
    for r in &reports {
        total.unreachable += r.rejected.unreachable;
        total.joint_limit += r.rejected.joint_limit;
        total.singular += r.rejected.singular;
        total.interference += r.rejected.interference;
        total.no_path += r.rejected.no_path;
    }
    let report = PlanReport {
        bar: bar.name.clone(),
        shell_radius_mm: radius_mm,
        grid_points: reports.iter().map(|r| r.grid_points).sum(),
        planned: reports.iter().map(|r| r.planned).sum(),
        via_points: reports.iter().map(|r| r.via_points).sum(),
        rejected: total,
        pairings: reports,
    };
    Ok((plan, report))
}
