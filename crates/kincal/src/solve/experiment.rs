//! What an experiment's data and set-up alone limit, read without evaluating the model: one
//! chuck or sphere, collinear chucks or spheres, a joint that never moved, too few readings. The
//! identifiability analysis and the solver's verdict both read [`experiment_limits`].

/// A joint whose readings span less than this (deg for revolute, mm for prismatic joints) is
/// reported as barely moved: real excitation spans tens of degrees, encoder jitter a fraction of
/// one.
pub const MIN_JOINT_RANGE: f64 = 2.0;

use std::fmt;

use nalgebra::DMatrix;
use serde::Serialize;

use crate::measure::measurement::Observation;
use crate::measure::problem::Problem;
use crate::model::JointKind;

/// Something about an experiment (its data and set-up, read without any evaluation) that limits
/// what it can identify. [`analyze`] lists them in [`Identifiability::experiment`] and puts their
/// text in [`Identifiability::notes`]. Chucks, spheres and joints are numbered from 1 in the text
/// and in these fields, as a user counts them.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "issue", rename_all = "snake_case")]
pub enum ExperimentIssue {
    /// Fewer scalar residuals than unknowns: at most `residuals` of them can be identified.
    FewerResidualsThanParams {
        residuals: usize,
        params: usize,
        identifiable: usize,
    },
    /// Every reading was taken at one joint configuration.
    OneConfiguration { readings: usize },
    /// A joint's reading never changes (deg or mm): its scale acts as its offset.
    JointNeverMoved {
        joint: usize,
        value: f64,
        unit: String,
    },
    /// A joint's readings span less than [`MIN_JOINT_RANGE`] (deg or mm): what it shows is
    /// jitter, about the size of encoder noise, so its scale is fitted to noise.
    JointBarelyMoved {
        joint: usize,
        range: f64,
        unit: String,
    },
    /// All ball-bar readings use one chuck and one sphere.
    OnePairing { chuck: usize, sphere: usize },
    /// The chucks the ball-bar readings use are one point or lie on one line (`lost`: the world
    /// directions no bar length sees, 3 for one chuck, 1 for a line).
    CollinearChucks { chucks: Vec<usize>, lost: usize },
    /// The spheres the point readings use are one point or lie on one line (`lost`: tool
    /// directions no reading sees, 3 for one sphere, 1 for a line).
    CollinearSpheres { spheres: Vec<usize>, lost: usize },
    /// Ball-bar lengths of zero or below, which no bar can read (a wrong or empty column, a dead
    /// LVDT); `example_*` is the first of them. (Lengths merely outside the bar's travel are
    /// not flagged: simulated data at random configurations have them by design.)
    LengthsNotPositive {
        count: usize,
        total: usize,
        example_reading: crate::measure::measurement::ReadingRef,
        example_length_mm: f64,
    },
}

fn list_1based(ix: &[usize]) -> String {
    ix.iter()
        .map(|i| (i + 1).to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

impl fmt::Display for ExperimentIssue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ExperimentIssue::FewerResidualsThanParams {
                residuals,
                params,
                identifiable,
            } => write!(
                f,
                "fewer residuals ({residuals}) than parameters ({params}): at most {residuals} of \
                 the {identifiable} identifiable parameters can be determined; take more readings"
            ),
            ExperimentIssue::OneConfiguration { readings } => write!(
                f,
                "all readings ({readings}) at one configuration: the data see the robot in one \
                 posture only, so almost nothing about its joints can be identified; move the \
                 robot between readings"
            ),
            ExperimentIssue::JointNeverMoved { joint, value, unit } => write!(
                f,
                "joint {joint} never moved (q{joint} constant at {value} {unit}): its scale is \
                 not identifiable (it acts as J{joint}.offset), nor is its axis told apart from \
                 the neighbouring links; move joint {joint} over its range"
            ),
            ExperimentIssue::JointBarelyMoved { joint, range, unit } => write!(
                f,
                "joint {joint} barely moved (q{joint} spans {range:.3} {unit}, under \
                 {MIN_JOINT_RANGE} {unit}: jitter the size of encoder noise, not excitation): \
                 J{joint}.scale is fitted to noise; move joint {joint} over its range or fix \
                 J{joint}.scale"
            ),
            ExperimentIssue::OnePairing { chuck, sphere } => write!(
                f,
                "only one pairing (chuck {chuck}, sphere {sphere}): one distance cannot fix the \
                 world frame's rotation about the chuck nor the tool's about the sphere \
                 (at most 6 fewer parameters); use every chuck and every sphere"
            ),
            ExperimentIssue::CollinearChucks { chucks, lost } => {
                if chucks.len() == 1 || *lost == 3 {
                    write!(
                        f,
                        "only one chuck position (chuck {}): a rotation of the world frame about \
                         it changes no bar length ({lost} directions lost); use three chucks \
                         not on one line",
                        list_1based(chucks)
                    )
                } else {
                    write!(
                        f,
                        "chucks are collinear (chucks {}): a rotation of the world frame about \
                         their line changes no bar length (1 direction lost); use three chucks \
                         not on one line",
                        list_1based(chucks)
                    )
                }
            }
            ExperimentIssue::CollinearSpheres { spheres, lost } => {
                if spheres.len() == 1 || *lost == 3 {
                    write!(
                        f,
                        "only one sphere position (sphere {}): a rotation of the tool about it \
                         changes no reading ({lost} directions lost); use three spheres not on \
                         one line",
                        list_1based(spheres)
                    )
                } else {
                    write!(
                        f,
                        "spheres are collinear (spheres {}): a rotation of the tool about their \
                         line changes no reading (1 direction lost); use three spheres not on one \
                         line",
                        list_1based(spheres)
                    )
                }
            }
            ExperimentIssue::LengthsNotPositive {
                count,
                total,
                example_reading,
                example_length_mm,
            } => write!(
                f,
                "{count} of {total} ball-bar lengths are zero or negative ({example_reading}: \
                 {example_length_mm} mm), which no bar can read: the fit \
                 cannot match them; check the length column and its unit"
            ),
        }
    }
}

/// Affine dimension of a set of points (0: one point, 1: a line, 2 or more: a plane or space),
/// with a tolerance of `1e-9` of the set's extent (and at least 1e-9 mm).
fn affine_dimension(points: &[nalgebra::Vector3<f64>]) -> usize {
    let Some(first) = points.first() else {
        return 0;
    };
    let d: Vec<nalgebra::Vector3<f64>> = points.iter().map(|p| p - first).collect();
    let extent = d.iter().map(|v| v.norm()).fold(0.0, f64::max);
    let tol = 1e-9 * extent.max(1.0);
    if extent <= tol {
        return 0;
    }
    let m = DMatrix::from_fn(3, d.len(), |i, k| d[k][i]);
    crate::solve::bounded::singular_values(&m).map_or(0, |s| s.iter().filter(|&&s| s > tol).count())
}

/// Directions a set of points with this affine dimension cannot see as a rigid body: 3
/// rotations about one point, 1 rotation about a line, none otherwise.
fn rotations_lost(dimension: usize) -> usize {
    match dimension {
        0 => 3,
        1 => 1,
        _ => 0,
    }
}

/// What an experiment's data and set-up alone say about what it can identify.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ExperimentLimits {
    /// The issues found, in a fixed order.
    pub issues: Vec<ExperimentIssue>,
    /// The most this experiment can identify: [`Identifiability::max_identifiable`] less the
    /// world rotations the chucks do not fix (ball-bar data only), the tool rotations the spheres
    /// do not fix (no pose data), 5 per revolute joint that never moved (3 per prismatic), and at
    /// most the number of residuals. An upper bound: the rank can fall short of it for other
    /// reasons (too few or too similar configurations).
    pub max_identifiable: usize,
    /// The most data of this kind could identify with a complete set-up (three chucks and
    /// three spheres, not collinear) and every joint moving: [`Identifiability::max_identifiable`]
    /// less, for position-only data, the tool rotations its spheres cannot fix.
    pub kind_max_identifiable: usize,
}

/// Reads `problem`'s data and fixture for the experiment issues of [`ExperimentIssue`], without
/// evaluating the model. Indices outside the fixture are skipped (the analysis reports them).
pub fn experiment_limits(problem: &Problem) -> ExperimentLimits {
    let (model, fixture) = (problem.model, problem.fixture);
    let mut issues = Vec::new();
    let mut max = crate::model::structural::max_identifiable(model);
    if problem.identify_bar_offsets {
        max += bars_used(problem);
    }
    let full = max;
    // Two passes over the readings, side by side (the data may be 10^6 long).
    let nj = model.n_readings().min(problem.data.n_joints());
    let (used, ranges) = rayon::join(|| Usage::of(problem), || problem.data.joint_ranges(nj));

    // What the kind of data could identify at best.
    let mut kind_max = full;
    if !used.has_bar && !used.has_pose && used.has_position {
        let pts: Vec<_> = used
            .point_spheres
            .iter()
            .map(|&s| fixture.spheres_mm[s])
            .collect();
        kind_max -= rotations_lost(affine_dimension(&pts));
    }

    let m = problem.n_residuals();
    if !problem.data.is_empty() && m < problem.n_params() {
        issues.push(ExperimentIssue::FewerResidualsThanParams {
            residuals: m,
            params: problem.n_params(),
            identifiable: full,
        });
    }
    joint_motion_issues(problem, &ranges, &mut issues, &mut max);
    if used.pairings.len() == 1 && !used.has_position && !used.has_pose {
        let (chuck, sphere) = used.pairings[0];
        issues.push(ExperimentIssue::OnePairing {
            chuck: chuck + 1,
            sphere: sphere + 1,
        });
    }
    collinear_issues(problem, &used, &mut issues, &mut max);
    if let Some((reading, length_mm)) = used.example_not_positive {
        issues.push(ExperimentIssue::LengthsNotPositive {
            count: used.not_positive,
            total: problem
                .data
                .readings()
                .iter()
                .filter(|r| matches!(r.observation, Observation::BallBar { .. }))
                .count(),
            example_reading: problem.data.reading_ref(reading),
            example_length_mm: length_mm,
        });
    }
    ExperimentLimits {
        issues,
        max_identifiable: max.min(m),
        kind_max_identifiable: kind_max,
    }
}

/// Which chucks, spheres and pairings the readings use (ids ascending), and which kinds.
struct Usage {
    chucks: Vec<usize>,
    spheres: Vec<usize>,
    /// Spheres of position readings.
    point_spheres: Vec<usize>,
    /// (chuck, sphere) of ball-bar readings.
    pairings: Vec<(usize, usize)>,
    has_bar: bool,
    has_position: bool,
    has_pose: bool,
    /// Ball-bar lengths (mm) at or below 0, and the first: (reading, length).
    not_positive: usize,
    example_not_positive: Option<(usize, f64)>,
}

impl Usage {
    /// Flags indexed by id, in one pass over the readings.
    fn of(problem: &Problem) -> Usage {
        let fixture = problem.fixture;
        let (nc, ns) = (fixture.chucks_mm.len(), fixture.spheres_mm.len());
        let (mut chuck_used, mut sphere_used, mut point_used) =
            (vec![false; nc], vec![false; ns], vec![false; ns]);
        let mut pairing_used = vec![false; nc * ns];
        let (mut has_bar, mut has_position, mut has_pose) = (false, false, false);
        let (mut outside, mut example) = (0, None);
        for (i, r) in problem.data.readings().iter().enumerate() {
            match r.observation {
                Observation::BallBar {
                    chuck,
                    sphere,
                    length_mm,
                    ..
                } => {
                    has_bar = true;
                    if chuck < nc && sphere < ns {
                        chuck_used[chuck] = true;
                        sphere_used[sphere] = true;
                        pairing_used[chuck * ns + sphere] = true;
                    }
                    if length_mm <= 0.0 {
                        outside += 1;
                        example.get_or_insert((i, length_mm));
                    }
                }
                Observation::Position { sphere, .. } => {
                    has_position = true;
                    if sphere < ns {
                        sphere_used[sphere] = true;
                        point_used[sphere] = true;
                    }
                }
                Observation::Pose { .. } => has_pose = true,
                // A socket reading sees the ball as a position reading does (its target unknown).
                Observation::Socket { sphere, .. } => {
                    has_position = true;
                    if sphere < ns {
                        sphere_used[sphere] = true;
                        point_used[sphere] = true;
                    }
                }
                Observation::Distance { .. } | Observation::Prior { .. } => {}
            }
        }
        let ids = |used: &[bool]| -> Vec<usize> { (0..used.len()).filter(|&k| used[k]).collect() };
        Usage {
            chucks: ids(&chuck_used),
            spheres: ids(&sphere_used),
            point_spheres: ids(&point_used),
            pairings: ids(&pairing_used)
                .into_iter()
                .map(|k| (k / ns, k % ns))
                .collect(),
            has_bar,
            has_position,
            has_pose,
            not_positive: outside,
            example_not_positive: example,
        }
    }
}

/// One configuration only, or joints that never (or barely) move (`ranges`: the readings' lowest
/// and highest value of each joint); a joint that never moves takes its parameters off `max`.
fn joint_motion_issues(
    problem: &Problem,
    ranges: &[(f64, f64)],
    issues: &mut Vec<ExperimentIssue>,
    max: &mut usize,
) {
    let (model, data) = (problem.model, problem.data);
    let n = data.len();
    let nj = ranges.len();
    let reading_joints: Vec<&crate::model::Joint> = model.reading_joints().collect();
    let (lo, hi): (Vec<f64>, Vec<f64>) = ranges.iter().copied().unzip();
    let one_config = n > 1 && (0..nj).all(|j| lo[j] == hi[j]);
    if one_config {
        issues.push(ExperimentIssue::OneConfiguration { readings: n });
    } else if n > 1 {
        for j in 0..nj {
            let (q0, lo, hi) = (data.q(0)[j], lo[j], hi[j]);
            if hi - lo <= 1e-9 * hi.abs().max(1.0) {
                let kind = reading_joints[j].kind;
                issues.push(ExperimentIssue::JointNeverMoved {
                    joint: j + 1,
                    value: q0,
                    unit: kind.unit().to_string(),
                });
                *max = max.saturating_sub(match kind {
                    JointKind::Revolute => 5,
                    JointKind::Prismatic => 3,
                });
            } else if hi - lo < MIN_JOINT_RANGE {
                issues.push(ExperimentIssue::JointBarelyMoved {
                    joint: j + 1,
                    range: hi - lo,
                    unit: reading_joints[j].kind.unit().to_string(),
                });
            }
        }
    }
}

/// Chucks (ball-bar data alone) or spheres (no pose data) on a line or at a point: the
/// rotations about it are lost, and taken off `max`.
fn collinear_issues(
    problem: &Problem,
    used: &Usage,
    issues: &mut Vec<ExperimentIssue>,
    max: &mut usize,
) {
    let fixture = problem.fixture;
    if used.has_bar && !used.has_position && !used.has_pose {
        let pts: Vec<_> = used.chucks.iter().map(|&c| fixture.chucks_mm[c]).collect();
        let lost = rotations_lost(affine_dimension(&pts));
        if lost > 0 {
            issues.push(ExperimentIssue::CollinearChucks {
                chucks: used.chucks.clone(),
                lost,
            });
            *max = max.saturating_sub(lost);
        }
    }
    if (used.has_bar || used.has_position) && !used.has_pose {
        let pts: Vec<_> = used
            .spheres
            .iter()
            .map(|&s| fixture.spheres_mm[s])
            .collect();
        let lost = rotations_lost(affine_dimension(&pts));
        if lost > 0 {
            issues.push(ExperimentIssue::CollinearSpheres {
                spheres: used.spheres.clone(),
                lost,
            });
            *max = max.saturating_sub(lost);
        }
    }
}

/// Number of ball-bars referenced by the data's ball-bar readings (each adds an identifiable
/// offset when offsets are estimated).
pub(crate) fn bars_used(problem: &Problem) -> usize {
    let mut used = vec![false; problem.fixture.bars.len()];
    for r in problem.data.readings() {
        if let Observation::BallBar { bar, .. } = r.observation
            && bar < used.len()
        {
            used[bar] = true;
        }
    }
    used.iter().filter(|&&u| u).count()
}
