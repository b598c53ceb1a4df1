//! Plan options: the grid, the orientation strategy, the checks' thresholds, and their
//! validation against the model and the fixture.

use crate::cell::ik::{IkOptions, MAX_IK_JOINTS};
use crate::measure::fixture::Fixture;
use crate::model::Model;

use super::interference::DEFAULT_LINK_RADIUS_MM;
use super::types::Pairing;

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
    pub(super) fn candidates(&self, k: usize) -> Vec<(f64, f64)> {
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
    /// Radius (mm) of the capsule about each link's segment between consecutive joint frame
    /// origins (and from the last joint to the end point), kept `min_endpoint_height_mm` from the
    /// table plane and from every chuck at every sample of every move
    /// ([`super::interference`]). Default [`DEFAULT_LINK_RADIUS_MM`].
    pub link_radius_mm: f64,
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
    /// Unidirectional approach ([`mod@super::approach`]): a via point before each data point at its
    /// joints minus this angle on every revolute joint (deg), so that every revolute joint comes
    /// to every reading turning positively and a gear backlash is a constant offset. Default 0:
    /// off (the paper's plan).
    pub approach_deg: f64,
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
            link_radius_mm: DEFAULT_LINK_RADIUS_MM,
            min_manipulability: 0.01,
            characteristic_length_mm: 500.0,
            travel_margin_mm: 7.5,
            max_joint_step: 40.0,
            path_sample_step: 1.0,
            max_via_depth: 5,
            start_q: None,
            joint_limit_margin: 1.0,
            approach_deg: 0.0,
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
        self.check_grid()?;
        self.check_joints(model)?;
        self.check_fixture(fixture)?;
        self.check_orientation()?;
        self.check_thresholds(fixture)?;
        self.check_model(model)?;
        self.ik
            .validate()
            .map_err(|e| PlanError::InvalidOptions(e.to_string()))
    }

    /// The grid, the via depth and the sample step.
    fn check_grid(&self) -> Result<(), PlanError> {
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
        Ok(())
    }

    /// The joint limit margin against every joint's range.
    fn check_joints(&self, model: &Model) -> Result<(), PlanError> {
        let bad = |m: String| Err(PlanError::InvalidOptions(m));
        if let Some(j) = model.reading_joints().find(|j| {
            !(self.joint_limit_margin >= 0.0 && 2.0 * self.joint_limit_margin < j.upper - j.lower)
        }) {
            return bad(format!(
                "joint limit margin {} leaves no range of joint {} [{}, {}]",
                self.joint_limit_margin, j.name, j.lower, j.upper
            ));
        }
        Ok(())
    }

    /// The bar and the pairings against the fixture.
    fn check_fixture(&self, fixture: &Fixture) -> Result<(), PlanError> {
        let bad = |m: String| Err(PlanError::InvalidOptions(m));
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
        Ok(())
    }

    /// The orientation strategy's tilts and rolls.
    fn check_orientation(&self) -> Result<(), PlanError> {
        let bad = |m: String| Err(PlanError::InvalidOptions(m));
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
        Ok(())
    }

    /// The checks' thresholds: angles, lengths, steps, margins.
    fn check_thresholds(&self, fixture: &Fixture) -> Result<(), PlanError> {
        let bad = |m: String| Err(PlanError::InvalidOptions(m));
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
        if !(self.approach_deg >= 0.0 && self.approach_deg <= self.max_joint_step) {
            return bad(format!(
                "approach_deg must be in [0, max_joint_step {}], got {}",
                self.max_joint_step, self.approach_deg
            ));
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
        if !(self.link_radius_mm >= 0.0 && self.link_radius_mm.is_finite()) {
            return bad(format!(
                "link_radius_mm must be finite and 0 or more, got {}",
                self.link_radius_mm
            ));
        }
        Ok(())
    }

    /// The start and the arm's joint count.
    fn check_model(&self, model: &Model) -> Result<(), PlanError> {
        let bad = |m: String| Err(PlanError::InvalidOptions(m));
        if let Some(q) = &self.start_q
            && q.len() != model.n_readings()
        {
            return bad(format!(
                "start_q has {} values, the model {} joints",
                q.len(),
                model.n_readings()
            ));
        }
        if !(6..=MAX_IK_JOINTS).contains(&model.n_readings()) {
            return bad(format!(
                "shell planning needs an arm of 6 to {MAX_IK_JOINTS} joints, the model has {}",
                model.n_readings()
            ));
        }
        Ok(())
    }
}
