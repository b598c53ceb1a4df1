//! Forward kinematics and exact derivatives.
//!
//! [`Chain`] caches each link's constant transform; build it once per parameter update, then
//! evaluate any number of joint readings against it. Every function takes an explicit
//! [`Workspace`] for its buffers, so nothing allocates per reading and nothing hides state.
//!
//! Frames: `world` is the measurement frame (for the ball-bar, the chuck fixture's), `endpoint`
//! is the frame after the last link `L(n+1)`. Points on the end-point are given in `endpoint`.
//! Derivatives are per interface unit: per mm, per degree, per unit of encoder scale. A link's
//! rotation columns are with respect to the chart coordinates of [`crate::model::chart`] (`rz`,
//! `ry`, `rx` in the slots of alpha, beta, gamma), never the Euler angles themselves.

use nalgebra::{Matrix3, Vector3};

use crate::model::mimic::{ReadingSource, reading_sources};
pub(crate) use crate::model::trig::fma;
pub use crate::model::trig::{DEG, sin_cos_deg};
use crate::model::{JointKind, LINK_PARAMS, Model};

/// A rigid transform: `p_to = rotation * p_from + translation_mm`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub rotation: Matrix3<f64>,
    pub translation_mm: Vector3<f64>,
}

impl Pose {
    pub fn identity() -> Pose {
        Pose {
            rotation: Matrix3::identity(),
            translation_mm: Vector3::zeros(),
        }
    }
    /// Maps a point from the right-hand frame into the left-hand one.
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation_mm
    }
    /// `self * other`: `a_from_c = a_from_b * b_from_c`.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: self.rotation * other.rotation,
            translation_mm: self.rotation * other.translation_mm + self.translation_mm,
        }
    }
    pub fn inverse(&self) -> Pose {
        let rt = self.rotation.transpose();
        Pose {
            rotation: rt,
            translation_mm: -(rt * self.translation_mm),
        }
    }
    /// The link transform `Trans(x, y, z) * Rz(alpha) * Ry(beta) * Rx(gamma)`, angles in degrees.
    pub fn from_link_params(p: &[f64; 6]) -> Pose {
        Pose {
            rotation: rotation_zyx_deg(p[3], p[4], p[5]),
            translation_mm: Vector3::new(p[0], p[1], p[2]),
        }
    }
    /// The inverse of [`Pose::from_link_params`]: (x, y, z, alpha, beta, gamma) in mm and deg.
    /// At `beta = ±90` (gimbal lock) alpha takes the whole rotation about z and gamma is zero.
    pub fn to_link_params(&self) -> [f64; 6] {
        let (alpha, beta, gamma) = zyx_deg_from_rotation(&self.rotation);
        let t = self.translation_mm;
        [t.x, t.y, t.z, alpha, beta, gamma]
    }
}

/// The axes (proximal frame) of the chart coordinates the link rotation columns are
/// derivatives for ([`crate::model::chart`]), in the slots of alpha, beta, gamma: `z`,
/// `Rz(alpha) y`, `Rz(alpha) x`.
pub fn chart_rotation_axes(alpha_deg: f64) -> [Vector3<f64>; 3] {
    // The same sine and cosine as the link's own Rz(alpha) (rot_z).
    let (s, c) = (alpha_deg * DEG).sin_cos();
    [
        Vector3::z(),
        Vector3::new(-s, c, 0.0),
        Vector3::new(c, s, 0.0),
    ]
}

/// `Rz(alpha) * Ry(beta) * Rx(gamma)`, angles in degrees.
pub fn rotation_zyx_deg(alpha_deg: f64, beta_deg: f64, gamma_deg: f64) -> Matrix3<f64> {
    rot_z(alpha_deg * DEG) * rot_y(beta_deg * DEG) * rot_x(gamma_deg * DEG)
}

/// ZYX Euler angles (alpha about z, beta about y, gamma about x), degrees, of a rotation matrix,
/// with beta in [-90, 90]. Alpha is taken first, then beta and gamma from `Rz(-alpha) * r`, so
/// that near gimbal lock (cos beta tiny, alpha ill-determined) gamma absorbs alpha's error instead
/// of the rebuilt rotation tilting. At exact lock alpha takes the whole turn about z.
pub fn zyx_deg_from_rotation(r: &Matrix3<f64>) -> (f64, f64, f64) {
    let horizontal = r[(0, 0)].hypot(r[(1, 0)]);
    let alpha = if horizontal > 0.0 {
        r[(1, 0)].atan2(r[(0, 0)])
    } else {
        (-r[(0, 1)]).atan2(r[(1, 1)])
    };
    // n = Ry(beta) Rx(gamma) = [[cb, sb sg, sb cg], [0, cg, -sg], [-sb, cb sg, cb cg]].
    let n = rot_z(-alpha) * r;
    let beta = (-n[(2, 0)]).atan2(n[(0, 0)]);
    let gamma = (-n[(1, 2)]).atan2(n[(1, 1)]);
    (alpha / DEG, beta / DEG, gamma / DEG)
}

pub fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}
pub fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}
pub fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// The rotation vector (axis times angle, radians) of a rotation matrix.
pub fn rotation_vector(r: &Matrix3<f64>) -> Vector3<f64> {
    // The skew part gives sin(angle) * axis to full precision at small angles, where an
    // acos of the trace would lose half the digits.
    let v = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) * 0.5;
    let s = v.norm();
    let c = 0.5 * (r.trace() - 1.0);
    if c > -0.9 {
        let angle = s.atan2(c);
        if s < 1e-300 { v } else { v * (angle / s) }
    } else {
        // Near a half turn the skew part vanishes; nalgebra takes the axis from the symmetric part.
        nalgebra::Rotation3::from_matrix_unchecked(*r).scaled_axis()
    }
}

/// `a * v` with fused multiply-adds (the kernels below are bound by floating-point throughput).
#[inline(always)]
fn mat_vec(a: &Matrix3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::from_fn(|i, _| fma(a[(i, 0)], v.x, fma(a[(i, 1)], v.y, a[(i, 2)] * v.z)))
}

/// `a^T * v` with fused multiply-adds.
#[inline(always)]
fn mat_t_vec(a: &Matrix3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::from_fn(|i, _| fma(a[(0, i)], v.x, fma(a[(1, i)], v.y, a[(2, i)] * v.z)))
}

/// `a * b` with fused multiply-adds.
#[inline(always)]
fn mat_mul(a: &Matrix3<f64>, b: &Matrix3<f64>) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| {
        fma(
            a[(i, 0)],
            b[(0, j)],
            fma(a[(i, 1)], b[(1, j)], a[(i, 2)] * b[(2, j)]),
        )
    })
}

/// One link's constant transform and the local axes its three angles turn about.
#[derive(Clone, Copy, Debug)]
struct LinkCache {
    rotation: Matrix3<f64>,
    translation_mm: Vector3<f64>,
    /// Axes of the chart's rotations (slots of alpha, beta, gamma) in the proximal frame: z,
    /// Rz*y, Rz*x ([`crate::model::chart`]).
    angle_axes: [Vector3<f64>; 3],
}

#[derive(Clone, Copy, Debug)]
struct JointCache {
    kind: JointKind,
    offset: f64,
    scale: f64,
}

/// A model's link transforms, built once per parameter update.
#[derive(Clone, Debug)]
pub struct Chain {
    links: Vec<LinkCache>,
    joints: Vec<JointCache>,
    /// Per joint, where its reading comes from (mimic joints follow their master).
    sources: Vec<ReadingSource>,
    n_readings: usize,
}

impl Chain {
    /// Caches the transforms of `model` at its current parameters.
    pub fn new(model: &Model) -> Chain {
        Chain::with_params(model, model.params())
    }

    /// Caches the transforms of `model`'s structure at parameter values `params` (flat layout of
    /// [`crate::model`]); `params` must have `model.n_params()` entries.
    pub fn with_params(model: &Model, params: &[f64]) -> Chain {
        assert_eq!(params.len(), model.n_params(), "parameter vector length");
        let stride = LINK_PARAMS + 2;
        let links = (0..model.n_links())
            .map(|l| {
                let p = &params[stride * l..stride * l + 6];
                LinkCache {
                    rotation: rotation_zyx_deg(p[3], p[4], p[5]),
                    translation_mm: Vector3::new(p[0], p[1], p[2]),
                    angle_axes: chart_rotation_axes(p[3]),
                }
            })
            .collect();
        let joints = model
            .joints()
            .iter()
            .enumerate()
            .map(|(j, joint)| JointCache {
                kind: joint.kind,
                offset: params[stride * j + 6],
                scale: params[stride * j + 7],
            })
            .collect();
        Chain {
            links,
            joints,
            sources: reading_sources(model),
            n_readings: model.n_readings(),
        }
    }

    /// The base point in the world frame (mm): joint 1's origin, which no joint moves.
    pub fn base_world_mm(&self) -> Vector3<f64> {
        self.links[0].translation_mm
    }

    pub fn n_joints(&self) -> usize {
        self.joints.len()
    }

    /// Readings per configuration: the actuated joints ([`Model::actuated`]).
    pub fn n_readings(&self) -> usize {
        self.n_readings
    }

    /// Number of parameters the derivatives have columns for.
    pub fn n_params(&self) -> usize {
        crate::model::param_count(self.joints.len())
    }

    /// The joint variable (deg for revolute, mm for prismatic) at reading `q`.
    pub fn joint_value(&self, joint: usize, q: f64) -> f64 {
        let j = &self.joints[joint];
        j.offset + j.scale * q
    }

    /// Joint `joint`'s reading from the actuated joints' readings `q` (a mimic joint's from its
    /// master's).
    #[inline(always)]
    pub(crate) fn joint_reading(&self, joint: usize, q: &[f64]) -> f64 {
        if self.n_readings == self.joints.len() {
            q[joint]
        } else {
            self.sources[joint].value(q, |j, qj| self.joint_value(j, qj))
        }
    }

    /// Joint `joint`'s encoder offset (deg or mm) and scale.
    #[inline(always)]
    pub(crate) fn joint_offset_scale(&self, joint: usize) -> (f64, f64) {
        (self.joints[joint].offset, self.joints[joint].scale)
    }

    #[inline(always)]
    pub(crate) fn joint_kind(&self, joint: usize) -> JointKind {
        self.joints[joint].kind
    }

    /// Link `link`'s constant rotation and translation (mm).
    #[inline(always)]
    pub(crate) fn link_transform(&self, link: usize) -> (&Matrix3<f64>, &Vector3<f64>) {
        (&self.links[link].rotation, &self.links[link].translation_mm)
    }

    /// The axes link `link`'s three chart angles turn about, in its proximal frame.
    #[inline(always)]
    pub(crate) fn link_angle_axes(&self, link: usize) -> [Vector3<f64>; 3] {
        self.links[link].angle_axes
    }
}

/// Frames of one evaluation, filled by [`forward_kinematics`].
#[derive(Clone, Debug)]
pub struct Workspace {
    /// Rotation of the frame just before each link (world_from_proximal), one per link.
    link_base_rotation: Vec<Matrix3<f64>>,
    /// Origin (world, mm) of each link's distal frame; its rotations turn about it.
    link_origin_mm: Vec<Vector3<f64>>,
    /// Joint axis (world, unit) and the frame origin on it (world, mm), one per joint.
    joint_axis: Vec<Vector3<f64>>,
    joint_origin_mm: Vec<Vector3<f64>>,
    /// Every joint's reading (mimic joints' expanded) at the last evaluation.
    q: Vec<f64>,
    /// Joint variables (deg or mm) and, for revolute joints, their sines and cosines, computed
    /// in one pass ahead of the chain of products (a loop the compiler can vectorise).
    joint_value: Vec<f64>,
    joint_sin_cos: Vec<(f64, f64)>,
    world_from_endpoint: Pose,
}

impl Workspace {
    /// Buffers sized for `chain`.
    pub fn new(chain: &Chain) -> Workspace {
        let n = chain.n_joints();
        Workspace {
            link_base_rotation: vec![Matrix3::identity(); n + 1],
            link_origin_mm: vec![Vector3::zeros(); n + 1],
            joint_axis: vec![Vector3::zeros(); n],
            joint_origin_mm: vec![Vector3::zeros(); n],
            q: vec![0.0; n],
            joint_value: vec![0.0; n],
            joint_sin_cos: vec![(0.0, 1.0); n],
            world_from_endpoint: Pose::identity(),
        }
    }

    /// The end-point pose of the last [`forward_kinematics`] call.
    pub fn world_from_endpoint(&self) -> &Pose {
        &self.world_from_endpoint
    }

    /// Joint `j`'s axis (unit, world frame) at the last evaluation.
    pub fn joint_axis_world(&self, j: usize) -> Vector3<f64> {
        self.joint_axis[j]
    }
    /// A point on joint `j`'s axis (world frame, mm) at the last evaluation.
    pub fn joint_origin_world_mm(&self, j: usize) -> Vector3<f64> {
        self.joint_origin_mm[j]
    }
}

/// Pose of the end-point frame in the world frame at joint readings `q` (the actuated joints'),
/// also recording every intermediate frame in `ws` for the derivative functions below.
pub fn forward_kinematics(chain: &Chain, ws: &mut Workspace, q: &[f64]) -> Pose {
    let n = chain.n_joints();
    assert_eq!(q.len(), chain.n_readings, "joint reading count");
    if chain.n_readings == n {
        ws.q.copy_from_slice(q);
    } else {
        let value = |j: usize, qj: f64| chain.joint_value(j, qj);
        for (qj, source) in ws.q.iter_mut().zip(&chain.sources) {
            *qj = source.value(q, value);
        }
    }
    for ((value, sc), (joint, &q)) in ws
        .joint_value
        .iter_mut()
        .zip(ws.joint_sin_cos.iter_mut())
        .zip(chain.joints.iter().zip(&ws.q))
    {
        *value = joint.offset + joint.scale * q;
        *sc = sin_cos_deg(*value);
    }
    let mut rot = Matrix3::identity();
    let mut pos = Vector3::zeros();
    for l in 0..=n {
        let link = &chain.links[l];
        ws.link_base_rotation[l] = rot;
        pos += mat_vec(&rot, &link.translation_mm);
        ws.link_origin_mm[l] = pos;
        if l == n {
            rot = mat_mul(&rot, &link.rotation);
            break;
        }
        let joint = &chain.joints[l];
        let value = ws.joint_value[l];
        // The link's rotation times the joint's Rz(value), which turns only its first two
        // columns: it depends on the reading alone, so it stays off the chain of products.
        let mut local = link.rotation;
        if joint.kind == JointKind::Revolute {
            let (sin, cos) = ws.joint_sin_cos[l];
            let (c0, c1) = (local.column(0).into_owned(), local.column(1).into_owned());
            local.set_column(0, &(c0 * cos + c1 * sin));
            local.set_column(1, &(c1 * cos - c0 * sin));
        }
        rot = mat_mul(&rot, &local);
        // Rz leaves the z column alone: this is the axis before and after the joint.
        let axis = rot.column(2).into_owned();
        ws.joint_axis[l] = axis;
        ws.joint_origin_mm[l] = pos;
        if joint.kind == JointKind::Prismatic {
            pos += axis * value;
        }
    }
    let pose = Pose {
        rotation: rot,
        translation_mm: pos,
    };
    ws.world_from_endpoint = pose;
    pose
}

/// World position (mm) of `point_in_endpoint_mm` at joint readings `q`.
pub fn point_world_mm(
    chain: &Chain,
    ws: &mut Workspace,
    q: &[f64],
    point_in_endpoint_mm: &Vector3<f64>,
) -> Vector3<f64> {
    forward_kinematics(chain, ws, q).transform_point(point_in_endpoint_mm)
}

/// Derivative of a world point `point_world_mm` (fixed to the end-point) with respect to every
/// parameter, projected on `direction`: writes `direction . d(point)/d(param_j)` into `row[j]`.
/// Call after [`forward_kinematics`] on the same `ws`. Cost O(links).
pub fn point_param_row(
    chain: &Chain,
    ws: &Workspace,
    point_world_mm: &Vector3<f64>,
    direction: &Vector3<f64>,
    row: &mut [f64],
) {
    let n = chain.n_joints();
    assert_eq!(row.len(), chain.n_params(), "row length");
    let stride = LINK_PARAMS + 2;
    for l in 0..=n {
        let base = &ws.link_base_rotation[l];
        // d/d(x,y,z): the proximal frame's axes.
        let d_world = mat_t_vec(base, direction);
        // d/d(angle) = (axis x lever) . dir = axis . (lever x dir). The joint turns about the
        // same origin as the link's angles (the link's distal origin), so the lever serves both.
        let lever_cross_dir = (point_world_mm - ws.link_origin_mm[l]).cross(direction);
        let lcd_local = mat_t_vec(base, &lever_cross_dir);
        let axes = &chain.links[l].angle_axes;
        let link_part = [
            d_world.x,
            d_world.y,
            d_world.z,
            axes[0].dot(&lcd_local) * DEG,
            axes[1].dot(&lcd_local) * DEG,
            axes[2].dot(&lcd_local) * DEG,
        ];
        if l == n {
            row[stride * l..stride * l + 6].copy_from_slice(&link_part);
            break;
        }
        let d_value = match chain.joints[l].kind {
            JointKind::Revolute => ws.joint_axis[l].dot(&lever_cross_dir) * DEG,
            JointKind::Prismatic => ws.joint_axis[l].dot(direction),
        };
        let c: &mut [f64; 8] = (&mut row[stride * l..stride * (l + 1)])
            .try_into()
            .expect("a whole link and joint block");
        c[..6].copy_from_slice(&link_part);
        c[6] = d_value;
        c[7] = d_value * ws.q[l];
    }
    mimic_chain_rule(
        chain,
        |j| ws.q[j],
        |from, to, factor| row[to] += row[from] * factor,
    );
}

/// [`mimic_chain_rule`] on three rows at the evaluation in `ws`.
fn mimic_chain_rule_rows(chain: &Chain, ws: &Workspace, rows: [&mut [f64]; 3]) {
    let [rx, ry, rz] = rows;
    mimic_chain_rule(
        chain,
        |j| ws.q[j],
        |from, to, factor| {
            for r in [&mut *rx, &mut *ry, &mut *rz] {
                r[to] += r[from] * factor;
            }
        },
    );
}

/// Adds each mimic joint's share to its master's offset and scale columns: the mimic's value
/// moves with `theta_master` by `scale_mimic * multiplier`. `add(from, to, factor)` adds column
/// `from` (the mimic's offset column, `d/d theta_mimic`) times `factor` to column `to`.
/// `reading(j)` is joint `j`'s reading at the evaluation.
pub(crate) fn mimic_chain_rule(
    chain: &Chain,
    reading: impl Fn(usize) -> f64,
    mut add: impl FnMut(usize, usize, f64),
) {
    if chain.n_readings == chain.joints.len() {
        return;
    }
    let stride = LINK_PARAMS + 2;
    for (j, source) in chain.sources.iter().enumerate() {
        if let ReadingSource::Mimic {
            master, multiplier, ..
        } = *source
        {
            let factor = chain.joints[j].scale * multiplier;
            let (from, to) = (stride * j + 6, stride * master + 6);
            add(from, to, factor);
            add(from, to + 1, factor * reading(master));
        }
    }
}

/// The full 3 x P derivative of a point fixed to the end-point: `rows[k][j] = d point_k /
/// d param_j` for k = x, y, z. Call after [`forward_kinematics`].
pub fn point_param_jacobian(
    chain: &Chain,
    ws: &Workspace,
    point_world_mm: &Vector3<f64>,
    rows: [&mut [f64]; 3],
) {
    let n = chain.n_joints();
    let stride = LINK_PARAMS + 2;
    let [rx, ry, rz] = rows;
    for r in [&*rx, &*ry, &*rz] {
        assert_eq!(r.len(), chain.n_params(), "row length");
    }
    let mut put = |j: usize, v: Vector3<f64>| {
        rx[j] = v.x;
        ry[j] = v.y;
        rz[j] = v.z;
    };
    for l in 0..=n {
        let base = &ws.link_base_rotation[l];
        let s = stride * l;
        for k in 0..3 {
            put(s + k, base.column(k).into_owned());
        }
        let lever = point_world_mm - ws.link_origin_mm[l];
        for (k, axis) in chain.links[l].angle_axes.iter().enumerate() {
            put(s + 3 + k, (base * axis).cross(&lever) * DEG);
        }
        if l == n {
            break;
        }
        let axis = ws.joint_axis[l];
        let d_value = match chain.joints[l].kind {
            JointKind::Revolute => axis.cross(&(point_world_mm - ws.joint_origin_mm[l])) * DEG,
            JointKind::Prismatic => axis,
        };
        put(s + 6, d_value);
        put(s + 7, d_value * ws.q[l]);
    }
    mimic_chain_rule_rows(chain, ws, [rx, ry, rz]);
}

/// Derivative of the end-point orientation with respect to every parameter, as the world-frame
/// rotation vector per unit parameter (rad per mm, deg, or unit scale): `rows[k][j]` for k = x, y,
/// z. Translations have zero columns. Call after [`forward_kinematics`].
pub fn orientation_param_jacobian(chain: &Chain, ws: &Workspace, rows: [&mut [f64]; 3]) {
    let n = chain.n_joints();
    let stride = LINK_PARAMS + 2;
    let [rx, ry, rz] = rows;
    let mut put = |j: usize, v: Vector3<f64>| {
        rx[j] = v.x;
        ry[j] = v.y;
        rz[j] = v.z;
    };
    for l in 0..=n {
        let base = &ws.link_base_rotation[l];
        let s = stride * l;
        for k in 0..3 {
            put(s + k, Vector3::zeros());
        }
        for (k, axis) in chain.links[l].angle_axes.iter().enumerate() {
            put(s + 3 + k, base * axis * DEG);
        }
        if l == n {
            break;
        }
        let d_value = match chain.joints[l].kind {
            JointKind::Revolute => ws.joint_axis[l] * DEG,
            JointKind::Prismatic => Vector3::zeros(),
        };
        put(s + 6, d_value);
        put(s + 7, d_value * ws.q[l]);
    }
    mimic_chain_rule_rows(chain, ws, [rx, ry, rz]);
}

/// Joint-space Jacobian of a point fixed to the end-point and of the end-point orientation:
/// column k is `(d point / d q_k [mm per reading unit], d rotation vector / d q_k [rad per reading
/// unit])`, one per actuated reading; a mimic joint adds its column times its multiplier to its
/// master's (the chain rule). Call after [`forward_kinematics`].
pub fn joint_jacobian(
    chain: &Chain,
    ws: &Workspace,
    point_world_mm: &Vector3<f64>,
) -> Vec<[f64; 6]> {
    let mut columns = vec![[0.0; 6]; chain.n_readings];
    for (j, source) in chain.sources.iter().enumerate() {
        // d theta_j / d q_k: the scale, times the master's scale and the multiplier for a mimic.
        let (k, dq_dreading) = match *source {
            ReadingSource::Reading(k) => (k, 1.0),
            ReadingSource::Mimic {
                master,
                reading,
                multiplier,
                ..
            } => (reading, multiplier * chain.joints[master].scale),
        };
        let axis = ws.joint_axis[j];
        let scale = chain.joints[j].scale * dq_dreading;
        let (lin, ang) = match chain.joints[j].kind {
            JointKind::Revolute => (
                axis.cross(&(point_world_mm - ws.joint_origin_mm[j])) * (scale * DEG),
                axis * (scale * DEG),
            ),
            JointKind::Prismatic => (axis * scale, Vector3::zeros()),
        };
        for (c, v) in columns[k]
            .iter_mut()
            .zip([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z])
        {
            *c += v;
        }
    }
    columns
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::model::{Joint, Model};
    use crate::samples::puma560;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A random chain of `n` joints, some prismatic, with arbitrary geometry.
    pub(crate) fn random_model(rng: &mut ChaCha8Rng, n: usize) -> Model {
        let joints = (0..n)
            .map(|j| Joint {
                name: format!("j{j}"),
                kind: if rng.random_range(0.0..1.0) < 0.3 {
                    JointKind::Prismatic
                } else {
                    JointKind::Revolute
                },
                lower: -180.0,
                upper: 180.0,
            })
            .collect();
        let mut params = Vec::new();
        for l in 0..=n {
            for _ in 0..3 {
                params.push(rng.random_range(-400.0..400.0));
            }
            for _ in 0..3 {
                params.push(rng.random_range(-180.0..180.0));
            }
            if l < n {
                params.push(rng.random_range(-90.0..90.0));
                params.push(rng.random_range(0.8..1.2));
            }
        }
        Model::try_new("random", joints, params).unwrap()
    }

    fn random_q(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
        (0..n).map(|_| rng.random_range(-170.0..170.0)).collect()
    }

    /// Central differences of `f` over every chart coordinate (crate::model::chart), step
    /// scaled to the parameter's size.
    fn numeric_columns(model: &Model, f: impl Fn(&Chain) -> Vec<f64>) -> Vec<Vec<f64>> {
        let p0 = model.params().to_vec();
        let stepped = |j: usize, h: f64| {
            let mut p = p0.clone();
            let mut step = vec![0.0; p0.len()];
            step[j] = h;
            crate::model::chart::retract(model, &mut p, &step);
            p
        };
        (0..p0.len())
            .map(|j| {
                let h = 1e-5 * p0[j].abs().max(1.0);
                let plus = stepped(j, h);
                let minus = stepped(j, -h);
                let fp = f(&Chain::with_params(model, &plus));
                let fm = f(&Chain::with_params(model, &minus));
                fp.iter()
                    .zip(&fm)
                    .map(|(a, b)| (a - b) / (2.0 * h))
                    .collect()
            })
            .collect()
    }

    fn assert_close(analytic: f64, numeric: f64, scale: f64, what: &str) {
        let err = (analytic - numeric).abs() / scale.max(1.0);
        assert!(
            err < 1e-7,
            "{what}: analytic {analytic} vs numeric {numeric} (rel {err:e})"
        );
    }

    #[test]
    fn point_and_orientation_jacobians_match_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for trial in 0..12 {
            let n = 1 + trial % 7;
            let model = if trial == 0 {
                puma560()
            } else {
                random_model(&mut rng, n)
            };
            let n = model.n_joints();
            let q = random_q(&mut rng, n);
            let p_e = Vector3::new(
                rng.random_range(-100.0..100.0),
                rng.random_range(-100.0..100.0),
                rng.random_range(-100.0..100.0),
            );
            let chain = Chain::new(&model);
            let mut ws = Workspace::new(&chain);
            let pose = forward_kinematics(&chain, &mut ws, &q);
            let p_w = pose.transform_point(&p_e);
            let np = model.n_params();
            let (mut jx, mut jy, mut jz) = (vec![0.0; np], vec![0.0; np], vec![0.0; np]);
            point_param_jacobian(&chain, &ws, &p_w, [&mut jx, &mut jy, &mut jz]);
            let (mut ox, mut oy, mut oz) = (vec![0.0; np], vec![0.0; np], vec![0.0; np]);
            orientation_param_jacobian(&chain, &ws, [&mut ox, &mut oy, &mut oz]);
            let dir = Vector3::new(0.3, -0.5, 0.8).normalize();
            let mut row = vec![0.0; np];
            point_param_row(&chain, &ws, &p_w, &dir, &mut row);

            let r0 = pose.rotation;
            let num = numeric_columns(&model, |c| {
                let mut w = Workspace::new(c);
                let pose = forward_kinematics(c, &mut w, &q);
                let p = pose.transform_point(&p_e);
                // Orientation change as a world-frame rotation vector: log(R R0^T).
                let dr = rotation_vector(&(pose.rotation * r0.transpose()));
                vec![p.x, p.y, p.z, dr.x, dr.y, dr.z]
            });
            let scale = p_w.norm();
            for j in 0..np {
                let name = model.param_name(j);
                assert_close(jx[j], num[j][0], scale, &format!("x/{name}"));
                assert_close(jy[j], num[j][1], scale, &format!("y/{name}"));
                assert_close(jz[j], num[j][2], scale, &format!("z/{name}"));
                assert_close(ox[j], num[j][3], 1.0, &format!("rx/{name}"));
                assert_close(oy[j], num[j][4], 1.0, &format!("ry/{name}"));
                assert_close(oz[j], num[j][5], 1.0, &format!("rz/{name}"));
                let projected = dir.x * num[j][0] + dir.y * num[j][1] + dir.z * num[j][2];
                assert_close(row[j], projected, scale, &format!("row/{name}"));
            }
        }
    }

    #[test]
    fn joint_jacobian_matches_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for trial in 0..8 {
            let model = if trial == 0 {
                puma560()
            } else {
                random_model(&mut rng, 2 + trial)
            };
            let n = model.n_joints();
            let q = random_q(&mut rng, n);
            let p_e = Vector3::new(10.0, -20.0, 30.0);
            let chain = Chain::new(&model);
            let mut ws = Workspace::new(&chain);
            let pose = forward_kinematics(&chain, &mut ws, &q);
            let p_w = pose.transform_point(&p_e);
            let jac = joint_jacobian(&chain, &ws, &p_w);
            for j in 0..n {
                let h = 1e-6;
                let eval = |dq: f64| {
                    let mut qq = q.clone();
                    qq[j] += dq;
                    let mut w = Workspace::new(&chain);
                    let pose = forward_kinematics(&chain, &mut w, &qq);
                    (pose.transform_point(&p_e), pose.rotation)
                };
                let (pp, rp) = eval(h);
                let (pm, rm) = eval(-h);
                let dp = (pp - pm) / (2.0 * h);
                let dr = rotation_vector(&(rp * rm.transpose())) / (2.0 * h);
                for k in 0..3 {
                    assert_close(jac[j][k], dp[k], p_w.norm(), "dq linear");
                    assert_close(jac[j][3 + k], dr[k], 1.0, "dq angular");
                }
            }
        }
    }

    #[test]
    fn euler_angles_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let a = rng.random_range(-179.0..179.0);
            let b = rng.random_range(-89.0..89.0);
            let g = rng.random_range(-179.0..179.0);
            let (a2, b2, g2) = zyx_deg_from_rotation(&rotation_zyx_deg(a, b, g));
            assert!((a - a2).abs() < 1e-9 && (b - b2).abs() < 1e-9 && (g - g2).abs() < 1e-9);
        }
        // Gimbal lock keeps the rotation even though the angles are not unique.
        let r = rotation_zyx_deg(30.0, 90.0, 10.0);
        let (a, b, g) = zyx_deg_from_rotation(&r);
        assert!((rotation_zyx_deg(a, b, g) - r).norm() < 1e-12);
    }

    #[test]
    fn puma_wrist_axes_are_consistent_with_table_two() {
        // paper-notes.md, "Order check": at zero joint angles joint 4 lies along the forearm,
        // joint 5 is perpendicular to it and joint 6 is parallel to joint 4.
        let model = puma560();
        let chain = Chain::new(&model);
        let mut ws = Workspace::new(&chain);
        forward_kinematics(&chain, &mut ws, &[0.0; 6]);
        let elbow = ws.joint_origin_world_mm(2);
        let wrist = ws.joint_origin_world_mm(3);
        let forearm = (wrist - elbow).normalize();
        let (z4, z5, z6) = (ws.joint_axis[3], ws.joint_axis[4], ws.joint_axis[5]);
        // The forearm is x4 = 433.07 mm along joint 4 plus the 20.32 mm offset across it.
        let along = (wrist - elbow).dot(&z4);
        assert!(
            (along - 433.07).abs() < 1e-9,
            "forearm along joint 4: {along}"
        );
        assert!(forearm.dot(&z4) > 0.998);
        assert!(z4.dot(&z5).abs() < 1e-12);
        assert!((z4.dot(&z6) - 1.0).abs() < 1e-12);
        // The other Euler order does not give this geometry.
        let p = model.link_params(3);
        let r_xyz = rot_x(p[5] * DEG) * rot_y(p[4] * DEG) * rot_z(p[3] * DEG);
        let r_zyx = rotation_zyx_deg(p[3], p[4], p[5]);
        assert!((r_xyz - r_zyx).norm() > 0.5);
    }
}
