//! Residuals and their exact Jacobians, one reading at a time.
//!
//! A residual is `(measured - computed) / sigma`; its Jacobian row is `d(computed)/d(param) /
//! sigma`, so that the Gauss-Newton step is `(J^T J) dp = J^T r` (paper eq. 10).

use nalgebra::Vector3;

use crate::measure::fixture::Fixture;
use crate::measure::measurement::{Observation, ObservationKind};
use crate::model::kinematics::{
    Chain, DEG, Workspace, forward_kinematics, orientation_param_jacobian, point_param_jacobian,
    point_param_row, rotation_vector,
};
use crate::model::lanes::{
    F4, LANES, LaneFrames, V4, add3, dot3, forward_kinematics_lanes, point_param_rows_lanes,
    rotate_point, sub3,
};

/// Standard deviation of each kind of observation: the weights of the least-squares problem.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct NoiseSigmas {
    /// Ball-bar length noise (mm).
    pub ballbar_mm: f64,
    /// Position noise per axis (mm).
    pub position_mm: f64,
    /// Pose measurements: position noise per axis (mm).
    pub pose_position_mm: f64,
    /// Pose measurements: orientation noise per axis (deg).
    pub pose_orientation_deg: f64,
    /// Ball-in-socket readings: how far the ball's centre may sit from the socket's, per axis
    /// (mm): the seating's play plus the robot's repeatability.
    pub socket_mm: f64,
}

impl Default for NoiseSigmas {
    /// A reading's whole error budget, not the instrument's alone: a ball-bar reading carries the
    /// LVDT's noise and the robot's own (backlash, encoder resolution), about 0.03 mm on a PUMA-class
    /// arm; a laser tracker's position 0.01 mm; a pose's orientation 0.01 deg.
    fn default() -> Self {
        NoiseSigmas {
            ballbar_mm: 0.03,
            position_mm: 0.01,
            pose_position_mm: 0.01,
            pose_orientation_deg: 0.01,
            socket_mm: 0.1,
        }
    }
}

impl NoiseSigmas {
    /// The sigma of residual component `component` of `obs`: its kind's, or the row's own for a
    /// distance or a prior.
    pub fn row_sigma(&self, obs: &Observation, component: usize) -> f64 {
        match *obs {
            Observation::Distance { sigma_mm, .. } => sigma_mm,
            Observation::Prior { sigma, .. } => sigma,
            _ => self.sigma(obs.kind(), component),
        }
    }

    /// The accepted range of every sigma (mm or deg). Beyond it the weights (1 / sigma) leave the
    /// range in which the Jacobian's squares stay finite and meaningful.
    pub const RANGE: (f64, f64) = (1e-6, 1e3);

    /// Whether `v` is an accepted sigma ([`NoiseSigmas::RANGE`]).
    pub fn in_range(v: f64) -> bool {
        (Self::RANGE.0..=Self::RANGE.1).contains(&v)
    }

    /// The sigma of one residual component of `kind` (component index within the observation).
    pub fn sigma(&self, kind: ObservationKind, component: usize) -> f64 {
        match kind {
            ObservationKind::BallBar => self.ballbar_mm,
            ObservationKind::Position => self.position_mm,
            ObservationKind::Pose if component < 3 => self.pose_position_mm,
            ObservationKind::Pose => self.pose_orientation_deg,
            ObservationKind::Socket => self.socket_mm,
            // These rows carry their own sigma.
            ObservationKind::Distance | ObservationKind::Prior => 1.0,
        }
    }
}

/// What the model predicts for an observation at joint readings `q`, in the observation's units
/// (ball-bar: length mm; position: xyz mm; pose: xyz mm then rotation vector deg).
/// Returns the number of values written to `out` (1, 3 or 6).
pub fn predict(
    chain: &Chain,
    ws: &mut Workspace,
    fixture: &Fixture,
    q: &[f64],
    obs: &Observation,
    out: &mut [f64],
) -> usize {
    let pose = forward_kinematics(chain, ws, q);
    match *obs {
        Observation::BallBar { chuck, sphere, .. } => {
            let p = pose.transform_point(&fixture.spheres_mm[sphere]);
            out[0] = (p - fixture.chucks_mm[chuck]).norm();
            1
        }
        Observation::Position { sphere, .. } => {
            let p = pose.transform_point(&fixture.spheres_mm[sphere]);
            out[..3].copy_from_slice(p.as_slice());
            3
        }
        Observation::Pose { .. } => {
            let p = pose.translation_mm;
            let r = rotation_vector(&pose.rotation) / DEG;
            out[..3].copy_from_slice(p.as_slice());
            out[3..6].copy_from_slice(r.as_slice());
            6
        }
        // These need the stations' unknowns ([`crate::measure::station_residual`]).
        Observation::Socket { .. } | Observation::Distance { .. } | Observation::Prior { .. } => {
            out[..obs.dim()].fill(0.0);
            obs.dim()
        }
    }
}

/// Weighted residuals `(measured - computed) / sigma` of one reading, and, if `jacobian` is
/// given, the rows `d(computed)/d(param) / sigma` (row-major, `n_params` per row). Returns the
/// number of rows (1, 3 or 6).
///
/// Pose orientation residuals are the world-frame rotation vector of `R_measured R_computed^T`
/// (deg), whose derivative is the orientation Jacobian to first order at the solution.
pub fn weighted_residuals(
    chain: &Chain,
    ws: &mut Workspace,
    fixture: &Fixture,
    sigmas: &NoiseSigmas,
    q: &[f64],
    obs: &Observation,
    residuals: &mut [f64],
    jacobian: Option<&mut [f64]>,
) -> usize {
    let np = chain.n_params();
    let pose = forward_kinematics(chain, ws, q);
    match *obs {
        Observation::BallBar {
            chuck,
            sphere,
            length_mm,
            ..
        } => {
            let p = pose.transform_point(&fixture.spheres_mm[sphere]);
            let d = p - fixture.chucks_mm[chuck];
            let length = d.norm();
            let w = 1.0 / sigmas.ballbar_mm;
            residuals[0] = (length_mm - length) * w;
            if let Some(jac) = jacobian {
                // d|d|/dp = u . dP; zero length has no direction (and cannot be a reading).
                let u = if length > 0.0 {
                    d / length
                } else {
                    Vector3::zeros()
                };
                point_param_row(chain, ws, &p, &(u * w), &mut jac[..np]);
            }
            1
        }
        Observation::Position {
            sphere,
            position_mm,
        } => {
            let p = pose.transform_point(&fixture.spheres_mm[sphere]);
            let w = 1.0 / sigmas.position_mm;
            for k in 0..3 {
                residuals[k] = (position_mm[k] - p[k]) * w;
            }
            if let Some(jac) = jacobian {
                let (a, rest) = jac[..3 * np].split_at_mut(np);
                let (b, c) = rest.split_at_mut(np);
                point_param_jacobian(chain, ws, &p, [a, b, c]);
                jac[..3 * np].iter_mut().for_each(|v| *v *= w);
            }
            3
        }
        Observation::Pose {
            position_mm,
            rotation_vector_deg,
        } => {
            let p = pose.translation_mm;
            let wp = 1.0 / sigmas.pose_position_mm;
            let wr = 1.0 / sigmas.pose_orientation_deg;
            let r_meas = nalgebra::Rotation3::from_scaled_axis(rotation_vector_deg * DEG);
            let err = rotation_vector(&(r_meas.matrix() * pose.rotation.transpose())) / DEG;
            for k in 0..3 {
                residuals[k] = (position_mm[k] - p[k]) * wp;
                residuals[3 + k] = err[k] * wr;
            }
            if let Some(jac) = jacobian {
                let (pos, ori) = jac[..6 * np].split_at_mut(3 * np);
                let (a, rest) = pos.split_at_mut(np);
                let (b, c) = rest.split_at_mut(np);
                point_param_jacobian(chain, ws, &p, [a, b, c]);
                let (d, rest) = ori.split_at_mut(np);
                let (e, f) = rest.split_at_mut(np);
                orientation_param_jacobian(chain, ws, [d, e, f]);
                pos.iter_mut().for_each(|v| *v *= wp);
                // Orientation rows come in rad per unit; residuals are in deg.
                ori.iter_mut().for_each(|v| *v *= wr / DEG);
            }
            6
        }
        // Evaluated with the stations' unknowns ([`crate::measure::station_residual`]);
        // `Problem::check` keeps them from this path.
        Observation::Socket { .. } | Observation::Distance { .. } | Observation::Prior { .. } => {
            let n = obs.dim();
            residuals[..n].fill(0.0);
            if let Some(jac) = jacobian {
                jac[..n * np].fill(0.0);
            }
            n
        }
    }
}

/// A ball-bar reading's chuck, sphere and measured length (mm).
#[derive(Clone, Copy, Debug)]
pub(crate) struct BarReading {
    pub chuck: usize,
    pub sphere: usize,
    pub length_mm: f64,
}

/// [`weighted_residuals`] of [`LANES`] ball-bar readings at once, with its bits: `residuals[k]`
/// and, if `jacobian` is given, `jacobian[k * row_stride..][..P]` are reading `k`'s.
#[allow(clippy::too_many_arguments)]
pub(crate) fn ballbar_residuals_lanes(
    chain: &Chain,
    frames: &mut LaneFrames,
    fixture: &Fixture,
    sigmas: &NoiseSigmas,
    q: [&[f64]; LANES],
    bars: &[BarReading; LANES],
    residuals: &mut [f64; LANES],
    jacobian: Option<(&mut [f64], usize)>,
) {
    forward_kinematics_lanes(chain, frames, q);
    let gather = |points: &[Vector3<f64>], pick: fn(&BarReading) -> usize| -> V4 {
        std::array::from_fn(|i| F4(std::array::from_fn(|k| points[pick(&bars[k])][i])))
    };
    let sphere = gather(&fixture.spheres_mm, |b| b.sphere);
    let chuck = gather(&fixture.chucks_mm, |b| b.chuck);
    let p = add3(
        &rotate_point(&frames.rotation, &sphere),
        &frames.translation_mm,
    );
    let d = sub3(&p, &chuck);
    let length = dot3(&d, &d).sqrt();
    let w = 1.0 / sigmas.ballbar_mm;
    for k in 0..LANES {
        residuals[k] = (bars[k].length_mm - length.0[k]) * w;
    }
    if let Some((jac, row_stride)) = jacobian {
        // Zero length has no direction (and cannot be a reading).
        let ws = F4::splat(w);
        let direction = d.map(|c| {
            let u = c / length;
            F4(std::array::from_fn(|k| {
                if length.0[k] > 0.0 { u.0[k] } else { 0.0 }
            })) * ws
        });
        point_param_rows_lanes(chain, frames, &p, &direction, jac, row_stride);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Model;
    use crate::model::kinematics::Chain;
    use crate::samples::{paper_fixture, puma560};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn perturbed(model: &Model, rng: &mut ChaCha8Rng) -> Model {
        let p: Vec<f64> = model
            .params()
            .iter()
            .map(|v| v + rng.random_range(-0.01..0.01))
            .collect();
        model.with_params(&p).unwrap()
    }

    #[test]
    fn residual_jacobians_match_central_differences_for_every_kind() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let fixture = paper_fixture();
        let sigmas = NoiseSigmas {
            ballbar_mm: 0.02,
            position_mm: 0.05,
            pose_position_mm: 0.1,
            pose_orientation_deg: 0.03,
            socket_mm: 0.1,
        };
        let model = perturbed(&puma560(), &mut rng);
        let q = [20.0, -40.0, 30.0, 15.0, 40.0, -60.0];
        let obs = [
            Observation::BallBar {
                chuck: 1,
                sphere: 2,
                bar: 0,
                length_mm: 460.0,
            },
            Observation::Position {
                sphere: 1,
                position_mm: Vector3::new(100.0, 200.0, 300.0),
            },
            Observation::Pose {
                position_mm: Vector3::new(100.0, 200.0, 300.0),
                rotation_vector_deg: Vector3::new(10.0, -20.0, 30.0),
            },
        ];
        let np = model.n_params();
        // The pose reading sits 0.05 mm / 0.01 deg from the prediction, where the orientation
        // rows are exact to first order.
        let mut pred = [0.0; 6];
        {
            let chain = Chain::new(&model);
            let mut ws = Workspace::new(&chain);
            predict(&chain, &mut ws, &fixture, &q, &obs[2], &mut pred);
        }
        let mut obs = obs;
        obs[2] = Observation::Pose {
            position_mm: Vector3::new(pred[0] + 0.05, pred[1], pred[2]),
            rotation_vector_deg: Vector3::new(pred[3] + 0.01, pred[4], pred[5] - 0.01),
        };
        for o in &obs {
            let chain = Chain::new(&model);
            let mut ws = Workspace::new(&chain);
            let mut r0 = [0.0; 6];
            let mut jac = vec![0.0; 6 * np];
            let rows = weighted_residuals(
                &chain,
                &mut ws,
                &fixture,
                &sigmas,
                &q,
                o,
                &mut r0,
                Some(&mut jac),
            );
            assert_eq!(rows, o.dim());
            // Predictions agree with the residuals.
            let mut pred = [0.0; 6];
            predict(&chain, &mut ws, &fixture, &q, o, &mut pred);
            if let Observation::BallBar { length_mm, .. } = o {
                assert!(((length_mm - pred[0]) / 0.02 - r0[0]).abs() < 1e-9);
            }
            for j in 0..np {
                let h = 1e-4 * model.params()[j].abs().max(1.0);
                let eval = |delta: f64| {
                    // A step in the chart coordinates the rows are derivatives for.
                    let mut p = model.params().to_vec();
                    let mut step = vec![0.0; np];
                    step[j] = delta;
                    crate::model::chart::retract(&model, &mut p, &step);
                    let c = Chain::with_params(&model, &p);
                    let mut w = Workspace::new(&c);
                    let mut r = [0.0; 6];
                    weighted_residuals(&c, &mut w, &fixture, &sigmas, &q, o, &mut r, None);
                    r
                };
                let (rp, rm) = (eval(h), eval(-h));
                for k in 0..rows {
                    // Jacobian of computed = -(d residual).
                    let numeric = -(rp[k] - rm[k]) / (2.0 * h);
                    let analytic = jac[k * np + j];
                    let row_scale = jac[k * np..(k + 1) * np]
                        .iter()
                        .fold(1.0f64, |m, v| m.max(v.abs()));
                    let scale = analytic.abs().max(numeric.abs()).max(row_scale);
                    // The pose orientation row is exact only at zero error; compare loosely.
                    let tol = if matches!(o, Observation::Pose { .. }) && k >= 3 {
                        1e-3
                    } else {
                        1e-6
                    };
                    assert!(
                        (analytic - numeric).abs() / scale < tol,
                        "{:?} row {k} {}: {analytic} vs {numeric}",
                        o.kind(),
                        model.param_name(j)
                    );
                }
            }
        }
    }
}
