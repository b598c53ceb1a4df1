//! The measurement set-up: chucks fixed in the world, spheres fixed on the end-point, and the
//! ball-bar (an LVDT with a limited travel around a reference length) that joins one to the other.

use nalgebra::Vector3;

/// One ball-bar configuration (the bar alone, or with an extension rod).
#[derive(Clone, Debug, PartialEq)]
pub struct BallBar {
    pub name: String,
    /// Centre-to-centre length (mm) at mid-travel of the LVDT.
    pub reference_length_mm: f64,
    /// Full LVDT travel (mm); readings lie within `reference ± travel / 2`.
    pub travel_mm: f64,
}

impl BallBar {
    /// Shortest length (mm) the bar can read.
    pub fn min_length_mm(&self) -> f64 {
        self.reference_length_mm - 0.5 * self.travel_mm
    }
    /// Longest length (mm) the bar can read.
    pub fn max_length_mm(&self) -> f64 {
        self.reference_length_mm + 0.5 * self.travel_mm
    }
    /// Whether a length (mm) is inside the bar's travel.
    pub fn in_travel(&self, length_mm: f64) -> bool {
        length_mm >= self.min_length_mm() && length_mm <= self.max_length_mm()
    }
}

/// Chucks (world frame, mm), spheres (end-point frame, mm) and the bars in use.
#[derive(Clone, Debug, PartialEq)]
pub struct Fixture {
    pub chucks_mm: Vec<Vector3<f64>>,
    pub spheres_mm: Vec<Vector3<f64>>,
    pub bars: Vec<BallBar>,
}

/// Horizontal distance (mm) from a chuck within which a robot base is taken to stand on the
/// fixture: a base is wider than this, and a ball-bar needs room around its chuck.
pub const BASE_CLEARANCE_MM: f64 = 150.0;

/// Where a robot's base stands relative to the chucks (world frame, horizontal = x, y).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BasePlacement {
    /// The base point in the world frame (mm): joint 1's origin.
    pub base_world_mm: [f64; 3],
    /// The nearest chuck (0-based) and its horizontal distance (mm) from the base.
    pub nearest_chuck: usize,
    pub nearest_chuck_distance_mm: f64,
    /// Whether the base is within the chucks' footprint: the circle about their centroid
    /// through the farthest chuck, or within [`BASE_CLEARANCE_MM`] of a chuck.
    pub inside_fixture: bool,
}

impl Fixture {
    /// Where a base at `base_world_mm` stands relative to the chucks; `None` without chucks.
    pub fn base_placement(&self, base_world_mm: &Vector3<f64>) -> Option<BasePlacement> {
        let horizontal = |a: &Vector3<f64>, b: &Vector3<f64>| (a.xy() - b.xy()).norm();
        let (nearest_chuck, d) = self
            .chucks_mm
            .iter()
            .map(|c| horizontal(c, base_world_mm))
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        let n = self.chucks_mm.len() as f64;
        let centroid = self.chucks_mm.iter().sum::<Vector3<f64>>() / n;
        let radius = self
            .chucks_mm
            .iter()
            .map(|c| horizontal(c, &centroid))
            .fold(0.0f64, f64::max);
        let inside = d < BASE_CLEARANCE_MM || horizontal(base_world_mm, &centroid) < radius;
        Some(BasePlacement {
            base_world_mm: [base_world_mm.x, base_world_mm.y, base_world_mm.z],
            nearest_chuck,
            nearest_chuck_distance_mm: d,
            inside_fixture: inside,
        })
    }

    /// Index of a bar by name.
    pub fn bar_index(&self, name: &str) -> Option<usize> {
        self.bars.iter().position(|b| b.name == name)
    }
}
