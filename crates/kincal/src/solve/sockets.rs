//! Figures of socket data per station, from the robot model alone: the consistency of the
//! ball positions seated in one socket and the error of the known distance between sockets
//! (the MUKCa figures), and the re-fit of held-out stations with the robot held.
//!
//! - consistency = `sqrt(sum_i |p_i - m_k(i)|^2 / N)` over the station's socket readings,
//!   `p_i` the model's ball position, `m_k` the mean of its socket's readings (3-D, mm);
//! - distance error = `| |m_a - m_b| - d |` for the station's known distance `d` between
//!   sockets `a` and `b` (mm).

use nalgebra::Vector3;
use serde::Serialize;

use crate::measure::fixture::Fixture;
use crate::measure::measurement::{Dataset, Observation};
use crate::measure::problem::Problem;
use crate::measure::unknowns::UnknownKind;
use crate::model::FreeSet;
use crate::model::Model;
use crate::model::kinematics::{Chain, Workspace, forward_kinematics};
use crate::solve::lm::{CalibrationOptions, CalibrationSummary, SolveError, calibrate};

/// Readings of one socket of a station.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SocketCount {
    pub socket: usize,
    pub readings: usize,
}

/// The socket figures of one station under one model.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StationSocketFigures {
    pub station: String,
    pub sockets: Vec<SocketCount>,
    /// RMS distance (mm) of the ball positions from their socket's mean.
    pub consistency_mm: f64,
    /// `|m_a - m_b|` (mm) of the station's known distance, if it has one.
    pub distance_mm: Option<f64>,
    /// The known distance (mm).
    pub known_distance_mm: Option<f64>,
    /// `| distance_mm - known_distance_mm |`.
    pub distance_error_mm: Option<f64>,
}

/// The socket figures of every station of `data` with socket readings, under `model`.
pub fn socket_figures(
    model: &Model,
    fixture: &Fixture,
    data: &Dataset,
) -> Vec<StationSocketFigures> {
    let chain = Chain::new(model);
    let mut ws = Workspace::new(&chain);
    let n_st = data.station_names.len().max(1);
    // Ball positions per (station, socket id).
    let mut points: Vec<Vec<(usize, Vec<Vector3<f64>>)>> = vec![Vec::new(); n_st];
    let mut known: Vec<Option<(usize, usize, f64)>> = vec![None; n_st];
    for (i, r) in data.readings().iter().enumerate() {
        let s = data.station(i);
        match r.observation {
            Observation::Socket { sphere, socket } => {
                let e = fixture
                    .spheres_mm
                    .get(sphere)
                    .copied()
                    .unwrap_or_else(Vector3::zeros);
                let p = forward_kinematics(&chain, &mut ws, data.q(i)).transform_point(&e);
                match points[s].iter_mut().find(|(k, _)| *k == socket) {
                    Some((_, list)) => list.push(p),
                    None => points[s].push((socket, vec![p])),
                }
            }
            Observation::Distance {
                a, b, length_mm, ..
            } => {
                known[s].get_or_insert((a, b, length_mm));
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    for (s, sockets) in points.iter_mut().enumerate() {
        if sockets.is_empty() {
            continue;
        }
        sockets.sort_by_key(|(k, _)| *k);
        let mean = |list: &[Vector3<f64>]| list.iter().sum::<Vector3<f64>>() / list.len() as f64;
        let (mut sq, mut n) = (0.0, 0);
        for (_, list) in sockets.iter() {
            let m = mean(list);
            sq += list.iter().map(|p| (p - m).norm_squared()).sum::<f64>();
            n += list.len();
        }
        let find = |id: usize| sockets.iter().find(|(k, _)| *k == id).map(|(_, l)| mean(l));
        let distance = known[s].and_then(|(a, b, d)| Some(((find(a)? - find(b)?).norm(), d)));
        out.push(StationSocketFigures {
            station: data
                .station_names
                .get(s)
                .cloned()
                .unwrap_or_else(|| "world".into()),
            sockets: sockets
                .iter()
                .map(|(k, l)| SocketCount {
                    socket: *k,
                    readings: l.len(),
                })
                .collect(),
            consistency_mm: (sq / n as f64).sqrt(),
            distance_mm: distance.map(|x| x.0),
            known_distance_mm: distance.map(|x| x.1),
            distance_error_mm: distance.map(|(m, d)| (m - d).abs()),
        });
    }
    out
}

/// Re-fits only the station unknowns (frames, sockets) of `problem` with the robot held at
/// its model's values: what a placement not used for calibration predicts. Bar offsets, chucks
/// and spheres are held too.
pub fn fit_stations(problem: &Problem) -> Result<CalibrationSummary, SolveError> {
    let unknowns = problem.unknowns();
    let fixed: Vec<usize> = unknowns
        .iter()
        .enumerate()
        .filter(|(_, u)| {
            !matches!(
                u.kind,
                UnknownKind::StationFrame { .. } | UnknownKind::Socket { .. }
            )
        })
        .map(|(i, _)| i)
        .collect();
    let options = CalibrationOptions {
        free: Some(FreeSet::all_free_except(unknowns.len(), &fixed)),
        require_identified: false,
        ..CalibrationOptions::default()
    };
    calibrate(problem, &options)
}
