//! Off-line planning of ball-bar shells (paper.md, "path planning"; paper-notes.md, "The
//! measurement set-up").
//!
//! For each chosen chuck/sphere pairing the data points lie where latitude and longitude lines
//! cross on the upper hemisphere about the chuck, of radius the bar's length at mid-travel. At
//! each point the end-point orientation is chosen so that the bar, from the sphere to the chuck,
//! leaves the plate close to the plate normal (the end-point z axis), and it is varied from point
//! to point (tilt of the normal away from the bar, roll about the bar) so that the data excite the
//! wrist parameters. IK on the nominal model gives the joint readings. Between consecutive data
//! points the robot moves in a straight line in joint space; every move is checked on dense
//! samples for the bar's travel, the joint limits, the singularity margin, the IK branch and the
//! bar-plate angle, and when a check fails via points are inserted on the shell (bisecting the
//! great circle between the two points; at a via the plate normal may lie anywhere within
//! [`PlanOptions::fallback_cone_deg`] of the bar, IK choosing the orientation nearest the
//! straight move's midpoint) until every piece
//! passes.
//!
//! Conventions: latitude 0 deg is the table plane through the chuck (world z = chuck z), 90 deg
//! the pole above it; longitude 0 deg is the world +x axis, counter-clockwise about world z.
//! Chucks, spheres and bars are 0-based in the library and 1-based in plan files.
//!
//! The singularity margin is the normalised Yoshikawa measure `|det J_n|` of the 6 x 6 joint
//! Jacobian, with linear rows divided by [`PlanOptions::characteristic_length_mm`] and revolute
//! columns per radian. Its sign tells the IK branch apart: a path that keeps `|det J_n|` above the
//! threshold and its sign fixed cannot have changed branch (elbow, shoulder or wrist flip), for
//! each change passes through `det J = 0`.

use nalgebra::{Matrix3, Matrix6, Vector3};
use serde::Serialize;

use crate::cell::ik::{IkOptions, IkTarget, OrientationGoal, solve_ik};
use crate::measure::fixture::Fixture;
use crate::model::kinematics::{
    Chain, DEG, Workspace, forward_kinematics, joint_jacobian, rot_x, rot_z,
};
use crate::model::{Joint, JointKind, Model};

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

/// How the end-point orientation is chosen at each data point.
#[derive(Clone, Debug, PartialEq)]
pub enum OrientationStrategy {
    /// The plate normal points along the bar (towards the chuck); the roll is fixed.
    AlongBar,
    /// Cycle through tilts of the plate normal away from the bar (deg) and rolls about the bar
    /// (deg): point k of a pairing uses `tilts_deg[k % nt]` and `rolls_deg[(k / nt) % nr]`. A
    /// point whose first choice fails (unreachable, limits, singular) tries the others in turn.
    Varied {
        tilts_deg: Vec<f64>,
        rolls_deg: Vec<f64>,
    },
}

impl Default for OrientationStrategy {
    /// Tilts 0, 15, 30 deg and rolls -45, 0, 45 deg: nine wrist postures.
    fn default() -> Self {
        OrientationStrategy::Varied {
            tilts_deg: vec![0.0, 15.0, 30.0],
            rolls_deg: vec![-45.0, 0.0, 45.0],
        }
    }
}

impl OrientationStrategy {
    /// The (tilt, roll) candidates in the order point `k` tries them.
    fn candidates(&self, k: usize) -> Vec<(f64, f64)> {
        match self {
            OrientationStrategy::AlongBar => vec![(0.0, 0.0)],
            OrientationStrategy::Varied {
                tilts_deg,
                rolls_deg,
            } => {
                let nt = tilts_deg.len();
                let nr = rolls_deg.len();
                let all: Vec<(f64, f64)> = (0..nt * nr)
                    .map(|i| (tilts_deg[i % nt], rolls_deg[(i / nt) % nr]))
                    .collect();
                let first = k % all.len();
                (0..all.len())
                    .map(|i| all[(first + i) % all.len()])
                    .collect()
            }
        }
    }
}

/// Most latitudes, and most longitudes, of a grid (each).
pub const MAX_GRID_LINES: usize = 1000;
/// Most grid points (latitudes x longitudes) per pairing: planning takes about 0.1 ms a point.
pub const MAX_GRID_POINTS: usize = 20_000;
/// Deepest allowed via bisection ([`PlanOptions::max_via_depth`]).
pub const MAX_VIA_DEPTH: usize = 12;
/// Finest allowed path sample step ([`PlanOptions::path_sample_step`], deg or mm).
pub const MIN_PATH_SAMPLE_STEP: f64 = 1e-3;

/// Planning settings.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanOptions {
    /// Latitudes of the grid (deg above the table plane). Default 12 to 72 deg, 7 lines.
    pub latitudes_deg: Vec<f64>,
    /// Longitudes of the grid (deg about world z from +x). Default 15 lines from 120 to 240 deg:
    /// the third of the hemisphere facing the robot (which sits on the -x side); the far side
    /// would need the wrist to bend back beyond joint 5's limits.
    pub longitudes_deg: Vec<f64>,
    /// Pairings to plan, in order. Default: empty, meaning all chuck/sphere pairings.
    pub pairings: Vec<Pairing>,
    /// Index of the bar in `fixture.bars`; the shell radius is its reference length. Default 0.
    pub bar: usize,
    pub orientation: OrientationStrategy,
    /// Most the bar may lean from the plate normal (deg) at every point of every move, so that
    /// the bar clears the plate and the other spheres. Default 60 deg.
    pub max_bar_angle_deg: f64,
    /// How many of the orientation strategy's candidates a point tries, from its own in the
    /// cycle onwards, before the fallback. Default 2.
    pub orientation_tries: usize,
    /// Data points per grid point, each with another of the orientation strategy's candidates
    /// (all of them are tried, in the cycle's order). Default 1; more makes a candidate pool for
    /// pose selection ([`crate::cell::select`]).
    pub orientations_per_point: usize,
    /// The fallback, and the goal at via points: the plate normal anywhere within this cone
    /// about the bar (deg), IK choosing the orientation nearest the previous point's. Default
    /// 40 deg.
    pub fallback_cone_deg: f64,
    /// Lowest allowed end-point frame origin above the chuck plane (mm), at every sample of every
    /// move: the plate must not touch the table. Default 20 mm.
    pub min_endpoint_height_mm: f64,
    /// Lowest allowed normalised Yoshikawa measure `|det J_n|` (see the module docs), at every
    /// point and along every move. Default 0.01.
    pub min_manipulability: f64,
    /// Length dividing the linear rows of the Jacobian in the manipulability measure (mm).
    /// Default 500 mm (about a link length of a PUMA 560).
    pub characteristic_length_mm: f64,
    /// The bar must stay this far inside its travel on the nominal model along every move (mm),
    /// leaving room for the true robot's deviation. Default 7.5 mm (of 37.5 mm each side).
    pub travel_margin_mm: f64,
    /// Largest joint change between consecutive points, data or via (deg, or mm for prismatic
    /// joints); longer moves get via points. Default 40.
    pub max_joint_step: f64,
    /// Spacing of the dense samples that check each move (largest joint change between samples,
    /// deg or mm). Default 1.
    pub path_sample_step: f64,
    /// Deepest bisection of a move into via points (up to 2^depth - 1 vias). Default 5.
    pub max_via_depth: usize,
    /// Joint readings to start each pairing's IK from; the first data point of a pairing takes
    /// the IK branch nearest to it. Default `None`: the middle of the joint limits, then seeded
    /// random starts.
    pub start_q: Option<Vec<f64>>,
    /// Every planned joint reading stays this far inside its joint's limits (deg, or mm for
    /// prismatic joints), so that servo repeatability and backlash never carry the real joint past
    /// a limit. Default 1.
    pub joint_limit_margin: f64,
    /// Settings of the IK solves. Default [`IkOptions::default`].
    pub ik: IkOptions,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            latitudes_deg: linspace(12.0, 72.0, 7),
            longitudes_deg: linspace(120.0, 240.0, 15),
            pairings: Vec::new(),
            bar: 0,
            orientation: OrientationStrategy::default(),
            max_bar_angle_deg: 60.0,
            orientation_tries: 2,
            orientations_per_point: 1,
            fallback_cone_deg: 40.0,
            min_endpoint_height_mm: 20.0,
            min_manipulability: 0.01,
            characteristic_length_mm: 500.0,
            travel_margin_mm: 7.5,
            max_joint_step: 40.0,
            path_sample_step: 1.0,
            max_via_depth: 5,
            start_q: None,
            joint_limit_margin: 1.0,
            ik: IkOptions::default(),
        }
    }
}

/// `n` evenly spaced values from `a` to `b` inclusive (`a` alone if `n == 1`).
pub fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    match n {
        0 => vec![],
        1 => vec![a],
        _ => (0..n)
            .map(|i| a + (b - a) * i as f64 / (n - 1) as f64)
            .collect(),
    }
}

/// Why a plan cannot be made or read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("invalid plan options: {0}")]
    InvalidOptions(String),
}

impl PlanOptions {
    /// Checks the options against the model and the fixture.
    pub fn validate(&self, model: &Model, fixture: &Fixture) -> Result<(), PlanError> {
        let bad = |m: String| Err(PlanError::InvalidOptions(m));
        if self.latitudes_deg.is_empty() || self.longitudes_deg.is_empty() {
            return bad("the grid needs at least one latitude and one longitude".into());
        }
        let (n_lat, n_lon) = (self.latitudes_deg.len(), self.longitudes_deg.len());
        if n_lat > MAX_GRID_LINES || n_lon > MAX_GRID_LINES || n_lat * n_lon > MAX_GRID_POINTS {
            return bad(format!(
                "{n_lat} latitudes x {n_lon} longitudes is too large a grid: at most \
                 {MAX_GRID_LINES} lines each and {MAX_GRID_POINTS} points"
            ));
        }
        if self.max_via_depth > MAX_VIA_DEPTH {
            return bad(format!(
                "max_via_depth {} is above {MAX_VIA_DEPTH}",
                self.max_via_depth
            ));
        }
        if self.path_sample_step < MIN_PATH_SAMPLE_STEP {
            return bad(format!(
                "path_sample_step {} is below {MIN_PATH_SAMPLE_STEP}",
                self.path_sample_step
            ));
        }
        if let Some(l) = self
            .latitudes_deg
            .iter()
            .find(|l| !(**l >= 0.0 && **l < 90.0))
        {
            return bad(format!(
                "latitude {l} deg is outside [0, 90) (the upper hemisphere, pole excluded)"
            ));
        }
        if self.longitudes_deg.iter().any(|l| !l.is_finite()) {
            return bad("longitudes must be finite".into());
        }
        if let Some(j) = model.reading_joints().find(|j| {
            !(self.joint_limit_margin >= 0.0 && 2.0 * self.joint_limit_margin < j.upper - j.lower)
        }) {
            return bad(format!(
                "joint limit margin {} leaves no range of joint {} [{}, {}]",
                self.joint_limit_margin, j.name, j.lower, j.upper
            ));
        }
        if self.bar >= fixture.bars.len() {
            return bad(format!(
                "bar {} does not exist (the fixture has {})",
                self.bar + 1,
                fixture.bars.len()
            ));
        }
        for (k, p) in self.pairings.iter().enumerate() {
            if self.pairings[..k].contains(p) {
                return bad(format!(
                    "pairing chuck {} sphere {} is given twice",
                    p.chuck + 1,
                    p.sphere + 1
                ));
            }
            if p.chuck >= fixture.chucks_mm.len() || p.sphere >= fixture.spheres_mm.len() {
                return bad(format!(
                    "pairing chuck {} sphere {} is outside the fixture ({} chucks, {} spheres)",
                    p.chuck + 1,
                    p.sphere + 1,
                    fixture.chucks_mm.len(),
                    fixture.spheres_mm.len()
                ));
            }
        }
        if let OrientationStrategy::Varied {
            tilts_deg,
            rolls_deg,
        } = &self.orientation
        {
            if tilts_deg.is_empty() || rolls_deg.is_empty() {
                return bad("the varied orientation needs at least one tilt and one roll".into());
            }
            if tilts_deg
                .iter()
                .any(|t| t.is_nan() || t.abs() > self.max_bar_angle_deg)
                || rolls_deg.iter().any(|r| !r.is_finite())
            {
                return bad("tilts must lie within max_bar_angle_deg, rolls be finite".into());
            }
        }
        let positive = [
            ("max_bar_angle_deg", self.max_bar_angle_deg),
            ("characteristic_length_mm", self.characteristic_length_mm),
            ("max_joint_step", self.max_joint_step),
            ("path_sample_step", self.path_sample_step),
            ("fallback_cone_deg", self.fallback_cone_deg),
        ];
        for (name, v) in positive {
            if !(v > 0.0 && v.is_finite()) {
                return bad(format!("{name} must be positive, got {v}"));
            }
        }
        if self.fallback_cone_deg > self.max_bar_angle_deg {
            return bad("fallback_cone_deg must not exceed max_bar_angle_deg".into());
        }
        let bar = &fixture.bars[self.bar];
        if !(self.travel_margin_mm >= 0.0 && self.travel_margin_mm < 0.5 * bar.travel_mm) {
            return bad(format!(
                "travel_margin_mm must be in [0, {}) for bar {}",
                0.5 * bar.travel_mm,
                bar.name
            ));
        }
        if self.min_manipulability.is_nan()
            || self.min_manipulability < 0.0
            || !self.min_endpoint_height_mm.is_finite()
        {
            return bad("min_manipulability must be >= 0, min_endpoint_height_mm finite".into());
        }
        if let Some(q) = &self.start_q
            && q.len() != model.n_readings()
        {
            return bad(format!(
                "start_q has {} values, the model {} joints",
                q.len(),
                model.n_readings()
            ));
        }
        if model.n_readings() != 6 {
            return bad("shell planning needs a 6-joint arm".into());
        }
        self.ik
            .validate()
            .map_err(|e| PlanError::InvalidOptions(e.to_string()))
    }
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
    /// No move from the previous point stays in travel, in branch and clear, even with vias.
    pub no_path: usize,
}

impl Rejections {
    pub fn total(&self) -> usize {
        self.unreachable + self.joint_limit + self.singular + self.interference + self.no_path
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
    /// Smallest `|det J_n|` over the data points.
    pub min_manipulability: f64,
    /// Largest |bar length - reference| (mm, nominal model) over all dense move samples.
    pub max_bar_deviation_mm: f64,
}

/// What the planner did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlanReport {
    pub bar: String,
    pub shell_radius_mm: f64,
    pub pairings: Vec<PairingReport>,
    pub grid_points: usize,
    pub planned: usize,
    pub via_points: usize,
    pub rejected: Rejections,
}

/// The normalised Yoshikawa measure `det J_n` (signed; see the module docs) at the last
/// [`forward_kinematics`] in `ws`. The model must have 6 joints.
pub fn signed_manipulability(
    chain: &Chain,
    ws: &Workspace,
    joints: &[Joint],
    characteristic_length_mm: f64,
) -> f64 {
    // The determinant does not depend on the reference point of the linear rows.
    let origin = ws.world_from_endpoint().translation_mm;
    let cols = joint_jacobian(chain, ws, &origin);
    let mut j = Matrix6::zeros();
    for (c, col) in cols.iter().enumerate() {
        let per = match joints[c].kind {
            JointKind::Revolute => 1.0 / DEG,
            JointKind::Prismatic => characteristic_length_mm,
        };
        for k in 0..3 {
            j[(k, c)] = col[k] * per / characteristic_length_mm;
            j[(3 + k, c)] = col[3 + k] * per;
        }
    }
    j.determinant()
}

/// A point on the shell with its orientation and joint readings.
#[derive(Clone, Debug)]
struct Node {
    /// Unit direction from the chuck to the sphere (world).
    dir: Vector3<f64>,
    q: Vec<f64>,
}

/// The furthest stage a candidate reached, in order of the checks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Stage {
    Unreachable,
    JointLimit,
    Singular,
    Interference,
    NoPath,
}

struct Planner<'a> {
    model: &'a Model,
    /// The actuated joints (the readings' and the joint Jacobian's columns).
    reading_joints: Vec<Joint>,
    /// The same robot with joint limits opened wide, to tell limits from reach.
    relaxed: Model,
    chain: Chain,
    ws: Workspace,
    fixture: &'a Fixture,
    opts: &'a PlanOptions,
    chuck: Vector3<f64>,
    sphere: Vector3<f64>,
    radius_mm: f64,
    /// Sign of `det J_n` of the pairing's branch, once its first point is planned.
    branch: Option<f64>,
    max_dev_mm: f64,
}

impl Planner<'_> {
    fn shell_dir(lat_deg: f64, lon_deg: f64) -> Vector3<f64> {
        let (sl, cl) = (lat_deg * DEG).sin_cos();
        let (so, co) = (lon_deg * DEG).sin_cos();
        Vector3::new(cl * co, cl * so, sl)
    }

    /// world_from_endpoint at shell direction `dir`: plate normal tilted by `tilt` from the bar
    /// (which points from the sphere to the chuck, `-dir`), rolled by `roll` about it.
    fn orientation(dir: &Vector3<f64>, tilt_deg: f64, roll_deg: f64) -> Matrix3<f64> {
        let z = -dir;
        // East along the latitude line; defined away from the pole, which the grid excludes.
        let east = Vector3::z().cross(dir);
        let x = east.try_normalize(1e-9).unwrap_or(Vector3::y());
        let y = z.cross(&x);
        let reference = Matrix3::from_columns(&[x, y, z]);
        reference * rot_z(roll_deg * DEG) * rot_x(tilt_deg * DEG)
    }

    fn target(&self, dir: &Vector3<f64>, rotation: &Matrix3<f64>) -> IkTarget {
        IkTarget {
            point_endpoint_mm: self.sphere,
            target_world_mm: self.chuck + dir * self.radius_mm,
            orientation: OrientationGoal::Rotation {
                world_from_endpoint: *rotation,
                tolerance_deg: 1e-6,
            },
        }
    }

    /// Position on the shell with the plate normal anywhere within the fallback cone about the
    /// bar (IK picks the orientation nearest its seed).
    fn cone_target(&self, dir: &Vector3<f64>) -> IkTarget {
        IkTarget {
            point_endpoint_mm: self.sphere,
            target_world_mm: self.chuck + dir * self.radius_mm,
            orientation: OrientationGoal::AxisWithin {
                axis_endpoint: Vector3::z(),
                direction_world: -dir,
                cone_deg: self.opts.fallback_cone_deg,
            },
        }
    }

    fn manipulability(&mut self, q: &[f64]) -> f64 {
        forward_kinematics(&self.chain, &mut self.ws, q);
        signed_manipulability(
            &self.chain,
            &self.ws,
            &self.reading_joints,
            self.opts.characteristic_length_mm,
        )
    }

    /// Clearance checks at the last FK: bar-plate angle and plate height. Also returns the bar
    /// length (mm).
    fn clear_at_last_fk(&self) -> (bool, f64) {
        let pose = self.ws.world_from_endpoint();
        let p = pose.transform_point(&self.sphere);
        let to_chuck = self.chuck - p;
        let length = to_chuck.norm();
        let normal = pose.rotation * Vector3::z();
        let cos = normal.dot(&to_chuck) / length.max(1e-12);
        let clear = cos >= (self.opts.max_bar_angle_deg * DEG).cos()
            && pose.translation_mm.z - self.chuck.z >= self.opts.min_endpoint_height_mm;
        (clear, length)
    }

    /// Plans one data point from orientation candidate (tilt, roll), seeded by `seeds`.
    fn solve_point(
        &mut self,
        dir: &Vector3<f64>,
        candidate: Option<(f64, f64)>,
        seeds: &[&[f64]],
        restarts: usize,
    ) -> Result<Node, Stage> {
        let target = match candidate {
            Some((tilt, roll)) => self.target(dir, &Self::orientation(dir, tilt, roll)),
            None => self.cone_target(dir),
        };
        let mut ik = self.opts.ik;
        ik.random_restarts = restarts;
        let Ok(sol) = solve_ik(self.model, &self.chain, &mut self.ws, &target, seeds, &ik) else {
            return Err(Stage::Unreachable);
        };
        let mut q = sol.q;
        let mut m = self.manipulability(&q);
        if self.branch.is_some_and(|b| b * m < 0.0) {
            // Most often the wrist flipped (q4 + 180, -q5, q6 + 180 is the same pose for a
            // spherical wrist): retry from the flipped seed, which lies in the other branch.
            let mut flipped = q.clone();
            flipped[3] += 180.0;
            flipped[4] = -flipped[4];
            flipped[5] += 180.0;
            ik.random_restarts = 0;
            match solve_ik(
                self.model,
                &self.chain,
                &mut self.ws,
                &target,
                &[&flipped],
                &ik,
            ) {
                Ok(s) => {
                    q = s.q;
                    m = self.manipulability(&q);
                }
                Err(_) => return Err(Stage::JointLimit),
            }
        }
        if m.abs() < self.opts.min_manipulability || self.branch.is_some_and(|b| b * m < 0.0) {
            return Err(Stage::Singular);
        }
        if !self.clear_at_last_fk().0 {
            return Err(Stage::Interference);
        }
        Ok(Node { dir: *dir, q })
    }

    /// Whether IK without joint limits reaches the point with orientation (tilt, roll): tells a
    /// joint-limit rejection from an unreachable one (run only once all candidates failed).
    fn reachable_ignoring_limits(
        &mut self,
        dir: &Vector3<f64>,
        tilt: f64,
        roll: f64,
        seed: &[f64],
    ) -> bool {
        let rotation = Self::orientation(dir, tilt, roll);
        let target = self.target(dir, &rotation);
        let mut ik = self.opts.ik;
        ik.random_restarts = 4;
        solve_ik(
            &self.relaxed,
            &self.chain,
            &mut self.ws,
            &target,
            &[seed],
            &ik,
        )
        .is_ok()
    }

    /// Whether the straight joint move `a -> b` passes every dense-sample check.
    fn move_ok(&mut self, a: &[f64], b: &[f64]) -> bool {
        let bar = &self.fixture.bars[self.opts.bar];
        let lo = bar.min_length_mm() + self.opts.travel_margin_mm;
        let hi = bar.max_length_mm() - self.opts.travel_margin_mm;
        let step = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        if step > self.opts.max_joint_step {
            return false;
        }
        let n = (step / self.opts.path_sample_step).ceil().max(1.0) as usize;
        let branch = self.branch.unwrap_or(1.0);
        let mut q = vec![0.0; a.len()];
        let mut max_dev: f64 = 0.0;
        for s in 0..=n {
            let t = s as f64 / n as f64;
            for j in 0..q.len() {
                q[j] = a[j] + (b[j] - a[j]) * t;
            }
            let m = self.manipulability(&q);
            let (clear, length) = self.clear_at_last_fk();
            if !clear || length < lo || length > hi || m * branch < self.opts.min_manipulability {
                return false;
            }
            max_dev = max_dev.max((length - bar.reference_length_mm).abs());
        }
        self.max_dev_mm = self.max_dev_mm.max(max_dev);
        true
    }

    /// Via points (in order) that connect `a` to `b`, bisecting on the great circle.
    fn connect(&mut self, a: &Node, b: &Node, depth: usize) -> Option<Vec<Node>> {
        if self.move_ok(&a.q, &b.q) {
            return Some(Vec::new());
        }
        if depth == 0 {
            return None;
        }
        let mid_dir = slerp_dir(&a.dir, &b.dir);
        let q_mid: Vec<f64> = a.q.iter().zip(&b.q).map(|(x, y)| 0.5 * (x + y)).collect();
        let target = self.cone_target(&mid_dir);
        let mut ik = self.opts.ik;
        ik.random_restarts = 0;
        let seeds: [&[f64]; 2] = [&q_mid, &a.q];
        let sol = solve_ik(self.model, &self.chain, &mut self.ws, &target, &seeds, &ik).ok()?;
        let m = self.manipulability(&sol.q);
        if m * self.branch.unwrap_or(1.0) < self.opts.min_manipulability {
            return None;
        }
        let mid = Node {
            dir: mid_dir,
            q: sol.q,
        };
        let mut vias = self.connect(a, &mid, depth - 1)?;
        let tail = self.connect(&mid, b, depth - 1)?;
        vias.push(mid);
        vias.extend(tail);
        Some(vias)
    }
}

/// The unit vector halfway along the great circle from `a` to `b` (both unit).
fn slerp_dir(a: &Vector3<f64>, b: &Vector3<f64>) -> Vector3<f64> {
    let s = a + b;
    // Antipodal points have no unique midpoint; go over the top.
    s.try_normalize(1e-9)
        .unwrap_or_else(|| a.cross(&Vector3::z()).cross(a).normalize())
}

fn lat_lon_deg(dir: &Vector3<f64>) -> (f64, f64) {
    let lat = dir.z.clamp(-1.0, 1.0).asin() / DEG;
    let mut lon = dir.y.atan2(dir.x) / DEG;
    if lon < 0.0 {
        lon += 360.0;
    }
    (lat, lon)
}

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
        .reading_joints()
        .map(|j| 0.5 * (j.lower + j.upper))
        .collect();
    let start_q = opts.start_q.clone().unwrap_or(mid_q);

    let mut plan = Plan::default();
    let mut reports = Vec::new();
    let mut planner = Planner {
        model,
        reading_joints: model.reading_joints().cloned().collect(),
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

/// The model with limits narrowed by the margin (everything the planner checks sees only
/// those), and the same with limits opened wide (to tell limits from reach).
fn narrowed_models(model: &Model, opts: &PlanOptions) -> Result<(Model, Model), PlanError> {
    let with_limits = |widen: f64| {
        let joints: Vec<Joint> = model
            .joints()
            .iter()
            .map(|j| Joint {
                lower: j.lower - widen,
                upper: j.upper + widen,
                ..j.clone()
            })
            .collect();
        model
            .with_joint_limits(&joints)
            .map_err(|e| PlanError::InvalidOptions(e.to_string()))
    };
    let narrowed = with_limits(-opts.joint_limit_margin)?;
    let relaxed = with_limits(720.0 - opts.joint_limit_margin)?;
    Ok((narrowed, relaxed))
}

/// What [`reconnect`] did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ReconnectReport {
    /// Moves between kept data points planned afresh (straight, or through new via points).
    pub replanned_moves: usize,
    /// Moves for which no fresh path passed the checks, so the candidate plan's own path was
    /// kept (its dropped data points become via points).
    pub kept_paths: usize,
    pub via_points: usize,
}

/// The data points of `plan` with `keep[k]` set (`k` counting data points), in the plan's order,
/// connected afresh: between consecutive kept points of one pairing the planner's move checks
/// (travel, limits, clearance, singularity, branch) and via-point bisection run again; where they
/// find no path, the plan's own path between the two points is kept, which passed them when the
/// plan was made. `opts` are the options the plan was made with.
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
    opts.validate(model, fixture)?;
    let (narrowed, relaxed) = narrowed_models(model, opts)?;
    let chain = Chain::new(&narrowed);
    let ws = Workspace::new(&chain);
    let mut planner = Planner {
        reading_joints: narrowed.reading_joints().cloned().collect(),
        model: &narrowed,
        relaxed,
        chain,
        ws,
        fixture,
        opts,
        chuck: Vector3::zeros(),
        sphere: Vector3::zeros(),
        radius_mm: 0.0,
        branch: None,
        max_dev_mm: 0.0,
    };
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
        let node = Node {
            dir: Planner::shell_dir(p.latitude_deg, p.longitude_deg),
            q: p.q.clone(),
        };
        let same_pairing = last.as_ref().is_some_and(|(i, _)| {
            let a = &plan.points[*i];
            (a.chuck, a.sphere, a.bar) == (p.chuck, p.sphere, p.bar)
        });
        if same_pairing {
            let (li, lnode) = last.as_ref().expect("checked");
            match planner.connect(lnode, &node, opts.max_via_depth) {
                Some(vias) => {
                    report.replanned_moves += 1;
                    report.via_points += vias.len();
                    for v in vias {
                        let (lat, lon) = lat_lon_deg(&v.dir);
                        out.points.push(PlanPoint {
                            kind: PointKind::Via,
                            latitude_deg: lat,
                            longitude_deg: lon,
                            q: v.q,
                            ..p.clone()
                        });
                    }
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
    Ok((out, report))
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
