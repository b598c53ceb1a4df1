//! Forward kinematics and a point's parameter row for [`LANES`] readings at once.
//!
//! Each lane does exactly the operations of [`crate::model::kinematics`] in the same order (the
//! same fused multiply-adds, the same sums), so its results are those of the one-reading functions
//! bit for bit; the lanes only lay the work out for the CPU's 4-wide vector instructions. The
//! chain of frame products is a dependency chain: one reading leaves the vector units idle
//! waiting on it, four fill them.

use std::ops::{Add, Mul, Sub};

use crate::model::JointKind;
use crate::model::kinematics::{Chain, DEG, fma, mimic_chain_rule};
use crate::model::trig::{KernelArith, quarter_turns, reduced_rad, sin_cos_kernels, to_quadrant};

/// Readings evaluated together.
pub const LANES: usize = 4;

/// One `f64` per reading.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(align(32))]
pub struct F4(pub [f64; LANES]);

impl F4 {
    #[inline(always)]
    pub fn splat(v: f64) -> F4 {
        F4([v; LANES])
    }
    #[inline(always)]
    fn zip(self, b: F4, f: impl Fn(f64, f64) -> f64) -> F4 {
        F4([
            f(self.0[0], b.0[0]),
            f(self.0[1], b.0[1]),
            f(self.0[2], b.0[2]),
            f(self.0[3], b.0[3]),
        ])
    }
    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> F4 {
        F4([f(self.0[0]), f(self.0[1]), f(self.0[2]), f(self.0[3])])
    }
    /// `a * b + c`, fused as [`fma`] is.
    #[inline(always)]
    fn fma(a: F4, b: F4, c: F4) -> F4 {
        F4([
            fma(a.0[0], b.0[0], c.0[0]),
            fma(a.0[1], b.0[1], c.0[1]),
            fma(a.0[2], b.0[2], c.0[2]),
            fma(a.0[3], b.0[3], c.0[3]),
        ])
    }
    #[inline(always)]
    pub fn sqrt(self) -> F4 {
        self.map(f64::sqrt)
    }
}

impl Add for F4 {
    type Output = F4;
    #[inline(always)]
    fn add(self, b: F4) -> F4 {
        self.zip(b, |x, y| x + y)
    }
}
impl Sub for F4 {
    type Output = F4;
    #[inline(always)]
    fn sub(self, b: F4) -> F4 {
        self.zip(b, |x, y| x - y)
    }
}
impl Mul for F4 {
    type Output = F4;
    #[inline(always)]
    fn mul(self, b: F4) -> F4 {
        self.zip(b, |x, y| x * y)
    }
}
impl std::ops::Div for F4 {
    type Output = F4;
    #[inline(always)]
    fn div(self, b: F4) -> F4 {
        self.zip(b, |x, y| x / y)
    }
}

/// A 3-vector per reading (x, y, z).
pub type V4 = [F4; 3];
/// A 3 x 3 matrix per reading, `m[row][column]`.
pub type M4 = [[F4; 3]; 3];

/// nalgebra's `a + b` component by component.
#[inline(always)]
pub fn add3(a: &V4, b: &V4) -> V4 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// nalgebra's `v * s`: every component times `s`.
#[inline(always)]
fn scale3(v: &V4, s: F4) -> V4 {
    [v[0] * s, v[1] * s, v[2] * s]
}

/// `a - b` component by component.
#[inline(always)]
pub fn sub3(a: &V4, b: &V4) -> V4 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// nalgebra's `a.dot(b)` on 3-vectors: `(x + y) + z` of the products, unfused.
#[inline(always)]
pub fn dot3(a: &V4, b: &V4) -> F4 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// nalgebra's `a.cross(b)`.
#[inline(always)]
fn cross3(a: &V4, b: &V4) -> V4 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `a * v` with the fused multiply-adds of the one-reading kernel.
#[inline(always)]
fn mat_vec(a: &M4, v: &V4) -> V4 {
    let row = |i: usize| F4::fma(a[i][0], v[0], F4::fma(a[i][1], v[1], a[i][2] * v[2]));
    [row(0), row(1), row(2)]
}

/// `a^T * v` with the fused multiply-adds of the one-reading kernel.
#[inline(always)]
fn mat_t_vec(a: &M4, v: &V4) -> V4 {
    let col = |i: usize| F4::fma(a[0][i], v[0], F4::fma(a[1][i], v[1], a[2][i] * v[2]));
    [col(0), col(1), col(2)]
}

/// `a * b` with the fused multiply-adds of the one-reading kernel.
#[inline(always)]
fn mat_mul(a: &M4, b: &M4) -> M4 {
    let entry = |i: usize, j: usize| {
        F4::fma(
            a[i][0],
            b[0][j],
            F4::fma(a[i][1], b[1][j], a[i][2] * b[2][j]),
        )
    };
    [
        [entry(0, 0), entry(0, 1), entry(0, 2)],
        [entry(1, 0), entry(1, 1), entry(1, 2)],
        [entry(2, 0), entry(2, 1), entry(2, 2)],
    ]
}

/// nalgebra's `m * p`, unfused (its gemv).
#[inline(always)]
pub fn rotate_point(m: &M4, p: &V4) -> V4 {
    let row = |i: usize| m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2];
    [row(0), row(1), row(2)]
}

#[inline(always)]
fn splat_matrix(m: &nalgebra::Matrix3<f64>) -> M4 {
    let row = |i: usize| {
        [
            F4::splat(m[(i, 0)]),
            F4::splat(m[(i, 1)]),
            F4::splat(m[(i, 2)]),
        ]
    };
    [row(0), row(1), row(2)]
}

#[inline(always)]
fn splat_vector(v: &nalgebra::Vector3<f64>) -> V4 {
    [F4::splat(v.x), F4::splat(v.y), F4::splat(v.z)]
}

/// The frames of one evaluation of [`LANES`] readings, as [`crate::model::kinematics::Workspace`]
/// holds them for one.
#[derive(Clone, Debug)]
pub struct LaneFrames {
    link_base_rotation: Vec<M4>,
    link_origin_mm: Vec<V4>,
    joint_axis: Vec<V4>,
    /// Every joint's reading (mimic joints' expanded).
    q: Vec<F4>,
    joint_value: Vec<F4>,
    /// The end-point frame: world_from_endpoint.
    pub rotation: M4,
    pub translation_mm: V4,
}

impl LaneFrames {
    /// Buffers sized for `chain`.
    pub fn new(chain: &Chain) -> LaneFrames {
        let n = chain.n_joints();
        LaneFrames {
            link_base_rotation: vec![[[F4::default(); 3]; 3]; n + 1],
            link_origin_mm: vec![[F4::default(); 3]; n + 1],
            joint_axis: vec![[F4::default(); 3]; n],
            q: vec![F4::default(); n],
            joint_value: vec![F4::default(); n],
            rotation: [[F4::default(); 3]; 3],
            translation_mm: [F4::default(); 3],
        }
    }
}

/// [`crate::model::kinematics::forward_kinematics`] at the readings `q[lane]` (the actuated
/// joints'), the end-point frame left in `frames.rotation` and `frames.translation_mm`.
pub fn forward_kinematics_lanes(chain: &Chain, frames: &mut LaneFrames, q: [&[f64]; LANES]) {
    let n = chain.n_joints();
    for qk in q {
        assert_eq!(qk.len(), chain.n_readings(), "joint reading count");
    }
    for (j, qj) in frames.q.iter_mut().enumerate() {
        *qj = F4(std::array::from_fn(|k| chain.joint_reading(j, q[k])));
    }
    for (j, (value, &qj)) in frames.joint_value.iter_mut().zip(&frames.q).enumerate() {
        let (offset, scale) = chain.joint_offset_scale(j);
        *value = F4::splat(offset) + F4::splat(scale) * qj;
    }
    let mut rot = splat_matrix(&nalgebra::Matrix3::identity());
    let mut pos = [F4::default(); 3];
    for l in 0..=n {
        let (link_rotation, link_translation) = chain.link_transform(l);
        frames.link_base_rotation[l] = rot;
        pos = add3(&pos, &mat_vec(&rot, &splat_vector(link_translation)));
        frames.link_origin_mm[l] = pos;
        let mut local = splat_matrix(link_rotation);
        if l == n {
            rot = mat_mul(&rot, &local);
            break;
        }
        let kind = chain.joint_kind(l);
        let value = frames.joint_value[l];
        if kind == JointKind::Revolute {
            let (sin, cos) = sin_cos_lanes(value);
            for row in &mut local {
                let (c0, c1) = (row[0], row[1]);
                row[0] = c0 * cos + c1 * sin;
                row[1] = c1 * cos - c0 * sin;
            }
        }
        rot = mat_mul(&rot, &local);
        let axis = [rot[0][2], rot[1][2], rot[2][2]];
        frames.joint_axis[l] = axis;
        if kind == JointKind::Prismatic {
            pos = add3(&pos, &scale3(&axis, value));
        }
    }
    frames.rotation = rot;
    frames.translation_mm = pos;
}

/// [`crate::model::trig::sin_cos_deg`] of every lane, the kernels four-wide.
#[inline(always)]
fn sin_cos_lanes(x_deg: F4) -> (F4, F4) {
    let k = x_deg.map(quarter_turns);
    let (sin, cos) = sin_cos_kernels(reduced_rad(x_deg, k));
    let mut out = (F4::default(), F4::default());
    for lane in 0..LANES {
        (out.0.0[lane], out.1.0[lane]) = to_quadrant(k.0[lane], sin.0[lane], cos.0[lane]);
    }
    out
}

impl KernelArith for F4 {
    #[inline(always)]
    fn splat(v: f64) -> F4 {
        F4::splat(v)
    }
    #[inline(always)]
    fn fma(a: F4, b: F4, c: F4) -> F4 {
        F4::fma(a, b, c)
    }
}

/// [`crate::model::kinematics::point_param_row`] for each lane: `rows[lane * row_stride..][..P]`
/// gets `direction . d(point)/d(param)` of that lane's reading (the rest of each row is left as
/// it is). Call after [`forward_kinematics_lanes`] on the same `frames`.
pub fn point_param_rows_lanes(
    chain: &Chain,
    frames: &LaneFrames,
    point_world_mm: &V4,
    direction: &V4,
    rows: &mut [f64],
    row_stride: usize,
) {
    let n = chain.n_joints();
    let np = chain.n_params();
    assert!(
        row_stride >= np && rows.len() >= (LANES - 1) * row_stride + np,
        "rows length"
    );
    let stride = crate::model::LINK_PARAMS + 2;
    let deg = F4::splat(DEG);
    // Lane k of four lane vectors, as one row's four consecutive entries.
    let transpose = |v: [F4; 4], k: usize| [v[0].0[k], v[1].0[k], v[2].0[k], v[3].0[k]];
    for l in 0..=n {
        let base = &frames.link_base_rotation[l];
        let d_world = mat_t_vec(base, direction);
        let lever = sub3(point_world_mm, &frames.link_origin_mm[l]);
        let lever_cross_dir = cross3(&lever, direction);
        let lcd_local = mat_t_vec(base, &lever_cross_dir);
        let axes = chain.link_angle_axes(l);
        let angle = |a: usize| dot3(&splat_vector(&axes[a]), &lcd_local) * deg;
        let angle = [angle(0), angle(1), angle(2)];
        let first = [d_world[0], d_world[1], d_world[2], angle[0]];
        if l == n {
            for k in 0..LANES {
                let c = &mut rows[k * row_stride + stride * l..][..6];
                c[..4].copy_from_slice(&transpose(first, k));
                c[4] = angle[1].0[k];
                c[5] = angle[2].0[k];
            }
            break;
        }
        let d_value = match chain.joint_kind(l) {
            JointKind::Revolute => dot3(&frames.joint_axis[l], &lever_cross_dir) * deg,
            JointKind::Prismatic => dot3(&frames.joint_axis[l], direction),
        };
        let second = [angle[1], angle[2], d_value, d_value * frames.q[l]];
        for k in 0..LANES {
            let c = &mut rows[k * row_stride + stride * l..][..8];
            c[..4].copy_from_slice(&transpose(first, k));
            c[4..].copy_from_slice(&transpose(second, k));
        }
    }
    for k in 0..LANES {
        let row = &mut rows[k * row_stride..][..np];
        mimic_chain_rule(
            chain,
            |j| frames.q[j].0[k],
            |from, to, factor| row[to] += row[from] * factor,
        );
    }
}

/// [`crate::model::kinematics::point_param_jacobian`] for each lane, with its bits: `jacobian[j]`
/// gets `d point / d param_j` (x, y, z) of every lane's reading; `jacobian` has P entries. Call
/// after [`forward_kinematics_lanes`] on the same `frames`.
pub fn point_jacobian_lanes(
    chain: &Chain,
    frames: &LaneFrames,
    point_world_mm: &V4,
    jacobian: &mut [V4],
) {
    let n = chain.n_joints();
    assert_eq!(jacobian.len(), chain.n_params(), "jacobian length");
    let stride = crate::model::LINK_PARAMS + 2;
    let deg = F4::splat(DEG);
    for l in 0..=n {
        let base = &frames.link_base_rotation[l];
        let columns = &mut jacobian[stride * l..];
        for c in 0..3 {
            columns[c] = [base[0][c], base[1][c], base[2][c]];
        }
        // The joint's origin is the link's (a prismatic joint moves the next link's).
        let lever = sub3(point_world_mm, &frames.link_origin_mm[l]);
        for (c, axis) in chain.link_angle_axes(l).iter().enumerate() {
            let turned = rotate_point(base, &splat_vector(axis));
            columns[3 + c] = scale3(&cross3(&turned, &lever), deg);
        }
        if l == n {
            break;
        }
        let axis = &frames.joint_axis[l];
        let d_value = match chain.joint_kind(l) {
            JointKind::Revolute => scale3(&cross3(axis, &lever), deg),
            JointKind::Prismatic => *axis,
        };
        columns[6] = d_value;
        columns[7] = scale3(&d_value, frames.q[l]);
    }
    for k in 0..LANES {
        mimic_chain_rule(
            chain,
            |j| frames.q[j].0[k],
            |from, to, factor| {
                for axis in 0..3 {
                    jacobian[to][axis].0[k] += jacobian[from][axis].0[k] * factor;
                }
            },
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::tests::random_model;
    use crate::model::kinematics::{
        Workspace, forward_kinematics, point_param_jacobian, point_param_row,
    };
    use crate::model::{Mimic, Model};
    use nalgebra::Vector3;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The PUMA, and random chains with prismatic joints, one with a mimic joint.
    fn models(rng: &mut ChaCha8Rng) -> Vec<Model> {
        let mut with_mimic = random_model(rng, 7);
        let mut mimic = vec![None; 7];
        mimic[5] = Some(Mimic {
            master: 2,
            multiplier: -1.5,
            offset: 3.0,
        });
        with_mimic.set_mimics(mimic).unwrap();
        vec![crate::samples::puma560(), random_model(rng, 3), with_mimic]
    }

    #[test]
    fn lanes_give_the_bits_of_the_one_reading_kernels() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for model in models(&mut rng) {
            let chain = Chain::new(&model);
            let mut ws = Workspace::new(&chain);
            let mut frames = LaneFrames::new(&chain);
            let np = chain.n_params();
            for _ in 0..50 {
                let q: Vec<Vec<f64>> = (0..LANES)
                    .map(|_| {
                        (0..chain.n_readings())
                            .map(|_| rng.random_range(-400.0..400.0))
                            .collect()
                    })
                    .collect();
                let point = [12.0, -30.5, 80.25];
                let dir_lanes: Vec<Vector3<f64>> = (0..LANES)
                    .map(|_| Vector3::from_fn(|_, _| rng.random_range(-2.0..2.0)))
                    .collect();
                forward_kinematics_lanes(&chain, &mut frames, std::array::from_fn(|k| &q[k][..]));
                let p_lanes = add3(
                    &rotate_point(&frames.rotation, &point.map(F4::splat)),
                    &frames.translation_mm,
                );
                let dir: V4 = std::array::from_fn(|i| F4(std::array::from_fn(|k| dir_lanes[k][i])));
                let mut rows = vec![0.0; LANES * np];
                point_param_rows_lanes(&chain, &frames, &p_lanes, &dir, &mut rows, np);
                let mut point_columns = vec![[F4::default(); 3]; np];
                point_jacobian_lanes(&chain, &frames, &p_lanes, &mut point_columns);
                for k in 0..LANES {
                    let pose = forward_kinematics(&chain, &mut ws, &q[k]);
                    let p = pose.transform_point(&Vector3::from(point));
                    for i in 0..3 {
                        assert_eq!(
                            p[i].to_bits(),
                            p_lanes[i].0[k].to_bits(),
                            "{}",
                            model.name()
                        );
                        for j in 0..3 {
                            let lane = frames.rotation[i][j].0[k];
                            assert_eq!(pose.rotation[(i, j)].to_bits(), lane.to_bits());
                        }
                    }
                    let mut jacobian = vec![vec![0.0; np]; 3];
                    let [jx, jy, jz] = &mut jacobian[..] else {
                        unreachable!()
                    };
                    point_param_jacobian(&chain, &ws, &p, [jx, jy, jz]);
                    for (axis, want) in jacobian.iter().enumerate() {
                        for (j, a) in want.iter().enumerate() {
                            let b = point_columns[j][axis].0[k];
                            assert_eq!(a.to_bits(), b.to_bits(), "{} d{axis}/d{j}", model.name());
                        }
                    }
                    let mut row = vec![0.0; np];
                    point_param_row(&chain, &ws, &p, &dir_lanes[k], &mut row);
                    for (j, (a, b)) in row.iter().zip(&rows[k * np..(k + 1) * np]).enumerate() {
                        assert_eq!(a.to_bits(), b.to_bits(), "{} column {j}", model.name());
                    }
                }
            }
        }
    }
}
