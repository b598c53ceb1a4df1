//! A simulated calibration cell: a "true" robot made by perturbing the nominal one within
//! manufacturing tolerances, and a ball-bar whose readings carry the errors of a real set-up.
//!
//! Error model of one reading at a commanded configuration `q_cmd` (deg):
//! - the joints settle at `q_actual = q_cmd + repeatability noise`;
//! - the encoders log `q_logged = quantise(q_actual)` (this is what the data set holds);
//! - the links, behind the gears, sit at `q_link = q_actual + backlash + compliance`: the backlash
//!   is a fixed half-play per joint with the sign of the joint's last motion, and the optional
//!   compliance (an unmodelled error) deflects joints 2 and 3 in proportion to the gravity torque
//!   of a unit load at the wrist centre;
//! - the LVDT reads the true centre-to-centre length at `q_link` plus Gaussian noise.
//!
//! Every random draw comes from a `ChaCha8Rng` seeded by the caller, in a fixed order, so the same
//! seed gives the same bytes.

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::random::standard_normal;
use serde::Serialize;

use crate::cell::plan::{Plan, PointKind};
use crate::measure::fixture::Fixture;
use crate::measure::measurement::{Dataset, Observation, Reading};
use crate::model::kinematics::{Chain, Workspace, forward_kinematics};
use crate::model::{JointKind, JointParam, LinkParam, Model, ParamKind};

/// Mixed into a simulation's seed for the readings (`seed ^ READINGS_SEED_SALT`), so that the
/// perturbation ([`perturb`] with `seed`) and the noise draw from different streams.
pub const READINGS_SEED_SALT: u64 = 0x5eed_da7a;

/// Manufacturing tolerances: the standard deviation of each kind of parameter's error.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ToleranceModel {
    /// Link lengths x, y, z (mm). Default 0.5 mm.
    pub length_mm: f64,
    /// Link angles alpha, beta, gamma (deg). Default 0.05 deg.
    pub angle_deg: f64,
    /// Encoder zero offsets (deg; mm for prismatic joints). Default 0.05.
    pub encoder_offset: f64,
    /// Encoder scales (unitless, about 1). Default 5e-4.
    pub scale: f64,
}

impl Default for ToleranceModel {
    fn default() -> Self {
        ToleranceModel {
            length_mm: 0.5,
            angle_deg: 0.05,
            encoder_offset: 0.05,
            scale: 5e-4,
        }
    }
}

impl ToleranceModel {
    /// Every tolerance finite, not negative and physically plausible (lengths up to 1 m, angles
    /// and offsets up to 90 deg, scales up to 0.5), so that [`perturb`] gives a valid model.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v, max) in [
            ("length_mm", self.length_mm, 1000.0),
            ("angle_deg", self.angle_deg, 90.0),
            ("encoder_offset", self.encoder_offset, 90.0),
            ("scale", self.scale, 0.5),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(format!("{name} = {v} is outside [0, {max}]"));
            }
        }
        Ok(())
    }
}

/// The "true" robot: every parameter of `nominal` plus a Gaussian error with the tolerance of
/// its kind (all of them, fixed or not: the real robot does not know the mask).
pub fn perturb(nominal: &Model, tol: &ToleranceModel, seed: u64) -> Model {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let params: Vec<f64> = (0..nominal.n_params())
        .map(|i| {
            let sigma = match nominal.kind(i) {
                ParamKind::Link { which, .. } => match which {
                    LinkParam::X | LinkParam::Y | LinkParam::Z => tol.length_mm,
                    _ => tol.angle_deg,
                },
                ParamKind::Joint { which, .. } => match which {
                    JointParam::Offset => tol.encoder_offset,
                    JointParam::Scale => tol.scale,
                },
            };
            nominal.params()[i] + sigma * standard_normal(&mut rng)
        })
        .collect();
    let mut truth = nominal
        .with_params(&params)
        .expect("perturbations within ToleranceModel::validate keep a valid model");
    truth.set_name(format!("{} (perturbed, seed {seed})", nominal.name()));
    truth
}

/// Measurement and robot errors; each component can be switched off by setting it to zero
/// (`None` for the compliance).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct NoiseModel {
    /// LVDT noise (mm, standard deviation). Default 0.02 mm.
    pub lvdt_mm: f64,
    /// Joint repeatability (deg, standard deviation): the actual joint angle about the commanded
    /// one. The encoders see it, so it moves the data, not the error. Default 0.02 deg.
    pub repeatability_deg: f64,
    /// Gear backlash half-play per joint (deg): the link lags the encoder by this much against
    /// the direction of the joint's last motion. Default 0.004 deg.
    pub backlash_deg: f64,
    /// Encoder resolution (counts per degree); 0 means no quantisation. Default 200.
    pub counts_per_deg: f64,
    /// Unmodelled error: joints 2 and 3 deflect by this many degrees per unit gravity torque,
    /// the torque being that of a 1 N load at the wrist centre (N mm). `None` by default.
    pub compliance_deg_per_nmm: Option<f64>,
}

impl Default for NoiseModel {
    fn default() -> Self {
        NoiseModel {
            lvdt_mm: 0.02,
            repeatability_deg: 0.02,
            backlash_deg: 0.004,
            counts_per_deg: 200.0,
            compliance_deg_per_nmm: None,
        }
    }
}

impl NoiseModel {
    /// No error at all: readings are exact lengths of the true robot at the logged joints.
    pub fn none() -> NoiseModel {
        NoiseModel {
            lvdt_mm: 0.0,
            repeatability_deg: 0.0,
            backlash_deg: 0.0,
            counts_per_deg: 0.0,
            compliance_deg_per_nmm: None,
        }
    }

    /// Checks that every component is finite and not negative.
    pub fn validate(&self) -> Result<(), String> {
        let all = [
            ("lvdt_mm", self.lvdt_mm),
            ("repeatability_deg", self.repeatability_deg),
            ("backlash_deg", self.backlash_deg),
            ("counts_per_deg", self.counts_per_deg),
            (
                "compliance_deg_per_nmm",
                self.compliance_deg_per_nmm.unwrap_or(0.0),
            ),
        ];
        for (name, v) in all {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(format!("{name} must be finite and >= 0, got {v}"));
            }
        }
        Ok(())
    }
}

/// Why a simulation cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimulateError {
    #[error("invalid noise model: {0}")]
    Noise(String),
    #[error("plan point {index}: {message}")]
    Plan { index: usize, message: String },
}

/// A simulated run of a plan.
#[derive(Clone, Debug, PartialEq)]
pub struct SimulatedRun {
    /// The ball-bar readings at the data points inside the bar's travel, with the logged joint
    /// readings; `pose_id` is the plan point index. Extra columns: `shell_radius_mm`,
    /// `latitude_deg`, `longitude_deg` and the commanded joints `q1_cmd_deg` ...
    pub data: Dataset,
    /// Plan indices of the data points whose true length fell outside the bar's travel (the
    /// device refuses them, so they are not in `data`).
    pub out_of_travel: Vec<usize>,
}

/// State of the simulated robot between readings.
struct Robot<'a> {
    truth: &'a Model,
    chain: Chain,
    ws: Workspace,
    noise: NoiseModel,
    /// Sign of each joint's last motion (+1 or -1).
    last_motion: Vec<f64>,
    last_cmd: Option<Vec<f64>>,
}

impl<'a> Robot<'a> {
    fn new(truth: &'a Model, noise: NoiseModel) -> Robot<'a> {
        let chain = Chain::new(truth);
        let ws = Workspace::new(&chain);
        Robot {
            truth,
            chain,
            ws,
            noise,
            last_motion: vec![1.0; truth.n_readings()],
            last_cmd: None,
        }
    }

    /// Commands a move to `q_cmd` (updating the approach directions).
    fn move_to(&mut self, q_cmd: &[f64]) {
        if let Some(prev) = &self.last_cmd {
            for j in 0..q_cmd.len() {
                let d = q_cmd[j] - prev[j];
                if d != 0.0 {
                    self.last_motion[j] = d.signum();
                }
            }
        }
        self.last_cmd = Some(q_cmd.to_vec());
    }

    /// Takes a reading at the current commanded configuration: (logged joints, true length).
    fn read(
        &mut self,
        rng: &mut ChaCha8Rng,
        q_cmd: &[f64],
        chuck: &Vector3<f64>,
        sphere: &Vector3<f64>,
    ) -> (Vec<f64>, f64) {
        let n = q_cmd.len();
        let mut logged = vec![0.0; n];
        let mut link = vec![0.0; n];
        for j in 0..n {
            let revolute =
                self.truth.joints()[self.truth.actuated()[j]].kind == JointKind::Revolute;
            // Repeatability and backlash are angles: prismatic joints (mm) take neither.
            let repeat = if revolute {
                self.noise.repeatability_deg
            } else {
                0.0
            };
            let actual = q_cmd[j] + repeat * standard_normal(rng);
            logged[j] = if self.noise.counts_per_deg > 0.0 && revolute {
                (actual * self.noise.counts_per_deg).round() / self.noise.counts_per_deg
            } else {
                actual
            };
            // The link lags behind the motor against the last motion.
            let backlash = if revolute {
                self.noise.backlash_deg
            } else {
                0.0
            };
            link[j] = actual - backlash * self.last_motion[j];
        }
        if let Some(k) = self.noise.compliance_deg_per_nmm {
            forward_kinematics(&self.chain, &mut self.ws, &link);
            let wrist = self.ws.joint_origin_world_mm(n - 1);
            for j in [1usize, 2] {
                if j >= n {
                    continue;
                }
                // Torque of a 1 N downward load at the wrist about joint j's axis (N mm).
                let r = wrist - self.ws.joint_origin_world_mm(j);
                let torque = self.ws.joint_axis_world(j).dot(&r.cross(&-Vector3::z()));
                link[j] += k * torque;
            }
        }
        let p = forward_kinematics(&self.chain, &mut self.ws, &link).transform_point(sphere);
        let length = (p - chuck).norm() + self.noise.lvdt_mm * standard_normal(rng);
        (logged, length)
    }
}

fn joint_column_names(model: &Model, suffix: &str) -> Vec<String> {
    model
        .reading_joints()
        .enumerate()
        .map(|(j, joint)| format!("q{}_{suffix}{}", j + 1, joint.kind.unit()))
        .collect()
}

/// Runs `plan` on the true robot `truth` with the set-up `fixture`: the robot visits every point
/// (data and via, for the backlash follows the motion), and takes one ball-bar reading at each
/// data point.
pub fn simulate(
    truth: &Model,
    fixture: &Fixture,
    plan: &Plan,
    noise: &NoiseModel,
    seed: u64,
) -> Result<SimulatedRun, SimulateError> {
    noise.validate().map_err(SimulateError::Noise)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut robot = Robot::new(truth, *noise);
    let n = truth.n_readings();
    let mut data = Dataset::new(n);
    data.extra_names = vec![
        "shell_radius_mm".into(),
        "latitude_deg".into(),
        "longitude_deg".into(),
    ];
    data.extra_names.extend(joint_column_names(truth, "cmd_"));
    let mut out_of_travel = Vec::new();
    for (index, p) in plan.points.iter().enumerate() {
        let bad = |message: String| SimulateError::Plan { index, message };
        if p.q.len() != n {
            return Err(bad(format!(
                "{} joint values, the model has {n}",
                p.q.len()
            )));
        }
        if p.chuck >= fixture.chucks_mm.len()
            || p.sphere >= fixture.spheres_mm.len()
            || p.bar >= fixture.bars.len()
        {
            return Err(bad("chuck, sphere or bar outside the fixture".into()));
        }
        robot.move_to(&p.q);
        if p.kind != PointKind::Data {
            continue;
        }
        let chuck = fixture.chucks_mm[p.chuck];
        let sphere = fixture.spheres_mm[p.sphere];
        let (logged, length_mm) = robot.read(&mut rng, &p.q, &chuck, &sphere);
        if !fixture.bars[p.bar].in_travel(length_mm) {
            out_of_travel.push(index);
            continue;
        }
        let mut extra = vec![
            p.shell_radius_mm.to_string(),
            p.latitude_deg.to_string(),
            p.longitude_deg.to_string(),
        ];
        extra.extend(p.q.iter().map(|v| v.to_string()));
        data.push_with_extra(
            &logged,
            Reading {
                pose_id: index as u64,
                observation: Observation::BallBar {
                    chuck: p.chuck,
                    sphere: p.sphere,
                    bar: p.bar,
                    length_mm,
                },
            },
            &extra,
        );
    }
    Ok(SimulatedRun {
        data,
        out_of_travel,
    })
}

/// `n` ball-bar readings at random configurations inside the joint limits, pairings taken
/// round-robin over every chuck and sphere (chuck-major), bar `bar`, without files and without a
/// travel check (the lengths are whatever the configurations give): a data set of any size for
/// benchmarks and solver tests. The approach direction of each joint is drawn at random.
pub fn random_ballbar_dataset(
    truth: &Model,
    fixture: &Fixture,
    bar: usize,
    n: usize,
    noise: &NoiseModel,
    seed: u64,
) -> Result<Dataset, SimulateError> {
    noise.validate().map_err(SimulateError::Noise)?;
    if bar >= fixture.bars.len() || fixture.chucks_mm.is_empty() || fixture.spheres_mm.is_empty() {
        return Err(SimulateError::Plan {
            index: 0,
            message: "the fixture needs a chuck, a sphere and the bar".into(),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut robot = Robot::new(truth, *noise);
    let nj = truth.n_readings();
    let mut data = Dataset::new(nj);
    let (nc, ns) = (fixture.chucks_mm.len(), fixture.spheres_mm.len());
    let mut q = vec![0.0; nj];
    for i in 0..n {
        for (j, joint) in truth.reading_joints().enumerate() {
            let (lo, hi) = joint.finite_limits();
            q[j] = rng.random_range(lo..=hi);
            robot.last_motion[j] = if rng.random_range(0.0..1.0) < 0.5 {
                -1.0
            } else {
                1.0
            };
        }
        let (chuck, sphere) = ((i / ns) % nc, i % ns);
        let (logged, length_mm) = robot.read(
            &mut rng,
            &q,
            &fixture.chucks_mm[chuck],
            &fixture.spheres_mm[sphere],
        );
        data.push(
            &logged,
            Reading {
                pose_id: i as u64,
                observation: Observation::BallBar {
                    chuck,
                    sphere,
                    bar,
                    length_mm,
                },
            },
        );
    }
    Ok(data)
}

/// How many of `data`'s ball-bar readings lie outside their bar's travel.
pub fn readings_outside_travel(data: &Dataset, fixture: &Fixture) -> usize {
    data.readings()
        .iter()
        .filter(|r| match r.observation {
            Observation::BallBar { bar, length_mm, .. } => !fixture.bars[bar].in_travel(length_mm),
            _ => false,
        })
        .count()
}

/// The `n` largest length errors of `truth` against `nominal`: (name, unit, truth - nominal in
/// mm), largest first; the figures a reader can judge at a glance.
pub fn largest_length_deviations(
    nominal: &Model,
    truth: &Model,
    n: usize,
) -> Vec<(String, String, f64)> {
    let mut dev: Vec<(String, String, f64)> = (0..nominal.n_params())
        .map(|i| {
            (
                nominal.param_name(i),
                nominal.param_unit(i).to_string(),
                truth.params()[i] - nominal.params()[i],
            )
        })
        .collect();
    dev.sort_by(|a, b| b.2.abs().total_cmp(&a.2.abs()));
    dev.retain(|d| d.1 == "mm");
    dev.truncate(n);
    dev
}
