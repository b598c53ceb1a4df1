//! Inverse kinematics on a model: bring a point fixed to the end-point onto a world target, with
//! an orientation preference, inside the joint limits.
//!
//! The solver is a Levenberg-Marquardt iteration on the joint readings (damped least squares with
//! an adaptive damping): rows are the position error (mm) and, if asked, an orientation error
//! (rad, weighted into mm by [`IkOptions::orientation_weight_mm_per_rad`]). Each step is clamped
//! to the joint limits; a start that stalls (typically pinned at a limit) is followed by another
//! start, first the caller's seeds, then seeded random configurations inside the limits. A
//! failure is honest: [`IkError::NotConverged`] carries the best residual reached.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::model::kinematics::{
    Chain, DEG, Workspace, forward_kinematics, joint_jacobian, rotation_vector,
};
use crate::model::{JointKind, Model};

/// The most joints the solver handles (its matrices are fixed-size: 6 columns for arms of up
/// to 6 joints, 8 for a redundant arm of 7 or 8).
pub const MAX_IK_JOINTS: usize = 8;

/// What the end-point orientation should be.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OrientationGoal {
    /// Any orientation (position only; three rows).
    Free,
    /// The end-point axis `axis_endpoint` (end-point frame, unit) should point along
    /// `direction_world` (world frame, unit) within a cone of half-angle `cone_deg`; the roll about
    /// the axis is free.
    AxisWithin {
        axis_endpoint: Vector3<f64>,
        direction_world: Vector3<f64>,
        cone_deg: f64,
    },
    /// A full desired rotation `world_from_endpoint`, met within `tolerance_deg` (the angle of
    /// the residual rotation).
    Rotation {
        world_from_endpoint: Matrix3<f64>,
        tolerance_deg: f64,
    },
}

/// One IK request: bring `point_endpoint_mm` (end-point frame) to `target_world_mm` (world).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkTarget {
    pub point_endpoint_mm: Vector3<f64>,
    pub target_world_mm: Vector3<f64>,
    pub orientation: OrientationGoal,
}

/// Solver settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkOptions {
    /// Success when the position error is at most this (mm). Default 1e-8 mm.
    pub position_tolerance_mm: f64,
    /// Iterations per start. Default 60 (a converging start needs 5 to 15).
    pub max_iterations: usize,
    /// Random restarts after the caller's seeds are used up. Default 8.
    pub random_restarts: usize,
    /// Seed of the random restarts.
    pub seed: u64,
    /// Weight turning an orientation error (rad) into an equivalent length (mm), so that one
    /// least-squares problem holds both. Default 300 mm/rad (about the wrist's lever).
    pub orientation_weight_mm_per_rad: f64,
    /// Largest joint change per iteration (deg, or mm for prismatic joints). Default 30.
    pub max_step: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        IkOptions {
            position_tolerance_mm: 1e-8,
            max_iterations: 60,
            random_restarts: 8,
            seed: 0,
            orientation_weight_mm_per_rad: 300.0,
            max_step: 30.0,
        }
    }
}

impl IkOptions {
    pub fn validate(&self) -> Result<(), IkError> {
        let bad = |what: &str| Err(IkError::InvalidOptions(what.to_string()));
        if !(self.position_tolerance_mm > 0.0 && self.position_tolerance_mm.is_finite()) {
            return bad("position_tolerance_mm must be positive");
        }
        if self.max_iterations == 0 {
            return bad("max_iterations must be at least 1");
        }
        if !(self.orientation_weight_mm_per_rad > 0.0
            && self.orientation_weight_mm_per_rad.is_finite())
        {
            return bad("orientation_weight_mm_per_rad must be positive");
        }
        if !(self.max_step > 0.0 && self.max_step.is_finite()) {
            return bad("max_step must be positive");
        }
        Ok(())
    }
}

/// A converged solution.
#[derive(Clone, Debug, PartialEq)]
pub struct IkSolution {
    /// Joint readings (deg for revolute joints, mm for prismatic ones), inside the limits.
    pub q: Vec<f64>,
    /// Distance of the point from its target (mm).
    pub position_error_mm: f64,
    /// Orientation error beyond what the goal allows (deg; zero for [`OrientationGoal::Free`]).
    pub orientation_error_deg: f64,
    /// Iterations of the successful start.
    pub iterations: usize,
    /// Index of the successful start (0 = the first seed).
    pub start: usize,
}

/// Why IK failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum IkError {
    #[error("IK supports up to {MAX_IK_JOINTS} joints, the model has {0}")]
    TooManyJoints(usize),
    #[error("IK target is not finite")]
    NotFinite,
    #[error("invalid IK options: {0}")]
    InvalidOptions(String),
    #[error("seed {index} has {got} joint readings, the model has {expected}")]
    SeedLength {
        index: usize,
        got: usize,
        expected: usize,
    },
    /// No start reached the target within the limits: the best residual of all starts.
    #[error(
        "IK did not converge in {starts} starts: best position error {best_position_error_mm:.3e} mm, orientation error {best_orientation_error_deg:.3e} deg"
    )]
    NotConverged {
        starts: usize,
        best_position_error_mm: f64,
        best_orientation_error_deg: f64,
        best_q: Vec<f64>,
    },
}

/// The Jacobian of the residual, `N >= n` columns (the unused ones zero).
type Jac<const N: usize> = SMatrix<f64, 6, N>;
type Err6 = SVector<f64, 6>;

/// Residual (rows padded to 6) of `q` at the current FK in `ws`; returns (rows used, position
/// error mm, orientation excess deg).
fn residual<const N: usize>(
    chain: &Chain,
    ws: &mut Workspace,
    q: &[f64],
    target: &IkTarget,
    weight: f64,
    want_jacobian: Option<&mut Jac<N>>,
) -> (Err6, f64, f64) {
    let pose = forward_kinematics(chain, ws, q);
    let p = pose.transform_point(&target.point_endpoint_mm);
    let dp = target.target_world_mm - p;
    let mut e = Err6::zeros();
    e.fixed_rows_mut::<3>(0).copy_from(&dp);
    // Orientation residual as a world rotation vector (rad) and whether its rows are active.
    let (rot, excess_deg, active) = match target.orientation {
        OrientationGoal::Free => (Vector3::zeros(), 0.0, false),
        OrientationGoal::Rotation {
            world_from_endpoint,
            ..
        } => {
            let r = rotation_vector(&(world_from_endpoint * pose.rotation.transpose()));
            (r, r.norm() / DEG, true)
        }
        OrientationGoal::AxisWithin {
            axis_endpoint,
            direction_world,
            cone_deg,
        } => {
            let a = pose.rotation * axis_endpoint;
            let cross = a.cross(&direction_world);
            let angle = cross.norm().atan2(a.dot(&direction_world));
            let excess = angle - cone_deg * DEG;
            if excess > 0.0 {
                let axis = if cross.norm() > 1e-12 {
                    cross / cross.norm()
                } else {
                    // Exactly opposite: any perpendicular axis turns it back.
                    a.cross(&Vector3::x())
                        .try_normalize(1e-9)
                        .unwrap_or(Vector3::y())
                };
                (axis * excess, excess / DEG, true)
            } else {
                (Vector3::zeros(), 0.0, true)
            }
        }
    };
    e.fixed_rows_mut::<3>(3).copy_from(&(rot * weight));
    if let Some(jac) = want_jacobian {
        jac.fill(0.0);
        let cols = joint_jacobian(chain, ws, &p);
        for (j, c) in cols.iter().enumerate() {
            for k in 0..3 {
                jac[(k, j)] = c[k];
                if active {
                    jac[(3 + k, j)] = c[3 + k] * weight;
                }
            }
        }
    }
    (e, dp.norm(), excess_deg)
}

fn orientation_tolerance_deg(goal: &OrientationGoal) -> f64 {
    match goal {
        OrientationGoal::Rotation { tolerance_deg, .. } => *tolerance_deg,
        // The cone's own slack is the tolerance; allow rounding.
        _ => 1e-9,
    }
}

/// Brings revolute readings outside the limits back by whole turns where that lands inside.
fn wrap_into_limits(model: &Model, q: &mut [f64]) {
    for (j, joint) in model.reading_joints().enumerate() {
        if joint.kind != JointKind::Revolute {
            continue;
        }
        for turn in [-360.0, 360.0] {
            if !joint.within_limits(q[j]) && joint.within_limits(q[j] + turn) {
                q[j] += turn;
            }
        }
    }
}

fn clamp_to_limits(model: &Model, q: &mut [f64]) {
    for (j, joint) in model.reading_joints().enumerate() {
        q[j] = q[j].clamp(joint.lower, joint.upper);
    }
}

/// One start of the iteration from `q` (already inside the limits), on `N >= q.len()` columns.
/// Returns the final q, its position error, orientation excess and iterations.
fn solve_from<const N: usize>(
    model: &Model,
    chain: &Chain,
    ws: &mut Workspace,
    target: &IkTarget,
    opts: &IkOptions,
    q: &mut [f64],
) -> (f64, f64, usize) {
    let n = q.len();
    let w = opts.orientation_weight_mm_per_rad;
    let rot_tol = orientation_tolerance_deg(&target.orientation);
    let mut jac = Jac::<N>::zeros();
    let (mut e, mut pos_err, mut rot_err) = residual(chain, ws, q, target, w, Some(&mut jac));
    let mut cost = e.norm_squared();
    let mut lambda = 1e-3;
    let mut trial = vec![0.0; n];
    for it in 0..opts.max_iterations {
        if pos_err <= opts.position_tolerance_mm && rot_err <= rot_tol {
            return (pos_err, rot_err, it);
        }
        // (J^T J + lambda diag) dq = J^T e on the first n columns.
        let jtj = jac.transpose() * jac;
        let jte = jac.transpose() * e;
        let mut improved = false;
        for _ in 0..8 {
            let mut a = jtj;
            for j in 0..N {
                a[(j, j)] += if j < n {
                    lambda * (1.0 + jtj[(j, j)])
                } else {
                    1.0
                };
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let mut dq = chol.solve(&jte);
            if n > 6 {
                hold_at_limits(model, q, &a, &jte, &mut dq);
            }
            let big = dq.rows(0, n).amax();
            let shrink = if big > opts.max_step {
                opts.max_step / big
            } else {
                1.0
            };
            for j in 0..n {
                trial[j] = q[j] + dq[j] * shrink;
            }
            clamp_to_limits(model, &mut trial);
            let (e2, p2, r2) = residual::<N>(chain, ws, &trial, target, w, None);
            let c2 = e2.norm_squared();
            if c2 < cost {
                q.copy_from_slice(&trial);
                (e, pos_err, rot_err) = residual(chain, ws, q, target, w, Some(&mut jac));
                let _ = (p2, r2);
                cost = c2;
                lambda = (lambda * 0.1).max(1e-12);
                improved = true;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            return (pos_err, rot_err, it);
        }
    }
    (pos_err, rot_err, opts.max_iterations)
}

/// A redundant arm's step `dq` of `a dq = jte`, solved again with the joints held that sit at a
/// limit the descent direction `jte` pushes them past. Self-motion often ends on a limit, where
/// clipping the step would leave the arm creeping along it. Held by the gradient's sign, not the
/// step's, so that a joint the step would take off the limit stays free.
fn hold_at_limits<const N: usize>(
    model: &Model,
    q: &[f64],
    a: &SMatrix<f64, N, N>,
    jte: &SVector<f64, N>,
    dq: &mut SVector<f64, N>,
) {
    let mut held: Option<(SMatrix<f64, N, N>, SVector<f64, N>)> = None;
    for (j, joint) in model.reading_joints().enumerate() {
        if (q[j] >= joint.upper && jte[j] > 0.0) || (q[j] <= joint.lower && jte[j] < 0.0) {
            let (a, jte) = held.get_or_insert((*a, *jte));
            a.row_mut(j).fill(0.0);
            a.column_mut(j).fill(0.0);
            a[(j, j)] = 1.0;
            jte[j] = 0.0;
        }
    }
    if let Some((a, jte)) = held
        && let Some(chol) = a.cholesky()
    {
        *dq = chol.solve(&jte);
    }
}

/// Solves IK on `chain` (built from `model`, whose joint limits are respected). Starts are the
/// `seeds` in order, then `opts.random_restarts` random configurations inside the limits (seeded
/// by `opts.seed`). The first start that converges wins, so a seed near the wanted branch keeps
/// the solution in that branch.
pub fn solve_ik(
    model: &Model,
    chain: &Chain,
    ws: &mut Workspace,
    target: &IkTarget,
    seeds: &[&[f64]],
    opts: &IkOptions,
) -> Result<IkSolution, IkError> {
    opts.validate()?;
    let n = model.n_readings();
    if n > MAX_IK_JOINTS {
        return Err(IkError::TooManyJoints(n));
    }
    let finite = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
    let orientation_finite = match &target.orientation {
        OrientationGoal::Free => true,
        OrientationGoal::AxisWithin {
            axis_endpoint,
            direction_world,
            cone_deg,
        } => finite(axis_endpoint) && finite(direction_world) && cone_deg.is_finite(),
        OrientationGoal::Rotation {
            world_from_endpoint,
            tolerance_deg,
        } => world_from_endpoint.iter().all(|x| x.is_finite()) && tolerance_deg.is_finite(),
    };
    if !finite(&target.point_endpoint_mm) || !finite(&target.target_world_mm) || !orientation_finite
    {
        return Err(IkError::NotFinite);
    }
    for (index, s) in seeds.iter().enumerate() {
        if s.len() != n {
            return Err(IkError::SeedLength {
                index,
                got: s.len(),
                expected: n,
            });
        }
    }
    let rot_tol = orientation_tolerance_deg(&target.orientation);
    // 6 columns up to 6 joints, 8 for a redundant arm.
    let solve = if n <= 6 {
        solve_from::<6>
    } else {
        solve_from::<MAX_IK_JOINTS>
    };
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut best: Option<(f64, f64, Vec<f64>)> = None;
    let starts = seeds.len() + opts.random_restarts;
    let mut q = vec![0.0; n];
    for start in 0..starts {
        if start < seeds.len() {
            q.copy_from_slice(seeds[start]);
            wrap_into_limits(model, &mut q);
            clamp_to_limits(model, &mut q);
        } else {
            for (j, joint) in model.reading_joints().enumerate() {
                let (lo, hi) = joint.finite_limits();
                q[j] = rng.random_range(lo..=hi);
            }
        }
        let (pos_err, rot_err, iterations) = solve(model, chain, ws, target, opts, &mut q);
        if pos_err <= opts.position_tolerance_mm && rot_err <= rot_tol {
            return Ok(IkSolution {
                q,
                position_error_mm: pos_err,
                orientation_error_deg: rot_err,
                iterations,
                start,
            });
        }
        let score = pos_err + rot_err * DEG * opts.orientation_weight_mm_per_rad;
        if best
            .as_ref()
            .is_none_or(|b| score < b.0 + b.1 * DEG * opts.orientation_weight_mm_per_rad)
        {
            best = Some((pos_err, rot_err, q.clone()));
        }
    }
    let (best_position_error_mm, best_orientation_error_deg, best_q) =
        best.unwrap_or((f64::INFINITY, f64::INFINITY, vec![]));
    Err(IkError::NotConverged {
        starts,
        best_position_error_mm,
        best_orientation_error_deg,
        best_q,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::puma560;

    fn random_q(model: &Model, rng: &mut ChaCha8Rng) -> Vec<f64> {
        model
            .joints()
            .iter()
            .map(|j| {
                let (lo, hi) = j.finite_limits();
                rng.random_range(lo..=hi)
            })
            .collect()
    }

    #[test]
    fn reproduces_random_reachable_targets_within_limits() {
        let model = puma560();
        let chain = Chain::new(&model);
        let mut ws = Workspace::new(&chain);
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let point = Vector3::new(30.0, -20.0, 25.0);
        let opts = IkOptions::default();
        for trial in 0..60 {
            let q_true = random_q(&model, &mut rng);
            let pose = forward_kinematics(&chain, &mut ws, &q_true);
            let target_world_mm = pose.transform_point(&point);
            let orientation = match trial % 3 {
                0 => OrientationGoal::Free,
                1 => OrientationGoal::AxisWithin {
                    axis_endpoint: Vector3::z(),
                    direction_world: pose.rotation * Vector3::new(0.1, 0.0, 1.0).normalize(),
                    cone_deg: 8.0, // q_true is 5.7 deg off-axis: inside the cone
                },
                _ => OrientationGoal::Rotation {
                    world_from_endpoint: pose.rotation,
                    tolerance_deg: 1e-6,
                },
            };
            let target = IkTarget {
                point_endpoint_mm: point,
                target_world_mm,
                orientation,
            };
            // Start away from the truth: a perturbed seed.
            let seed: Vec<f64> = q_true
                .iter()
                .map(|v| v + rng.random_range(-25.0..25.0))
                .collect();
            let sol = solve_ik(&model, &chain, &mut ws, &target, &[&seed], &opts)
                .unwrap_or_else(|e| panic!("trial {trial}: {e}"));
            assert!(model.within_limits(&sol.q), "trial {trial}: {:?}", sol.q);
            let reached = forward_kinematics(&chain, &mut ws, &sol.q).transform_point(&point);
            let err = (reached - target_world_mm).norm();
            assert!(err < 1e-6, "trial {trial}: {err} mm");
            match orientation {
                OrientationGoal::Rotation {
                    world_from_endpoint,
                    ..
                } => {
                    let r = forward_kinematics(&chain, &mut ws, &sol.q).rotation;
                    let ang = rotation_vector(&(world_from_endpoint * r.transpose())).norm() / DEG;
                    assert!(ang < 1e-5, "trial {trial}: orientation {ang} deg");
                }
                OrientationGoal::AxisWithin {
                    direction_world,
                    cone_deg,
                    ..
                } => {
                    let z = forward_kinematics(&chain, &mut ws, &sol.q).rotation * Vector3::z();
                    let ang = z.dot(&direction_world).clamp(-1.0, 1.0).acos() / DEG;
                    assert!(ang <= cone_deg + 1e-6, "trial {trial}: cone {ang} deg");
                }
                OrientationGoal::Free => {}
            }
        }
    }

    #[test]
    fn unreachable_targets_fail_with_their_residual() {
        let model = puma560();
        let chain = Chain::new(&model);
        let mut ws = Workspace::new(&chain);
        // 3 m from the base: beyond the arm's reach of under 1 m.
        let target = IkTarget {
            point_endpoint_mm: Vector3::zeros(),
            target_world_mm: Vector3::new(2500.0, 0.0, 660.0),
            orientation: OrientationGoal::Free,
        };
        let err = solve_ik(
            &model,
            &chain,
            &mut ws,
            &target,
            &[&[0.0; 6]],
            &IkOptions::default(),
        )
        .unwrap_err();
        match err {
            IkError::NotConverged {
                best_position_error_mm,
                best_q,
                ..
            } => {
                assert!(best_position_error_mm > 1000.0, "{best_position_error_mm}");
                assert!(model.within_limits(&best_q));
            }
            other => panic!("unexpected {other}"),
        }
        // Bad input is an error, not a panic.
        let nan = IkTarget {
            target_world_mm: Vector3::new(f64::NAN, 0.0, 0.0),
            ..target
        };
        assert_eq!(
            solve_ik(&model, &chain, &mut ws, &nan, &[], &IkOptions::default()),
            Err(IkError::NotFinite)
        );
        assert!(matches!(
            solve_ik(
                &model,
                &chain,
                &mut ws,
                &target,
                &[&[0.0; 5]],
                &IkOptions::default()
            ),
            Err(IkError::SeedLength { .. })
        ));
    }

    #[test]
    fn a_reachable_target_only_outside_a_limit_fails() {
        // Narrow joint 1 to [0, 10] deg; a target beside the robot needs joint 1 near 90.
        let mut model = puma560();
        let mut joints = model.joints().to_vec();
        joints[0].lower = 0.0;
        joints[0].upper = 10.0;
        model = Model::try_new("narrow", joints, model.params().to_vec()).unwrap();
        let chain = Chain::new(&model);
        let mut ws = Workspace::new(&chain);
        let q = [90.0, 60.0, -100.0, 0.0, 30.0, 0.0];
        let p = forward_kinematics(&chain, &mut ws, &q).translation_mm;
        let target = IkTarget {
            point_endpoint_mm: Vector3::zeros(),
            target_world_mm: p,
            orientation: OrientationGoal::Free,
        };
        let res = solve_ik(
            &model,
            &chain,
            &mut ws,
            &target,
            &[&q],
            &IkOptions::default(),
        );
        assert!(matches!(res, Err(IkError::NotConverged { .. })), "{res:?}");
    }
}
