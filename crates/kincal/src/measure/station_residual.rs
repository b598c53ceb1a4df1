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
use crate::model::kinematics::{Chain, DEG, Pose, Workspace, forward_kinematics, point_param_row};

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
    let at = AtStation {
        chain,
        state,
        cols,
        station,
        world_from_station: &state.world_from_station[station],
        frame_col: cols.stations.station_col(station).map(|c| cols.first + c),
    };
    match *obs {
        Observation::BallBar {
            chuck,
            sphere,
            length_mm,
            ..
        } => {
            let offset_mm = cols.bar_offset.map_or(0.0, |b| params[b]);
            let w = 1.0 / sigmas.ballbar_mm;
            at.ballbar_rows(ws, q, chuck, sphere, length_mm + offset_mm, w, r, jacobian);
            Some(1)
        }
        Observation::Position {
            sphere,
            position_mm,
        } => {
            let w = 1.0 / sigmas.position_mm;
            at.position_rows(ws, q, sphere, &position_mm, w, r, jacobian);
            Some(3)
        }
        Observation::Socket { sphere, socket } => {
            let w = 1.0 / sigmas.socket_mm;
            at.socket_rows(ws, q, sphere, socket, w, r, jacobian);
            Some(3)
        }
        Observation::Distance {
            a,
            b,
            length_mm,
            sigma_mm,
        } => {
            at.distance_row(a, b, length_mm, 1.0 / sigma_mm, r, jacobian);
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

/// One reading's station: its frame, the frames and points of the cell, and where the
/// unknowns sit. Each method writes residuals weighted by `w` (1/sigma) into `r` and, if given,
/// Jacobian rows into `jacobian`.
struct AtStation<'a> {
    chain: &'a Chain,
    state: &'a CellState,
    cols: &'a Columns<'a>,
    station: usize,
    world_from_station: &'a Pose,
    /// Column of the station's first frame unknown (x, y, z mm, then rotation deg), if unknown.
    frame_col: Option<usize>,
}

impl AtStation<'_> {
    /// A ball-bar from chuck `chuck` of the station (station frame) to sphere `sphere` (flange
    /// frame), whose true length (reading plus bar offset, mm) is `true_length_mm`.
    #[allow(clippy::too_many_arguments)]
    fn ballbar_rows(
        &self,
        ws: &mut Workspace,
        q: &[f64],
        chuck: usize,
        sphere: usize,
        true_length_mm: f64,
        w: f64,
        r: &mut [f64; 6],
        jacobian: Option<&mut [f64]>,
    ) {
        let (chain, state, st) = (self.chain, self.state, self.cols.stations);
        let (c0, np, frame) = (self.cols.first, chain.n_params(), self.world_from_station);
        let world_from_flange = forward_kinematics(chain, ws, q);
        let chuck_offset_world = frame.rotation * state.chucks_mm[chuck];
        let chuck_world = chuck_offset_world + frame.translation_mm;
        let sphere_world = world_from_flange.transform_point(&state.spheres_mm[sphere]);
        let d = sphere_world - chuck_world;
        let len = d.norm();
        r[0] = (true_length_mm - len) * w;
        let Some(j) = jacobian else { return };
        let u = if len > 0.0 { d / len } else { Vector3::zeros() };
        point_param_row(chain, ws, &sphere_world, &(u * w), &mut j[..np]);
        if let Some(b) = self.cols.bar_offset {
            j[b] = -w;
        }
        if let Some(s) = st.sphere_col(sphere) {
            let g = world_from_flange.rotation.transpose() * u * w;
            put(j, c0 + s, &[g.x, g.y, g.z]);
        }
        if let Some(k) = st.chuck_col(chuck) {
            let g = -(frame.rotation.transpose() * u) * w;
            put(j, c0 + k, &[g.x, g.y, g.z]);
        }
        if let Some(f) = self.frame_col {
            let g = -u * w;
            put(j, f, &[g.x, g.y, g.z]);
            let h = u.cross(&chuck_offset_world) * (DEG * w);
            put(j, f + 3, &[h.x, h.y, h.z]);
        }
    }

    /// Sphere `sphere` measured at `position_mm` in the station's frame.
    #[allow(clippy::too_many_arguments)]
    fn position_rows(
        &self,
        ws: &mut Workspace,
        q: &[f64],
        sphere: usize,
        position_mm: &Vector3<f64>,
        w: f64,
        r: &mut [f64; 6],
        jacobian: Option<&mut [f64]>,
    ) {
        let (chain, state, st) = (self.chain, self.state, self.cols.stations);
        let (c0, np, frame) = (self.cols.first, chain.n_params(), self.world_from_station);
        let stride = self.cols.stride;
        let world_from_flange = forward_kinematics(chain, ws, q);
        let sphere_world = world_from_flange.transform_point(&state.spheres_mm[sphere]);
        let station_from_world = frame.rotation.transpose();
        let lever = sphere_world - frame.translation_mm;
        let computed = station_from_world * lever;
        for k in 0..3 {
            r[k] = (position_mm[k] - computed[k]) * w;
        }
        let Some(j) = jacobian else { return };
        let sphere_rows = station_from_world * world_from_flange.rotation;
        let frame_rows = station_from_world * skew(&lever);
        for k in 0..3 {
            let row = &mut j[k * stride..(k + 1) * stride];
            let dir = frame.rotation.column(k) * w;
            point_param_row(chain, ws, &sphere_world, &dir.into_owned(), &mut row[..np]);
            if let Some(s) = st.sphere_col(sphere) {
                put(row, c0 + s, &row3(&sphere_rows, k, w));
            }
            if let Some(f) = self.frame_col {
                put(row, f, &row3(&station_from_world, k, -w));
                put(row, f + 3, &row3(&frame_rows, k, w * DEG));
            }
        }
    }

    /// Sphere `sphere` seated in socket `socket` of the station: computed `sphere - socket`
    /// (world frame, mm), measured 0.
    #[allow(clippy::too_many_arguments)]
    fn socket_rows(
        &self,
        ws: &mut Workspace,
        q: &[f64],
        sphere: usize,
        socket: usize,
        w: f64,
        r: &mut [f64; 6],
        jacobian: Option<&mut [f64]>,
    ) {
        let (chain, state, st) = (self.chain, self.state, self.cols.stations);
        let (c0, np, frame) = (self.cols.first, chain.n_params(), self.world_from_station);
        let stride = self.cols.stride;
        let world_from_flange = forward_kinematics(chain, ws, q);
        let sphere_world = world_from_flange.transform_point(&state.spheres_mm[sphere]);
        let k_socket = st
            .socket_index(self.station, socket)
            .expect("checked socket");
        let socket_offset_world = frame.rotation * state.sockets_mm[k_socket];
        let socket_world = socket_offset_world + frame.translation_mm;
        for k in 0..3 {
            r[k] = (socket_world[k] - sphere_world[k]) * w;
        }
        let Some(j) = jacobian else { return };
        let frame_rows = skew(&socket_offset_world);
        for k in 0..3 {
            let row = &mut j[k * stride..(k + 1) * stride];
            let mut dir = Vector3::zeros();
            dir[k] = w;
            point_param_row(chain, ws, &sphere_world, &dir, &mut row[..np]);
            if let Some(s) = st.sphere_col(sphere) {
                put(row, c0 + s, &row3(&world_from_flange.rotation, k, w));
            }
            if let Some(s) = st.socket_col(k_socket) {
                put(row, c0 + s, &row3(&frame.rotation, k, -w));
            }
            if let Some(f) = self.frame_col {
                let mut e = [0.0; 3];
                e[k] = -w;
                put(row, f, &e);
                put(row, f + 3, &row3(&frame_rows, k, w * DEG));
            }
        }
    }

    /// A known distance `length_mm` between sockets `a` and `b` of the station.
    fn distance_row(
        &self,
        a: usize,
        b: usize,
        length_mm: f64,
        w: f64,
        r: &mut [f64; 6],
        jacobian: Option<&mut [f64]>,
    ) {
        let (state, st, c0) = (self.state, self.cols.stations, self.cols.first);
        let ka = st.socket_index(self.station, a).expect("checked socket");
        let kb = st.socket_index(self.station, b).expect("checked socket");
        let d = state.sockets_mm[ka] - state.sockets_mm[kb];
        let len = d.norm();
        r[0] = (length_mm - len) * w;
        let Some(j) = jacobian else { return };
        let u = if len > 0.0 { d / len } else { Vector3::zeros() } * w;
        if let Some(s) = st.socket_col(ka) {
            put(j, c0 + s, &[u.x, u.y, u.z]);
        }
        if let Some(s) = st.socket_col(kb) {
            put(j, c0 + s, &[-u.x, -u.y, -u.z]);
        }
    }
}
