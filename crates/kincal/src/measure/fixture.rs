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

impl Fixture {
    /// Index of a bar by name.
    pub fn bar_index(&self, name: &str) -> Option<usize> {
        self.bars.iter().position(|b| b.name == name)
    }
}
