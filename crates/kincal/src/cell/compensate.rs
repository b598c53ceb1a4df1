//! Compensation: what to send a controller that runs its nominal kinematics so that the real
//! (calibrated) robot goes where the program means.
//!
//! - **Joint targets** (taught or generated for the nominal model): for each `q`, the `q'` with
//!   `calibrated_FK(q') = nominal_FK(q)`, the full pose; IK on the calibrated model seeded at `q`
//!   (no random restarts, so the solution stays on `q`'s branch), inside the limits.
//! - **Pose targets** (mm and deg): `X' = nominal_FK(calibrated_IK(X))`, the pose whose nominal
//!   IK gives the joints at which the real robot reaches `X`. IK is seeded at the row's joint
//!   hint when it has one (the configuration the controller would pick), else at seeded random
//!   starts; the controller must land on the same branch, so give hints.
//!
//! Every row gets a [`CompensatedRow`]: the output, its residual, or why it failed
//! ([`RowStatus`]); no row is dropped. Rows are independent and solved in parallel; the result
//! does not depend on the thread count.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::Serialize;

use crate::cell::ik::{IkError, IkOptions, IkTarget, OrientationGoal, solve_ik};
use crate::model::Model;
use crate::model::kinematics::{
    Chain, DEG, Pose, Workspace, forward_kinematics, joint_jacobian, rotation_vector,
};

/// Settings of [`compensate_joint_targets`] and [`compensate_pose_targets`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CompensateOptions {
    /// A row succeeds when the calibrated end-point is this close to the intended position (mm).
    /// Default 1e-7 mm.
    pub position_tolerance_mm: f64,
    /// ... and orientation (deg). Default 1e-7 deg.
    pub orientation_tolerance_deg: f64,
    /// The IK iteration (its tolerances are set from the two above).
    pub ik: IkOptions,
    /// Random IK starts for a pose target without a joint hint. Default 8.
    pub random_starts: usize,
    /// Seed of those starts (mixed with the row number).
    pub seed: u64,
}

impl Default for CompensateOptions {
    fn default() -> Self {
        CompensateOptions {
            position_tolerance_mm: 1e-7,
            orientation_tolerance_deg: 1e-7,
            ik: IkOptions::default(),
            random_starts: 8,
            seed: 0,
        }
    }
}

/// How a row ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RowStatus {
    Ok,
    /// The input is outside the joint limits, or the solution would need a joint beyond one.
    Limit,
    /// IK stalled at a configuration where the calibrated Jacobian loses rank.
    Singular,
    /// IK did not reach the pose (out of the calibrated robot's reach from this seed).
    Unreachable,
    /// The row itself is unusable (wrong length, not finite).
    Invalid,
}

/// One compensated target.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CompensatedRow {
    /// 1-based index of the target in the input.
    pub row: usize,
    pub status: RowStatus,
    /// Joint targets: `q'` (deg, mm for prismatic joints). Pose targets: `X'` as
    /// `x, y, z` (mm), `alpha, beta, gamma` (deg, `Rz Ry Rx`). Empty unless `status` is `Ok`.
    pub output: Vec<f64>,
    /// Pose targets: the calibrated joints that reach `X` (empty otherwise or on failure).
    pub joints: Vec<f64>,
    /// Distance of the calibrated end-point from the intended one (mm); for a failed row the
    /// best IK reached.
    pub position_residual_mm: f64,
    /// Angle between the calibrated and the intended end-point orientation (deg).
    pub orientation_residual_deg: f64,
    /// What went wrong, empty when `Ok`.
    pub message: String,
}

/// A pose target: `x, y, z` (mm), `alpha, beta, gamma` (deg), and optionally the configuration
/// the controller would use for it (joint readings, a seed for IK).
#[derive(Clone, Debug, PartialEq)]
pub struct PoseTarget {
    pub pose: [f64; 6],
    pub joint_hint: Option<Vec<f64>>,
}

/// A calibrated IK that reached its goal: joints and residuals (mm, deg).
struct Reached {
    q: Vec<f64>,
    position_mm: f64,
    orientation_deg: f64,
}

/// A calibrated IK that did not: why, and the best residuals (mm, deg).
struct Failure {
    status: RowStatus,
    message: String,
    position_mm: f64,
    orientation_deg: f64,
}

impl Failure {
    fn into_row(self, row: usize) -> CompensatedRow {
        failed(
            row,
            self.status,
            self.message,
            self.position_mm,
            self.orientation_deg,
        )
    }
}

/// Per-thread scratch: both chains and their workspaces.
struct Kin<'a> {
    calibrated: &'a Model,
    cal_chain: Chain,
    cal_ws: Workspace,
    nom_chain: Chain,
    nom_ws: Workspace,
}

impl<'a> Kin<'a> {
    fn new(calibrated: &'a Model, nominal: &Model) -> Kin<'a> {
        let cal_chain = Chain::new(calibrated);
        let nom_chain = Chain::new(nominal);
        Kin {
            calibrated,
            cal_ws: Workspace::new(&cal_chain),
            nom_ws: Workspace::new(&nom_chain),
            cal_chain,
            nom_chain,
        }
    }

    /// Calibrated IK to `goal`, seeded by `seeds` then `random_starts` random starts.
    fn reach(
        &mut self,
        goal: &Pose,
        seeds: &[&[f64]],
        random_starts: usize,
        seed: u64,
        opts: &CompensateOptions,
    ) -> Result<Reached, Failure> {
        let target = IkTarget {
            point_endpoint_mm: Vector3::zeros(),
            target_world_mm: goal.translation_mm,
            orientation: OrientationGoal::Rotation {
                world_from_endpoint: goal.rotation,
                tolerance_deg: opts.orientation_tolerance_deg,
            },
        };
        let ik = IkOptions {
            position_tolerance_mm: opts.position_tolerance_mm,
            random_restarts: random_starts,
            seed,
            ..opts.ik
        };
        let model = self.calibrated;
        match solve_ik(
            model,
            &self.cal_chain,
            &mut self.cal_ws,
            &target,
            seeds,
            &ik,
        ) {
            Ok(s) => Ok(Reached {
                q: s.q,
                position_mm: s.position_error_mm,
                orientation_deg: s.orientation_error_deg,
            }),
            Err(IkError::NotConverged {
                best_position_error_mm,
                best_orientation_error_deg,
                best_q,
                ..
            }) => {
                let (status, message) = self.why_not(&best_q);
                Err(Failure {
                    status,
                    message,
                    position_mm: best_position_error_mm,
                    orientation_deg: best_orientation_error_deg,
                })
            }
            Err(e) => Err(Failure {
                status: RowStatus::Invalid,
                message: e.to_string(),
                position_mm: f64::NAN,
                orientation_deg: f64::NAN,
            }),
        }
    }

    /// Why IK stalled at `q`: a joint at its limit, a singular Jacobian, or neither.
    fn why_not(&mut self, q: &[f64]) -> (RowStatus, String) {
        let model = self.calibrated;
        if q.len() != model.n_readings() {
            return (RowStatus::Unreachable, "IK found no start".into());
        }
        for (j, joint) in model.reading_joints().enumerate() {
            if q[j] <= joint.lower + 1e-9 || q[j] >= joint.upper - 1e-9 {
                return (
                    RowStatus::Limit,
                    format!(
                        "joint {} ({}) stops at its limit {} before the target is reached",
                        j + 1,
                        joint.name,
                        q[j]
                    ),
                );
            }
        }
        let pose = forward_kinematics(&self.cal_chain, &mut self.cal_ws, q);
        let cols = joint_jacobian(&self.cal_chain, &self.cal_ws, &pose.translation_mm);
        // Orientation rows in mm (300 mm/rad, the IK's weighting), so one ratio covers both.
        let jac = nalgebra::DMatrix::from_fn(6, cols.len(), |r, c| {
            cols[c][r] * if r < 3 { 1.0 } else { 300.0 }
        });
        let sv = jac.singular_values();
        let (lo, hi) = (sv.min(), sv.max());
        if cols.len() < 6 || lo <= 1e-6 * hi {
            return (
                RowStatus::Singular,
                format!(
                    "IK stalls at a singular configuration (singular values {lo:.3e} .. {hi:.3e})"
                ),
            );
        }
        (
            RowStatus::Unreachable,
            "the calibrated robot does not reach this pose from the seed".into(),
        )
    }
}

fn failed(row: usize, status: RowStatus, message: String, pos: f64, rot: f64) -> CompensatedRow {
    CompensatedRow {
        row,
        status,
        output: Vec::new(),
        joints: Vec::new(),
        position_residual_mm: pos,
        orientation_residual_deg: rot,
        message,
    }
}

/// Angle between two rotations (deg).
fn angle_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    rotation_vector(&(a.transpose() * b)).norm() / DEG
}

/// Checks a joint vector against the model's joint count, finiteness and limits.
fn check_joints(model: &Model, q: &[f64], what: &str) -> Result<(), (RowStatus, String)> {
    if q.len() != model.n_readings() {
        return Err((
            RowStatus::Invalid,
            format!(
                "{what} has {} joint values, the model {}",
                q.len(),
                model.n_readings()
            ),
        ));
    }
    if let Some(j) = q.iter().position(|v| !v.is_finite()) {
        return Err((
            RowStatus::Invalid,
            format!("{what}: joint {} is not finite", j + 1),
        ));
    }
    let joints: Vec<&crate::model::Joint> = model.reading_joints().collect();
    if let Some(j) = (0..q.len()).find(|&j| !joints[j].within_limits(q[j])) {
        let joint = joints[j];
        return Err((
            RowStatus::Limit,
            format!(
                "{what}: joint {} ({}) = {} is outside its limits [{}, {}]",
                j + 1,
                joint.name,
                q[j],
                joint.lower,
                joint.upper
            ),
        ));
    }
    Ok(())
}

/// Why a compensation cannot start.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CompensateError {
    #[error(
        "the calibrated model's joints ({calibrated}) do not match the nominal model's ({nominal}): count and kinds must agree"
    )]
    JointMismatch { calibrated: String, nominal: String },
    #[error(
        "the calibrated and the nominal model put the end-point {gap_mm:.1} mm apart at the same joint readings ({at}; deg, or mm for a prismatic joint), more than the {MAX_MODEL_GAP_MM} mm a calibration moves it: they are not the same robot in the same base frame (a URDF robot calibrated with a fixture's [root_in_world] has that placement in its calibrated first link: compare it with the nominal placed the same way, or export it with `kincal model export-urdf --fixture` and compensate that file)"
    )]
    ModelsApart { gap_mm: f64, at: String },
}

/// The largest end-point distance (mm) at which a calibrated model and its nominal one are taken
/// for the same robot in the same frame: a calibration moves the end-point by millimetres (the
/// paper's PUMA 12 mm RMS, a Panda's 10 mm), a base frame placed elsewhere by far more.
pub const MAX_MODEL_GAP_MM: f64 = 50.0;

/// Joint readings at which [`check_same_frame`] compares the two models: the middle of every
/// joint's range, then each joint a quarter range either side of it.
fn frame_check_configurations(model: &Model) -> Vec<Vec<f64>> {
    let ranges: Vec<(f64, f64)> = model.reading_joints().map(|j| j.finite_limits()).collect();
    let mid: Vec<f64> = ranges.iter().map(|(lo, hi)| 0.5 * (lo + hi)).collect();
    let mut out = vec![mid.clone()];
    for (j, (lo, hi)) in ranges.iter().enumerate() {
        for side in [-0.25, 0.25] {
            let mut q = mid.clone();
            q[j] += side * (hi - lo);
            out.push(q);
        }
    }
    out
}

/// Refuses two models whose end-points are more than [`MAX_MODEL_GAP_MM`] apart at the same
/// joint readings: a compensation between them would move the robot by that much.
fn check_same_frame(calibrated: &Model, nominal: &Model) -> Result<(), CompensateError> {
    let mut kin = Kin::new(calibrated, nominal);
    let mut worst: Option<(f64, Vec<f64>)> = None;
    for q in frame_check_configurations(nominal) {
        let a = forward_kinematics(&kin.cal_chain, &mut kin.cal_ws, &q).translation_mm;
        let b = forward_kinematics(&kin.nom_chain, &mut kin.nom_ws, &q).translation_mm;
        let gap = (a - b).norm();
        if worst.as_ref().is_none_or(|(w, _)| gap > *w) {
            worst = Some((gap, q));
        }
    }
    match worst {
        Some((gap_mm, q)) if gap_mm > MAX_MODEL_GAP_MM => Err(CompensateError::ModelsApart {
            gap_mm,
            at: q
                .iter()
                .map(|v| format!("{v:.1}"))
                .collect::<Vec<_>>()
                .join(", "),
        }),
        _ => Ok(()),
    }
}

fn check_same_joints(calibrated: &Model, nominal: &Model) -> Result<(), CompensateError> {
    let describe = |m: &Model| {
        m.joints()
            .iter()
            .map(|j| format!("{:?}", j.kind))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let same = calibrated.n_joints() == nominal.n_joints()
        && calibrated
            .joints()
            .iter()
            .zip(nominal.joints())
            .all(|(a, b)| a.kind == b.kind);
    if same {
        Ok(())
    } else {
        Err(CompensateError::JointMismatch {
            calibrated: describe(calibrated),
            nominal: describe(nominal),
        })
    }
}

/// The scaffold both compensations share: checks the two models agree, then solves every
/// target in parallel (one [`Kin`] per thread), `solve_row(kin, row, target)` with the 1-based
/// row number, keeping the input order.
fn compensate_rows<T: Sync>(
    calibrated: &Model,
    nominal: &Model,
    targets: &[T],
    solve_row: impl Fn(&mut Kin, usize, &T) -> CompensatedRow + Sync + Send,
) -> Result<Vec<CompensatedRow>, CompensateError> {
    check_same_joints(calibrated, nominal)?;
    check_same_frame(calibrated, nominal)?;
    Ok(targets
        .par_iter()
        .enumerate()
        .map_init(
            || Kin::new(calibrated, nominal),
            |kin, (i, target)| solve_row(kin, i + 1, target),
        )
        .collect())
}

/// A row that reached its goal: `output` sent to the controller, `joints` the calibrated ones.
fn reached_row(row: usize, output: Vec<f64>, joints: Vec<f64>, r: &Reached) -> CompensatedRow {
    CompensatedRow {
        row,
        status: RowStatus::Ok,
        output,
        joints,
        position_residual_mm: r.position_mm,
        orientation_residual_deg: r.orientation_deg,
        message: String::new(),
    }
}

/// Joint targets of the nominal model, compensated for the calibrated one (see the module docs).
pub fn compensate_joint_targets(
    calibrated: &Model,
    nominal: &Model,
    targets: &[Vec<f64>],
    opts: &CompensateOptions,
) -> Result<Vec<CompensatedRow>, CompensateError> {
    compensate_rows(calibrated, nominal, targets, |kin, row, q| {
        if let Err((status, message)) = check_joints(nominal, q, "target") {
            return failed(row, status, message, f64::NAN, f64::NAN);
        }
        let goal = forward_kinematics(&kin.nom_chain, &mut kin.nom_ws, q);
        match kin.reach(&goal, &[q], 0, opts.seed, opts) {
            Ok(r) => {
                let output = r.q.clone();
                reached_row(row, output, Vec::new(), &r)
            }
            Err(f) => f.into_row(row),
        }
    })
}

/// Pose targets (mm, deg) the real robot should reach, turned into the poses to send a
/// controller that runs the nominal kinematics (see the module docs).
pub fn compensate_pose_targets(
    calibrated: &Model,
    nominal: &Model,
    targets: &[PoseTarget],
    opts: &CompensateOptions,
) -> Result<Vec<CompensatedRow>, CompensateError> {
    compensate_rows(calibrated, nominal, targets, |kin, row, t| {
        if t.pose.iter().any(|v| !v.is_finite()) {
            return failed(
                row,
                RowStatus::Invalid,
                "the pose is not finite".into(),
                f64::NAN,
                f64::NAN,
            );
        }
        let seeds: Vec<&[f64]> = t.joint_hint.iter().map(Vec::as_slice).collect();
        if let Some(hint) = &t.joint_hint
            && let Err((status, message)) = check_joints(calibrated, hint, "joint hint")
        {
            return failed(row, status, message, f64::NAN, f64::NAN);
        }
        let goal = Pose::from_link_params(&t.pose);
        // With a hint, stay on its branch; without one, search.
        let starts = if seeds.is_empty() {
            opts.random_starts
        } else {
            0
        };
        let row_seed = opts.seed ^ (row as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        match kin.reach(&goal, &seeds, starts, row_seed, opts) {
            Ok(r) => {
                let sent = forward_kinematics(&kin.nom_chain, &mut kin.nom_ws, &r.q);
                reached_row(row, sent.to_link_params().to_vec(), r.q.clone(), &r)
            }
            Err(f) => f.into_row(row),
        }
    })
}

/// Counts and worst residuals of a compensation, for reports.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CompensationSummary {
    pub rows: usize,
    pub ok: usize,
    pub failed: usize,
    /// Worst residuals over the `Ok` rows (0 when there are none).
    pub max_position_residual_mm: f64,
    pub max_orientation_residual_deg: f64,
}

/// The summary of `rows`.
pub fn summarize(rows: &[CompensatedRow]) -> CompensationSummary {
    let ok: Vec<&CompensatedRow> = rows.iter().filter(|r| r.status == RowStatus::Ok).collect();
    CompensationSummary {
        rows: rows.len(),
        ok: ok.len(),
        failed: rows.len() - ok.len(),
        max_position_residual_mm: ok
            .iter()
            .map(|r| r.position_residual_mm)
            .fold(0.0, f64::max),
        max_orientation_residual_deg: ok
            .iter()
            .map(|r| r.orientation_residual_deg)
            .fold(0.0, f64::max),
    }
}

/// The pose error of `q` on `model` against `goal`: (mm, deg). For tests and reports.
pub fn pose_error(model: &Model, q: &[f64], goal: &Pose) -> (f64, f64) {
    let chain = Chain::new(model);
    let mut ws = Workspace::new(&chain);
    let p = forward_kinematics(&chain, &mut ws, q);
    (
        (p.translation_mm - goal.translation_mm).norm(),
        angle_deg(&p.rotation, &goal.rotation),
    )
}
