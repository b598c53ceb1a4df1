//! Writing the measurement CSV ([`super::csv_data`] reads it): one reading per row, the columns
//! the readings use, numbers in shortest round-trip form.

use std::path::Path;

use super::csv_data::{Class, classify, kind_word, resolve_bar};
use super::{Field, IoError, IoErrorKind, atomic, fmt_f64};
use crate::measure::fixture::Fixture;
use crate::measure::measurement::{Dataset, Observation, ObservationKind};
use crate::model::Model;

/// The dataset as CSV in the format [`super::parse_dataset`] reads, floats written so that they read
/// back bit for bit. The header holds only the columns the readings use (a `kind` column only
/// when kinds are mixed); bars are written by name, or by index where a name would not read back.
pub fn write_dataset(data: &Dataset, model: &Model, fixture: &Fixture) -> Result<String, IoError> {
    let here = Path::new("<csv writer>");
    if data.n_joints() != model.n_readings() {
        return Err(IoError::new(
            IoErrorKind::JointCount,
            here,
            format!(
                "the data has {} joint readings per row and the model {} has {} joints",
                data.n_joints(),
                model.name(),
                model.n_readings()
            ),
        ));
    }
    let columns = Columns::of(data, here)?;
    let mut header = columns.header(model);
    let n_known = header.len();
    for (k, name) in data.extra_names.iter().enumerate() {
        if !matches!(classify(name), Class::Extra) || data.extra_names[..k].contains(name) {
            return Err(IoError::new(
                IoErrorKind::Invalid,
                here,
                format!("extra column {name:?} would not read back as an extra column (it is a known column name, a unit mistake or a repeat)"),
            )
            .with_field(Field::Column(name.clone())));
        }
        header.push(name.clone());
    }
    let bar_cells = bar_cells(fixture);

    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    let write_err = |e: csv::Error| IoError::new(IoErrorKind::Io, here, e.to_string());
    w.write_record(&header).map_err(write_err)?;
    let n_extra = data.extra_names.len();
    let mut row: Vec<String> = Vec::with_capacity(header.len());
    for i in 0..data.len() {
        row.clear();
        row.resize(n_known, String::new());
        columns.fill_row(data, i, &bar_cells, &mut row);
        row.extend_from_slice(&data.extra_values[i * n_extra..(i + 1) * n_extra]);
        w.write_record(&row).map_err(write_err)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| IoError::new(IoErrorKind::Io, here, e.to_string()))?;
    Ok(String::from_utf8(bytes).expect("CSV of UTF-8 strings is UTF-8"))
}

/// Which known columns the readings use.
struct Columns {
    kind: bool,
    station: bool,
    ballbar: bool,
    position: bool,
    pose: bool,
    socket: bool,
    distance: bool,
}

impl Columns {
    /// The columns of `data`'s readings; prior readings have none (`here` names the writer in
    /// the error).
    fn of(data: &Dataset, here: &Path) -> Result<Columns, IoError> {
        let kinds: Vec<ObservationKind> = {
            let mut k: Vec<_> = data
                .readings()
                .iter()
                .map(|r| r.observation.kind())
                .collect();
            k.sort();
            k.dedup();
            k
        };
        let has = |k| kinds.contains(&k);
        if has(ObservationKind::Prior) {
            return Err(IoError::new(
                IoErrorKind::Invalid,
                here,
                "prior rows come from the set-up (fixture file), not from a data file".to_string(),
            ));
        }
        let distance = has(ObservationKind::Distance);
        Ok(Columns {
            kind: kinds.len() > 1 || distance,
            station: data.has_stations(),
            ballbar: has(ObservationKind::BallBar),
            position: has(ObservationKind::Position),
            pose: has(ObservationKind::Pose),
            socket: has(ObservationKind::Socket),
            distance,
        })
    }

    fn sphere(&self) -> bool {
        self.ballbar || self.position || self.socket
    }

    fn length(&self) -> bool {
        self.ballbar || self.distance
    }

    /// The header's known columns, in the order [`Columns::fill_row`] fills them.
    fn header(&self, model: &Model) -> Vec<String> {
        let mut header: Vec<String> = Vec::new();
        let mut push = |on: bool, names: &[&str]| {
            if on {
                header.extend(names.iter().map(|s| s.to_string()));
            }
        };
        push(self.kind, &["kind"]);
        push(true, &["pose"]);
        push(self.station, &["station"]);
        push(self.ballbar, &["chuck"]);
        push(self.sphere(), &["sphere"]);
        push(self.ballbar, &["bar"]);
        push(self.socket || self.distance, &["socket"]);
        push(self.distance, &["socket_b"]);
        for (j, joint) in model.reading_joints().enumerate() {
            push(true, &[&format!("q{}_{}", j + 1, joint.kind.unit())]);
        }
        push(self.length(), &["length_mm"]);
        push(self.distance, &["sigma_mm"]);
        push(self.position || self.pose, &["x_mm", "y_mm", "z_mm"]);
        push(self.pose, &["rx_deg", "ry_deg", "rz_deg"]);
        header
    }

    /// The known cells of reading `i` into `row` (blank, one cell per known column).
    fn fill_row(&self, data: &Dataset, i: usize, bar_cells: &[String], row: &mut [String]) {
        let r = data.reading(i);
        let mut c = 0;
        let mut put = |on: bool, v: String| {
            if on {
                row[c] = v;
                c += 1;
            }
        };
        let obs = r.observation;
        put(self.kind, kind_word(obs.kind()).into());
        put(true, r.pose_id.to_string());
        put(
            self.station,
            data.station_names
                .get(data.station(i))
                .cloned()
                .unwrap_or_default(),
        );
        let (chuck, sphere, bar) = match obs {
            Observation::BallBar {
                chuck, sphere, bar, ..
            } => (
                (chuck + 1).to_string(),
                (sphere + 1).to_string(),
                match bar_cells.get(bar) {
                    Some(cell) => cell.clone(),
                    None => (bar + 1).to_string(),
                },
            ),
            Observation::Position { sphere, .. } | Observation::Socket { sphere, .. } => {
                (String::new(), (sphere + 1).to_string(), String::new())
            }
            _ => Default::default(),
        };
        put(self.ballbar, chuck);
        put(self.sphere(), sphere);
        put(self.ballbar, bar);
        let (socket_a, socket_b) = match obs {
            Observation::Socket { socket, .. } => (socket.to_string(), String::new()),
            Observation::Distance { a, b, .. } => (a.to_string(), b.to_string()),
            _ => Default::default(),
        };
        put(self.socket || self.distance, socket_a);
        put(self.distance, socket_b);
        for &v in data.q(i) {
            put(true, fmt_f64(v));
        }
        let (length, p, rv) = match obs {
            Observation::BallBar { length_mm, .. } => (Some(length_mm), None, None),
            Observation::Distance { length_mm, .. } => (Some(length_mm), None, None),
            Observation::Position { position_mm, .. } => (None, Some(position_mm), None),
            Observation::Pose {
                position_mm,
                rotation_vector_deg,
            } => (None, Some(position_mm), Some(rotation_vector_deg)),
            _ => (None, None, None),
        };
        put(self.length(), length.map(fmt_f64).unwrap_or_default());
        let sigma = match obs {
            Observation::Distance { sigma_mm, .. } => fmt_f64(sigma_mm),
            _ => String::new(),
        };
        put(self.distance, sigma);
        for k in 0..3 {
            put(
                self.position || self.pose,
                p.map(|v| fmt_f64(v[k])).unwrap_or_default(),
            );
        }
        for k in 0..3 {
            put(self.pose, rv.map(|v| fmt_f64(v[k])).unwrap_or_default());
        }
    }
}

/// The cell of each bar: its name where the name reads back as the same bar, else its 1-based
/// index.
fn bar_cells(fixture: &Fixture) -> Vec<String> {
    (0..fixture.bars.len())
        .map(|i| {
            let name = &fixture.bars[i].name;
            if resolve_bar(name, fixture) == Some(i) && !name.trim().is_empty() {
                name.clone()
            } else {
                (i + 1).to_string()
            }
        })
        .collect()
}

/// Writes the dataset CSV atomically.
pub fn save_dataset(
    path: &Path,
    data: &Dataset,
    model: &Model,
    fixture: &Fixture,
) -> Result<(), IoError> {
    let text = write_dataset(data, model, fixture).map_err(|mut e| {
        e.path = path.to_path_buf();
        e
    })?;
    atomic::write_atomic(path, text.as_bytes())
}
