//! Residuals and exact Jacobians of readings that involve stations and fixture points
//! ([`crate::measure::stations`]): ball-bar lengths to chucks of a station, positions in a
//! station's frame, ball-in-socket readings, known distances and priors.
//!
//! Conventions as in [`crate::measure::residual`]: residual `(measured - computed) / sigma`,
//! Jacobian `d(computed)/d(unknown) / sigma`. A station's rotation columns are the derivative
//! with respect to a small rotation `w` (deg) about world axes, `R = exp(w) R0`, the chart the
//! solver steps in.

use nalgebra::{Matrix3, Vector3};

use crate::measure::measurement::Observation;
use crate::measure::residual::NoiseSigmas;
use crate::measure::stations::{CellState, Stations};
use crate::model::kinematics::{Chain, DEG, Workspace, forward_kinematics, point_param_row};

/// `[v]x`, the matrix of `v x .`.
fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Where one reading's unknowns sit in its Jacobian rows.
pub(crate) struct Columns<'a> {
    pub stations: &'a Stations,
    /// Column of the first station unknown.
    pub first: usize,
    /// Column of this reading's bar offset, if identified.
    pub bar_offset: Option<usize>,
    /// Distance between consecutive rows in `jacobian`.
    pub stride: usize,
}

/// Writes `v` (one row of three) at relative column `col` of the station block.
fn put(row: &mut [f64], at: usize, v: &[f64; 3]) {
    row[at..at + 3].copy_from_slice(v);
}

fn row3(m: &Matrix3<f64>, k: usize, w: f64) -> [f64; 3] {
    [m[(k, 0)] * w, m[(k, 1)] * w, m[(k, 2)] * w]
}

/// Residuals of reading `obs` at station `station` into `r` and, if given, its Jacobian rows
/// (zeroed, `cols.stride` apart) into `jacobian`. `params` are the unknowns `state` was built
/// from. Returns the row count, or `None` for a pose reading (the plain path handles it).
#[allow(clippy::too_many_arguments)]
pub(crate) fn station_rows(
    chain: &Chain,
    ws: &mut Workspace,
    state: &CellState,
    cols: &Columns,
    sigmas: &NoiseSigmas,
    q: &[f64],
    station: usize,
    obs: &Observation,
    params: &[f64],
    r: &mut [f64; 6],
    jacobian: Option<&mut [f64]>,
) -> Option<usize> {
    let np = chain.n_params();
    let st = cols.stations;
    let c0 = cols.first;
    let stride = cols.stride;
    let frame = &state.world_from_station[station];
    let fcol = st.station_col(station).map(|c| c0 + c);
    match *obs {
        Observation::BallBar {
            chuck,
            sphere,
            length_mm,
            ..
        } => {
            let pose = forward_kinematics(chain, ws, q);
            let v = frame.rotation * state.chucks_mm[chuck];
            let c = v + frame.translation_mm;
            let p = pose.transform_point(&state.spheres_mm[sphere]);
            let d = p - c;
            let len = d.norm();
            let w = 1.0 / sigmas.ballbar_mm;
            let offset = cols.bar_offset.map_or(0.0, |b| params[b]);
            r[0] = (length_mm + offset - len) * w;
            if let Some(j) = jacobian {
                let u = if len > 0.0 { d / len } else { Vector3::zeros() };
                point_param_row(chain, ws, &p, &(u * w), &mut j[..np]);
                if let Some(b) = cols.bar_offset {
                    j[b] = -w;
                }
                if let Some(s) = st.sphere_col(sphere) {
                    let g = pose.rotation.transpose() * u * w;
                    put(j, c0 + s, &[g.x, g.y, g.z]);
                }
                if let Some(k) = st.chuck_col(chuck) {
                    let g = -(frame.rotation.transpose() * u) * w;
                    put(j, c0 + k, &[g.x, g.y, g.z]);
                }
                if let Some(f) = fcol {
                    let g = -u * w;
                    put(j, f, &[g.x, g.y, g.z]);
                    let h = u.cross(&v) * (DEG * w);
                    put(j, f + 3, &[h.x, h.y, h.z]);
                }
            }
            Some(1)
        }
        Observation::Position {
            sphere,
            position_mm,
        } => {
            let pose = forward_kinematics(chain, ws, q);
            let p = pose.transform_point(&state.spheres_mm[sphere]);
            let rt = frame.rotation.transpose();
            let lever = p - frame.translation_mm;
            let computed = rt * lever;
            let w = 1.0 / sigmas.position_mm;
            for k in 0..3 {
                r[k] = (position_mm[k] - computed[k]) * w;
            }
            if let Some(j) = jacobian {
                let sphere_rows = rt * pose.rotation;
                let frame_rows = rt * skew(&lever);
                for k in 0..3 {
                    let row = &mut j[k * stride..(k + 1) * stride];
                    let dir = frame.rotation.column(k) * w;
                    point_param_row(chain, ws, &p, &dir.into_owned(), &mut row[..np]);
                    if let Some(s) = st.sphere_col(sphere) {
                        put(row, c0 + s, &row3(&sphere_rows, k, w));
                    }
                    if let Some(f) = fcol {
                        put(row, f, &row3(&rt, k, -w));
                        put(row, f + 3, &row3(&frame_rows, k, w * DEG));
                    }
                }
            }
            Some(3)
        }
        Observation::Socket { sphere, socket } => {
            let pose = forward_kinematics(chain, ws, q);
            let p = pose.transform_point(&state.spheres_mm[sphere]);
            let k_socket = st.socket_index(station, socket).expect("checked socket");
            let v = frame.rotation * state.sockets_mm[k_socket];
            let target = v + frame.translation_mm;
            let w = 1.0 / sigmas.socket_mm;
            // computed = p - target, measured = 0.
            for k in 0..3 {
                r[k] = (target[k] - p[k]) * w;
            }
            if let Some(j) = jacobian {
                let frame_rows = skew(&v);
                for k in 0..3 {
                    let row = &mut j[k * stride..(k + 1) * stride];
                    let mut dir = Vector3::zeros();
                    dir[k] = w;
                    point_param_row(chain, ws, &p, &dir, &mut row[..np]);
                    if let Some(s) = st.sphere_col(sphere) {
                        put(row, c0 + s, &row3(&pose.rotation, k, w));
                    }
                    if let Some(s) = st.socket_col(k_socket) {
                        put(row, c0 + s, &row3(&frame.rotation, k, -w));
                    }
                    if let Some(f) = fcol {
                        let mut e = [0.0; 3];
                        e[k] = -w;
                        put(row, f, &e);
                        put(row, f + 3, &row3(&frame_rows, k, w * DEG));
                    }
                }
            }
            Some(3)
        }
        Observation::Distance {
            a,
            b,
            length_mm,
            sigma_mm,
        } => {
            let ka = st.socket_index(station, a).expect("checked socket");
            let kb = st.socket_index(station, b).expect("checked socket");
            let d = state.sockets_mm[ka] - state.sockets_mm[kb];
            let len = d.norm();
            let w = 1.0 / sigma_mm;
            r[0] = (length_mm - len) * w;
            if let Some(j) = jacobian {
                let u = if len > 0.0 { d / len } else { Vector3::zeros() } * w;
                if let Some(s) = st.socket_col(ka) {
                    put(j, c0 + s, &[u.x, u.y, u.z]);
                }
                if let Some(s) = st.socket_col(kb) {
                    put(j, c0 + s, &[-u.x, -u.y, -u.z]);
                }
            }
            Some(1)
        }
        Observation::Prior {
            unknown,
            value,
            sigma,
        } => {
            r[0] = (value - params[unknown]) / sigma;
            if let Some(j) = jacobian {
                j[unknown] = 1.0 / sigma;
            }
            Some(1)
        }
        Observation::Pose { .. } => None,
    }
}
