//! What data with unknown stations and fixture points can never see, and the convention that
//! fixes it.
//!
//! Readings that only relate the robot to unknown frames and points (every chuck unknown,
//! every station frame unknown, every socket unknown) cannot see where the world is: moving
//! the robot's base and every unknown frame and point by one rigid motion changes no residual.
//! That is 6 directions of the unknowns, whatever the experiment. They are fixed by holding,
//! at their start values:
//! - ball-bar data with every chuck unknown: the paper's convention, chuck 1 at the origin
//!   (x, y, z), chuck 2 on the x axis (y, z), chuck 3 in the xy plane (z);
//! - else, positions in an unknown station: that station's frame (the world is that station);
//! - else (sockets): the robot's base link `L1` (the world is the robot's base).

use serde::Serialize;

use crate::measure::measurement::Observation;
use crate::measure::problem::Problem;

/// A set of directions the data cannot see and how it is fixed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Gauge {
    /// What is unseen (`"the world frame"`).
    pub what: String,
    /// How many directions (6 for a frame).
    pub dimension: usize,
    /// Why the data cannot see it.
    pub reason: String,
    /// The convention that fixes it.
    pub convention: String,
    /// The unknowns held at their start values by the convention.
    pub fixed: Vec<String>,
}

/// The world-frame gauge of `problem`, if its data leave it free.
pub fn world_gauge(problem: &Problem) -> Option<Gauge> {
    let st = problem.stations?;
    let data = problem.data;
    let mut robot_readings = 0;
    let mut anchored = false;
    let mut ballbar = false;
    let mut position_station = None;
    for (i, r) in data.readings().iter().enumerate() {
        let s = data.station(i);
        let frame_known = !st.stations().get(s).is_some_and(|x| x.unknown);
        match r.observation {
            Observation::BallBar { chuck, .. } => {
                robot_readings += 1;
                ballbar = true;
                anchored |= frame_known && !st.chuck_unknown(chuck);
            }
            Observation::Position { .. } => {
                robot_readings += 1;
                anchored |= frame_known;
                position_station.get_or_insert(s);
            }
            Observation::Pose { .. } => {
                robot_readings += 1;
                anchored = true;
            }
            Observation::Socket { socket, .. } => {
                robot_readings += 1;
                let known = st
                    .socket_index(s, socket)
                    .is_some_and(|k| !st.sockets()[k].unknown);
                anchored |= frame_known && known;
            }
            Observation::Distance { .. } | Observation::Prior { .. } => {}
        }
    }
    if anchored || robot_readings == 0 {
        return None;
    }
    let names = problem.unknowns();
    let have = |n: &str| names.find(n).is_some();
    let all = |v: Vec<String>| v.iter().all(|n| have(n)).then_some(v);
    let chuck_names = [
        (1, "x_mm"),
        (1, "y_mm"),
        (1, "z_mm"),
        (2, "y_mm"),
        (2, "z_mm"),
        (3, "z_mm"),
    ]
    .iter()
    .map(|(c, a)| format!("chuck{c}.{a}"))
    .collect::<Vec<_>>();
    let (reason, convention, fixed) = if let Some(f) = ballbar.then(|| all(chuck_names)).flatten() {
        (
            "every chuck is unknown: ball-bar lengths do not change when the robot and the chucks move together",
            "chuck 1 at the origin, chuck 2 on the x axis, chuck 3 in the xy plane (held at their start values)",
            f,
        )
    } else if let Some(f) = position_station.and_then(|s| {
        let n = &st.stations()[s].name;
        all(crate::measure::stations::AXIS_NAMES
            .iter()
            .map(|a| format!("station.{n}.{a}"))
            .collect())
    }) {
        (
            "every station frame is unknown: positions do not change when the robot and the stations move together",
            "the world is the first station's frame (held at its start value)",
            f,
        )
    } else if let Some(f) = all(["x", "y", "z", "alpha", "beta", "gamma"]
        .iter()
        .map(|a| format!("L1.{a}"))
        .collect())
    {
        (
            "every socket is unknown: a seated ball does not move when the robot and the sockets move together",
            "the world is the robot's base: L1 held at its start value",
            f,
        )
    } else {
        return None;
    };
    Some(Gauge {
        what: "the world frame".into(),
        dimension: 6,
        reason: reason.into(),
        convention: convention.into(),
        fixed,
    })
}
