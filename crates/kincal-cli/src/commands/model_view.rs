//! The model as people and scripts read it: one table and one JSON shape, shared by
//! `model show` and `model import-urdf`.

use std::fmt::Write as _;

use anyhow::Result;
use kincal::Model;

use super::inputs::trimmed;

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
        "model {}: {} joints ({} revolute, {} prismatic), {} parameters, at most {} identifiable (5 n_r + 3 n_p + 6)",
        m.name(),
        m.n_joints(),
        m.n_revolute(),
        m.n_prismatic(),
        m.n_params(),
        m.max_identifiable()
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
        writeln!(
            s,
            "  J{:<3} {:<24} {:?} [{}, {}]",
            i + 1,
            j.name,
            j.kind,
            trimmed(j.lower, TABLE_DECIMALS),
            trimmed(j.upper, TABLE_DECIMALS)
        )?;
    }
    Ok(s)
}
