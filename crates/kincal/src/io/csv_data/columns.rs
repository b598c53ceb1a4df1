//! The measurement CSV's column names: what each header name means, which columns each kind of
//! row needs, and the label of each column in messages.

use crate::measure::measurement::ObservationKind;
use crate::model::JointKind;

/// A known non-joint column (joint columns are kept apart, in `Layout::joints`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(in crate::io) enum Col {
    Kind,
    Pose,
    Chuck,
    Sphere,
    Bar,
    Length,
    X,
    Y,
    Z,
    Rx,
    Ry,
    Rz,
    Station,
    Socket,
    SocketB,
    SigmaMm,
}

/// A header name's meaning: a known column, a unit mistake (the message), or an extra column.
pub(in crate::io) enum Class {
    Known(Col),
    /// A joint reading (0-based joint) and the unit its suffix gave (`None` for a bare `q1`).
    Joint(usize, Option<JointKind>),
    WrongUnit(String),
    Extra,
}

pub(in crate::io) fn classify(raw: &str) -> Class {
    let name = raw.trim().to_ascii_lowercase();
    let known = match name.as_str() {
        "kind" => Some(Col::Kind),
        "pose" => Some(Col::Pose),
        "chuck" => Some(Col::Chuck),
        "sphere" => Some(Col::Sphere),
        "bar" => Some(Col::Bar),
        "length_mm" => Some(Col::Length),
        "x_mm" => Some(Col::X),
        "y_mm" => Some(Col::Y),
        "z_mm" => Some(Col::Z),
        "rx_deg" => Some(Col::Rx),
        "ry_deg" => Some(Col::Ry),
        "rz_deg" => Some(Col::Rz),
        "station" => Some(Col::Station),
        "socket" => Some(Col::Socket),
        "socket_b" => Some(Col::SocketB),
        "sigma_mm" => Some(Col::SigmaMm),
        _ => None,
    };
    if let Some(c) = known {
        return Class::Known(c);
    }
    for base in ["length", "x", "y", "z"] {
        for unit in ["m", "cm", "in"] {
            if name == format!("{base}_{unit}") {
                return Class::WrongUnit(format!(
                    "kincal expects mm: name the column {base}_mm and give the values in mm"
                ));
            }
        }
    }
    for base in ["rx", "ry", "rz"] {
        if name == format!("{base}_rad") {
            return Class::WrongUnit(format!(
                "kincal expects degrees: name the column {base}_deg and give the values in deg"
            ));
        }
    }
    if let Some(rest) = name.strip_prefix('q') {
        let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
        if digits > 0 {
            let (num, unit) = rest.split_at(digits);
            if let Ok(k) = num.parse::<usize>()
                && k >= 1
            {
                match unit {
                    "" => return Class::Joint(k - 1, None),
                    "_deg" => return Class::Joint(k - 1, Some(JointKind::Revolute)),
                    "_mm" => return Class::Joint(k - 1, Some(JointKind::Prismatic)),
                    "_rad" => {
                        return Class::WrongUnit(format!(
                            "kincal expects revolute joint readings in degrees: name the column q{k}_deg (or q{k}) and give the values in deg"
                        ));
                    }
                    _ => {}
                }
            }
        }
    }
    Class::Extra
}

/// Number of [`Col`] variants.
pub(super) const N_COLS: usize = 16;

pub(in crate::io) fn kind_word(kind: ObservationKind) -> &'static str {
    match kind {
        ObservationKind::BallBar => "ballbar",
        ObservationKind::Position => "position",
        ObservationKind::Pose => "pose",
        ObservationKind::Socket => "socket",
        ObservationKind::Distance => "distance",
        ObservationKind::Prior => "prior",
    }
}

/// Columns each kind of row needs.
pub(super) fn required(kind: ObservationKind) -> &'static [Col] {
    match kind {
        ObservationKind::BallBar => &[Col::Chuck, Col::Sphere, Col::Length],
        ObservationKind::Position => &[Col::X, Col::Y, Col::Z],
        ObservationKind::Pose => &[Col::X, Col::Y, Col::Z, Col::Rx, Col::Ry, Col::Rz],
        ObservationKind::Socket => &[Col::Socket],
        ObservationKind::Distance => &[Col::Socket, Col::SocketB, Col::Length, Col::SigmaMm],
        // Priors come from the set-up, not from data files.
        ObservationKind::Prior => &[],
    }
}

pub(super) fn col_label(c: Col) -> &'static str {
    match c {
        Col::Kind => "kind",
        Col::Pose => "pose",
        Col::Chuck => "chuck",
        Col::Sphere => "sphere",
        Col::Bar => "bar",
        Col::Length => "length_mm",
        Col::X => "x_mm",
        Col::Y => "y_mm",
        Col::Z => "z_mm",
        Col::Rx => "rx_deg",
        Col::Ry => "ry_deg",
        Col::Rz => "rz_deg",
        Col::Station => "station",
        Col::Socket => "socket",
        Col::SocketB => "socket_b",
        Col::SigmaMm => "sigma_mm",
    }
}
