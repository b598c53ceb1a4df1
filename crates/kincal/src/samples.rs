//! Built-in sample models and set-ups, so that examples and tests start from something real.

use nalgebra::Vector3;

use crate::measure::fixture::{BallBar, Fixture};
use crate::model::{Joint, JointKind, Model};

/// Names of the built-in models, for `kincal model show NAME`.
pub const MODEL_NAMES: &[&str] = &["puma560"];

/// A built-in model by name.
pub fn model(name: &str) -> Option<Model> {
    match name {
        "puma560" | "puma" => Some(puma560()),
        _ => None,
    }
}

/// The PUMA 560 of paper.md Table II, with paper-notes.md's documented choices for the rows the
/// paper lacks: the shoulder 660 mm up and a 180 mm shoulder offset (so that with z3 = -30.91 mm
/// the arm plane is 149.09 mm from joint 1's axis). The base placement L1 is moved from
/// paper-notes.md's 500 mm (as the notes allow) so that the 460 mm and 610 mm shells are mostly
/// reachable: joint 1's axis stands 800 mm behind chuck 1 (world x = -800 mm) and the robot's
/// mounting plane is 200 mm below the chuck table (world z = -200 mm), so the shoulder is 460 mm
/// above the table. With the base at 500 mm, the shell's near side comes within the pedestal and
/// its far side beyond the arm's reach (see `kincal::cell::plan`).
///
/// World frame: the chuck fixture's (chuck 1 at the origin, z up). End-point frame: 56.25 mm
/// along joint 6's axis from the wrist centre (L7).
///
/// Joint limits are Corke's PUMA 560 limits (Robotics Toolbox `mdl_puma560`: J2 [-45, 225],
/// J3 [-225, 45] deg) mapped into this zero convention: joints 2 and 3 turn about the opposite
/// axis to Corke's (here `q = (0, -90, 90, 0, 0, 0)` is Corke's arm-up `qr = (0, 90, -90, ...)`),
/// so their ranges are negated, J2 [-225, 45] and J3 [-45, 225]; joints 1, 4, 5 and 6 share
/// Corke's zero and sense. (paper-notes.md lists J2 and J3 the other way round; with those the
/// upper arm could point down into the pedestal but not up.)
pub fn puma560() -> Model {
    // (name, limits in deg), then the links as rows x, y, z (mm), alpha, beta, gamma (deg).
    let joints = [
        ("J1", -160.0, 160.0),
        ("J2", -225.0, 45.0),
        ("J3", -45.0, 225.0),
        ("J4", -110.0, 170.0),
        ("J5", -100.0, 100.0),
        ("J6", -266.0, 266.0),
    ]
    .into_iter()
    .map(|(name, lower, upper)| Joint {
        name: name.to_string(),
        kind: JointKind::Revolute,
        lower,
        upper,
    })
    .collect();
    let links: [[f64; 6]; 7] = [
        [-800.0, 0.0, -200.0, 0.0, 0.0, 0.0],
        [-180.0, 0.0, 660.0, 90.0, 0.0, -90.0],
        [431.8, 0.0, -30.91, 0.0, 0.0, 0.0],
        [433.07, -20.32, 0.0, 90.0, 0.0, 90.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, -90.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 90.0],
        [0.0, 0.0, 56.25, 0.0, 0.0, 0.0],
    ];
    let offsets_deg = [0.0, 0.0, -90.0, 0.0, 0.0, 0.0];
    let mut params = Vec::with_capacity(54);
    for (l, link) in links.iter().enumerate() {
        params.extend_from_slice(link);
        if l < 6 {
            params.extend_from_slice(&[offsets_deg[l], 1.0]);
        }
    }
    Model::try_new("puma560", joints, params).expect("the built-in PUMA 560 is valid")
}

/// Side of the equilateral chuck triangle on the table (mm). The paper gives no size; Fig. 1
/// suggests some tens of cm (paper-notes.md).
pub const PAPER_CHUCK_SIDE_MM: f64 = 170.0;
/// Side of the equilateral sphere triangle on the end-point plate (mm).
pub const PAPER_SPHERE_SIDE_MM: f64 = 85.0;
/// Height of the sphere centres above the end-point frame, along joint 6's axis (mm).
pub const PAPER_SPHERE_STANDOFF_MM: f64 = 25.0;

/// The paper's measurement set-up: three chucks on an equilateral table triangle (chuck 1 at the
/// world origin, the triangle in the table plane z = 0, pointing away from the robot), three
/// spheres on an equilateral plate centred on joint 6's axis, and a ball-bar of 460 mm with a
/// 150 mm extension rod (610 mm), 75 mm of LVDT travel.
pub fn paper_fixture() -> Fixture {
    let c = PAPER_CHUCK_SIDE_MM;
    let h = c * 3f64.sqrt() / 2.0;
    let chucks_mm = vec![
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(h, c / 2.0, 0.0),
        Vector3::new(h, -c / 2.0, 0.0),
    ];
    let r = PAPER_SPHERE_SIDE_MM / 3f64.sqrt();
    let spheres_mm = (0..3)
        .map(|k| {
            let a = (90.0 + 120.0 * k as f64).to_radians();
            Vector3::new(r * a.cos(), r * a.sin(), PAPER_SPHERE_STANDOFF_MM)
        })
        .collect();
    Fixture {
        chucks_mm,
        spheres_mm,
        bars: vec![
            BallBar {
                name: "bar460".into(),
                reference_length_mm: 460.0,
                travel_mm: 75.0,
            },
            BallBar {
                name: "bar610".into(),
                reference_length_mm: 610.0,
                travel_mm: 75.0,
            },
        ],
    }
}
