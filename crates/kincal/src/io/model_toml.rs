//! The model TOML: a robot's joints and links in interface units, the units in the keys.
//!
//! ```toml
//! name = "puma560"
//!
//! [[link]]            # L1: world -> joint 1
//! x_mm = -500.0
//! fixed = ["z_mm"]    # optional: parameters held at their value
//!
//! [[joint]]           # J1
//! name = "J1"
//! kind = "revolute"   # or "prismatic": then lower_mm, upper_mm, offset_mm
//! lower_deg = -160.0
//! upper_deg = 160.0
//! offset_deg = 0.0    # optional, default 0
//! scale = 1.0         # optional, default 1
//! mimic_joint = "J1"  # optional: no reading of its own, q = mimic_multiplier * q_J1 +
//! mimic_multiplier = 0.5   # mimic_offset_deg (defaults 1 and 0; units: this joint's
//! mimic_offset_deg = 2.0   # reading unit, per the master's for the multiplier)
//! ```
//!
//! There are `n` `[[joint]]` tables and `n + 1` `[[link]]` tables (the chain is
//! `L1 J1 L2 ... Jn L(n+1)`); a link's keys are `x_mm y_mm z_mm alpha_deg beta_deg gamma_deg`,
//! each 0 when absent. `docs/formats.md` has the full description.

use std::path::Path;

use super::toml_doc::{Doc, Section};
use super::{IoError, IoErrorKind, atomic, fmt_f64, read_text};
use crate::model::{
    FreeSet, JOINT_PARAMS, Joint, JointKind, JointParam, LINK_PARAMS, LinkParam, Mimic, Model,
    ParamKind, param_index,
};

/// Keys of a link table, in parameter order.
const LINK_KEYS: [&str; 6] = ["x_mm", "y_mm", "z_mm", "alpha_deg", "beta_deg", "gamma_deg"];

/// The unit suffix of a joint kind's keys.
fn suffix(kind: JointKind) -> &'static str {
    match kind {
        JointKind::Revolute => "deg",
        JointKind::Prismatic => "mm",
    }
}

fn kind_name(kind: JointKind) -> &'static str {
    match kind {
        JointKind::Revolute => "revolute",
        JointKind::Prismatic => "prismatic",
    }
}

/// Reads a model TOML file.
pub fn load_model(path: &Path) -> Result<Model, IoError> {
    parse_model(&read_text(path)?, path)
}

/// Parses model TOML text; `path` names the file in errors (and gives the default model name).
pub fn parse_model(text: &str, path: &Path) -> Result<Model, IoError> {
    let (doc, root) = Doc::parse(text, path)?;
    let top = Section::new(&doc, (root.get_ref(), 0), None);
    top.check_keys(&["name", "joint", "link", "fixed"], |_| None)?;
    let name = match top.str_opt("name")? {
        Some((s, _)) => s.to_string(),
        None => path
            .file_stem()
            .map_or("model".to_string(), |s| s.to_string_lossy().into_owned()),
    };

    let joint_tables = top.tables("joint")?;
    let link_tables = top.tables("link")?;
    if joint_tables.is_empty() {
        return Err(top
            .missing("joint")
            .with_message("no [[joint]] tables; a model needs at least one joint"));
    }
    let n = joint_tables.len();
    if link_tables.len() != n + 1 {
        let at = link_tables.last().map_or(0, |t| t.1);
        return Err(IoError::new(
            IoErrorKind::Invalid,
            path,
            format!(
                "the chain L1 J1 ... J{n} L{} has {} links, but the file has {} [[link]] tables",
                n + 1,
                n + 1,
                link_tables.len()
            ),
        )
        .at_line(doc.line(at))
        .with_field(super::Field::Key("link".into())));
    }

    let mut joints: Vec<Joint> = Vec::with_capacity(n);
    let mut params = vec![0.0; crate::model::param_count(n)];
    let mut free = FreeSet::all_free(params.len());
    let mut mimics = Vec::with_capacity(n);
    for (l, &table) in link_tables.iter().enumerate() {
        let sec = Section::new(&doc, table, Some(format!("link {}", l + 1)));
        read_link(&sec, l, &mut params, &mut free)?;
    }
    let sections: Vec<Section> = (joint_tables.iter().enumerate())
        .map(|(j, &table)| Section::new(&doc, table, Some(format!("joint {}", j + 1))))
        .collect();
    for (j, sec) in sections.iter().enumerate() {
        let (joint, mimic) = read_joint(sec, j, &joints, &mut params, &mut free)?;
        joints.push(joint);
        mimics.push(mimic);
    }

    let mut model = Model::try_new(name, joints, params)
        .map_err(|e| IoError::new(IoErrorKind::Invalid, path, e.to_string()))?;
    set_mimics(path, &mut model, &sections, mimics)?;
    // Top-level `fixed = ["L1.x", "J6.offset"]`, by parameter name, adds to the per-table lists.
    for (item, span) in top.str_list("fixed")? {
        let i = model
            .find_param(item)
            .map_err(|e| top.err(IoErrorKind::Unknown, span.start, "fixed", e.to_string()))?;
        free.fix(i);
    }
    model
        .set_free_set(free)
        .map_err(|e| IoError::new(IoErrorKind::Invalid, path, e.to_string()))?;
    Ok(model)
}

/// One `[[link]]` table: its six values (absent ones 0) and its `fixed` list.
fn read_link(
    sec: &Section,
    l: usize,
    params: &mut [f64],
    free: &mut FreeSet,
) -> Result<(), IoError> {
    let mut keys = LINK_KEYS.to_vec();
    keys.push("fixed");
    sec.check_keys(&keys, |_| None)?;
    for (k, which) in LinkParam::ALL.iter().enumerate() {
        let i = param_index(ParamKind::Link {
            link: l,
            which: *which,
        });
        params[i] = sec.f64_or(LINK_KEYS[k], 0.0)?;
    }
    for (item, span) in sec.str_list("fixed")? {
        let Some(k) = LINK_KEYS.iter().position(|&key| key == item) else {
            return Err(sec.err(
                IoErrorKind::Unknown,
                span.start,
                "fixed",
                format!(
                    "{item:?} is not a link parameter; expected one of: {}",
                    LINK_KEYS.join(", ")
                ),
            ));
        };
        free.fix(param_index(ParamKind::Link {
            link: l,
            which: LinkParam::ALL[k],
        }));
    }
    Ok(())
}

/// A joint table's mimic keys: master name (and its offset in the file), multiplier, offset.
struct MimicKeys {
    master: String,
    at: usize,
    multiplier: f64,
    offset: f64,
}

/// Resolves the mimic keys of every joint (a master may come later in the chain).
fn set_mimics(
    path: &Path,
    model: &mut Model,
    sections: &[Section],
    keys: Vec<Option<MimicKeys>>,
) -> Result<(), IoError> {
    let mut relations = Vec::with_capacity(keys.len());
    for (j, k) in keys.iter().enumerate() {
        let Some(k) = k else {
            relations.push(None);
            continue;
        };
        let sec = &sections[j];
        let Some(master) = model.joints().iter().position(|o| o.name == k.master) else {
            return Err(sec.err(
                IoErrorKind::Unknown,
                k.at,
                "mimic_joint",
                format!("no joint is named {:?}", k.master),
            ));
        };
        relations.push(Some(Mimic {
            master,
            multiplier: k.multiplier,
            offset: k.offset,
        }));
        let mut one = vec![None; keys.len()];
        one[j] = relations[j].clone();
        // Checked one at a time so that the error points at this table.
        let masters_actuated = keys[master].is_none();
        if let Err(e) = model.set_mimics(one).and_then(|()| {
            if masters_actuated {
                Ok(())
            } else {
                Err(crate::model::ModelError::Mimic {
                    name: model.joints()[j].name.clone(),
                    message: format!(
                        "its master {:?} is itself a mimic joint; name the actuated joint",
                        k.master
                    ),
                })
            }
        }) {
            return Err(sec.err(IoErrorKind::Invalid, k.at, "mimic_joint", e.to_string()));
        }
    }
    model
        .set_mimics(relations)
        .map_err(|e| IoError::new(IoErrorKind::Invalid, path, e.to_string()))
}

/// A joint table's `mimic_joint`, `mimic_multiplier` and `mimic_offset_{unit}` (`offset_key`).
fn read_mimic_keys(sec: &Section, offset_key: &str) -> Result<Option<MimicKeys>, IoError> {
    if let Some((master, span)) = sec.str_opt("mimic_joint")? {
        return Ok(Some(MimicKeys {
            master: master.to_string(),
            at: span.start,
            multiplier: sec.f64_or("mimic_multiplier", 1.0)?,
            offset: sec.f64_or(offset_key, 0.0)?,
        }));
    }
    for key in ["mimic_multiplier", offset_key] {
        if let Some(v) = sec.get(key) {
            return Err(sec.err(
                IoErrorKind::Invalid,
                v.span().start,
                key,
                "only a mimic joint (one with mimic_joint) has this key",
            ));
        }
    }
    Ok(None)
}

/// One `[[joint]]` table: kind, name (unique among `earlier`), limits, offset, scale, its
/// `fixed` list and its mimic keys.
fn read_joint(
    sec: &Section,
    j: usize,
    earlier: &[Joint],
    params: &mut [f64],
    free: &mut FreeSet,
) -> Result<(Joint, Option<MimicKeys>), IoError> {
    let kind = joint_kind(sec)?;
    let u = suffix(kind);
    let (lower_key, upper_key, offset_key, mimic_offset_key) = (
        format!("lower_{u}"),
        format!("upper_{u}"),
        format!("offset_{u}"),
        format!("mimic_offset_{u}"),
    );
    let allowed = [
        "name",
        "kind",
        &lower_key,
        &upper_key,
        &offset_key,
        "scale",
        "fixed",
        "mimic_joint",
        "mimic_multiplier",
        &mimic_offset_key,
    ];
    sec.check_keys(&allowed, |key| {
        let other = if u == "deg" { "_mm" } else { "_deg" };
        key.strip_suffix(other).map(|base| {
            format!(
                "joint {} is {}: its keys end in _{u} ({base}_{u}), not {other}",
                j + 1,
                kind_name(kind)
            )
        })
    })?;
    let joint_name = joint_name(sec, j, earlier)?;
    // Limits may be infinite (a joint without stops); NaN is not a limit.
    let lower = sec
        .f64_opt_ext(&lower_key, true)?
        .ok_or_else(|| sec.missing(&lower_key))?;
    let upper = sec
        .f64_opt_ext(&upper_key, true)?
        .ok_or_else(|| sec.missing(&upper_key))?;
    if lower.0 > upper.0 {
        return Err(sec.err(
            IoErrorKind::Invalid,
            upper.1.start,
            &upper_key,
            format!("{} is below {lower_key} = {}", upper.0, lower.0),
        ));
    }
    let offset_i = param_index(ParamKind::Joint {
        joint: j,
        which: JointParam::Offset,
    });
    params[offset_i] = sec.f64_or(&offset_key, 0.0)?;
    let scale = sec.f64_opt("scale")?;
    params[offset_i + 1] = match scale {
        None => 1.0,
        Some((0.0, span)) => {
            return Err(sec.err(
                IoErrorKind::Invalid,
                span.start,
                "scale",
                "the encoder scale must not be zero",
            ));
        }
        Some((s, _)) => s,
    };
    fix_joint_params(sec, &offset_key, offset_i, free)?;
    let mimic = read_mimic_keys(sec, &mimic_offset_key)?;
    let joint = Joint {
        name: joint_name,
        kind,
        lower: lower.0,
        upper: upper.0,
    };
    Ok((joint, mimic))
}

/// A joint's `kind`: `"revolute"` or `"prismatic"`, required.
fn joint_kind(sec: &Section) -> Result<JointKind, IoError> {
    match sec.str_opt("kind")? {
        None => Err(sec.missing("kind")),
        Some(("revolute", _)) => Ok(JointKind::Revolute),
        Some(("prismatic", _)) => Ok(JointKind::Prismatic),
        Some((other, span)) => Err(sec.err(
            IoErrorKind::Invalid,
            span.start,
            "kind",
            format!("{other:?} is not a joint kind; expected \"revolute\" or \"prismatic\""),
        )),
    }
}

/// Joint `j`'s (0-based) `name`, not empty and not one of the `earlier` joints'; `J{j+1}` when
/// absent.
fn joint_name(sec: &Section, j: usize, earlier: &[Joint]) -> Result<String, IoError> {
    Ok(match sec.str_opt("name")? {
        Some((s, span)) => {
            if s.is_empty() {
                return Err(sec.err(IoErrorKind::Invalid, span.start, "name", "is empty"));
            }
            if let Some(k) = earlier.iter().position(|o| o.name == s) {
                return Err(sec.err(
                    IoErrorKind::Invalid,
                    span.start,
                    "name",
                    format!("joint {} is already named {s:?}", k + 1),
                ));
            }
            s.to_string()
        }
        None => format!("J{}", j + 1),
    })
}

/// A joint's `fixed` list: its offset (key `offset_key`, parameter `offset_i`) or its scale
/// (parameter `offset_i + 1`).
fn fix_joint_params(
    sec: &Section,
    offset_key: &str,
    offset_i: usize,
    free: &mut FreeSet,
) -> Result<(), IoError> {
    for (item, span) in sec.str_list("fixed")? {
        let i = if item == offset_key {
            offset_i
        } else if item == "scale" {
            offset_i + 1
        } else {
            return Err(sec.err(
                IoErrorKind::Unknown,
                span.start,
                "fixed",
                format!("{item:?} is not a joint parameter; expected {offset_key} or scale"),
            ));
        };
        free.fix(i);
    }
    Ok(())
}

/// The model as TOML, in chain order (`L1, J1, L2, ..., L(n+1)`), every value written so that
/// [`parse_model`] gives back exactly this model (bit for bit).
pub fn model_to_toml(model: &Model) -> String {
    let mut out = String::new();
    out.push_str("# kincal model: the chain L1 J1 L2 J2 ... Jn L(n+1).\n");
    out.push_str(
        "# Link = Trans(x, y, z) * Rz(alpha) * Ry(beta) * Rx(gamma); joint: theta = offset + scale * q.\n",
    );
    out.push_str(&format!("name = {}\n", quote(model.name())));
    let p = model.params();
    let fixed: Vec<bool> = (0..model.n_params())
        .map(|i| model.free_set().is_fixed(i))
        .collect();
    let n = model.n_joints();
    for l in 0..model.n_links() {
        let what = if l == 0 {
            "world -> joint 1".to_string()
        } else if l == n {
            format!("joint {n} -> end-point")
        } else {
            format!("joint {l} -> joint {}", l + 1)
        };
        out.push_str(&format!("\n[[link]] # L{} ({what})\n", l + 1));
        let base = l * (LINK_PARAMS + JOINT_PARAMS);
        for (k, key) in LINK_KEYS.iter().enumerate() {
            out.push_str(&format!("{key} = {}\n", fmt_f64(p[base + k])));
        }
        let held: Vec<&str> = (0..LINK_PARAMS)
            .filter(|&k| fixed[base + k])
            .map(|k| LINK_KEYS[k])
            .collect();
        push_fixed(&mut out, &held);
        if l < n {
            let joint = &model.joints()[l];
            let u = suffix(joint.kind);
            let off = base + LINK_PARAMS;
            out.push_str(&format!("\n[[joint]] # J{}\n", l + 1));
            out.push_str(&format!("name = {}\n", quote(&joint.name)));
            out.push_str(&format!("kind = \"{}\"\n", kind_name(joint.kind)));
            out.push_str(&format!("lower_{u} = {}\n", fmt_f64(joint.lower)));
            out.push_str(&format!("upper_{u} = {}\n", fmt_f64(joint.upper)));
            out.push_str(&format!("offset_{u} = {}\n", fmt_f64(p[off])));
            out.push_str(&format!("scale = {}\n", fmt_f64(p[off + 1])));
            if let Some(m) = model.mimic(l) {
                let master = &model.joints()[m.master].name;
                out.push_str(&format!("mimic_joint = {}\n", quote(master)));
                out.push_str(&format!("mimic_multiplier = {}\n", fmt_f64(m.multiplier)));
                out.push_str(&format!("mimic_offset_{u} = {}\n", fmt_f64(m.offset)));
            }
            let offset_key = format!("offset_{u}");
            let mut held = Vec::new();
            if fixed[off] {
                held.push(offset_key.as_str());
            }
            if fixed[off + 1] {
                held.push("scale");
            }
            push_fixed(&mut out, &held);
        }
    }
    out
}

/// Writes the model TOML atomically (see [`atomic::write_atomic`]).
pub fn save_model(path: &Path, model: &Model) -> Result<(), IoError> {
    atomic::write_atomic(path, model_to_toml(model).as_bytes())
}

/// The model TOML staged for an atomic write ([`atomic::stage_all`]): in place once committed.
pub fn stage_model(path: &Path, model: &Model) -> Result<atomic::StagedFiles, IoError> {
    atomic::stage_all(&[(path, model_to_toml(model).as_bytes())])
}

fn push_fixed(out: &mut String, keys: &[&str]) {
    if !keys.is_empty() {
        let list: Vec<String> = keys.iter().map(|k| quote(k)).collect();
        out.push_str(&format!("fixed = [{}]\n", list.join(", ")));
    }
}

/// A TOML basic string with every needed escape.
pub(crate) fn quote(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}
