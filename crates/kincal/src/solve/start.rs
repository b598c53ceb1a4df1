//! Closed-form start values for unknown stations and sockets, from the nominal model and the
//! readings: never from the user.
//!
//! A station's frame is the rigid fit (Kabsch / Horn, SVD of the cross-covariance) of the
//! readings' station-frame positions onto the nominal forward kinematics of the same points;
//! a socket's position is the mean of the nominal ball positions of the readings seated in it.

use nalgebra::{Matrix3, Vector3};

use crate::measure::fixture::Fixture;
use crate::measure::measurement::{Dataset, Observation};
use crate::measure::stations::Stations;
use crate::model::Model;
use crate::model::kinematics::{Chain, Pose, Workspace, forward_kinematics};

/// The rigid transform `T` minimising `sum |T from_i - to_i|^2` (Kabsch), or `None` when the
/// points do not fix it (fewer than 3, or all on one line).
pub fn kabsch(from: &[Vector3<f64>], to: &[Vector3<f64>]) -> Option<Pose> {
    if from.len() != to.len() || from.len() < 3 {
        return None;
    }
    let n = from.len() as f64;
    let cf = from.iter().sum::<Vector3<f64>>() / n;
    let ct = to.iter().sum::<Vector3<f64>>() / n;
    let mut h = Matrix3::zeros();
    for (a, b) in from.iter().zip(to) {
        h += (a - cf) * (b - ct).transpose();
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let s = svd.singular_values;
    // The second singular value is zero for collinear points: the rotation about the line is free.
    if s[1] <= 1e-9 * s[0].max(f64::MIN_POSITIVE) {
        return None;
    }
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let rotation = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    Some(Pose {
        rotation,
        translation_mm: ct - rotation * cf,
    })
}

/// Sets the start of every unknown station frame and socket of `stations` from the nominal
/// `model` and the readings of `data`: Kabsch of position readings first, then the socket means
/// (in the station's frame as just started). A station without position readings keeps its
/// frame; a socket without readings keeps its position.
pub fn closed_form_starts(
    model: &Model,
    fixture: &Fixture,
    data: &Dataset,
    stations: &mut Stations,
) {
    let chain = Chain::new(model);
    let mut ws = Workspace::new(&chain);
    let n_st = stations.stations().len();
    // Per station: readings in its frame, nominal positions in the world.
    type Pairs = (Vec<Vector3<f64>>, Vec<Vector3<f64>>);
    let mut pairs: Vec<Pairs> = vec![Default::default(); n_st];
    let mut seated: Vec<Vec<Vector3<f64>>> = vec![Vec::new(); stations.sockets().len()];
    for (i, r) in data.readings().iter().enumerate() {
        let s = data.station(i);
        if s >= n_st {
            continue;
        }
        let ball = |sphere: usize, ws: &mut Workspace| {
            let e = fixture
                .spheres_mm
                .get(sphere)
                .copied()
                .unwrap_or_else(Vector3::zeros);
            forward_kinematics(&chain, ws, data.q(i)).transform_point(&e)
        };
        match r.observation {
            Observation::Position {
                sphere,
                position_mm,
            } if stations.stations()[s].unknown => {
                let p = ball(sphere, &mut ws);
                pairs[s].0.push(position_mm);
                pairs[s].1.push(p);
            }
            Observation::Socket { sphere, socket } => {
                if let Some(k) = stations.socket_index(s, socket) {
                    let p = ball(sphere, &mut ws);
                    seated[k].push(p);
                }
            }
            _ => {}
        }
    }
    for (s, (from, to)) in pairs.iter().enumerate() {
        if let Some(frame) = kabsch(from, to) {
            stations.set_frame(s, frame);
        }
    }
    for (k, points) in seated.iter().enumerate() {
        let socket = &stations.sockets()[k];
        if !socket.unknown || points.is_empty() {
            continue;
        }
        let mean = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
        let frame = stations.stations()[socket.station].world_from_station;
        stations.set_socket_position(k, frame.inverse().transform_point(&mean));
    }
}
