//! The fixture TOML: chucks (world frame, mm), spheres (end-point frame, mm), ball-bars, the noise
//! sigma of each kind of observation and, for URDF robots, where the URDF root sits in the world.
//!
//! ```toml
//! [[chuck]]              # chuck 1 (ids are 1-based, in file order)
//! x_mm = 0.0
//! y_mm = 0.0
//! z_mm = 0.0
//!
//! [[sphere]]             # sphere 1, in the end-point frame
//! x_mm = 0.0
//! y_mm = 49.07
//! z_mm = 25.0
//!
//! [[bar]]                # bar 1
//! name = "bar460"
//! reference_length_mm = 460.0
//! travel_mm = 75.0
//!
//! [sigma]                # optional; defaults ballbar_mm 0.03, the others 0.01
//! ballbar_mm = 0.03
//!
//! [root_in_world]        # optional; like a link: Trans(x, y, z) Rz(alpha) Ry(beta) Rx(gamma)
//! x_mm = -500.0
//!
//! [unknowns]             # optional: "all" or "none" (default) of the chucks and spheres
//! chucks = "all"
//!
//! [[station]]            # optional; stations the data name and the file leaves out are known,
//! name = "tracker2"      # at the identity
//! frame = "unknown"      # or "known"; x_mm.. rz_deg: the frame (rotation vector, deg)
//!
//! [[socket]]             # optional; sockets the data use and the file leaves out are unknown
//! station = "front"
//! id = 0
//! position = "unknown"   # or "known" with x_mm, y_mm, z_mm in the station's frame
//! ```

use std::path::Path;

use nalgebra::Vector3;

use super::model_toml::quote;
use super::toml_doc::{Doc, Section};
use super::{IoError, IoErrorKind, atomic, fmt_f64, read_text};
use crate::measure::fixture::{BallBar, Fixture};
use crate::measure::residual::NoiseSigmas;
use crate::measure::stations::{SocketSpec, StationSpec, StationsSpec, rotation_from_vector_deg};
use crate::model::kinematics::Pose;

/// A pose in interface units, laid out like a link: `Trans(x, y, z) * Rz(alpha) * Ry(beta) *
/// Rx(gamma)` (mm, deg).
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize)]
pub struct PoseMmDeg {
    pub x_mm: f64,
    pub y_mm: f64,
    pub z_mm: f64,
    pub alpha_deg: f64,
    pub beta_deg: f64,
    pub gamma_deg: f64,
}

impl PoseMmDeg {
    /// The six values in link order (x, y, z, alpha, beta, gamma).
    pub fn to_array(&self) -> [f64; 6] {
        [
            self.x_mm,
            self.y_mm,
            self.z_mm,
            self.alpha_deg,
            self.beta_deg,
            self.gamma_deg,
        ]
    }
    pub fn to_pose(&self) -> Pose {
        Pose::from_link_params(&self.to_array())
    }
}

/// Everything a fixture file holds.
#[derive(Clone, Debug, PartialEq)]
pub struct FixtureFile {
    pub fixture: Fixture,
    /// Noise sigma per kind of observation (the weights); [`NoiseSigmas::default`] for keys the
    /// file leaves out.
    pub sigmas: NoiseSigmas,
    /// `world_from_root` of a URDF robot, if the file gives one. kincal's own models start at
    /// the world frame (their first link places the base), so they leave it out.
    pub root_in_world: Option<PoseMmDeg>,
    /// Stations, sockets and unknown fixture points ([`StationsSpec::default`]: none).
    pub stations: StationsSpec,
}

const POINT_KEYS: [&str; 4] = ["id", "x_mm", "y_mm", "z_mm"];
const POSE_KEYS: [&str; 6] = ["x_mm", "y_mm", "z_mm", "alpha_deg", "beta_deg", "gamma_deg"];
const SIGMA_KEYS: [&str; 5] = [
    "ballbar_mm",
    "position_mm",
    "pose_position_mm",
    "pose_orientation_deg",
    "socket_mm",
];
const STATION_KEYS: [&str; 8] = [
    "name", "frame", "x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg",
];
const SOCKET_KEYS: [&str; 6] = ["station", "id", "position", "x_mm", "y_mm", "z_mm"];

/// A bar reference length (mm) below this is taken for metres: no ball-bar is 1 cm long.
pub const MIN_BAR_LENGTH_MM: f64 = 10.0;

/// Reads a fixture TOML file.
pub fn load_fixture(path: &Path) -> Result<FixtureFile, IoError> {
    parse_fixture(&read_text(path)?, path)
}

/// Parses fixture TOML text; `path` names the file in errors.
pub fn parse_fixture(text: &str, path: &Path) -> Result<FixtureFile, IoError> {
    let (doc, root) = Doc::parse(text, path)?;
    let top = Section::new(&doc, (root.get_ref(), 0), None);
    top.check_keys(
        &[
            "chuck",
            "sphere",
            "bar",
            "sigma",
            "root_in_world",
            "unknowns",
            "station",
            "socket",
        ],
        |_| None,
    )?;
    let chucks_mm = points(&top, "chuck")?;
    let spheres_mm = points(&top, "sphere")?;
    let bars = bars(&top)?;
    let sigmas = sigmas(&top)?;
    let root_in_world = root_in_world(&top)?;
    let stations = stations_spec(&top)?;
    Ok(FixtureFile {
        fixture: Fixture {
            chucks_mm,
            spheres_mm,
            bars,
        },
        sigmas,
        root_in_world,
        stations,
    })
}

/// The `[[bar]]` tables: unique names, positive reference length and travel (mm).
fn bars(top: &Section) -> Result<Vec<BallBar>, IoError> {
    let mut bars: Vec<BallBar> = Vec::new();
    for (k, &table) in top.tables("bar")?.iter().enumerate() {
        let sec = Section::new(top.doc, table, Some(format!("bar {}", k + 1)));
        sec.check_keys(&["name", "reference_length_mm", "travel_mm"], |_| None)?;
        let name = bar_name(&sec, &bars)?;
        let positive = |key: &str| -> Result<f64, IoError> {
            let (v, span) = sec.f64_req(key)?;
            if v <= 0.0 {
                return Err(sec.err(
                    IoErrorKind::Invalid,
                    span.start,
                    key,
                    format!("must be positive, found {v}"),
                ));
            }
            Ok(v)
        };
        let reference_length_mm = positive("reference_length_mm")?;
        if reference_length_mm < MIN_BAR_LENGTH_MM {
            let span = sec.f64_req("reference_length_mm")?.1;
            return Err(sec.err(
                IoErrorKind::Invalid,
                span.start,
                "reference_length_mm",
                format!(
                    "{reference_length_mm} mm is shorter than any ball-bar ({MIN_BAR_LENGTH_MM} mm); \
                     it looks like metres (about {:.0} mm?): kincal expects mm",
                    reference_length_mm * 1000.0
                ),
            ));
        }
        let travel_mm = positive("travel_mm")?;
        bars.push(BallBar {
            name,
            reference_length_mm,
            travel_mm,
        });
    }
    Ok(bars)
}

/// A bar's `name`: required, without surrounding spaces, not one of the `earlier` bars'.
fn bar_name(sec: &Section, earlier: &[BallBar]) -> Result<String, IoError> {
    match sec.str_opt("name")? {
        None => Err(sec.missing("name")),
        Some((s, span)) => {
            if s.trim().is_empty() || s.trim() != s {
                return Err(sec.err(
                    IoErrorKind::Invalid,
                    span.start,
                    "name",
                    format!("{s:?}: a bar name must be non-empty, without surrounding spaces"),
                ));
            }
            if let Some(other) = earlier.iter().position(|b| b.name == s) {
                return Err(sec.err(
                    IoErrorKind::Invalid,
                    span.start,
                    "name",
                    format!("bar {} is already named {s:?}", other + 1),
                ));
            }
            Ok(s.to_string())
        }
    }
}

/// The `[sigma]` table (mm or deg); defaults for the keys it leaves out.
fn sigmas(top: &Section) -> Result<NoiseSigmas, IoError> {
    let mut sigmas = NoiseSigmas::default();
    if let Some(table) = top.table_opt("sigma")? {
        let sec = Section::new(top.doc, table, Some("sigma".into()));
        sec.check_keys(&SIGMA_KEYS, |_| None)?;
        let slots = [
            &mut sigmas.ballbar_mm,
            &mut sigmas.position_mm,
            &mut sigmas.pose_position_mm,
            &mut sigmas.pose_orientation_deg,
            &mut sigmas.socket_mm,
        ];
        for (key, slot) in SIGMA_KEYS.iter().zip(slots) {
            if let Some((v, span)) = sec.f64_opt(key)? {
                if !NoiseSigmas::in_range(v) {
                    let (lo, hi) = NoiseSigmas::RANGE;
                    return Err(sec.err(
                        IoErrorKind::Invalid,
                        span.start,
                        key,
                        format!(
                            "a noise sigma must be positive, from {lo:e} to {hi:e} (mm or deg), \
                             found {v}"
                        ),
                    ));
                }
                *slot = v;
            }
        }
    }
    Ok(sigmas)
}

/// The `[root_in_world]` table (`world_from_root`, mm and deg; absent keys 0), if any.
fn root_in_world(top: &Section) -> Result<Option<PoseMmDeg>, IoError> {
    let Some(table) = top.table_opt("root_in_world")? else {
        return Ok(None);
    };
    let sec = Section::new(top.doc, table, Some("root_in_world".into()));
    sec.check_keys(&POSE_KEYS, |_| None)?;
    let v: Vec<f64> = POSE_KEYS
        .iter()
        .map(|k| sec.f64_or(k, 0.0))
        .collect::<Result<_, _>>()?;
    Ok(Some(PoseMmDeg {
        x_mm: v[0],
        y_mm: v[1],
        z_mm: v[2],
        alpha_deg: v[3],
        beta_deg: v[4],
        gamma_deg: v[5],
    }))
}

/// `"known"` / `"unknown"` under `key` (default known).
fn known_word(sec: &Section, key: &str) -> Result<bool, IoError> {
    match sec.str_opt(key)? {
        None | Some(("known", _)) => Ok(false),
        Some(("unknown", _)) => Ok(true),
        Some((other, span)) => Err(sec.err(
            IoErrorKind::Invalid,
            span.start,
            key,
            format!("{other:?}: expected \"known\" or \"unknown\""),
        )),
    }
}

/// The `[unknowns]`, `[[station]]` and `[[socket]]` sections.
fn stations_spec(top: &Section) -> Result<StationsSpec, IoError> {
    let mut spec = StationsSpec::default();
    if let Some(table) = top.table_opt("unknowns")? {
        let sec = Section::new(top.doc, table, Some("unknowns".into()));
        sec.check_keys(&["chucks", "spheres"], |_| None)?;
        for (key, slot) in [
            ("chucks", &mut spec.chucks_unknown),
            ("spheres", &mut spec.spheres_unknown),
        ] {
            *slot = match sec.str_opt(key)? {
                None | Some(("none", _)) => false,
                Some(("all", _)) => true,
                Some((other, span)) => {
                    return Err(sec.err(
                        IoErrorKind::Invalid,
                        span.start,
                        key,
                        format!("{other:?}: expected \"all\" or \"none\""),
                    ));
                }
            };
        }
    }
    for (k, &table) in top.tables("station")?.iter().enumerate() {
        let sec = Section::new(top.doc, table, Some(format!("station {}", k + 1)));
        sec.check_keys(&STATION_KEYS, |_| None)?;
        let name = match sec.str_opt("name")? {
            Some((n, _)) if !n.trim().is_empty() => n.to_string(),
            _ => return Err(sec.missing("name")),
        };
        let unknown = known_word(&sec, "frame")?;
        let given = STATION_KEYS[2..].iter().any(|key| sec.get(key).is_some());
        let world_from_station = if given {
            let v: Vec<f64> = STATION_KEYS[2..]
                .iter()
                .map(|key| sec.f64_or(key, 0.0))
                .collect::<Result<_, _>>()?;
            Some(Pose {
                rotation: rotation_from_vector_deg(&Vector3::new(v[3], v[4], v[5])),
                translation_mm: Vector3::new(v[0], v[1], v[2]),
            })
        } else {
            None
        };
        spec.stations.push(StationSpec {
            name,
            unknown,
            world_from_station,
        });
    }
    for (k, &table) in top.tables("socket")?.iter().enumerate() {
        let sec = Section::new(top.doc, table, Some(format!("socket {}", k + 1)));
        sec.check_keys(&SOCKET_KEYS, |_| None)?;
        let station = match sec.str_opt("station")? {
            Some((n, _)) => n.to_string(),
            None => return Err(sec.missing("station")),
        };
        let (id, span) = sec.f64_req("id")?;
        if !(id >= 0.0 && id.fract() == 0.0 && id < 1e9) {
            return Err(sec.err(
                IoErrorKind::Invalid,
                span.start,
                "id",
                format!("{id}: a socket id is an integer >= 0"),
            ));
        }
        let unknown = known_word(&sec, "position")?;
        let given = SOCKET_KEYS[3..].iter().any(|key| sec.get(key).is_some());
        let position_mm = if given {
            Some(Vector3::new(
                sec.f64_req("x_mm")?.0,
                sec.f64_req("y_mm")?.0,
                sec.f64_req("z_mm")?.0,
            ))
        } else if !unknown {
            return Err(sec.missing("x_mm"));
        } else {
            None
        };
        spec.sockets.push(SocketSpec {
            station,
            id: id as usize,
            unknown,
            position_mm,
        });
    }
    Ok(spec)
}

/// The `[[chuck]]` or `[[sphere]]` points: x, y, z required; an `id`, if given, must be the
/// table's 1-based position (ids are positions; the key only guards against reordering).
fn points(top: &Section, key: &str) -> Result<Vec<Vector3<f64>>, IoError> {
    let mut out = Vec::new();
    for (k, &table) in top.tables(key)?.iter().enumerate() {
        let sec = Section::new(top.doc, table, Some(format!("{key} {}", k + 1)));
        sec.check_keys(&POINT_KEYS, |_| None)?;
        if let Some((id, span)) = sec.f64_opt("id")?
            && id != (k + 1) as f64
        {
            return Err(sec.err(
                IoErrorKind::Invalid,
                span.start,
                "id",
                format!(
                    "is {id}, but this is [[{key}]] number {}: ids are 1-based and in file order",
                    k + 1
                ),
            ));
        }
        out.push(Vector3::new(
            sec.f64_req("x_mm")?.0,
            sec.f64_req("y_mm")?.0,
            sec.f64_req("z_mm")?.0,
        ));
    }
    Ok(out)
}

/// The fixture file as TOML that [`parse_fixture`] reads back exactly (bit for bit; -0 as 0).
pub fn fixture_to_toml(file: &FixtureFile) -> String {
    let mut out = String::from(
        "# kincal fixture: chucks in the world frame, spheres in the end-point frame (mm).\n",
    );
    for (what, frame, points) in [
        ("chuck", "world frame", &file.fixture.chucks_mm),
        ("sphere", "end-point frame", &file.fixture.spheres_mm),
    ] {
        for (k, p) in points.iter().enumerate() {
            out.push_str(&format!("\n[[{what}]] # {frame}\nid = {}\n", k + 1));
            for (key, v) in ["x_mm", "y_mm", "z_mm"].iter().zip(p.iter()) {
                out.push_str(&format!("{key} = {}\n", fmt_f64(*v)));
            }
        }
    }
    for bar in &file.fixture.bars {
        out.push_str(&format!(
            "\n[[bar]]\nname = {}\nreference_length_mm = {}\ntravel_mm = {}\n",
            quote(&bar.name),
            fmt_f64(bar.reference_length_mm),
            fmt_f64(bar.travel_mm)
        ));
    }
    let s = &file.sigmas;
    out.push_str("\n[sigma] # noise per kind of observation: the least-squares weights\n");
    for (key, v) in SIGMA_KEYS.iter().zip([
        s.ballbar_mm,
        s.position_mm,
        s.pose_position_mm,
        s.pose_orientation_deg,
        s.socket_mm,
    ]) {
        out.push_str(&format!("{key} = {}\n", fmt_f64(v)));
    }
    match &file.root_in_world {
        Some(root) => {
            out.push_str("\n[root_in_world] # world_from_root of a URDF robot\n");
            for (key, v) in POSE_KEYS.iter().zip(root.to_array()) {
                out.push_str(&format!("{key} = {}\n", fmt_f64(v)));
            }
        }
        None => out.push_str(ROOT_IN_WORLD_HINT),
    }
    stations_to_toml(&file.stations, &mut out);
    out
}

fn stations_to_toml(spec: &StationsSpec, out: &mut String) {
    let word = |all: bool| if all { "all" } else { "none" };
    if spec.chucks_unknown || spec.spheres_unknown {
        out.push_str(&format!(
            "\n[unknowns]\nchucks = \"{}\"\nspheres = \"{}\"\n",
            word(spec.chucks_unknown),
            word(spec.spheres_unknown)
        ));
    }
    let known = |u: bool| if u { "unknown" } else { "known" };
    for s in &spec.stations {
        out.push_str(&format!(
            "\n[[station]]\nname = {}\nframe = \"{}\"\n",
            quote(&s.name),
            known(s.unknown)
        ));
        if let Some(f) = &s.world_from_station {
            let w = crate::model::kinematics::rotation_vector(&f.rotation)
                / crate::model::kinematics::DEG;
            let v = [f.translation_mm, w];
            for (key, x) in STATION_KEYS[2..]
                .iter()
                .zip(v.iter().flat_map(|v| v.iter()))
            {
                out.push_str(&format!("{key} = {}\n", fmt_f64(*x)));
            }
        }
    }
    for s in &spec.sockets {
        out.push_str(&format!(
            "\n[[socket]]\nstation = {}\nid = {}\nposition = \"{}\"\n",
            quote(&s.station),
            s.id,
            known(s.unknown)
        ));
        if let Some(p) = &s.position_mm {
            for (key, x) in ["x_mm", "y_mm", "z_mm"].iter().zip(p.iter()) {
                out.push_str(&format!("{key} = {}\n", fmt_f64(*x)));
            }
        }
    }
}

/// What a fixture without a placement says about it: a URDF robot's base link would sit at the
/// world origin (chuck 1) without one. Commented out, for kincal's own models place their base
/// with their first link and refuse a `[root_in_world]`.
const ROOT_IN_WORLD_HINT: &str = "
# For a URDF robot: where its base link sits in this world frame (mm, deg; a link's
# Trans(x, y, z) Rz(alpha) Ry(beta) Rx(gamma)). Without it the base sits at the world origin,
# on chuck 1. kincal's own model TOML places its base with its first link ([[link]] 1) instead.
# The built-in PUMA 560's base, for example:
# [root_in_world]
# x_mm = -800.0
# z_mm = -200.0
";

/// Writes the fixture TOML atomically.
pub fn save_fixture(path: &Path, file: &FixtureFile) -> Result<(), IoError> {
    atomic::write_atomic(path, fixture_to_toml(file).as_bytes())
}
