//! The model as people and scripts read it: one table and one JSON shape, shared by
//! `model show` and `model import-urdf`.

use std::fmt::Write as _;

use anyhow::Result;
use kincal::Model;

use super::inputs::trimmed;

/// Every joint with its mimic relation (`null` for an actuated joint), for `--json`.
pub fn model_joints_json(m: &Model) -> Vec<serde_json::Value> {
    (m.joints().iter().enumerate())
        .map(|(i, j)| {
            let mut v = serde_json::to_value(j).unwrap_or_default();
            v["mimic"] = m.mimic(i).map_or(serde_json::Value::Null, |r| {
                serde_json::json!({
                    "joint": m.joints()[r.master].name,
                    "multiplier": r.multiplier,
                    "offset": r.offset,
                    "offset_unit": j.kind.unit().to_string(),
                })
            });
            v
        })
        .collect()
}

/// Every parameter as `{name, unit, value, fixed}`, for `--json`.
pub fn model_params_json(m: &Model) -> Vec<serde_json::Value> {
    (0..m.n_params())
        .map(|i| {
            serde_json::json!({
                "name": m.param_name(i),
                "unit": m.param_unit(i).to_string(),
                "value": m.params()[i],
                "fixed": m.free_set().is_fixed(i),
            })
        })
        .collect()
}

/// Decimals of a value in the table (0.000001 mm, deg).
const TABLE_DECIMALS: usize = 6;

/// The table `model show` prints: every parameter with its unit and value, then the joints.
pub fn model_table(m: &Model) -> Result<String> {
    let mut s = String::new();
    writeln!(
        s,
        "model {}: {} joints ({} revolute, {} prismatic), {} parameters, at most {} identifiable ({})",
        m.name(),
        m.n_joints(),
        m.n_revolute(),
        m.n_prismatic(),
        m.n_params(),
        kincal::model::structural::max_identifiable(m),
        if m.has_mimic() {
            "the pose Jacobian's rank: mimic joints move with their masters"
        } else {
            "5 n_r + 3 n_p + 6"
        }
    )?;
    writeln!(
        s,
        "{:<12} {:>5} {:>16}   (at most {TABLE_DECIMALS} decimals; the model file keeps every digit)",
        "parameter", "unit", "value"
    )?;
    for i in 0..m.n_params() {
        writeln!(
            s,
            "{:<12} {:>5} {:>16}{}",
            m.param_name(i),
            m.param_unit(i).to_string(),
            trimmed(m.params()[i], TABLE_DECIMALS),
            if m.free_set().is_fixed(i) {
                "  fixed"
            } else {
                ""
            }
        )?;
    }
    writeln!(
        s,
        "\njoints (limits on the reading q; deg for revolute, mm for prismatic):"
    )?;
    for (i, j) in m.joints().iter().enumerate() {
        let mimic = match m.mimic(i) {
            None => String::new(),
            Some(r) => {
                let master = &m.joints()[r.master];
                let u = j.kind.unit();
                format!(
                    "  mimic: q = {} {u}/{} * theta_J{} ({}) + {} {u}, no reading of its own",
                    trimmed(r.multiplier, TABLE_DECIMALS),
                    master.kind.unit(),
                    r.master + 1,
                    master.name,
                    trimmed(r.offset, TABLE_DECIMALS)
                )
            }
        };
        writeln!(
            s,
            "  J{:<3} {:<24} {:?} [{}, {}]{mimic}",
            i + 1,
            j.name,
            j.kind,
            trimmed(j.lower, TABLE_DECIMALS),
            trimmed(j.upper, TABLE_DECIMALS)
        )?;
    }
    if m.has_mimic() {
        let names: Vec<&str> = m.reading_joints().map(|j| j.name.as_str()).collect();
        writeln!(
            s,
            "readings (q1..q{}): the actuated joints {}",
            names.len(),
            names.join(", ")
        )?;
    }
    Ok(s)
}
