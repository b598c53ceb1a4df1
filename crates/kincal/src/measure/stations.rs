//! Stations and fixture points: what a cell adds to the robot's unknowns.
//!
//! A *station* is one set-up of an instrument or a fixture (a laser-tracker or total-station
//! set-up, a placement of a ball-bar fixture or of a socket tool), a frame `world_from_station`.
//! Readings name their station ([`crate::measure::measurement::Dataset::station`]); position
//! readings are in the station's frame, chucks and sockets are fixed in it.
//!
//! Unknowns (after the model's parameters and the bar offsets, in this order):
//! - an unknown station frame: 6 (`station.NAME.x_mm`, `.y_mm`, `.z_mm`, `.rx_deg`, `.ry_deg`,
//!   `.rz_deg`): the translation of `world_from_station` and its rotation as a rotation vector.
//!   The solver steps in a local chart: a step `(dt, dw)` moves the frame to
//!   `(t + dt, exp(dw) R)` (the rotation turned about world axes), re-centred after every step,
//!   so the rotation has no singular value anywhere;
//! - an unknown chuck: 3 (`chuck1.x_mm`, ...), in its station's frame;
//! - an unknown sphere (tool ball): 3 (`sphere1.x_mm`, ...), in the end-point frame;
//! - an unknown socket: 3 (`NAME.socket0.x_mm`, ...), in its station's frame.
//!
//! Priors (a measured value and its sigma) and known distances between sockets are readings of
//! their own ([`crate::measure::measurement::Observation::Prior`] and `Distance`), so the solver,
//! the loss, the diagnostics and the rank service treat them like any other row.

use nalgebra::{Rotation3, Vector3};

use crate::model::kinematics::{DEG, Pose, rotation_vector};

/// One station: its frame in the world and whether the frame is unknown.
#[derive(Clone, Debug, PartialEq)]
pub struct Station {
    pub name: String,
    /// The frame (start value when unknown).
    pub world_from_station: Pose,
    pub unknown: bool,
}

/// A socket: a point fixed in a station's frame where the tool's ball is seated.
#[derive(Clone, Debug, PartialEq)]
pub struct Socket {
    pub station: usize,
    /// The socket's id within its station (`socket` column of the data).
    pub id: usize,
    /// Position in the station's frame (mm; the start value when unknown).
    pub position_mm: Vector3<f64>,
    pub unknown: bool,
}

/// Which part of an entity an unknown is: translation x, y, z (mm) or rotation x, y, z (deg).
pub const AXIS_NAMES: [&str; 6] = ["x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg"];

/// The stations, sockets and the unknown fixture points of a problem, with their columns.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Stations {
    stations: Vec<Station>,
    sockets: Vec<Socket>,
    chucks_unknown: Vec<bool>,
    spheres_unknown: Vec<bool>,
    /// Column offsets relative to the first station unknown.
    station_col: Vec<Option<usize>>,
    chuck_col: Vec<Option<usize>>,
    sphere_col: Vec<Option<usize>>,
    socket_col: Vec<Option<usize>>,
    /// `socket_of[station][id]`: index into `sockets`.
    socket_of: Vec<Vec<Option<usize>>>,
    n_unknowns: usize,
}

/// An inconsistent description of the stations.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StationsError {
    #[error("no stations: a cell has at least one (the world)")]
    NoStations,
    #[error("station {0:?} is named twice")]
    DuplicateStation(String),
    #[error("socket {id} of station {station} is given twice")]
    DuplicateSocket { station: usize, id: usize },
    #[error("a socket names station {0:?}, which is not in the set-up")]
    UnknownStationName(String),
    #[error("socket {id}: station {station} does not exist")]
    BadStation { station: usize, id: usize },
}

/// What a set-up file says of the stations, before the data are seen: the stations by name
/// (frame known or unknown, with a start or known value), the sockets by station and id, and
/// whether the fixture's chucks and spheres are unknown.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct StationsSpec {
    pub stations: Vec<StationSpec>,
    pub sockets: Vec<SocketSpec>,
    pub chucks_unknown: bool,
    pub spheres_unknown: bool,
}

/// One `[[station]]` of a set-up file.
#[derive(Clone, Debug, PartialEq)]
pub struct StationSpec {
    pub name: String,
    pub unknown: bool,
    /// The known frame, or a start for an unknown one (`None`: the identity when known, the
    /// closed-form start when unknown).
    pub world_from_station: Option<Pose>,
}

/// One `[[socket]]` of a set-up file.
#[derive(Clone, Debug, PartialEq)]
pub struct SocketSpec {
    pub station: String,
    pub id: usize,
    pub unknown: bool,
    /// Position in the station's frame (mm): known value, or start (`None`: closed form).
    pub position_mm: Option<Vector3<f64>>,
}

impl StationsSpec {
    /// Whether the file says anything beyond one known world frame.
    pub fn is_empty(&self) -> bool {
        self.stations.is_empty()
            && self.sockets.is_empty()
            && !self.chucks_unknown
            && !self.spheres_unknown
    }

    /// The stations of `data`: first those the readings name, in their order, then the rest of
    /// the file's; a station the file does not list is known, at the identity. Every socket the
    /// readings use that the file does not list is unknown. `n_chucks`/`n_spheres`: the
    /// fixture's counts.
    pub fn for_data(
        &self,
        data: &crate::measure::measurement::Dataset,
        n_chucks: usize,
        n_spheres: usize,
    ) -> Result<Stations, StationsError> {
        use crate::measure::measurement::Observation;
        let mut names: Vec<String> = if data.has_stations() {
            data.station_names.clone()
        } else {
            vec![
                self.stations
                    .first()
                    .map_or("world".into(), |s| s.name.clone()),
            ]
        };
        for s in &self.stations {
            if !names.contains(&s.name) {
                names.push(s.name.clone());
            }
        }
        let stations: Vec<Station> = names
            .iter()
            .map(|n| {
                let spec = self.stations.iter().find(|s| &s.name == n);
                Station {
                    name: n.clone(),
                    world_from_station: spec
                        .and_then(|s| s.world_from_station)
                        .unwrap_or_else(Pose::identity),
                    unknown: spec.is_some_and(|s| s.unknown),
                }
            })
            .collect();
        let mut sockets: Vec<Socket> = Vec::new();
        for s in &self.sockets {
            let station = names
                .iter()
                .position(|n| n == &s.station)
                .ok_or_else(|| StationsError::UnknownStationName(s.station.clone()))?;
            sockets.push(Socket {
                station,
                id: s.id,
                position_mm: s.position_mm.unwrap_or_else(Vector3::zeros),
                unknown: s.unknown,
            });
        }
        for (i, r) in data.readings().iter().enumerate() {
            let station = data.station(i);
            let ids: &[usize] = match r.observation {
                Observation::Socket { socket, .. } => &[socket],
                Observation::Distance { a, b, .. } => &[a, b],
                _ => &[],
            };
            for &id in ids {
                if !sockets.iter().any(|k| k.station == station && k.id == id) {
                    sockets.push(Socket {
                        station,
                        id,
                        position_mm: Vector3::zeros(),
                        unknown: true,
                    });
                }
            }
        }
        Stations::new(
            stations,
            sockets,
            vec![self.chucks_unknown; n_chucks],
            vec![self.spheres_unknown; n_spheres],
        )
    }
}

/// The current value of every station frame and fixture point at one unknown vector.
#[derive(Clone, Debug, PartialEq)]
pub struct CellState {
    pub world_from_station: Vec<Pose>,
    pub chucks_mm: Vec<Vector3<f64>>,
    pub spheres_mm: Vec<Vector3<f64>>,
    pub sockets_mm: Vec<Vector3<f64>>,
}

/// The rotation `exp(w)` of a rotation vector `w` in degrees.
pub fn rotation_from_vector_deg(w_deg: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
    Rotation3::new(w_deg * DEG).into_inner()
}

impl Stations {
    /// `stations` (index 0 first), `sockets`, and which of the fixture's chucks and spheres
    /// are unknown (shorter lists: the rest known).
    pub fn new(
        stations: Vec<Station>,
        sockets: Vec<Socket>,
        chucks_unknown: Vec<bool>,
        spheres_unknown: Vec<bool>,
    ) -> Result<Stations, StationsError> {
        if stations.is_empty() {
            return Err(StationsError::NoStations);
        }
        for (i, s) in stations.iter().enumerate() {
            if stations[..i].iter().any(|o| o.name == s.name) {
                return Err(StationsError::DuplicateStation(s.name.clone()));
            }
        }
        let mut socket_of = vec![Vec::new(); stations.len()];
        for (k, s) in sockets.iter().enumerate() {
            let list: &mut Vec<Option<usize>> =
                socket_of
                    .get_mut(s.station)
                    .ok_or(StationsError::BadStation {
                        station: s.station,
                        id: s.id,
                    })?;
            if list.len() <= s.id {
                list.resize(s.id + 1, None);
            }
            if list[s.id].is_some() {
                return Err(StationsError::DuplicateSocket {
                    station: s.station,
                    id: s.id,
                });
            }
            list[s.id] = Some(k);
        }
        let mut n = 0;
        let mut cols = |unknown: bool, width: usize| {
            unknown.then(|| {
                n += width;
                n - width
            })
        };
        let station_col = stations.iter().map(|s| cols(s.unknown, 6)).collect();
        let chuck_col = chucks_unknown.iter().map(|&u| cols(u, 3)).collect();
        let sphere_col = spheres_unknown.iter().map(|&u| cols(u, 3)).collect();
        let socket_col = sockets.iter().map(|s| cols(s.unknown, 3)).collect();
        Ok(Stations {
            stations,
            sockets,
            chucks_unknown,
            spheres_unknown,
            station_col,
            chuck_col,
            sphere_col,
            socket_col,
            socket_of,
            n_unknowns: n,
        })
    }

    /// One known station named `world` at the identity, nothing unknown.
    pub fn world() -> Stations {
        Stations::new(
            vec![Station {
                name: "world".into(),
                world_from_station: Pose::identity(),
                unknown: false,
            }],
            Vec::new(),
            Vec::new(),
            Vec::new(),
        )
        .expect("one station")
    }

    pub fn stations(&self) -> &[Station] {
        &self.stations
    }
    pub fn sockets(&self) -> &[Socket] {
        &self.sockets
    }
    pub fn n_unknowns(&self) -> usize {
        self.n_unknowns
    }
    pub fn chuck_unknown(&self, chuck: usize) -> bool {
        self.chucks_unknown.get(chuck).copied().unwrap_or(false)
    }
    pub fn sphere_unknown(&self, sphere: usize) -> bool {
        self.spheres_unknown.get(sphere).copied().unwrap_or(false)
    }
    /// First column (relative) of station `s`'s frame, if unknown.
    pub fn station_col(&self, s: usize) -> Option<usize> {
        self.station_col.get(s).copied().flatten()
    }
    pub fn chuck_col(&self, c: usize) -> Option<usize> {
        self.chuck_col.get(c).copied().flatten()
    }
    pub fn sphere_col(&self, s: usize) -> Option<usize> {
        self.sphere_col.get(s).copied().flatten()
    }
    pub fn socket_col(&self, k: usize) -> Option<usize> {
        self.socket_col.get(k).copied().flatten()
    }
    /// Index into [`Stations::sockets`] of socket `id` of station `station`.
    pub fn socket_index(&self, station: usize, id: usize) -> Option<usize> {
        self.socket_of.get(station)?.get(id).copied().flatten()
    }
    /// Sets the frame of station `s` (the start value when unknown).
    pub fn set_frame(&mut self, s: usize, world_from_station: Pose) {
        self.stations[s].world_from_station = world_from_station;
    }
    /// Sets the position of socket `k` (index into [`Stations::sockets`]) in its station's frame.
    pub fn set_socket_position(&mut self, k: usize, position_mm: Vector3<f64>) {
        self.sockets[k].position_mm = position_mm;
    }
    /// The stations with `values` (this block of a solution) as their frames and points: the
    /// calibrated set-up, as a start for another solve.
    pub fn with_values(&self, values: &[f64]) -> Stations {
        let state = self.state(&[], &[], values);
        let mut out = self.clone();
        for s in 0..out.stations.len() {
            out.stations[s].world_from_station = state.world_from_station[s];
        }
        for (k, p) in state.sockets_mm.iter().enumerate() {
            out.sockets[k].position_mm = *p;
        }
        out
    }
    /// Index of the station named `name`.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.stations.iter().position(|s| s.name == name)
    }

    /// Which of the fixture's chucks are unknown (shorter than the fixture: the rest known).
    pub fn chucks_unknown(&self) -> &[bool] {
        &self.chucks_unknown
    }
    /// Which of the fixture's spheres are unknown.
    pub fn spheres_unknown(&self) -> &[bool] {
        &self.spheres_unknown
    }

    /// The start values of the unknowns, from the frames and points held here and the
    /// fixture's chucks and spheres.
    pub fn initial_values(
        &self,
        chucks_mm: &[Vector3<f64>],
        spheres_mm: &[Vector3<f64>],
    ) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.n_unknowns);
        for s in self.stations.iter().filter(|s| s.unknown) {
            let f = &s.world_from_station;
            v.extend_from_slice(f.translation_mm.as_slice());
            v.extend_from_slice((rotation_vector(&f.rotation) / DEG).as_slice());
        }
        for (c, p) in chucks_mm.iter().enumerate() {
            if self.chuck_unknown(c) {
                v.extend_from_slice(p.as_slice());
            }
        }
        for (c, p) in spheres_mm.iter().enumerate() {
            if self.sphere_unknown(c) {
                v.extend_from_slice(p.as_slice());
            }
        }
        for s in self.sockets.iter().filter(|s| s.unknown) {
            v.extend_from_slice(s.position_mm.as_slice());
        }
        v
    }

    /// Frames and points at unknowns `tail` (this block of the unknown vector).
    pub fn state(
        &self,
        chucks_mm: &[Vector3<f64>],
        spheres_mm: &[Vector3<f64>],
        tail: &[f64],
    ) -> CellState {
        let v3 = |c: usize| Vector3::new(tail[c], tail[c + 1], tail[c + 2]);
        let world_from_station = self
            .stations
            .iter()
            .enumerate()
            .map(|(s, st)| match self.station_col(s) {
                None => st.world_from_station,
                Some(c) => Pose {
                    rotation: rotation_from_vector_deg(&v3(c + 3)),
                    translation_mm: v3(c),
                },
            })
            .collect();
        let pick = |list: &[Vector3<f64>], col: &dyn Fn(usize) -> Option<usize>| {
            list.iter()
                .enumerate()
                .map(|(k, p)| col(k).map_or(*p, v3))
                .collect()
        };
        let sockets: Vec<Vector3<f64>> = self.sockets.iter().map(|s| s.position_mm).collect();
        CellState {
            world_from_station,
            chucks_mm: pick(chucks_mm, &|k| self.chuck_col(k)),
            spheres_mm: pick(spheres_mm, &|k| self.sphere_col(k)),
            sockets_mm: pick(&sockets, &|k| self.socket_col(k)),
        }
    }

    /// Re-centres the rotation charts after a step: `trial` is `current` plus the step in
    /// every column; each unknown frame's rotation becomes `exp(step) R(current)`.
    pub fn retract(&self, current: &[f64], trial: &mut [f64]) {
        for s in 0..self.stations.len() {
            let Some(c) = self.station_col(s) else {
                continue;
            };
            let at = |v: &[f64]| Vector3::new(v[c + 3], v[c + 4], v[c + 5]);
            let r0 = rotation_from_vector_deg(&at(current));
            let step = at(trial) - at(current);
            let r = rotation_from_vector_deg(&step) * r0;
            let w = rotation_vector(&r) / DEG;
            trial[c + 3..c + 6].copy_from_slice(w.as_slice());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_follow_the_documented_order() {
        let st = |name: &str, unknown| Station {
            name: name.into(),
            world_from_station: Pose::identity(),
            unknown,
        };
        let sockets = vec![
            Socket {
                station: 1,
                id: 1,
                position_mm: Vector3::zeros(),
                unknown: true,
            },
            Socket {
                station: 1,
                id: 0,
                position_mm: Vector3::zeros(),
                unknown: false,
            },
        ];
        let s = Stations::new(
            vec![st("a", false), st("b", true)],
            sockets,
            vec![true, false, true],
            vec![false, true],
        )
        .unwrap();
        assert_eq!(s.n_unknowns(), 6 + 3 + 3 + 3 + 3);
        assert_eq!(s.station_col(1), Some(0));
        assert_eq!(s.chuck_col(0), Some(6));
        assert_eq!(s.chuck_col(2), Some(9));
        assert_eq!(s.sphere_col(1), Some(12));
        assert_eq!(s.socket_col(0), Some(15));
        assert_eq!(s.socket_index(1, 0), Some(1));
        assert!(
            Stations::new(vec![st("a", false), st("a", true)], vec![], vec![], vec![]).is_err()
        );
    }

    #[test]
    fn retraction_composes_rotations_about_world_axes() {
        let s = Stations::new(
            vec![Station {
                name: "t".into(),
                world_from_station: Pose::identity(),
                unknown: true,
            }],
            vec![],
            vec![],
            vec![],
        )
        .unwrap();
        // Near a half turn, where a rotation vector chart is singular, a small step still
        // composes exactly.
        let current = [0.0, 0.0, 0.0, 179.9, 0.0, 0.0];
        let mut trial = current;
        trial[3] += 0.2;
        trial[4] += 0.1;
        s.retract(&current, &mut trial);
        let want = rotation_from_vector_deg(&Vector3::new(0.2, 0.1, 0.0))
            * rotation_from_vector_deg(&Vector3::new(179.9, 0.0, 0.0));
        let got = rotation_from_vector_deg(&Vector3::new(trial[3], trial[4], trial[5]));
        assert!((want - got).norm() < 1e-12);
    }
}
