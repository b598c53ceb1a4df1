//! The planner: IK at each data point, the dense checks of every move, and via-point bisection
//! on the shell.

use nalgebra::{DMatrix, Matrix3, Matrix6, Vector3};

use crate::cell::ik::{IkTarget, OrientationGoal, solve_ik};
use crate::measure::fixture::Fixture;
use crate::model::kinematics::{
    Chain, DEG, Workspace, forward_kinematics, joint_jacobian, rot_x, rot_z,
};
use crate::model::{Joint, JointKind, Model};

use super::interference::ArmCheck;
use super::options::{PlanError, PlanOptions};
use super::types::{Pairing, PlanPoint, PointKind, all_pairings};

/// The normalised Yoshikawa measure at the last [`forward_kinematics`] in `ws`: `det J_n` of a
/// 6-joint arm (signed; see the module docs), `sqrt(det(J_n J_n^T))` of another (not negative;
/// zero for fewer than 6 joints).
pub fn signed_manipulability(
    chain: &Chain,
    ws: &Workspace,
    joints: &[Joint],
    characteristic_length_mm: f64,
) -> f64 {
    // The determinant does not depend on the reference point of the linear rows.
    let origin = ws.world_from_endpoint().translation_mm;
    let cols = joint_jacobian(chain, ws, &origin);
    // Entry (r, c) of J_n: linear rows per characteristic length, columns per rad (or per
    // characteristic length of travel).
    let entry = |r: usize, c: usize| {
        let per = match joints[c].kind {
            JointKind::Revolute => 1.0 / DEG,
            JointKind::Prismatic => characteristic_length_mm,
        };
        if r < 3 {
            cols[c][r] * per / characteristic_length_mm
        } else {
            cols[c][r] * per
        }
    };
    if cols.len() == 6 {
        Matrix6::from_fn(entry).determinant()
    } else {
        let j = DMatrix::from_fn(6, cols.len(), entry);
        (&j * j.transpose()).determinant().max(0.0).sqrt()
    }
}

/// A point on the shell with its orientation and joint readings.
#[derive(Clone, Debug)]
pub(super) struct Node {
    /// Unit direction from the chuck to the sphere (world).
    pub(super) dir: Vector3<f64>,
    pub(super) q: Vec<f64>,
}

impl Node {
    /// This node as a via point of `like`'s pairing, bar and shell.
    pub(super) fn via_point(self, like: &PlanPoint) -> PlanPoint {
        let (latitude_deg, longitude_deg) = lat_lon_deg(&self.dir);
        PlanPoint {
            kind: PointKind::Via,
            latitude_deg,
            longitude_deg,
            q: self.q,
            ..like.clone()
        }
    }
}

/// The furthest stage a candidate reached, in order of the checks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(super) enum Stage {
    Unreachable,
    JointLimit,
    Singular,
    Interference,
    ArmInterference,
    NoPath,
}

pub(super) struct Planner<'a> {
    pub(super) model: &'a Model,
    /// The actuated joints (the readings' and the joint Jacobian's columns).
    pub(super) reading_joints: Vec<Joint>,
    /// The same robot with joint limits opened wide, to tell limits from reach.
    pub(super) relaxed: Model,
    pub(super) chain: Chain,
    pub(super) ws: Workspace,
    pub(super) fixture: &'a Fixture,
    pub(super) opts: &'a PlanOptions,
    pub(super) chuck: Vector3<f64>,
    pub(super) sphere: Vector3<f64>,
    pub(super) radius_mm: f64,
    /// Sign of `det J_n` of the pairing's branch, once its first point is planned.
    pub(super) branch: Option<f64>,
    pub(super) max_dev_mm: f64,
    /// The arm's links against the table and the chucks.
    pub(super) arm: ArmCheck,
}

impl<'a> Planner<'a> {
    /// A planner on `model` (limits already narrowed) for no pairing yet.
    pub(super) fn new(
        model: &'a Model,
        relaxed: Model,
        fixture: &'a Fixture,
        opts: &'a PlanOptions,
    ) -> Planner<'a> {
        let chain = Chain::new(model);
        let ws = Workspace::new(&chain);
        Planner {
            model,
            reading_joints: model.reading_joints().cloned().collect(),
            relaxed,
            chain,
            ws,
            fixture,
            opts,
            chuck: Vector3::zeros(),
            sphere: Vector3::zeros(),
            radius_mm: 0.0,
            branch: None,
            max_dev_mm: 0.0,
            arm: ArmCheck::new(fixture, opts.link_radius_mm),
        }
    }

    pub(super) fn shell_dir(lat_deg: f64, lon_deg: f64) -> Vector3<f64> {
        let (sl, cl) = (lat_deg * DEG).sin_cos();
        let (so, co) = (lon_deg * DEG).sin_cos();
        Vector3::new(cl * co, cl * so, sl)
    }

    /// world_from_endpoint at shell direction `dir`: plate normal tilted by `tilt` from the bar
    /// (which points from the sphere to the chuck, `-dir`), rolled by `roll` about it.
    pub(super) fn orientation(dir: &Vector3<f64>, tilt_deg: f64, roll_deg: f64) -> Matrix3<f64> {
        let z = -dir;
        // East along the latitude line; defined away from the pole, which the grid excludes.
        let east = Vector3::z().cross(dir);
        let x = east.try_normalize(1e-9).unwrap_or(Vector3::y());
        let y = z.cross(&x);
        let reference = Matrix3::from_columns(&[x, y, z]);
        reference * rot_z(roll_deg * DEG) * rot_x(tilt_deg * DEG)
    }

    pub(super) fn target(&self, dir: &Vector3<f64>, rotation: &Matrix3<f64>) -> IkTarget {
        IkTarget {
            point_endpoint_mm: self.sphere,
            target_world_mm: self.chuck + dir * self.radius_mm,
            orientation: OrientationGoal::Rotation {
                world_from_endpoint: *rotation,
                tolerance_deg: 1e-6,
            },
        }
    }

    /// Position on the shell with the plate normal anywhere within the fallback cone about the
    /// bar (IK picks the orientation nearest its seed).
    pub(super) fn cone_target(&self, dir: &Vector3<f64>) -> IkTarget {
        IkTarget {
            point_endpoint_mm: self.sphere,
            target_world_mm: self.chuck + dir * self.radius_mm,
            orientation: OrientationGoal::AxisWithin {
                axis_endpoint: Vector3::z(),
                direction_world: -dir,
                cone_deg: self.opts.fallback_cone_deg,
            },
        }
    }

    pub(super) fn manipulability(&mut self, q: &[f64]) -> f64 {
        forward_kinematics(&self.chain, &mut self.ws, q);
        signed_manipulability(
            &self.chain,
            &self.ws,
            &self.reading_joints,
            self.opts.characteristic_length_mm,
        )
    }

    /// Clearance checks at the last FK: bar-plate angle and plate height. Also returns the bar
    /// length (mm).
    pub(super) fn clear_at_last_fk(&self) -> (bool, f64) {
        let pose = self.ws.world_from_endpoint();
        let p = pose.transform_point(&self.sphere);
        let to_chuck = self.chuck - p;
        let length = to_chuck.norm();
        let normal = pose.rotation * Vector3::z();
        let cos = normal.dot(&to_chuck) / length.max(1e-12);
        let clear = cos >= (self.opts.max_bar_angle_deg * DEG).cos()
            && pose.translation_mm.z - self.chuck.z >= self.opts.min_endpoint_height_mm;
        (clear, length)
    }

    /// Whether every link keeps the clearance margin from the table and the chucks at the last
    /// FK ([`super::interference`]).
    pub(super) fn arm_clear_at_last_fk(&self) -> bool {
        self.arm
            .clearance_at_last_fk(&self.ws, self.model.n_joints())
            .clearance_mm
            >= self.opts.min_endpoint_height_mm
    }

    /// Plans one data point from orientation candidate (tilt, roll), seeded by `seeds`.
    pub(super) fn solve_point(
        &mut self,
        dir: &Vector3<f64>,
        candidate: Option<(f64, f64)>,
        seeds: &[&[f64]],
        restarts: usize,
    ) -> Result<Node, Stage> {
        let target = match candidate {
            Some((tilt, roll)) => self.target(dir, &Self::orientation(dir, tilt, roll)),
            None => self.cone_target(dir),
        };
        let mut ik = self.opts.ik;
        ik.random_restarts = restarts;
        let Ok(sol) = solve_ik(self.model, &self.chain, &mut self.ws, &target, seeds, &ik) else {
            return Err(Stage::Unreachable);
        };
        let mut q = sol.q;
        let mut m = self.manipulability(&q);
        if q.len() == 6 && self.branch.is_some_and(|b| b * m < 0.0) {
            // Most often the wrist flipped (q4 + 180, -q5, q6 + 180 is the same pose for a
            // spherical wrist): retry from the flipped seed, which lies in the other branch.
            let mut flipped = q.clone();
            flipped[3] += 180.0;
            flipped[4] = -flipped[4];
            flipped[5] += 180.0;
            ik.random_restarts = 0;
            match solve_ik(
                self.model,
                &self.chain,
                &mut self.ws,
                &target,
                &[&flipped],
                &ik,
            ) {
                Ok(s) => {
                    q = s.q;
                    m = self.manipulability(&q);
                }
                Err(_) => return Err(Stage::JointLimit),
            }
        }
        if m.abs() < self.opts.min_manipulability || self.branch.is_some_and(|b| b * m < 0.0) {
            return Err(Stage::Singular);
        }
        if !self.clear_at_last_fk().0 {
            return Err(Stage::Interference);
        }
        if !self.arm_clear_at_last_fk() {
            return Err(Stage::ArmInterference);
        }
        Ok(Node { dir: *dir, q })
    }

    /// Whether IK without joint limits reaches the point with orientation (tilt, roll): tells a
    /// joint-limit rejection from an unreachable one (run only once all candidates failed).
    pub(super) fn reachable_ignoring_limits(
        &mut self,
        dir: &Vector3<f64>,
        tilt: f64,
        roll: f64,
        seed: &[f64],
    ) -> bool {
        let rotation = Self::orientation(dir, tilt, roll);
        let target = self.target(dir, &rotation);
        let mut ik = self.opts.ik;
        ik.random_restarts = 4;
        solve_ik(
            &self.relaxed,
            &self.chain,
            &mut self.ws,
            &target,
            &[seed],
            &ik,
        )
        .is_ok()
    }

    /// Whether the straight joint move `a -> b` passes every dense-sample check.
    pub(super) fn move_ok(&mut self, a: &[f64], b: &[f64]) -> bool {
        let bar = &self.fixture.bars[self.opts.bar];
        let lo = bar.min_length_mm() + self.opts.travel_margin_mm;
        let hi = bar.max_length_mm() - self.opts.travel_margin_mm;
        let step = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        if step > self.opts.max_joint_step {
            return false;
        }
        let n = (step / self.opts.path_sample_step).ceil().max(1.0) as usize;
        let branch = self.branch.unwrap_or(1.0);
        let mut q = vec![0.0; a.len()];
        let mut max_dev: f64 = 0.0;
        for s in 0..=n {
            let t = s as f64 / n as f64;
            for j in 0..q.len() {
                q[j] = a[j] + (b[j] - a[j]) * t;
            }
            let m = self.manipulability(&q);
            let (clear, length) = self.clear_at_last_fk();
            if !clear
                || !self.arm_clear_at_last_fk()
                || length < lo
                || length > hi
                || m * branch < self.opts.min_manipulability
            {
                return false;
            }
            max_dev = max_dev.max((length - bar.reference_length_mm).abs());
        }
        self.max_dev_mm = self.max_dev_mm.max(max_dev);
        true
    }

    /// Via points (in order) that connect `a` to `b`, bisecting on the great circle.
    pub(super) fn connect(&mut self, a: &Node, b: &Node, depth: usize) -> Option<Vec<Node>> {
        if self.move_ok(&a.q, &b.q) {
            return Some(Vec::new());
        }
        if depth == 0 {
            return None;
        }
        let mid_dir = slerp_dir(&a.dir, &b.dir);
        let q_mid: Vec<f64> = a.q.iter().zip(&b.q).map(|(x, y)| 0.5 * (x + y)).collect();
        let target = self.cone_target(&mid_dir);
        let mut ik = self.opts.ik;
        ik.random_restarts = 0;
        let seeds: [&[f64]; 2] = [&q_mid, &a.q];
        let sol = solve_ik(self.model, &self.chain, &mut self.ws, &target, &seeds, &ik).ok()?;
        let m = self.manipulability(&sol.q);
        if m * self.branch.unwrap_or(1.0) < self.opts.min_manipulability {
            return None;
        }
        let mid = Node {
            dir: mid_dir,
            q: sol.q,
        };
        let mut vias = self.connect(a, &mid, depth - 1)?;
        let tail = self.connect(&mid, b, depth - 1)?;
        vias.push(mid);
        vias.extend(tail);
        Some(vias)
    }
}

/// The unit vector halfway along the great circle from `a` to `b` (both unit).
fn slerp_dir(a: &Vector3<f64>, b: &Vector3<f64>) -> Vector3<f64> {
    let s = a + b;
    // Antipodal points have no unique midpoint; go over the top.
    s.try_normalize(1e-9)
        .unwrap_or_else(|| a.cross(&Vector3::z()).cross(a).normalize())
}

pub(super) fn lat_lon_deg(dir: &Vector3<f64>) -> (f64, f64) {
    let lat = dir.z.clamp(-1.0, 1.0).asin() / DEG;
    let mut lon = dir.y.atan2(dir.x) / DEG;
    if lon < 0.0 {
        lon += 360.0;
    }
    (lat, lon)
}

/// What a planning run starts from: the narrowed and relaxed models ([`narrowed_models`]), the
/// pairings (all of the fixture's if `opts` names none) and the start configuration (the
/// joints' mid-range unless `opts` gives one).
pub(super) struct PlanStart {
    pub narrowed: Model,
    pub relaxed: Model,
    pub pairings: Vec<Pairing>,
    pub start_q: Vec<f64>,
}

pub(super) fn plan_start(
    model: &Model,
    fixture: &Fixture,
    opts: &PlanOptions,
) -> Result<PlanStart, PlanError> {
    let (narrowed, relaxed) = narrowed_models(model, opts)?;
    let pairings = if opts.pairings.is_empty() {
        all_pairings(fixture)
    } else {
        opts.pairings.clone()
    };
    let mid_q: Vec<f64> = narrowed
        .reading_joints()
        .map(|j| 0.5 * (j.lower + j.upper))
        .collect();
    let start_q = opts.start_q.clone().unwrap_or(mid_q);
    Ok(PlanStart {
        narrowed,
        relaxed,
        pairings,
        start_q,
    })
}

/// The model with limits narrowed by the margin (everything the planner checks sees only
/// those), and the same with limits opened wide (to tell limits from reach).
pub(super) fn narrowed_models(
    model: &Model,
    opts: &PlanOptions,
) -> Result<(Model, Model), PlanError> {
    let with_limits = |widen: f64| {
        let joints: Vec<Joint> = model
            .joints()
            .iter()
            .map(|j| Joint {
                lower: j.lower - widen,
                upper: j.upper + widen,
                ..j.clone()
            })
            .collect();
        model
            .with_joint_limits(&joints)
            .map_err(|e| PlanError::InvalidOptions(e.to_string()))
    };
    let narrowed = with_limits(-opts.joint_limit_margin)?;
    let relaxed = with_limits(720.0 - opts.joint_limit_margin)?;
    Ok((narrowed, relaxed))
}
