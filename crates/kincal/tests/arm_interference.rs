//! The arm's links against the table and the chucks (`cell::plan::interference`): checked against
//! a segment-plane and segment-point distance written here, on the PUMA 560 of the paper and on
//! UR robots from their public URDFs placed on the paper's fixture.

mod common;

use std::path::PathBuf;

use common::random_q_inset;
use kincal::cell::plan::interference::{ArmCheck, Obstacle, check_plan, table_height_mm};
use kincal::cell::plan::{Plan, PlanOptions, PlanPoint, PointKind, linspace, plan_shells};
use kincal::io::urdf::{ImportOptions, read_urdf};
use kincal::measure::fixture::Fixture;
use kincal::model::Model;
use kincal::model::kinematics::{Chain, Workspace, forward_kinematics};
use kincal::samples::{paper_fixture, puma560};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn urdf(file: &str, root_in_world: [f64; 6]) -> Model {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/urdf")
        .join(file);
    let mut o = ImportOptions::between("base_link", "tool0");
    o.root_in_world = root_in_world;
    read_urdf(&path, &o).unwrap().model
}

/// The smallest clearance (mm) of capsules of `radius` about the chain's segments from the table
/// plane at `table_z` and from the chucks, computed here: the segments from the point of joint
/// 1's axis nearest joint 2's origin, through every joint origin, to the end-point origin.
fn reference_clearance(
    model: &Model,
    fixture: &Fixture,
    q: &[f64],
    table_z: f64,
    radius: f64,
) -> f64 {
    let chain = Chain::new(model);
    let mut ws = Workspace::new(&chain);
    let pose = forward_kinematics(&chain, &mut ws, q);
    let n = model.n_joints();
    let mut pts: Vec<Vector3<f64>> = (1..n).map(|j| ws.joint_origin_world_mm(j)).collect();
    pts.push(pose.translation_mm);
    let o = ws.joint_origin_world_mm(0);
    let u = ws.joint_axis_world(0);
    let foot = o + u * u.dot(&(pts[0] - o));
    pts.insert(0, foot);
    let mut best = f64::INFINITY;
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        // Signed distance of the plane z = table_z, minimised over the segment by sampling it
        // finely (no use of the segment's linearity).
        for s in 0..=200 {
            let p = a + (b - a) * (s as f64 / 200.0);
            best = best.min(p.z - table_z - radius);
        }
        for c in &fixture.chucks_mm {
            // Closest point by projection, clamped.
            let d = b - a;
            let t = if d.norm() > 0.0 {
                ((c - a).dot(&d) / d.dot(&d)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            best = best.min((a + d * t - c).norm() - radius);
        }
    }
    best
}

fn plan_of(q: Vec<f64>) -> Plan {
    Plan {
        points: vec![PlanPoint {
            kind: PointKind::Data,
            chuck: 0,
            sphere: 0,
            bar: 0,
            shell_radius_mm: 460.0,
            latitude_deg: 0.0,
            longitude_deg: 0.0,
            q,
        }],
    }
}

#[test]
fn the_clearance_matches_a_reference_distance_on_random_poses() {
    let fixture = paper_fixture();
    let table_z = table_height_mm(&fixture);
    assert_eq!(
        table_z, 0.0,
        "the paper's chucks lie in the table plane z = 0"
    );
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for model in [
        puma560(),
        urdf("ur5_robot.urdf", [-500.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
    ] {
        let check = ArmCheck::new(&fixture, 25.0);
        let chain = Chain::new(&model);
        let mut ws = Workspace::new(&chain);
        for _ in 0..200 {
            let q = random_q_inset(&model, &mut rng, 0.0);
            forward_kinematics(&chain, &mut ws, &q);
            let got = check.clearance_at_last_fk(&ws, model.n_joints());
            let want = reference_clearance(&model, &fixture, &q, table_z, 25.0);
            // The reference samples the segments: it can only overestimate the table term.
            assert!(
                got.clearance_mm <= want + 1e-9 && got.clearance_mm >= want - 1e-6,
                "{}: {got:?} vs reference {want}",
                model.name()
            );
        }
    }
}

#[test]
fn a_pose_with_the_forearm_below_the_table_is_flagged() {
    let model = puma560();
    let fixture = paper_fixture();
    let margin = PlanOptions::default().min_endpoint_height_mm;
    // Search random poses for one whose forearm (link 3: joint 3 to joint 4) dips below the
    // table by the reference computation, with the plate itself above the margin.
    let chain = Chain::new(&model);
    let mut ws = Workspace::new(&chain);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let q = (0..20_000)
        .map(|_| random_q_inset(&model, &mut rng, 0.0))
        .find(|q| {
            let pose = forward_kinematics(&chain, &mut ws, q);
            let forearm_low = ws
                .joint_origin_world_mm(2)
                .z
                .min(ws.joint_origin_world_mm(3).z);
            pose.translation_mm.z > 30.0 && forearm_low < -10.0
        })
        .expect("a pose with the forearm below the table");
    assert!(reference_clearance(&model, &fixture, &q, 0.0, 0.0) < 0.0);
    let r = check_plan(&model, &fixture, &plan_of(q), 0.0, margin, 1.0);
    assert_eq!(r.interfering_points, 1);
    let c = r.min_clearance.unwrap();
    assert_eq!(c.obstacle, Obstacle::Table);
    assert!(c.clearance_mm < 0.0, "{c:?}");
    assert_eq!(r.first[0].index, 0);
}

#[test]
fn the_paper_plan_keeps_its_links_clear_and_a_thick_forearm_would_not() {
    let model = puma560();
    let fixture = paper_fixture();
    let opts = PlanOptions::default();
    let (plan, report) = plan_shells(&model, &fixture, &opts).unwrap();
    assert_eq!(plan.n_data(), 835);
    assert_eq!(report.rejected.arm_interference, 0);
    assert!(!report.base.as_ref().unwrap().inside_fixture);
    let r = check_plan(
        &model,
        &fixture,
        &plan,
        opts.link_radius_mm,
        opts.min_endpoint_height_mm,
        opts.path_sample_step,
    );
    assert_eq!((r.interfering_points, r.interfering_moves), (0, 0));
    // Every data point by the reference: clear by the margin.
    for p in plan.points.iter().filter(|p| p.kind == PointKind::Data) {
        let c = reference_clearance(&model, &fixture, &p.q, 0.0, opts.link_radius_mm);
        assert!(c >= opts.min_endpoint_height_mm - 1e-6, "{c}");
    }
    // The forearm's centre line passes about 35 mm above the table: a 40 mm capsule touches.
    let thick = check_plan(
        &model,
        &fixture,
        &plan,
        40.0,
        opts.min_endpoint_height_mm,
        1.0,
    );
    assert!(thick.interfering_points > 0, "{thick:?}");
    assert_eq!(thick.min_clearance.unwrap().link, 3, "the forearm");
}

fn small_grid() -> PlanOptions {
    PlanOptions {
        latitudes_deg: linspace(12.0, 72.0, 4),
        longitudes_deg: linspace(120.0, 240.0, 7),
        ..PlanOptions::default()
    }
}

#[test]
fn a_ur5_on_chuck_1_is_reported_inside_the_fixture_and_placed_it_plans_clear() {
    let fixture = paper_fixture();
    let opts = small_grid();
    // Without [root_in_world] the URDF's base link is the world origin: chuck 1.
    let on_chuck = urdf("ur5_robot.urdf", [0.0; 6]);
    let (_, report) = plan_shells(&on_chuck, &fixture, &opts).unwrap();
    let base = report.base.unwrap();
    assert!(base.inside_fixture);
    assert_eq!(base.nearest_chuck, 0);
    // Placed 500 mm behind chuck 1, as a fixture's [root_in_world] would.
    let placed = urdf("ur5_robot.urdf", [-500.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let (plan, report) = plan_shells(&placed, &fixture, &opts).unwrap();
    assert!(!report.base.as_ref().unwrap().inside_fixture);
    assert!(plan.n_data() > 50, "{report:?}");
    for p in &plan.points {
        let c = reference_clearance(&placed, &fixture, &p.q, 0.0, opts.link_radius_mm);
        assert!(c >= opts.min_endpoint_height_mm - 1e-6, "{c}");
    }
}

#[test]
fn a_ur10_mounted_below_the_table_has_every_reachable_point_rejected_for_its_links() {
    let fixture = paper_fixture();
    let opts = small_grid();
    // The shoulder (128 mm above the mount) ends up 72 mm below the table plane.
    let low = urdf("ur10_kinematics.urdf", [-700.0, 0.0, -200.0, 0.0, 0.0, 0.0]);
    let (plan, report) = plan_shells(&low, &fixture, &opts).unwrap();
    assert_eq!(plan.n_data(), 0);
    assert!(report.rejected.arm_interference > 0);
    assert_eq!(
        report.rejected.arm_interference + report.rejected.unreachable,
        report.grid_points,
        "{:?}",
        report.rejected
    );
}
