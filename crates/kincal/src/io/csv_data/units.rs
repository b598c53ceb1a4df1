//! Unit checks of a measurement CSV: data whose scale says metres (for mm) or radians (for deg).

use nalgebra::Vector3;

use super::columns::Col;
use super::header::Layout;
use super::report::Ctx;
use crate::io::{IoError, IoErrorKind};
use crate::measure::fixture::Fixture;
use crate::model::{JointKind, Model};

/// What the unit checks need, gathered row by row (see [`check_units`]).
pub(super) struct UnitEvidence {
    first_row_line: usize,
    rows: usize,
    lengths: usize,
    /// Line and bar of the first ball-bar reading.
    first_length: (usize, usize),
    longest: f64,
    all_lengths_tiny: bool,
    /// 1/100 of the model's reach (mm).
    tiny_position_mm: f64,
    positions: usize,
    first_position_line: usize,
    farthest: f64,
    all_positions_tiny: bool,
    /// The largest |q| of any revolute joint (deg).
    largest_revolute: f64,
}

impl UnitEvidence {
    pub fn new(model: &Model) -> Self {
        UnitEvidence {
            first_row_line: 0,
            rows: 0,
            lengths: 0,
            first_length: (0, 0),
            longest: 0.0,
            all_lengths_tiny: true,
            tiny_position_mm: 0.01 * reach_mm(model),
            positions: 0,
            first_position_line: 0,
            farthest: 0.0,
            all_positions_tiny: true,
            largest_revolute: 0.0,
        }
    }

    /// A data row at `line` with joint readings `q` (deg or mm); `revolute` lists the revolute
    /// joints.
    #[inline]
    pub fn row(&mut self, line: usize, q: &[f64], revolute: &[usize]) {
        if self.rows == 0 {
            self.first_row_line = line;
        }
        self.rows += 1;
        for &j in revolute {
            self.largest_revolute = self.largest_revolute.max(q[j].abs());
        }
    }

    /// A ball-bar length (mm) of bar `bar`, whose reference length is `reference_length_mm`.
    #[inline]
    pub fn ballbar(&mut self, line: usize, bar: usize, length_mm: f64, reference_length_mm: f64) {
        if self.lengths == 0 {
            self.first_length = (line, bar);
        }
        self.lengths += 1;
        self.longest = self.longest.max(length_mm);
        self.all_lengths_tiny &= length_mm < 0.01 * reference_length_mm;
    }

    /// A measured position `distance_mm` from the origin of its frame.
    #[inline]
    pub fn position(&mut self, line: usize, distance_mm: f64) {
        if self.positions == 0 {
            self.first_position_line = line;
        }
        self.positions += 1;
        self.farthest = self.farthest.max(distance_mm);
        self.all_positions_tiny &= distance_mm < self.tiny_position_mm;
    }
}

/// The largest distance (mm) the end-point can be from the world origin, roughly: every link
/// offset plus every prismatic travel.
fn reach_mm(model: &Model) -> f64 {
    let links: f64 = (0..model.n_links())
        .map(|l| {
            let p = model.link_params(l);
            Vector3::new(p[0], p[1], p[2]).norm()
        })
        .sum();
    let travel: f64 = model
        .reading_joints()
        .filter(|j| j.kind == JointKind::Prismatic)
        .map(|j| j.lower.abs().max(j.upper.abs()))
        .filter(|t| t.is_finite())
        .sum();
    links + travel
}

pub(super) fn check_units(
    ctx: &Ctx,
    layout: &Layout,
    units: &UnitEvidence,
    model: &Model,
    fixture: &Fixture,
) -> Result<(), IoError> {
    if units.lengths > 0 && units.all_lengths_tiny {
        let (line, bar) = units.first_length;
        let b = &fixture.bars[bar];
        return Err(ctx.err(
            IoErrorKind::Units,
            line,
            Some(&layout.names[layout.col(Col::Length).expect("length")]),
            format!(
                "all {} ball-bar lengths are at most {}, while bar {} reads {}..{} mm: they look like metres; kincal expects mm",
                units.lengths,
                units.longest,
                b.name,
                b.min_length_mm(),
                b.max_length_mm()
            ),
        ));
    }
    let reach = 100.0 * units.tiny_position_mm;
    if units.positions >= 2 && reach >= 100.0 && units.all_positions_tiny {
        return Err(ctx.err(
            IoErrorKind::Units,
            units.first_position_line,
            Some(&layout.names[layout.col(Col::X).expect("x column")]),
            format!(
                "all {} measured positions lie within {} of the origin, while the robot reaches about {reach:.0} mm: they look like metres; kincal expects mm",
                units.positions, units.farthest
            ),
        ));
    }
    let reading_joints: Vec<&crate::model::Joint> = model.reading_joints().collect();
    let widest = (0..reading_joints.len())
        .filter(|&j| reading_joints[j].kind == JointKind::Revolute)
        .map(|j| (j, reading_joints[j].upper - reading_joints[j].lower))
        .filter(|(_, span)| span.is_finite())
        .max_by(|a, b| a.1.total_cmp(&b.1));
    if let Some((j_wide, span)) = widest
        && units.rows >= 2
        && span >= 180.0
    {
        let largest = units.largest_revolute;
        if largest > 0.0 && largest <= std::f64::consts::TAU {
            return Err(ctx.err(
                IoErrorKind::Units,
                units.first_row_line,
                Some(&layout.names[layout.joints[j_wide]]),
                format!(
                    "every revolute joint reading is within ±2π (the largest |q| is {largest:.4}), while joint {}'s limits span {span:.1} deg: they look like radians; kincal expects degrees",
                    reading_joints[j_wide].name
                ),
            ));
        }
    }
    Ok(())
}
