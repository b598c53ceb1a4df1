//! The MUKCa socket tool's recordings (Franka Panda, github.com/platonics-delft/
//! kinematics_calibration): one folder per placement of the tool, `hole_K.csv` the joint
//! readings (rad, no header, one configuration a row) with the ball seated in socket `K`.
//!
//! Each folder becomes a station (named after the folder; `parent/folder` where two folders
//! share a name) whose frame is the robot's base frame (known) and whose sockets are unknown;
//! each reading a `socket` row; and each placement with sockets 0 and 1 one `distance` row of
//! the tool's socket spacing.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::fixture_toml::FixtureFile;
use super::{IoError, IoErrorKind, read_text};
use crate::measure::fixture::Fixture;
use crate::measure::measurement::{Dataset, Observation, Reading};
use crate::measure::residual::NoiseSigmas;
use crate::measure::stations::{SocketSpec, StationSpec, StationsSpec};

/// What the import assumes of the tool.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MukcaOptions {
    /// Centre-to-centre distance of sockets 0 and 1 (mm). Default 50 (the printed tool).
    pub socket_distance_mm: f64,
    /// Its sigma (mm). Default 0.1 (upstream: a caliper found the print within about 0.1 mm).
    pub socket_distance_sigma_mm: f64,
    /// Sigma of a seated ball's centre per axis (mm): seating play plus the arm's
    /// repeatability. Default 0.2.
    pub socket_sigma_mm: f64,
}

impl Default for MukcaOptions {
    fn default() -> Self {
        MukcaOptions {
            socket_distance_mm: 50.0,
            socket_distance_sigma_mm: 0.1,
            socket_sigma_mm: 0.2,
        }
    }
}

/// The data and the set-up of an import.
#[derive(Clone, Debug, PartialEq)]
pub struct MukcaImport {
    pub data: Dataset,
    /// One sphere (the ball: the tip link's origin), the stations and their unknown sockets.
    pub fixture: FixtureFile,
}

/// Socket id of a `hole_K.csv` file name.
fn socket_of(name: &str) -> Option<usize> {
    name.strip_prefix("hole_")?
        .strip_suffix(".csv")?
        .parse()
        .ok()
}

fn station_names(folders: &[PathBuf]) -> Vec<String> {
    let last = |p: &Path, k: usize| -> String {
        let parts: Vec<String> = p
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .filter(|c| c != "." && !c.is_empty())
            .collect();
        parts[parts.len().saturating_sub(k)..].join("/")
    };
    let short: Vec<String> = folders.iter().map(|f| last(f, 1)).collect();
    folders
        .iter()
        .enumerate()
        .map(|(i, f)| {
            if short.iter().filter(|s| **s == short[i]).count() > 1 {
                last(f, 2)
            } else {
                short[i].clone()
            }
        })
        .collect()
}

/// Reads the placements `folders` of a robot with `n_joints` joints.
pub fn import_mukca(
    folders: &[PathBuf],
    n_joints: usize,
    options: &MukcaOptions,
) -> Result<MukcaImport, IoError> {
    let names = station_names(folders);
    let mut data = Dataset::new(n_joints);
    let mut spec = StationsSpec::default();
    let mut pose_id = 0u64;
    for (folder, station) in folders.iter().zip(&names) {
        let entries = std::fs::read_dir(folder).map_err(|e| IoError::os(folder, "listing", &e))?;
        let mut files: Vec<(usize, PathBuf)> = entries
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                socket_of(&name).map(|k| (k, e.path()))
            })
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(IoError::new(
                IoErrorKind::Missing,
                folder,
                "no hole_K.csv files (joint readings in rad, one configuration a row)",
            ));
        }
        spec.stations.push(StationSpec {
            name: station.clone(),
            unknown: false,
            world_from_station: None,
        });
        for (socket, path) in &files {
            let text = read_text(path)?;
            for (k, line) in text.lines().enumerate() {
                let line = line.trim();
                if line.is_empty() || line.starts_with('#') {
                    continue;
                }
                let q: Vec<f64> = line
                    .split(',')
                    .map(|c| c.trim().parse::<f64>().map(f64::to_degrees))
                    .collect::<Result<_, _>>()
                    .ok()
                    .filter(|q: &Vec<f64>| q.len() == n_joints && q.iter().all(|v| v.is_finite()))
                    .ok_or_else(|| {
                        IoError::new(
                            IoErrorKind::Invalid,
                            path,
                            format!(
                                "expected {n_joints} finite joint angles (rad), comma-separated"
                            ),
                        )
                        .at_line(k + 1)
                    })?;
                let observation = Observation::Socket {
                    sphere: 0,
                    socket: *socket,
                };
                data.push_at_station(
                    &q,
                    Reading {
                        pose_id,
                        observation,
                    },
                    station,
                );
                pose_id += 1;
            }
            spec.sockets.push(SocketSpec {
                station: station.clone(),
                id: *socket,
                unknown: true,
                position_mm: None,
            });
        }
        let has = |id| files.iter().any(|(k, _)| *k == id);
        if has(0) && has(1) {
            let observation = Observation::Distance {
                a: 0,
                b: 1,
                length_mm: options.socket_distance_mm,
                sigma_mm: options.socket_distance_sigma_mm,
            };
            data.push_at_station(
                &vec![0.0; n_joints],
                Reading {
                    pose_id,
                    observation,
                },
                station,
            );
            pose_id += 1;
        }
    }
    let fixture = FixtureFile {
        fixture: Fixture {
            chucks_mm: Vec::new(),
            spheres_mm: vec![Vector3::zeros()],
            bars: Vec::new(),
        },
        sigmas: NoiseSigmas {
            socket_mm: options.socket_sigma_mm,
            ..NoiseSigmas::default()
        },
        root_in_world: None,
        stations: spec,
    };
    Ok(MukcaImport { data, fixture })
}
