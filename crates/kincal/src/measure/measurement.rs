//! Measurement data: one reading per row, each the controller's joint readings plus what an
//! instrument saw at that moment.

use nalgebra::Vector3;

/// What the instrument measured at one reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Observation {
    /// A ball-bar length (mm, centre to centre) between chuck `chuck` and sphere `sphere`
    /// (indices into the [`crate::measure::fixture::Fixture`]), read with bar `bar`.
    BallBar {
        chuck: usize,
        sphere: usize,
        bar: usize,
        length_mm: f64,
    },
    /// The world position (mm) of sphere `sphere` (a point on the end-point), as a laser tracker
    /// reports it.
    Position {
        sphere: usize,
        position_mm: Vector3<f64>,
    },
    /// The full end-point pose: world position (mm) of the end-point frame's origin and its
    /// orientation as a world-frame rotation vector (deg).
    Pose {
        position_mm: Vector3<f64>,
        rotation_vector_deg: Vector3<f64>,
    },
    /// The centre of sphere `sphere` (the tool's ball) is seated in socket `socket` of the
    /// reading's station ([`crate::measure::stations`]): a position reading whose target is a
    /// fixture point, with no length measured.
    Socket { sphere: usize, socket: usize },
    /// A known distance (mm, with its sigma) between sockets `a` and `b` of the reading's
    /// station (a printed tool's 50 mm). The joint readings of this row are not used.
    Distance {
        a: usize,
        b: usize,
        length_mm: f64,
        sigma_mm: f64,
    },
    /// A prior on unknown `unknown` (flat index): a measured value and its sigma, in the
    /// unknown's unit. The joint readings of this row are not used.
    Prior {
        unknown: usize,
        value: f64,
        sigma: f64,
    },
}

/// The kinds of observation, for per-kind weights and reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ObservationKind {
    BallBar,
    Position,
    Pose,
    Socket,
    Distance,
    Prior,
}

impl Observation {
    pub fn kind(&self) -> ObservationKind {
        match self {
            Observation::BallBar { .. } => ObservationKind::BallBar,
            Observation::Position { .. } => ObservationKind::Position,
            Observation::Pose { .. } => ObservationKind::Pose,
            Observation::Socket { .. } => ObservationKind::Socket,
            Observation::Distance { .. } => ObservationKind::Distance,
            Observation::Prior { .. } => ObservationKind::Prior,
        }
    }
    /// Number of scalar residuals this observation gives.
    pub fn dim(&self) -> usize {
        match self {
            Observation::BallBar { .. } | Observation::Distance { .. } => 1,
            Observation::Prior { .. } => 1,
            Observation::Position { .. } | Observation::Socket { .. } => 3,
            Observation::Pose { .. } => 6,
        }
    }
}

/// A reading as a user finds it: its line in the CSV it was read from, else (a data set made in
/// memory) its 1-based number. Every report and error names readings so (`line 12`,
/// `reading 3`); the JSON has both fields.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ReadingRef {
    /// 1-based position in the data set.
    pub number: usize,
    /// The line of the measurement CSV (1-based, the header and comments counted); `None` for a
    /// reading made in memory (then left out of the JSON).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub line: Option<usize>,
}

impl std::fmt::Display for ReadingRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.line {
            Some(line) => write!(f, "line {line}"),
            None => write!(f, "reading {}", self.number),
        }
    }
}

/// The source line of each reading. Where a reading came from is not what it is: two data sets
/// with the same readings are equal whatever their lines.
#[derive(Clone, Debug, Default)]
struct SourceLines(Vec<usize>);

impl PartialEq for SourceLines {
    fn eq(&self, _: &SourceLines) -> bool {
        true
    }
}

/// One reading: the robot pose id it was taken at and what was observed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    /// The planned pose this reading belongs to (several readings may share one).
    pub pose_id: u64,
    pub observation: Observation,
}

/// A data set: readings with their joint readings stored contiguously (`n_joints` per reading,
/// in controller units: deg for revolute joints, mm for prismatic ones), plus any extra columns
/// carried for reports (shell radius, latitude, longitude, ...).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Dataset {
    n_joints: usize,
    q: Vec<f64>,
    readings: Vec<Reading>,
    /// Names of extra columns kept from the input (not used by the solver).
    pub extra_names: Vec<String>,
    /// Extra values, `extra_names.len()` per reading, row-major.
    pub extra_values: Vec<String>,
    /// Station of each reading (index into `station_names`); empty when every reading is at
    /// station 0.
    stations: Vec<usize>,
    /// Names of the stations the readings name, in order of first appearance.
    pub station_names: Vec<String>,
    /// The CSV line of the first `lines.len()` readings (empty for data made in memory).
    lines: SourceLines,
    /// Scalar residual rows of the readings (kept as they are pushed: the passes ask often).
    n_residuals: usize,
}

impl Dataset {
    pub fn new(n_joints: usize) -> Dataset {
        Dataset {
            n_joints,
            ..Dataset::default()
        }
    }
    pub fn n_joints(&self) -> usize {
        self.n_joints
    }
    pub fn len(&self) -> usize {
        self.readings.len()
    }
    pub fn is_empty(&self) -> bool {
        self.readings.is_empty()
    }
    /// Room for `additional` more readings (without extra columns), with their CSV lines.
    pub fn reserve(&mut self, additional: usize) {
        self.q.reserve(additional * self.n_joints);
        self.readings.reserve(additional);
        self.lines.0.reserve(additional);
    }
    /// Gives back room reserved beyond the readings held.
    pub fn shrink_to_fit(&mut self) {
        self.q.shrink_to_fit();
        self.readings.shrink_to_fit();
        self.extra_values.shrink_to_fit();
        self.lines.0.shrink_to_fit();
    }
    /// Appends a reading; `q` must have `n_joints` entries.
    pub fn push(&mut self, q: &[f64], reading: Reading) {
        assert_eq!(q.len(), self.n_joints, "joint reading count");
        self.q.extend_from_slice(q);
        self.n_residuals += reading.observation.dim();
        self.readings.push(reading);
        if !self.stations.is_empty() {
            self.stations.push(0);
        }
    }
    /// Appends a reading taken at the station named `station` (added to `station_names` if new).
    pub fn push_at_station(&mut self, q: &[f64], reading: Reading, station: &str) {
        self.push(q, reading);
        self.set_station(self.len() - 1, station);
    }
    /// Puts reading `i` at the station named `station` (added to `station_names` if new).
    pub fn set_station(&mut self, i: usize, station: &str) {
        let s = match self.station_names.iter().position(|n| n == station) {
            Some(s) => s,
            None => {
                self.station_names.push(station.to_string());
                self.station_names.len() - 1
            }
        };
        // Tracked per reading once any reading is off station 0.
        if self.stations.is_empty() && s != 0 {
            self.stations = vec![0; self.readings.len()];
        }
        if let Some(slot) = self.stations.get_mut(i) {
            *slot = s;
        }
    }
    /// The station of reading `i` (0 when the data name none).
    pub fn station(&self, i: usize) -> usize {
        self.stations.get(i).copied().unwrap_or(0)
    }
    /// Records that the last reading pushed came from line `line` of its file (readings before
    /// it without a line keep none).
    pub fn set_last_line(&mut self, line: usize) {
        if self.lines.0.len() + 1 == self.readings.len() {
            self.lines.0.push(line);
        }
    }
    /// Reading `i` as a user finds it: its CSV line, else its 1-based number.
    pub fn reading_ref(&self, i: usize) -> ReadingRef {
        ReadingRef {
            number: i + 1,
            line: self.lines.0.get(i).copied(),
        }
    }
    /// Whether any reading names a station.
    pub fn has_stations(&self) -> bool {
        !self.station_names.is_empty()
    }
    /// Appends a reading with its extra column values.
    pub fn push_with_extra(&mut self, q: &[f64], reading: Reading, extra: &[String]) {
        assert_eq!(extra.len(), self.extra_names.len(), "extra column count");
        self.push(q, reading);
        self.extra_values.extend_from_slice(extra);
    }
    /// The smallest and largest reading of each of the first `n` joints over every reading (NaN
    /// readings skipped; `(inf, -inf)` when there are none).
    pub fn joint_ranges(&self, n: usize) -> Vec<(f64, f64)> {
        let n = n.min(self.n_joints);
        let mut range = vec![(f64::INFINITY, f64::NEG_INFINITY); n];
        if n == 0 {
            return range;
        }
        // One pass over the rows (the data may be 10^6 long); selects, not branches (random
        // readings mispredict) and not f64::min's NaN checks: x86's min and max.
        for row in self.q.chunks_exact(self.n_joints) {
            for ((lo, hi), &v) in range.iter_mut().zip(&row[..n]) {
                *lo = if v < *lo { v } else { *lo };
                *hi = if v > *hi { v } else { *hi };
            }
        }
        range
    }
    /// Joint readings of reading `i`.
    pub fn q(&self, i: usize) -> &[f64] {
        &self.q[i * self.n_joints..(i + 1) * self.n_joints]
    }
    pub fn reading(&self, i: usize) -> &Reading {
        &self.readings[i]
    }
    pub fn readings(&self) -> &[Reading] {
        &self.readings
    }
    /// Total number of scalar residuals.
    pub fn n_residuals(&self) -> usize {
        self.n_residuals
    }
    /// Extra column `name` parsed as numbers, where present and numeric.
    pub fn extra_f64(&self, name: &str) -> Option<Vec<Option<f64>>> {
        let k = self.extra_names.iter().position(|n| n == name)?;
        let w = self.extra_names.len();
        Some(
            (0..self.len())
                .map(|i| self.extra_values[i * w + k].trim().parse().ok())
                .collect(),
        )
    }
    /// The readings for which `keep` is true, with their extra values.
    pub fn filter(&self, mut keep: impl FnMut(usize, &Reading) -> bool) -> Dataset {
        let mut out = Dataset::new(self.n_joints);
        out.extra_names = self.extra_names.clone();
        out.station_names = self.station_names.clone();
        let w = self.extra_names.len();
        let mut lines_kept = true;
        for i in 0..self.len() {
            if keep(i, &self.readings[i]) {
                match self.lines.0.get(i) {
                    Some(&l) if lines_kept => out.lines.0.push(l),
                    _ => lines_kept = false,
                }
                out.q.extend_from_slice(self.q(i));
                out.n_residuals += self.readings[i].observation.dim();
                out.readings.push(self.readings[i]);
                out.extra_values
                    .extend_from_slice(&self.extra_values[i * w..(i + 1) * w]);
                if !self.stations.is_empty() {
                    out.stations.push(self.stations[i]);
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(pose_id: u64) -> Reading {
        Reading {
            pose_id,
            observation: Observation::Prior {
                unknown: 0,
                value: 0.0,
                sigma: 1.0,
            },
        }
    }

    #[test]
    fn readings_are_named_by_line_when_they_have_one_else_by_number() {
        let mut data = Dataset::new(1);
        data.push(&[0.0], reading(1));
        data.set_last_line(7);
        data.push(&[0.0], reading(2));
        data.set_last_line(9);
        data.push(&[0.0], reading(3));
        assert_eq!(data.reading_ref(0).to_string(), "line 7");
        assert_eq!(data.reading_ref(1).to_string(), "line 9");
        // Made in memory: its 1-based number, said as such.
        assert_eq!(data.reading_ref(2).to_string(), "reading 3");
        let kept = data.filter(|i, _| i != 0);
        assert_eq!(kept.reading_ref(0).line, Some(9));
        assert_eq!(kept.reading_ref(0).number, 1);
        assert_eq!(kept.reading_ref(1).line, None);
        // Lines do not make readings differ.
        let mut plain = Dataset::new(1);
        for p in 1..=3 {
            plain.push(&[0.0], reading(p));
        }
        assert_eq!(plain, data);
    }
}
