//! Mimic joints: a joint of the chain with no reading of its own, driven by another joint.
//!
//! A mimic joint follows its master's joint value, as URDF's `<mimic>` does: its own "reading"
//! is `q_mimic = multiplier * theta_master + offset`, where `theta_master = offset_master +
//! scale_master * q_master` is the master's joint variable (deg or mm), and then `theta_mimic =
//! offset_mimic + scale_mimic * q_mimic` as for any joint. `multiplier` is mimic units per master
//! unit, `offset` is in mimic units. The relation is structure, like a joint's kind: it is never
//! estimated. The mimic joint keeps its link and its encoder offset and scale, which are
//! parameters like any joint's: the calibrated scale is the correction of the multiplier, the
//! calibrated offset that of the mimic offset (the structural offset and the encoder offset
//! enter as one sum). Whether each is identifiable is the identifiability analysis' call: two
//! collinear prismatic joints, as in a telescoping column, move the end-point by one sum, so
//! only one of their scales (and one of their offsets and link lengths along the axis) is.
//!
//! Readings (joint columns, plans, targets, IK results) carry only the actuated joints, in chain
//! order ([`Model::actuated`]); [`expand_readings`] gives every joint's reading. A master is an
//! actuated joint of the same chain (a mimic of a mimic is refused at import).

use serde::Serialize;

use crate::model::{Model, ModelError};

/// How a mimic joint follows its master (see the module docs for the units).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Mimic {
    /// Chain index (0-based) of the master joint, an actuated joint.
    pub master: usize,
    /// Mimic reading units per master reading unit (deg/deg, mm/mm, mm/deg or deg/mm).
    pub multiplier: f64,
    /// In the mimic's reading unit (deg or mm).
    pub offset: f64,
}

/// Where a joint's reading comes from, per chain joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum ReadingSource {
    /// Column `k` of the actuated readings.
    Reading(usize),
    /// `multiplier * theta_master + offset`, column `reading` being the master's reading and
    /// `master` its chain index.
    Mimic {
        master: usize,
        reading: usize,
        multiplier: f64,
        offset: f64,
    },
}

impl ReadingSource {
    /// This joint's reading from the actuated readings `q`; `master_value(j, q_j)` is joint
    /// `j`'s variable at reading `q_j`.
    #[inline(always)]
    pub(crate) fn value(self, q: &[f64], master_value: impl Fn(usize, f64) -> f64) -> f64 {
        match self {
            ReadingSource::Reading(k) => q[k],
            ReadingSource::Mimic {
                master,
                reading,
                multiplier,
                offset,
            } => multiplier * master_value(master, q[reading]) + offset,
        }
    }
}

/// Checks the relations of a chain of `names.len()` joints: masters exist, are not mimic joints
/// themselves and are not the joint; numbers finite and the multiplier not zero.
pub(crate) fn check_mimics(names: &[String], mimic: &[Option<Mimic>]) -> Result<(), ModelError> {
    let bad = |j: usize, why: String| ModelError::Mimic {
        name: names[j].clone(),
        message: why,
    };
    for (j, m) in mimic.iter().enumerate() {
        let Some(m) = m else { continue };
        if m.master >= names.len() || m.master == j {
            return Err(bad(
                j,
                "its master must be another joint of the chain".into(),
            ));
        }
        if mimic[m.master].is_some() {
            return Err(bad(
                j,
                format!(
                    "its master {:?} is itself a mimic joint; name the actuated joint",
                    names[m.master]
                ),
            ));
        }
        if !(m.multiplier.is_finite() && m.offset.is_finite()) || m.multiplier == 0.0 {
            return Err(bad(
                j,
                format!(
                    "multiplier {} and offset {} must be finite, the multiplier not zero",
                    m.multiplier, m.offset
                ),
            ));
        }
    }
    Ok(())
}

/// Per chain joint, where its reading comes from.
pub(crate) fn reading_sources(model: &Model) -> Vec<ReadingSource> {
    let column = model.reading_columns();
    (0..model.n_joints())
        .map(|j| match model.mimic(j) {
            None => ReadingSource::Reading(column[j].expect("an actuated joint has a column")),
            Some(m) => ReadingSource::Mimic {
                master: m.master,
                reading: column[m.master].expect("a master is actuated"),
                multiplier: m.multiplier,
                offset: m.offset,
            },
        })
        .collect()
}

/// Every chain joint's reading (deg or mm) from the actuated readings `q` (one per
/// [`Model::actuated`] joint).
pub fn expand_readings(model: &Model, q: &[f64]) -> Vec<f64> {
    assert_eq!(q.len(), model.n_readings(), "actuated reading count");
    let p = model.params();
    let stride = crate::model::LINK_PARAMS + crate::model::JOINT_PARAMS;
    let value = |j: usize, qj: f64| p[stride * j + 6] + p[stride * j + 7] * qj;
    (reading_sources(model).iter())
        .map(|s| s.value(q, value))
        .collect()
}
