//! The kinematic model: a serial chain `L1 J1 L2 J2 ... Ln Jn L(n+1)`.
//!
//! Each link is six parameters, `Trans(x, y, z) * Rz(alpha) * Ry(beta) * Rx(gamma)` (the
//! Sheth-Uicker style; identical to a URDF `<origin xyz rpy>` with `rpy = (gamma, beta, alpha)`).
//! Each joint is an encoder offset and scale, `theta = offset + scale * q`, where `q` is the
//! controller's reading (degrees for a revolute joint, mm for a prismatic one).
//!
//! All parameters live in one flat vector in interface units (mm, degrees, unitless scale), laid
//! out link by link: `L1.x .. L1.gamma, J1.offset, J1.scale, L2.x, ...,  L(n+1).gamma`. A model
//! is a plain value: it never changes during a computation (see [`crate::model::kinematics::Chain`] for
//! the per-update cache).

pub mod align;
pub mod chart;
pub mod free_set;
pub mod kinematics;
pub mod lanes;
pub mod mimic;
pub mod structural;
pub mod trig;

pub use free_set::FreeSet;
pub use mimic::Mimic;

use std::fmt;

use serde::{Deserialize, Serialize};

/// Parameters per link (x, y, z, alpha, beta, gamma).
pub const LINK_PARAMS: usize = 6;
/// Parameters per joint (offset, scale).
pub const JOINT_PARAMS: usize = 2;

/// Revolute (angle about the local z axis) or prismatic (travel along it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointKind {
    Revolute,
    Prismatic,
}

impl JointKind {
    /// The unit of this joint's reading and its offset.
    pub fn unit(self) -> Unit {
        match self {
            JointKind::Revolute => Unit::Deg,
            JointKind::Prismatic => Unit::Mm,
        }
    }
}

/// The unit a parameter or reading is expressed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Unit {
    Mm,
    Deg,
    Unitless,
}

impl fmt::Display for Unit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Unit::Mm => "mm",
            Unit::Deg => "deg",
            Unit::Unitless => "-",
        })
    }
}

/// One of a link's six parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LinkParam {
    X,
    Y,
    Z,
    Alpha,
    Beta,
    Gamma,
}

impl LinkParam {
    pub const ALL: [LinkParam; 6] = [
        LinkParam::X,
        LinkParam::Y,
        LinkParam::Z,
        LinkParam::Alpha,
        LinkParam::Beta,
        LinkParam::Gamma,
    ];
    pub fn name(self) -> &'static str {
        ["x", "y", "z", "alpha", "beta", "gamma"][self as usize]
    }
    pub fn unit(self) -> Unit {
        if (self as usize) < 3 {
            Unit::Mm
        } else {
            Unit::Deg
        }
    }
}

/// One of a joint's two encoder parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum JointParam {
    Offset,
    Scale,
}

impl JointParam {
    pub fn name(self) -> &'static str {
        match self {
            JointParam::Offset => "offset",
            JointParam::Scale => "scale",
        }
    }
}

/// What a flat parameter index stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ParamKind {
    /// Link `link` (0-based; the paper's `L(link+1)`).
    Link { link: usize, which: LinkParam },
    /// Joint `joint` (0-based; the paper's `J(joint+1)`).
    Joint { joint: usize, which: JointParam },
}

/// A joint of the chain: its kind, name and limits on the controller's reading.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    /// Lower limit on the reading `q` (deg for revolute, mm for prismatic).
    pub lower: f64,
    /// Upper limit on the reading `q` (deg for revolute, mm for prismatic).
    pub upper: f64,
}

impl Joint {
    /// Whether reading `q` is inside `[lower, upper]`.
    pub fn within_limits(&self, q: f64) -> bool {
        q >= self.lower && q <= self.upper
    }

    /// The limits with an infinite side replaced so that the range spans a turn (360 deg) or two
    /// metres (2000 mm): the range random configurations are drawn from.
    pub fn finite_limits(&self) -> (f64, f64) {
        let span: f64 = match self.kind {
            JointKind::Revolute => 180.0,
            JointKind::Prismatic => 1000.0,
        };
        match (self.lower.is_finite(), self.upper.is_finite()) {
            (true, true) => (self.lower, self.upper),
            (true, false) => (self.lower, self.lower + 2.0 * span),
            (false, true) => (self.upper - 2.0 * span, self.upper),
            (false, false) => (-span, span),
        }
    }
}

/// Why a model cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("a model needs at least one joint")]
    NoJoints,
    #[error("expected {expected} parameters for {joints} joints, got {got}")]
    ParamCount {
        joints: usize,
        expected: usize,
        got: usize,
    },
    #[error("parameter {name} is not finite ({value})")]
    NotFinite { name: String, value: f64 },
    #[error("joint {name}: lower limit {lower} is above upper limit {upper}")]
    Limits {
        name: String,
        lower: f64,
        upper: f64,
    },
    #[error("joint {name}: encoder scale is zero")]
    ZeroScale { name: String },
    #[error("parameter {name} = {value} {unit} is outside the accepted range (magnitude {range})")]
    OutOfRange {
        name: String,
        value: f64,
        unit: Unit,
        range: &'static str,
    },
    #[error("{0} joints: a model has at most {MAX_JOINTS}")]
    TooManyJoints(usize),
    #[error("two joints are named {0:?}")]
    DuplicateJoint(String),
    #[error("unknown parameter {0:?} (names look like L3.x, L2.beta, J2.offset, J6.scale)")]
    UnknownParam(String),
    #[error("mimic joint {name:?}: {message}")]
    Mimic { name: String, message: String },
}

/// Most joints of a model: the analyses are cubic in the parameter count.
pub const MAX_JOINTS: usize = 64;
/// Largest magnitude of a length parameter (mm; 1 km).
pub const MAX_LENGTH_MM: f64 = 1e6;
/// Largest magnitude of an angle parameter (deg).
pub const MAX_ANGLE_DEG: f64 = 1e6;
/// Range of an encoder scale's magnitude.
pub const SCALE_RANGE: (f64, f64) = (1e-3, 1e3);

/// A serial robot: its joints and the current value of every parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    name: String,
    joints: Vec<Joint>,
    params: Vec<f64>,
    free: FreeSet,
    /// Per chain joint, its mimic relation (`None`: an actuated joint with its own reading).
    mimic: Vec<Option<Mimic>>,
    /// Chain indices of the actuated joints, in chain order: the readings' columns.
    actuated: Vec<usize>,
}

/// Number of parameters of a chain with `n_joints` joints: `6 (n+1) + 2 n`.
pub fn param_count(n_joints: usize) -> usize {
    LINK_PARAMS * (n_joints + 1) + JOINT_PARAMS * n_joints
}

/// Flat index of a parameter in a chain (no bounds check against a model).
pub fn param_index(kind: ParamKind) -> usize {
    let stride = LINK_PARAMS + JOINT_PARAMS;
    match kind {
        ParamKind::Link { link, which } => stride * link + which as usize,
        ParamKind::Joint { joint, which } => stride * joint + LINK_PARAMS + which as usize,
    }
}

impl Model {
    /// Builds a model from joints and the flat parameter vector (see the module docs for its
    /// layout). No parameter is declared fixed.
    pub fn try_new(
        name: impl Into<String>,
        joints: Vec<Joint>,
        params: Vec<f64>,
    ) -> Result<Model, ModelError> {
        if joints.is_empty() {
            return Err(ModelError::NoJoints);
        }
        if joints.len() > MAX_JOINTS {
            return Err(ModelError::TooManyJoints(joints.len()));
        }
        let expected = param_count(joints.len());
        if params.len() != expected {
            return Err(ModelError::ParamCount {
                joints: joints.len(),
                expected,
                got: params.len(),
            });
        }
        for (i, j) in joints.iter().enumerate() {
            if j.lower.is_nan() || j.upper.is_nan() || j.lower > j.upper {
                return Err(ModelError::Limits {
                    name: j.name.clone(),
                    lower: j.lower,
                    upper: j.upper,
                });
            }
            if joints[..i].iter().any(|o| o.name == j.name) {
                return Err(ModelError::DuplicateJoint(j.name.clone()));
            }
        }
        let n = params.len();
        let n_joints = joints.len();
        let model = Model {
            name: name.into(),
            joints,
            params,
            free: FreeSet::all_free(n),
            mimic: vec![None; n_joints],
            actuated: (0..n_joints).collect(),
        };
        model.check_params(&model.params)?;
        Ok(model)
    }

    /// Checks that `params` are finite and that no encoder scale is zero.
    pub fn check_params(&self, params: &[f64]) -> Result<(), ModelError> {
        if params.len() != self.params.len() {
            return Err(ModelError::ParamCount {
                joints: self.joints.len(),
                expected: self.params.len(),
                got: params.len(),
            });
        }
        for (i, &v) in params.iter().enumerate() {
            if !v.is_finite() {
                return Err(ModelError::NotFinite {
                    name: self.param_name(i),
                    value: v,
                });
            }
            let unit = self.param_unit(i);
            let (ok, range) = match unit {
                Unit::Mm => (v.abs() <= MAX_LENGTH_MM, "at most 1e6 mm"),
                Unit::Deg => (v.abs() <= MAX_ANGLE_DEG, "at most 1e6 deg"),
                Unit::Unitless => (
                    v == 0.0 || (SCALE_RANGE.0..=SCALE_RANGE.1).contains(&v.abs()),
                    "from 1e-3 to 1e3",
                ),
            };
            if !ok {
                return Err(ModelError::OutOfRange {
                    name: self.param_name(i),
                    value: v,
                    unit,
                    range,
                });
            }
        }
        for (j, joint) in self.joints.iter().enumerate() {
            if params[self.index(ParamKind::Joint {
                joint: j,
                which: JointParam::Scale,
            })] == 0.0
            {
                return Err(ModelError::ZeroScale {
                    name: joint.name.clone(),
                });
            }
        }
        Ok(())
    }

    pub fn name(&self) -> &str {
        &self.name
    }
    pub fn set_name(&mut self, name: impl Into<String>) {
        self.name = name.into();
    }
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }
    pub fn n_joints(&self) -> usize {
        self.joints.len()
    }
    pub fn n_links(&self) -> usize {
        self.joints.len() + 1
    }
    /// Number of revolute joints.
    pub fn n_revolute(&self) -> usize {
        self.joints
            .iter()
            .filter(|j| j.kind == JointKind::Revolute)
            .count()
    }
    /// Number of prismatic joints.
    pub fn n_prismatic(&self) -> usize {
        self.n_joints() - self.n_revolute()
    }
    /// The most parameters that end-point data can identify: `5 n_r + 3 n_p + 6` (paper eq. 1),
    /// for independent joints. [`structural::max_identifiable`] also counts chains with mimic
    /// joints, which the equation cannot.
    pub fn max_identifiable(&self) -> usize {
        5 * self.n_revolute() + 3 * self.n_prismatic() + 6
    }
    pub fn n_params(&self) -> usize {
        self.params.len()
    }
    /// Every parameter value, in interface units (mm, deg, unitless).
    pub fn params(&self) -> &[f64] {
        &self.params
    }
    /// Replaces every parameter value; rejects non-finite values and zero scales.
    pub fn set_params(&mut self, params: &[f64]) -> Result<(), ModelError> {
        self.check_params(params)?;
        self.params.copy_from_slice(params);
        Ok(())
    }
    /// A copy with other parameter values (same joints, same fixed mask).
    pub fn with_params(&self, params: &[f64]) -> Result<Model, ModelError> {
        let mut m = self.clone();
        m.set_params(params)?;
        Ok(m)
    }
    pub fn param(&self, kind: ParamKind) -> f64 {
        self.params[self.index(kind)]
    }
    pub fn set_param(&mut self, kind: ParamKind, value: f64) {
        let i = self.index(kind);
        self.params[i] = value;
    }

    /// Flat index of a parameter. Panics if the link or joint does not exist.
    pub fn index(&self, kind: ParamKind) -> usize {
        let i = param_index(kind);
        assert!(i < self.params.len(), "{kind:?} is outside this model");
        i
    }

    /// What flat index `i` stands for.
    pub fn kind(&self, i: usize) -> ParamKind {
        assert!(i < self.params.len(), "parameter {i} is outside this model");
        let stride = LINK_PARAMS + JOINT_PARAMS;
        let (block, off) = (i / stride, i % stride);
        if off < LINK_PARAMS {
            ParamKind::Link {
                link: block,
                which: LinkParam::ALL[off],
            }
        } else {
            ParamKind::Joint {
                joint: block,
                which: if off == LINK_PARAMS {
                    JointParam::Offset
                } else {
                    JointParam::Scale
                },
            }
        }
    }

    /// Stable name of parameter `i`: `L3.x`, `L2.beta`, `J2.offset`, `J6.scale` (1-based, as in
    /// the paper).
    pub fn param_name(&self, i: usize) -> String {
        match self.kind(i) {
            ParamKind::Link { link, which } => format!("L{}.{}", link + 1, which.name()),
            ParamKind::Joint { joint, which } => format!("J{}.{}", joint + 1, which.name()),
        }
    }

    /// All parameter names in flat order.
    pub fn param_names(&self) -> Vec<String> {
        (0..self.n_params()).map(|i| self.param_name(i)).collect()
    }

    /// Flat index of a parameter by its name (`L3.x`, `J2.scale`, ...).
    pub fn find_param(&self, name: &str) -> Result<usize, ModelError> {
        let unknown = || ModelError::UnknownParam(name.to_string());
        let (head, field) = name.split_once('.').ok_or_else(unknown)?;
        let number: usize = head
            .get(1..)
            .and_then(|s| s.parse().ok())
            .filter(|&k| k >= 1)
            .ok_or_else(unknown)?;
        let kind = match head.as_bytes()[0] {
            b'L' if number <= self.n_links() => ParamKind::Link {
                link: number - 1,
                which: *LinkParam::ALL
                    .iter()
                    .find(|p| p.name() == field)
                    .ok_or_else(unknown)?,
            },
            b'J' if number <= self.n_joints() => ParamKind::Joint {
                joint: number - 1,
                which: match field {
                    "offset" => JointParam::Offset,
                    "scale" => JointParam::Scale,
                    _ => return Err(unknown()),
                },
            },
            _ => return Err(unknown()),
        };
        Ok(self.index(kind))
    }

    /// Unit of parameter `i`.
    pub fn param_unit(&self, i: usize) -> Unit {
        match self.kind(i) {
            ParamKind::Link { which, .. } => which.unit(),
            ParamKind::Joint { joint, which } => match which {
                JointParam::Offset => self.joints[joint].kind.unit(),
                JointParam::Scale => Unit::Unitless,
            },
        }
    }

    /// The declared free set: the parameters the model file holds fixed (`fixed = [...]`) are
    /// held by default in every solve.
    pub fn free_set(&self) -> &FreeSet {
        &self.free
    }
    /// Declares parameter `i` fixed (`true`) or free.
    pub fn set_fixed(&mut self, i: usize, fixed: bool) {
        self.free.set_free(i, !fixed);
    }
    /// Replaces the declared free set (one flag per parameter).
    pub fn set_free_set(&mut self, free: FreeSet) -> Result<(), ModelError> {
        if free.len() != self.params.len() {
            return Err(ModelError::ParamCount {
                joints: self.joints.len(),
                expected: self.params.len(),
                got: free.len(),
            });
        }
        self.free = free;
        Ok(())
    }

    /// The six parameters of link `link` (0-based): x, y, z (mm), alpha, beta, gamma (deg).
    pub fn link_params(&self, link: usize) -> [f64; 6] {
        let s = param_index(ParamKind::Link {
            link,
            which: LinkParam::X,
        });
        self.params[s..s + 6]
            .try_into()
            .expect("six link parameters")
    }

    /// Whether every actuated reading of `q` is within its joint's limits. A mimic joint's
    /// limits are carried (for export) but not checked: its master's bound it.
    pub fn within_limits(&self, q: &[f64]) -> bool {
        q.len() == self.n_readings()
            && self
                .reading_joints()
                .zip(q)
                .all(|(j, &qi)| j.within_limits(qi))
    }

    /// A copy with the limits of `joints` (same names and kinds, in chain order); parameters,
    /// free set and mimic relations are kept.
    pub fn with_joint_limits(&self, joints: &[Joint]) -> Result<Model, ModelError> {
        let mut m = Model::try_new(self.name.clone(), joints.to_vec(), self.params.clone())?;
        m.free = self.free.clone();
        m.set_mimics(self.mimic.clone())?;
        Ok(m)
    }

    /// Joint `j`'s mimic relation, `None` for an actuated joint.
    pub fn mimic(&self, j: usize) -> Option<&Mimic> {
        self.mimic[j].as_ref()
    }
    /// Whether any joint is a mimic joint.
    pub fn has_mimic(&self) -> bool {
        self.actuated.len() < self.joints.len()
    }
    /// Declares the mimic relations, one entry per chain joint (see [`mimic`]).
    pub fn set_mimics(&mut self, mimic: Vec<Option<Mimic>>) -> Result<(), ModelError> {
        if mimic.len() != self.joints.len() {
            return Err(ModelError::ParamCount {
                joints: self.joints.len(),
                expected: self.joints.len(),
                got: mimic.len(),
            });
        }
        let names: Vec<String> = self.joints.iter().map(|j| j.name.clone()).collect();
        mimic::check_mimics(&names, &mimic)?;
        self.actuated = (0..mimic.len()).filter(|&j| mimic[j].is_none()).collect();
        self.mimic = mimic;
        Ok(())
    }
    /// Chain indices of the actuated joints (those with a reading), in chain order.
    pub fn actuated(&self) -> &[usize] {
        &self.actuated
    }
    /// Number of readings per configuration: the actuated joints.
    pub fn n_readings(&self) -> usize {
        self.actuated.len()
    }
    /// The actuated joints, in reading order.
    pub fn reading_joints(&self) -> impl ExactSizeIterator<Item = &Joint> + Clone + '_ {
        self.actuated.iter().map(|&j| &self.joints[j])
    }
    /// Per chain joint, its column in the readings (`None` for a mimic joint).
    pub fn reading_columns(&self) -> Vec<Option<usize>> {
        let mut column = vec![None; self.joints.len()];
        for (k, &j) in self.actuated.iter().enumerate() {
            column[j] = Some(k);
        }
        column
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::puma560;

    #[test]
    fn names_round_trip_through_indices() {
        let m = puma560();
        assert_eq!(m.n_params(), 54);
        for i in 0..m.n_params() {
            let name = m.param_name(i);
            assert_eq!(m.find_param(&name), Ok(i), "{name}");
            assert_eq!(param_index(m.kind(i)), i);
        }
        assert_eq!(m.param_name(0), "L1.x");
        assert_eq!(m.param_name(6), "J1.offset");
        assert_eq!(m.param_name(53), "L7.gamma");
        assert!(m.find_param("L8.x").is_err());
        assert!(m.find_param("J7.scale").is_err());
        assert!(m.find_param("L0.x").is_err());
        assert!(m.find_param("L1.w").is_err());
        assert!(m.find_param("").is_err());
    }

    #[test]
    fn finite_limits_bound_every_kind_of_range() {
        let j = |kind, lower, upper| Joint {
            name: "j".into(),
            kind,
            lower,
            upper,
        };
        let inf = f64::INFINITY;
        assert_eq!(
            j(JointKind::Revolute, -10.0, 20.0).finite_limits(),
            (-10.0, 20.0)
        );
        assert_eq!(
            j(JointKind::Revolute, -inf, inf).finite_limits(),
            (-180.0, 180.0)
        );
        assert_eq!(
            j(JointKind::Revolute, 5.0, inf).finite_limits(),
            (5.0, 365.0)
        );
        assert_eq!(
            j(JointKind::Prismatic, -inf, 0.0).finite_limits(),
            (-2000.0, 0.0)
        );
    }

    #[test]
    fn counts_follow_equation_one() {
        let m = puma560();
        assert_eq!(m.max_identifiable(), 36);
        assert_eq!(m.n_revolute(), 6);
    }

    #[test]
    fn rejects_bad_models() {
        let m = puma560();
        let mut p = m.params().to_vec();
        p[3] = f64::NAN;
        assert!(matches!(
            m.with_params(&p),
            Err(ModelError::NotFinite { .. })
        ));
        let mut p = m.params().to_vec();
        p[m.find_param("J2.scale").unwrap()] = 0.0;
        assert!(matches!(
            m.with_params(&p),
            Err(ModelError::ZeroScale { .. })
        ));
        assert!(matches!(
            Model::try_new("x", vec![], vec![0.0; 6]),
            Err(ModelError::NoJoints)
        ));
    }
}
