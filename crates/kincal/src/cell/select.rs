//! Fewer readings: choose the data points of a candidate plan (the shell grid) that identify the
//! robot best, by the exchange algorithm of [`crate::cell::exchange`], and connect them into a
//! plan the robot can run ([`crate::cell::plan::reconnect`]).
//!
//! The candidates' rows are the weighted identification Jacobian at the nominal model over the
//! free set the identifiability analysis chooses for the whole pool, each column divided by its
//! RMS over the pool (so that a reading adds about 1 to each diagonal entry of the information;
//! the D criterion does not depend on this, A and E do). Readings keep the candidate plan's order
//! (pairing by pairing, serpentine on each shell), which is already a short path; a pairing is one
//! bar mounting, and `max_pairings` caps how many the plan uses.

use nalgebra::DMatrix;
use serde::Serialize;

use crate::cell::exchange::{self, CandidateRows, Criterion, ExchangeOptions, Selection};
use crate::cell::plan::{self, Plan, PlanOptions, ReconnectReport};
use crate::cell::predict::{self, PredictError, Region};
use crate::cell::simulate::{self, NoiseModel, SimulateError};
use crate::measure::fixture::Fixture;
use crate::measure::problem::Problem;
use crate::measure::residual::NoiseSigmas;
use crate::model::Model;
use crate::model::kinematics::{Workspace, forward_kinematics, point_param_jacobian};
use crate::solve::calibration::{WorkflowOptions, calibrate_with_report};
use crate::solve::identifiability::{self, IdentifiabilityOptions};
use crate::solve::validate::endpoint_position_errors;

/// The joint noise a selection assumes unless told ([`SelectOptions::joint_noise_deg`], deg,
/// 1 sigma): the servo repeatability of a PUMA-class arm (about 0.1 mm at a 0.5 m lever), which
/// is also the demo cell's simulated repeatability. Criteria I and D reward a reading's
/// sensitivity to the joint offsets, hence to the joints' noise; without this weight they pick
/// the readings that noise moves most.
pub const DEFAULT_JOINT_NOISE_DEG: f64 = 0.02;

/// How many readings to choose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SelectSize {
    /// Exactly this many.
    Readings(usize),
    /// The fewest whose predicted RMS end-point error over the region is at most this (mm).
    TargetRmsMm(f64),
}

/// Settings of [`select_plan`].
#[derive(Clone, Debug, PartialEq)]
pub struct SelectOptions {
    pub size: SelectSize,
    /// Default I (the predicted end-point error over the region).
    pub criterion: Criterion,
    /// At most this many chuck/sphere pairings (bar mountings). Default `None`.
    pub max_pairings: Option<usize>,
    /// Seeded random starts after the greedy one. Default 8: designs of nearly the same
    /// criterion differ in their backlash error, so more starts give more to choose from
    /// ([`SelectOptions::backlash_deg`]).
    pub restarts: usize,
    pub seed: u64,
    /// Noise of each joint's reading (deg, 1 sigma; servo repeatability) that the readings carry
    /// beyond the sensor's sigma. The exchange then weighs each reading by its own noise,
    /// `sigma^2 + joint_noise^2 |dL/dq|^2`, so that it shuns readings whose length the joints'
    /// noise moves most; the reported predictions stay at the sigmas alone. 0 weighs by the
    /// sigmas alone. Default [`DEFAULT_JOINT_NOISE_DEG`].
    pub joint_noise_deg: f64,
    /// Gear backlash half-play of each joint (deg): the link lags its encoder by this much
    /// against the joint's last motion, a pattern the plan's path sets and the fit partly takes
    /// into the joint offsets. Each start's design is connected and run on the nominal model
    /// with the backlash alone, and the design of least predicted mean squared error plus the
    /// square of its backlash error ([`backlash_error_mm`]) wins. 0 keeps the design of least
    /// criterion, as does an approached plan ([`PlanOptions::approach_deg`]), whose backlash is
    /// an offset; its report gives the backlash error of its calibration centred on this
    /// backlash. Default [`DEFAULT_BACKLASH_DEG`].
    pub backlash_deg: f64,
}

/// The backlash a selection assumes unless told ([`SelectOptions::backlash_deg`], deg): a gear
/// half-play of a PUMA-class arm, as in the demo cell's simulation.
pub const DEFAULT_BACKLASH_DEG: f64 = 0.004;

impl Default for SelectOptions {
    fn default() -> Self {
        SelectOptions {
            size: SelectSize::Readings(120),
            criterion: Criterion::I,
            max_pairings: None,
            restarts: 8,
            seed: 1,
            joint_noise_deg: DEFAULT_JOINT_NOISE_DEG,
            backlash_deg: DEFAULT_BACKLASH_DEG,
        }
    }
}

/// Why a selection cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum SelectError {
    #[error("{0}")]
    Predict(#[from] PredictError),
    #[error("identifiability of the candidates: {0}")]
    Identifiability(#[from] identifiability::IdentifiabilityError),
    #[error("selection: {0}")]
    Exchange(#[from] exchange::ExchangeError),
    #[error("planning: {0}")]
    Plan(#[from] plan::PlanError),
    #[error("running the plan with backlash: {0}")]
    Simulate(#[from] SimulateError),
    #[error(
        "no plan from these candidates reaches {target_mm} mm: all {candidates} give \
         {best_mm:.4} mm predicted RMS"
    )]
    TargetUnreachable {
        target_mm: f64,
        candidates: usize,
        best_mm: f64,
    },
    #[error("the target must be a positive number of mm, got {0}")]
    BadTarget(f64),
}

/// The candidates' scaled rows over the free set, with what maps them back.
#[derive(Clone, Debug, PartialEq)]
pub struct Information {
    pub rows: CandidateRows,
    /// Flat indices of the free unknowns: the columns.
    pub free: Vec<usize>,
    /// Each column's divisor (its RMS over the pool's rows).
    pub scales: Vec<f64>,
}

/// Every weighted residual row of `problem` at `params` with its Jacobian over every unknown
/// (`n_params()` per row): the row count and the rows.
fn full_rows(problem: &Problem, params: &[f64]) -> (usize, Vec<f64>) {
    let chain = problem.chain(params);
    let mut ws = Workspace::new(&chain);
    let (mut residuals, mut full) = (Vec::new(), Vec::new());
    let n = problem.data.len();
    problem.evaluate_rows(
        &chain,
        &mut ws,
        params,
        0..n,
        &mut residuals,
        Some(&mut full),
    );
    (residuals.len(), full)
}

/// Rows of every reading of `problem` at its model's values, over the free set the
/// identifiability analysis chooses for all of them; `groups[i]` is reading `i`'s group.
pub fn information_rows(problem: &Problem, groups: Vec<usize>) -> Result<Information, SelectError> {
    let params = problem.initial_params();
    let ident = identifiability::analyze(problem, &params, &IdentifiabilityOptions::default())?;
    let free: Vec<usize> = ident.free.iter().map(|p| p.index).collect();
    let np = problem.n_params();
    let n = problem.data.len();
    let (n_rows, full) = full_rows(problem, &params);
    let p = free.len();
    let mut scales = vec![0.0; p];
    for r in 0..n_rows {
        for (c, &j) in free.iter().enumerate() {
            scales[c] += full[r * np + j].powi(2);
        }
    }
    for s in &mut scales {
        *s = (*s / n_rows.max(1) as f64).sqrt();
        if s.is_nan() || *s <= 0.0 {
            *s = 1.0;
        }
    }
    let mut rows = Vec::with_capacity(n_rows * p);
    for r in 0..n_rows {
        rows.extend(free.iter().zip(&scales).map(|(&j, s)| full[r * np + j] / s));
    }
    let mut starts = vec![0];
    for i in 0..n {
        starts.push(starts[i] + problem.data.reading(i).observation.dim());
    }
    Ok(Information {
        rows: CandidateRows {
            dim: p,
            rows,
            starts,
            groups,
        },
        free,
        scales,
    })
}

/// `info` with each reading's rows divided by its noise factor `sqrt(1 + joint_noise^2 |g|^2)`,
/// `g` its weighted derivative in every joint's reading (deg) at the model's values: the rows of a
/// reading whose noise is `sigma^2 + joint_noise^2 |dL/dq|^2` (see
/// [`SelectOptions::joint_noise_deg`]). The columns keep their scales.
pub fn noise_weighted(problem: &Problem, info: &Information, joint_noise_deg: f64) -> Information {
    let mut out = info.clone();
    if joint_noise_deg <= 0.0 {
        return out;
    }
    let (_, full) = full_rows(problem, &problem.initial_params());
    let np = problem.n_params();
    let offsets: Vec<usize> = (0..problem.model.n_joints())
        .map(|joint| {
            crate::model::param_index(crate::model::ParamKind::Joint {
                joint,
                which: crate::model::JointParam::Offset,
            })
        })
        .collect();
    let p = info.rows.dim;
    for i in 0..info.rows.len() {
        let rows = info.rows.starts[i]..info.rows.starts[i + 1];
        // The reading's joint sensitivity: its largest row's, in the sigma-weighted units.
        let g2 = rows
            .clone()
            .map(|r| {
                offsets
                    .iter()
                    .map(|&j| full[r * np + j].powi(2))
                    .sum::<f64>()
            })
            .fold(0.0, f64::max);
        let factor = (1.0 + joint_noise_deg * joint_noise_deg * g2).sqrt();
        for r in rows {
            for v in &mut out.rows.rows[r * p..(r + 1) * p] {
                *v /= factor;
            }
        }
    }
    out
}

/// The weight of criterion I in the scaled columns: the mean over the region of `G^T G`, `G` the
/// `3 x P` Jacobian of the point's world position (mm per parameter unit, columns divided by the
/// scales). With it, `tr(W M^-1)` is the predicted mean squared end-point error (mm^2).
pub fn region_weight(problem: &Problem, info: &Information, region: &Region) -> DMatrix<f64> {
    let params = problem.initial_params();
    let chain = problem.chain(&params);
    let mut ws = Workspace::new(&chain);
    let np_model = problem.model.n_params();
    let p = info.free.len();
    let mut w = DMatrix::zeros(p, p);
    let mut rows = vec![0.0; 3 * np_model];
    for q in &region.configurations {
        let pose = forward_kinematics(&chain, &mut ws, q);
        let x = pose.transform_point(&region.point_in_endpoint_mm);
        {
            let (a, rest) = rows.split_at_mut(np_model);
            let (b, c) = rest.split_at_mut(np_model);
            point_param_jacobian(&chain, &ws, &x, [a, b, c]);
        }
        for k in 0..3 {
            let g: Vec<f64> = info
                .free
                .iter()
                .zip(&info.scales)
                .map(|(&j, s)| {
                    if j < np_model {
                        rows[k * np_model + j] / s
                    } else {
                        0.0
                    }
                })
                .collect();
            for a in 0..p {
                for b in 0..p {
                    w[(a, b)] += g[a] * g[b];
                }
            }
        }
    }
    w / region.configurations.len().max(1) as f64
}

/// The predicted RMS end-point error (mm) over the region of the design `members`.
pub fn predicted_rms_mm(info: &Information, weight: &DMatrix<f64>, members: &[usize]) -> f64 {
    exchange::criterion_value(&info.rows, members, Criterion::I, Some(weight))
        .max(0.0)
        .sqrt()
}

/// The RMS end-point error (mm) over `region` that a gear backlash of `backlash_deg` on every
/// joint leaves in a calibration from `plan`: the plan run on `model` itself with the backlash
/// alone (each link lags its encoder against the joint's last motion, via points included),
/// calibrated by the default workflow, and the result compared with `model`. `None` when that
/// calibration fails. A backlash of the same sign at every reading is a joint offset, which the
/// fit takes in whole; the robot in use has none of it. For an `approached` plan
/// ([`mod@plan::approach`]) the calibrated model is first centred on the backlash
/// ([`plan::centred_on_backlash`]), as its user does.
pub fn backlash_error_mm(
    model: &Model,
    fixture: &Fixture,
    sigmas: NoiseSigmas,
    plan: &Plan,
    region: &Region,
    backlash_deg: f64,
    approached: bool,
) -> Result<Option<f64>, SelectError> {
    let noise = NoiseModel {
        backlash_deg,
        ..NoiseModel::none()
    };
    let run = simulate::simulate(model, fixture, plan, &noise, 0)?;
    let problem = Problem::new(model, fixture, &run.data, sigmas);
    // One thread: a few hundred readings gain nothing from more, and a selection runs this
    // once a start.
    let mut workflow = WorkflowOptions::default();
    workflow.solver.threads = Some(1);
    let calibrated = calibrate_with_report(&problem, &workflow)
        .ok()
        .and_then(|report| report.calibrated_model(model).ok())
        .and_then(|c| {
            if approached {
                plan::centred_on_backlash(&c, backlash_deg)
            } else {
                Some(c)
            }
        });
    Ok(calibrated.and_then(|c| {
        endpoint_position_errors(
            model,
            &c,
            &region.point_in_endpoint_mm,
            &region.configurations,
        )
        .ok()
        .map(|e| e.rms_mm)
    }))
}

/// What [`select_plan`] chose.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SelectReport {
    pub candidates: usize,
    pub selected: usize,
    pub criterion: Criterion,
    /// The joint noise the readings were weighed by (deg, 1 sigma; [`SelectOptions`]).
    pub joint_noise_deg: f64,
    /// The backlash the starts were compared by (deg), and the chosen plan's backlash error over
    /// the region ([`backlash_error_mm`], centred for an approached plan; 0 without backlash or
    /// when its calibration fails).
    pub backlash_deg: f64,
    pub backlash_error_mm: f64,
    /// The criterion's value ([`exchange::Selection::value`]) on the weighed readings.
    pub criterion_value: f64,
    /// Chuck/sphere pairings used: bar mountings.
    pub pairings: usize,
    /// The candidate pool's prediction, and the selection's (RMS over the region, mm).
    pub candidates_predicted_rms_mm: f64,
    pub predicted_rms_mm: f64,
    pub exchanges: usize,
    /// 0: the greedy start won; k: the k-th random start.
    pub start: usize,
    pub reconnect: ReconnectReport,
    /// For a target: each size tried and its predicted RMS (mm), in the order tried.
    pub sizes_tried: Vec<(usize, f64)>,
}

/// Chooses data points of `candidates` (a plan from [`plan::plan_shells`] with `plan_opts`) and
/// returns the runnable plan of them. The region sets criterion I and the predicted figures.
pub fn select_plan(
    model: &Model,
    fixture: &Fixture,
    sigmas: NoiseSigmas,
    candidates: &Plan,
    plan_opts: &PlanOptions,
    region: &Region,
    opts: &SelectOptions,
) -> Result<(Plan, SelectReport), SelectError> {
    let data = predict::plan_dataset(model, fixture, candidates)?;
    let problem = Problem::new(model, fixture, &data, sigmas);
    // Data readings are the candidate plan's data points in order (none is out of travel at
    // nominal, which plan_dataset would drop): map them back through pose_id. A group is a bar
    // mounting: a pairing, or one IK branch of it.
    let data_index = plan::data_indices(candidates);
    let mounting = plan::mountings(model, fixture, plan_opts, candidates)?;
    let groups = data
        .readings()
        .iter()
        .map(|r| mounting[data_index[r.pose_id as usize]])
        .collect();
    let info = information_rows(&problem, groups)?;
    if region.configurations.is_empty() {
        return Err(PredictError::EmptyRegion.into());
    }
    let weight = region_weight(&problem, &info, region);
    let all: Vec<usize> = (0..info.rows.len()).collect();
    let pool_rms = predicted_rms_mm(&info, &weight, &all);
    let chosen_on = noise_weighted(&problem, &info, opts.joint_noise_deg);
    let connect = |selected: &[usize]| {
        let mut keep = vec![false; candidates.n_data()];
        for &s in selected {
            keep[data_index[data.reading(s).pose_id as usize]] = true;
        }
        plan::reconnect(model, fixture, plan_opts, candidates, &keep)
    };
    // Approached designs all turn the backlash into an offset (but at the points no approach
    // passes), so their starts are compared by the criterion alone and the chosen plan's
    // backlash error is reported once.
    let approached = plan_opts.approach_deg > 0.0;
    let backlash_error = |plan: &Plan, approached: bool| {
        backlash_error_mm(
            model,
            fixture,
            sigmas,
            plan,
            region,
            opts.backlash_deg,
            approached,
        )
    };
    // A design of `n` readings, its predicted RMS and its backlash error (mm).
    let run = |n: usize| -> Result<(Selection, f64, f64), SelectError> {
        let ex = ExchangeOptions {
            n,
            criterion: opts.criterion,
            max_groups: opts.max_pairings,
            restarts: opts.restarts,
            seed: opts.seed,
            ..ExchangeOptions::default()
        };
        let mut starts = exchange::select_starts(&chosen_on.rows, Some(&weight), &ex)?;
        if opts.backlash_deg <= 0.0 || approached {
            let s = starts.swap_remove(0);
            let rms = predicted_rms_mm(&info, &weight, &s.selected);
            return Ok((s, rms, 0.0));
        }
        // Best criterion first: it stays unless another's total is smaller.
        let mut best: Option<(Selection, f64, f64)> = None;
        for s in starts {
            let rms = predicted_rms_mm(&info, &weight, &s.selected);
            let (plan, _) = connect(&s.selected)?;
            let err = backlash_error(&plan, false)?;
            let total =
                |rms: f64, err: Option<f64>| rms * rms + err.map_or(f64::INFINITY, |e| e * e);
            let better = best
                .as_ref()
                .is_none_or(|b| total(rms, err) < total(b.1, Some(b.2)));
            if better {
                best = Some((s, rms, err.unwrap_or(f64::INFINITY)));
            }
        }
        let (s, rms, err) = best.expect("the greedy start is always there");
        Ok((s, rms, if err.is_finite() { err } else { 0.0 }))
    };
    let mut sizes_tried = Vec::new();
    let (selection, rms, backlash_err) = match opts.size {
        SelectSize::Readings(n) => run(n)?,
        SelectSize::TargetRmsMm(target) => {
            if !(target > 0.0 && target.is_finite()) {
                return Err(SelectError::BadTarget(target));
            }
            let (mut lo, mut hi) = (info.free.len().min(all.len()), all.len());
            let top = run(hi)?;
            sizes_tried.push((hi, top.1));
            if top.1 > target {
                return Err(SelectError::TargetUnreachable {
                    target_mm: target,
                    candidates: all.len(),
                    best_mm: top.1,
                });
            }
            let mut best = top;
            // The smallest size meeting the target, by bisection (the predicted error falls
            // with the size of an optimal design).
            while lo < hi {
                let mid = (lo + hi) / 2;
                let r = run(mid)?;
                sizes_tried.push((mid, r.1));
                if r.1 <= target {
                    hi = mid;
                    best = r;
                } else {
                    lo = mid + 1;
                }
            }
            best
        }
    };
    let (plan, reconnect) = connect(&selection.selected)?;
    let backlash_err = if approached && opts.backlash_deg > 0.0 {
        backlash_error(&plan, true)?.unwrap_or(0.0)
    } else {
        backlash_err
    };
    Ok((
        plan,
        SelectReport {
            candidates: all.len(),
            selected: selection.selected.len(),
            criterion: selection.criterion,
            joint_noise_deg: opts.joint_noise_deg,
            backlash_deg: opts.backlash_deg,
            backlash_error_mm: backlash_err,
            criterion_value: selection.value,
            pairings: selection.groups,
            candidates_predicted_rms_mm: pool_rms,
            predicted_rms_mm: rms,
            exchanges: selection.exchanges,
            start: selection.start,
            reconnect,
            sizes_tried,
        },
    ))
}
