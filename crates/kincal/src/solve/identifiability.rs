//! Identifiability analysis: how many parameters a data set identifies, which ones to hold fixed,
//! and what the held ones cannot be told apart from.
//!
//! The number of identified parameters is the numerical rank of the weighted Jacobian `J`
//! (paper.md: "the number of non-zero singular values"), counted by the rank service
//! ([`crate::solve::rank`]) on the column-scaled streamed `R` factor.
//!
//! The held-fixed set is chosen by greedy Gram-Schmidt over the columns of `J_s` in a preference
//! order (see [`default_free_order`]): a parameter is kept free when its column is not, to the
//! tolerance, a combination of the columns already kept. The default order keeps free what is
//! physically meaningful and holds fixed, in the spirit of paper.md's Table II, the parameters
//! that only duplicate others: translations along and rotations about a joint's axis in the link
//! after the joint, and the joint offsets that duplicate a link rotation.
//!
//! ```
//! use kincal::solve::identifiability::{IdentifiabilityOptions, analyze};
//! use kincal::{Dataset, NoiseSigmas, Observation, Problem, Reading, samples};
//!
//! let (model, fixture) = (samples::puma560(), samples::paper_fixture());
//! // Pose readings at a few dozen configurations (the measured values do not enter the rank).
//! let mut data = Dataset::new(6);
//! for k in 0..40 {
//!     let t = k as f64;
//!     let q = [7.0 * t - 140.0, 3.0 * t, -4.0 * t, 5.0 * t - 100.0, 4.0 * t - 80.0, 11.0 * t - 200.0];
//!     let observation = Observation::Pose {
//!         position_mm: Default::default(),
//!         rotation_vector_deg: Default::default(),
//!     };
//!     data.push(&q, Reading { pose_id: k, observation });
//! }
//! let problem = Problem::new(&model, &fixture, &data, NoiseSigmas::default());
//! let report = analyze(&problem, model.params(), &IdentifiabilityOptions::default()).unwrap();
//! assert_eq!(report.rank, 36);
//! assert_eq!(report.fixed.len(), 18);
//! let j1 = report.combinations.iter().find(|c| c.fixed.name == "J1.offset").unwrap();
//! assert!(j1.text.starts_with("J1.offset ~ 1.000 L1.rz"));
//! ```

use std::fmt;

use nalgebra::{DMatrix, DVector, Dyn, QR};
use serde::Serialize;

use crate::measure::fixture::Fixture;
use crate::measure::measurement::{Dataset, Observation};
use crate::measure::problem::{Problem, ProblemError};
use crate::measure::residual::NoiseSigmas;
use crate::model::{FreeSet, JointKind, JointParam, LinkParam, Model, ParamKind};
use crate::solve::experiment::{ExperimentIssue, ExperimentLimits, bars_used, experiment_limits};
use crate::solve::gauge::{Gauge, world_gauge};
use crate::solve::loss::Loss;
use crate::solve::rank::{
    self, DEFAULT_BLOCK_READINGS, DEFAULT_RANK_TOLERANCE, RankOptions, ScaledFactor,
    numerical_rank, sorted_singular_values,
};

/// How [`analyze`] counts the rank and chooses the held-fixed set.
#[derive(Clone, Debug, PartialEq)]
pub struct IdentifiabilityOptions {
    /// Singular values of the column-scaled Jacobian at or below `rank_tolerance * sigma_max`
    /// count as zero; columns whose norm is at or below `rank_tolerance` times the largest
    /// column norm count as unseen. Default [`DEFAULT_RANK_TOLERANCE`] (1e-9). Must be in (0, 1).
    pub rank_tolerance: f64,
    /// Parameter names (`L3.x`, `J2.offset`, `bar460.offset`) to try first when choosing the free
    /// set, most wanted first; every other parameter follows in [`default_free_order`]. Default
    /// empty.
    pub prefer_free: Vec<String>,
    /// Parameters to hold fixed whatever the data say. Default empty.
    pub force_fixed: Vec<String>,
    /// Parameters to keep free whatever the data say; it is an error if they are not independent
    /// of one another. Default empty.
    pub force_free: Vec<String>,
    /// Terms of an unidentifiable combination whose coefficient, in column-scaled units (the
    /// held parameter's column has norm 1), is below this are dropped. Default 1e-6.
    pub combination_drop: f64,
    /// Readings per block of the streamed factorisation. The blocks are fixed by this number
    /// alone, never by the thread count, so results do not depend on the machine. Default 1024.
    pub block_readings: usize,
}

impl Default for IdentifiabilityOptions {
    fn default() -> Self {
        IdentifiabilityOptions {
            rank_tolerance: DEFAULT_RANK_TOLERANCE,
            prefer_free: Vec::new(),
            force_fixed: Vec::new(),
            force_free: Vec::new(),
            combination_drop: 1e-6,
            block_readings: DEFAULT_BLOCK_READINGS,
        }
    }
}

impl IdentifiabilityOptions {
    /// The factor settings of these options.
    pub fn rank_options(&self) -> RankOptions {
        RankOptions {
            rank_tolerance: self.rank_tolerance,
            block_readings: self.block_readings,
        }
    }

    /// Checks the numbers (names are checked against a problem by [`analyze`]).
    pub fn validate(&self) -> Result<(), IdentifiabilityError> {
        let bad = |field: &'static str, value: f64, want: &'static str| {
            Err(IdentifiabilityError::InvalidOption {
                field,
                value: value.to_string(),
                want,
            })
        };
        if !(self.rank_tolerance > 0.0 && self.rank_tolerance < 1.0) {
            return bad("rank_tolerance", self.rank_tolerance, "a number in (0, 1)");
        }
        if !(self.combination_drop >= 0.0 && self.combination_drop < 1.0) {
            return bad(
                "combination_drop",
                self.combination_drop,
                "a number in [0, 1)",
            );
        }
        if self.block_readings == 0 {
            return bad("block_readings", 0.0, "at least 1");
        }
        for name in &self.force_free {
            if self.force_fixed.contains(name) {
                return Err(IdentifiabilityError::ForcedBoth(name.clone()));
            }
        }
        Ok(())
    }
}

/// Why an analysis could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifiabilityError {
    #[error("option {field} = {value}: want {want}")]
    InvalidOption {
        field: &'static str,
        value: String,
        want: &'static str,
    },
    /// The data, set-up or unknowns cannot be evaluated.
    #[error(transparent)]
    Problem(#[from] ProblemError),
    #[error(
        "{field}: unknown parameter {name:?} (names look like L3.x, L2.beta, J2.offset, J6.scale, bar460.offset)"
    )]
    UnknownParam { field: &'static str, name: String },
    #[error("parameter {0} is both forced fixed and forced free")]
    ForcedBoth(String),
    #[error(
        "forcing {name} free makes the free set singular: the data cannot tell it from {combination}"
    )]
    ForcedFreeSingular { name: String, combination: String },
}

/// A parameter by flat index (into the problem's unknowns) and name.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ParamRef {
    pub index: usize,
    pub name: String,
}

/// One term of an unidentifiable combination.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Term {
    pub param: ParamRef,
    /// Change of this free parameter that mimics a unit change of the held one, in this
    /// parameter's units per the held parameter's unit (mm/mm, mm/deg, deg/deg, ...).
    pub coefficient: f64,
    /// The same coefficient in column-scaled units (both columns of norm 1): its size says how
    /// much of the held column this term carries.
    pub scaled_coefficient: f64,
}

/// What a held-fixed parameter cannot be told apart from: to first order, changing `fixed` by
/// `d` changes every residual as changing each term's parameter by `coefficient * d` does.
/// This is the null-space basis vector with a 1 at `fixed` and 0 at every other held column (the
/// reduced row echelon form of the null space over the held columns).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Combination {
    pub fixed: ParamRef,
    /// Terms by decreasing scaled coefficient; those below `combination_drop` are dropped.
    pub terms: Vec<Term>,
    /// Norm of the part of the held column the free columns do not reproduce (column-scaled, so
    /// 0 = an exact redundancy, 1 = independent of the free set). Zero for a column the data do
    /// not see.
    pub residual: f64,
    /// Whether the data do not see this parameter at all (a zero column).
    pub unseen: bool,
    /// The combination in words, e.g. `L3.z ~ 1.000 L2.z - 0.017 L2.x`.
    pub text: String,
}

impl fmt::Display for Combination {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

/// The result of [`analyze`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Identifiability {
    pub n_readings: usize,
    /// Rows of the Jacobian (scalar residuals).
    pub n_residuals: usize,
    /// Unknowns: model parameters plus bar offsets if identified.
    pub n_params: usize,
    /// Norm of each column of the weighted Jacobian before scaling (per unit of the parameter).
    pub column_norms: Vec<f64>,
    /// Singular values of the column-scaled weighted Jacobian, descending.
    pub singular_values: Vec<f64>,
    /// The relative rank tolerance asked for.
    pub rank_tolerance: f64,
    /// The absolute threshold used: `rank_tolerance * singular_values[0]`.
    pub tolerance: f64,
    /// Numerical rank: the number of identified parameters.
    pub rank: usize,
    /// `singular_values[rank - 1] / singular_values[rank]`: how clearly the rank stands out
    /// (`None` when either side is missing or the next value is exactly zero).
    pub rank_gap: Option<f64>,
    /// The most that end-point data can identify: `5 n_r + 3 n_p + 6` (paper eq. 1), plus one
    /// offset per bar used in the data when bar offsets are identified.
    pub max_identifiable: usize,
    /// The parameters kept free, by index.
    pub free: Vec<ParamRef>,
    /// The parameters held fixed, by index.
    pub fixed: Vec<ParamRef>,
    /// Condition number of the column-scaled Jacobian restricted to the free set (`None` when the
    /// free set is empty).
    pub condition_number: Option<f64>,
    /// Smallest singular value of the free set's scaled columns, relative to `sigma_max` of all.
    pub free_min_singular_value: f64,
    /// For each held parameter, what it cannot be told apart from.
    pub combinations: Vec<Combination>,
    /// What the experiment's data and set-up alone limit (collinear chucks, a joint that never
    /// moved, ...), each also in `notes`.
    pub experiment: Vec<ExperimentIssue>,
    /// The most this experiment can identify given those issues ([`ExperimentLimits`]).
    pub experiment_max_identifiable: usize,
    /// What the data can never see (the world frame when every chuck, station or socket is
    /// unknown), with the convention that holds it; its `fixed` are among `fixed`. Left out of
    /// the JSON when there is none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gauge: Option<Gauge>,
    /// Plain-language diagnoses: the experiment's issues first, then the rank below the maximum,
    /// nothing identified, a forced choice that costs a direction, an unclear rank gap.
    pub notes: Vec<String>,
}

impl Identifiability {
    /// The chosen free set: [`Identifiability::free`] free, [`Identifiability::fixed`] held.
    pub fn free_set(&self) -> FreeSet {
        let fixed: Vec<usize> = self.fixed.iter().map(|p| p.index).collect();
        FreeSet::all_free_except(self.n_params, &fixed)
    }
}

/// The number of parameters `problem`'s data identify at `params`: the numerical rank of the
/// column-scaled Jacobian (the fast path of [`analyze`]: no free set, no combinations).
pub fn count_identified(
    problem: &Problem,
    params: &[f64],
    opts: &IdentifiabilityOptions,
) -> Result<usize, IdentifiabilityError> {
    opts.validate()?;
    let factor = rank::scaled_factor(problem, params, &Loss::Squared, &opts.rank_options())?;
    let s = sorted_singular_values(&factor.r_scaled);
    Ok(numerical_rank(&s, opts.rank_tolerance))
}

/// Whether parameter `i` of `model` is one that, in most chains, only duplicates others: the
/// translation along and rotation about a joint's axis in the link right after the joint (for a
/// prismatic joint also the translations across it, which commute with it), and the joint's
/// offset (a rotation about, or travel along, its own axis).
fn redundancy_prone(model: &Model, i: usize) -> bool {
    match model.kind(i) {
        ParamKind::Joint {
            which: JointParam::Offset,
            ..
        } => true,
        ParamKind::Joint { .. } => false,
        ParamKind::Link { link: 0, .. } => false,
        ParamKind::Link { link, which } => match model.joints()[link - 1].kind {
            JointKind::Revolute => matches!(which, LinkParam::Z | LinkParam::Alpha),
            JointKind::Prismatic => matches!(
                which,
                LinkParam::X | LinkParam::Y | LinkParam::Z | LinkParam::Alpha
            ),
        },
    }
}

/// The default order in which [`analyze`] tries to keep parameters free, most wanted first:
/// 1. every model parameter that is not redundancy-prone, in flat order (link translations before
///    link angles, each link before the next), then the bar offsets;
/// 2. the redundancy-prone link translations (along the previous joint's axis, or across it for
///    a prismatic joint), in flat order;
/// 3. the redundancy-prone link rotations (about the previous joint's axis), in flat order;
/// 4. the joint offsets.
///
/// For the PUMA 560 with complete data, groups 2 to 4 are exactly the 18 parameters paper.md's
/// Table II holds fixed (`J_i.offset`, `L(i+1).z`, `L(i+1).alpha`), and group 1 the 36 it frees.
pub fn default_free_order(problem: &Problem) -> Vec<usize> {
    let model = problem.model;
    let m = model.n_params();
    let prone_translation = |i: usize| matches!(model.kind(i), ParamKind::Link { which, .. } if which.unit() == crate::model::Unit::Mm);
    let is_offset = |i: usize| matches!(model.kind(i), ParamKind::Joint { .. });
    let mut order: Vec<usize> = (0..m).filter(|&i| !redundancy_prone(model, i)).collect();
    order.extend(m..problem.n_params());
    let prone: Vec<usize> = (0..m).filter(|&i| redundancy_prone(model, i)).collect();
    order.extend(prone.iter().filter(|&&i| prone_translation(i)));
    order.extend(
        prone
            .iter()
            .filter(|&&i| !prone_translation(i) && !is_offset(i)),
    );
    order.extend(prone.iter().filter(|&&i| is_offset(i)));
    order
}

/// Flat index of an unknown by name: a model parameter or `BAR.offset` for an identified bar.
fn find_unknown(
    problem: &Problem,
    field: &'static str,
    name: &str,
) -> Result<usize, IdentifiabilityError> {
    problem
        .find_param(name)
        .ok_or_else(|| IdentifiabilityError::UnknownParam {
            field,
            name: name.to_string(),
        })
}

/// Formats a coefficient compactly: three decimals in the everyday range, else scientific.
fn format_coefficient(c: f64) -> String {
    let a = c.abs();
    if (1e-3..1e4).contains(&a) {
        format!("{a:.3}")
    } else {
        format!("{a:.3e}")
    }
}

/// `name ~ c1 n1 + c2 n2 - ...` from terms.
fn combination_text(fixed: &str, terms: &[Term], unseen: bool) -> String {
    if unseen {
        return format!("{fixed} ~ 0 (the data do not see it)");
    }
    if terms.is_empty() {
        return format!("{fixed} ~ (no combination of the free parameters)");
    }
    let mut s = format!("{fixed} ~");
    for (k, t) in terms.iter().enumerate() {
        let sign = if t.coefficient < 0.0 { "-" } else { "+" };
        if k == 0 {
            s.push(' ');
            if t.coefficient < 0.0 {
                s.push('-');
            }
        } else {
            s.push(' ');
            s.push_str(sign);
            s.push(' ');
        }
        s.push_str(&format_coefficient(t.coefficient));
        s.push(' ');
        s.push_str(&t.param.name);
    }
    s
}

/// The free columns and their QR factorisation, made once for every held column's combination.
struct FreeColumns {
    columns: DMatrix<f64>,
    qr: Option<(QR<f64, Dyn, Dyn>, DMatrix<f64>)>,
}

impl FreeColumns {
    fn new(columns: DMatrix<f64>) -> FreeColumns {
        let qr = (columns.ncols() > 0).then(|| {
            let qr = columns.clone().qr();
            let r = qr.r();
            (qr, r)
        });
        FreeColumns { columns, qr }
    }

    /// Least-squares coefficients of `target` on the (independent) columns, and the residual
    /// norm.
    fn express(&self, target: &DVector<f64>) -> (DVector<f64>, f64) {
        let Some((qr, r)) = &self.qr else {
            return (DVector::zeros(0), target.norm());
        };
        let mut qt_b = target.clone();
        qr.q_tr_mul(&mut qt_b);
        // Back substitution on the (independent, hence non-singular) square R.
        let k = self.columns.ncols();
        let mut c = DVector::zeros(k);
        for i in (0..k).rev() {
            let mut v = qt_b[i];
            for j in i + 1..k {
                v -= r[(i, j)] * c[j];
            }
            c[i] = if r[(i, i)] != 0.0 { v / r[(i, i)] } else { 0.0 };
        }
        let residual = (&self.columns * &c - target).norm();
        (c, residual)
    }
}

/// Builds the combination of a held column `f` on the free columns `free`.
fn combination(
    problem: &Problem,
    factor: &ScaledFactor,
    free: &[usize],
    free_columns: &FreeColumns,
    f: usize,
    drop: f64,
) -> Combination {
    let fixed = ParamRef {
        index: f,
        name: problem.param_name(f),
    };
    let unseen = factor.unseen[f];
    let target = factor.r_scaled.column(f).into_owned();
    let (c, residual) = if unseen {
        (DVector::zeros(free.len()), 0.0)
    } else {
        free_columns.express(&target)
    };
    let mut terms: Vec<Term> = free
        .iter()
        .zip(c.iter())
        .filter(|&(_, &cs)| cs.abs() >= drop && cs != 0.0)
        .map(|(&j, &cs)| Term {
            param: ParamRef {
                index: j,
                name: problem.param_name(j),
            },
            // J_f = n_f Js_f ~ n_f sum cs_j Js_j = sum cs_j (n_f / n_j) J_j.
            coefficient: cs * factor.column_norms[f] / factor.column_norms[j],
            scaled_coefficient: cs,
        })
        .collect();
    terms.sort_by(|a, b| {
        b.scaled_coefficient
            .abs()
            .total_cmp(&a.scaled_coefficient.abs())
            .then(a.param.index.cmp(&b.param.index))
    });
    let text = combination_text(&fixed.name, &terms, unseen);
    Combination {
        fixed,
        terms,
        residual,
        unseen,
        text,
    }
}

/// Columns `cols` of `m`.
fn select_columns(m: &DMatrix<f64>, cols: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(m.nrows(), cols.len(), |i, k| m[(i, cols[k])])
}

/// What [`analysis_notes`] reads.
struct NotesInput<'a> {
    limits: &'a ExperimentLimits,
    rank: usize,
    max_identifiable: usize,
    rank_gap: Option<f64>,
    n_free: usize,
    combinations: &'a [Combination],
    force_fixed: &'a [usize],
    rank_tolerance: f64,
}

/// Plain-language diagnoses: the experiment's issues first, then the rank below the maximum,
/// nothing identified, a forced choice that costs a direction, an unclear rank gap.
fn analysis_notes(inp: &NotesInput) -> Vec<String> {
    let rank = inp.rank;
    let max_identifiable = inp.max_identifiable;
    let mut notes: Vec<String> = inp.limits.issues.iter().map(|i| i.to_string()).collect();
    if rank == 0 {
        notes.push(
            "the data identify nothing: every column of the Jacobian is zero (are the readings \
             all at one configuration, or the weights infinite?)"
                .to_string(),
        );
    } else if rank < max_identifiable {
        let explained = max_identifiable - inp.limits.max_identifiable.min(max_identifiable);
        if rank >= inp.limits.max_identifiable {
            notes.push(format!(
                "rank {rank} is below the {max_identifiable} end-point data can identify: the \
                 experiment's issues above account for the {explained} missing"
            ));
        } else {
            notes.push(format!(
                "rank {rank} is below the {max_identifiable} end-point data can identify \
                 ({} once the experiment's issues are counted): the configurations do not \
                 excite every independent parameter (too few, or too much alike)",
                inp.limits.max_identifiable
            ));
        }
    } else if rank > max_identifiable {
        notes.push(format!(
            "rank {rank} exceeds the theoretical maximum {max_identifiable}: the rank tolerance \
             may be too loose"
        ));
    }
    if let Some(g) = inp.rank_gap
        && g < 1e3
    {
        notes.push(format!(
            "the rank is not clear-cut: singular value {rank} is only {g:.1} times singular \
             value {}",
            rank + 1
        ));
    }
    if inp.n_free > rank {
        notes.push(format!(
            "the free set has {} members for rank {rank}: some kept directions are borderline \
             (see the condition number)",
            inp.n_free
        ));
    }
    if inp.n_free < rank {
        notes.push(format!(
            "the free set has {} members for rank {rank}: forcing parameters fixed loses {} \
             identifiable direction(s)",
            inp.n_free,
            rank - inp.n_free
        ));
    }
    for c in inp.combinations {
        if inp.force_fixed.contains(&c.fixed.index) && c.residual > inp.rank_tolerance.sqrt() {
            notes.push(format!(
                "{} is held fixed by request, but the free parameters reproduce only part of \
                 its effect (residual {:.3}): the data could identify it",
                c.fixed.name, c.residual
            ));
        }
    }

    notes
}

/// The full identifiability analysis of `problem`'s data at unknowns `params` (model parameters,
/// then bar offsets if identified; usually [`Problem::initial_params`]).
/// The forced and preferred lists as flat indices; the gauge's convention joins the forced fixed.
struct Forced {
    free: Vec<usize>,
    fixed: Vec<usize>,
    prefer_free: Vec<usize>,
}

impl Forced {
    fn resolve(
        problem: &Problem,
        opts: &IdentifiabilityOptions,
    ) -> Result<Forced, IdentifiabilityError> {
        // Resolve names before the (possibly long) pass over the data.
        let resolve = |field, names: &[String]| -> Result<Vec<usize>, IdentifiabilityError> {
            names
                .iter()
                .map(|n| find_unknown(problem, field, n))
                .collect()
        };
        let force_free = resolve("force_free", &opts.force_free)?;
        let mut force_fixed = resolve("force_fixed", &opts.force_fixed)?;
        // What the data can never see is held by its convention before anything is chosen.
        for n in world_gauge(problem).iter().flat_map(|g| &g.fixed) {
            let i = find_unknown(problem, "gauge", n)?;
            if !force_fixed.contains(&i) {
                force_fixed.push(i);
            }
        }
        let prefer_free = resolve("prefer_free", &opts.prefer_free)?;
        if let Some(&i) = force_free.iter().find(|i| force_fixed.contains(i)) {
            return Err(IdentifiabilityError::ForcedBoth(problem.param_name(i)));
        }

        Ok(Forced {
            free: force_free,
            fixed: force_fixed,
            prefer_free,
        })
    }
}

/// The free set: a greedy Gram-Schmidt over the scaled columns (twice, for orthogonality to
/// working precision), in the order forced free, preferred, then the default order; a column
/// whose remainder is below `tolerance` is held. Forced fixed never enter.
fn greedy_free(
    problem: &Problem,
    factor: &ScaledFactor,
    forced: &Forced,
    tolerance: f64,
    opts: &IdentifiabilityOptions,
) -> Result<Vec<usize>, IdentifiabilityError> {
    let np = problem.n_params();
    let (force_free, force_fixed, prefer_free) = (&forced.free, &forced.fixed, &forced.prefer_free);
    // The order to try: forced free, preferred, then the default order; forced fixed never.
    let mut order: Vec<usize> = Vec::with_capacity(np);
    for i in force_free
        .iter()
        .chain(prefer_free)
        .copied()
        .chain(default_free_order(problem))
    {
        if !order.contains(&i) && !force_fixed.contains(&i) {
            order.push(i);
        }
    }

    let mut basis: Vec<DVector<f64>> = Vec::new();
    let mut free: Vec<usize> = Vec::new();
    for &i in &order {
        if factor.unseen[i] {
            if force_free.contains(&i) {
                return Err(IdentifiabilityError::ForcedFreeSingular {
                    name: problem.param_name(i),
                    combination: "nothing (the data do not see it)".into(),
                });
            }
            continue;
        }
        let mut v = factor.r_scaled.column(i).into_owned();
        for _ in 0..2 {
            for q in &basis {
                let d = q.dot(&v);
                v.axpy(-d, q, 1.0);
            }
        }
        let norm = v.norm();
        if norm > tolerance {
            basis.push(v / norm);
            free.push(i);
        } else if force_free.contains(&i) {
            let cols = FreeColumns::new(select_columns(&factor.r_scaled, &free));
            let c = combination(problem, factor, &free, &cols, i, opts.combination_drop);
            let text = c
                .text
                .split_once('~')
                .map_or(c.text.clone(), |(_, t)| t.trim().to_string());
            return Err(IdentifiabilityError::ForcedFreeSingular {
                name: problem.param_name(i),
                combination: text,
            });
        }
    }
    Ok(free)
}

pub fn analyze(
    problem: &Problem,
    params: &[f64],
    opts: &IdentifiabilityOptions,
) -> Result<Identifiability, IdentifiabilityError> {
    opts.validate()?;
    Forced::resolve(problem, opts)?;
    let factor = rank::scaled_factor(problem, params, &Loss::Squared, &opts.rank_options())?;
    analyze_factor(problem, &factor, opts)
}

/// [`analyze`] on a factor already built: [`rank::scaled_factor`] of the problem with
/// [`Loss::Squared`] and `opts.rank_options()` (a pass that also served something else, such as
/// the solver's first normal equations).
pub fn analyze_factor(
    problem: &Problem,
    factor: &ScaledFactor,
    opts: &IdentifiabilityOptions,
) -> Result<Identifiability, IdentifiabilityError> {
    analyze_factor_with(problem, factor, opts, &experiment_limits(problem))
}

/// [`analyze_factor`] with the problem's [`experiment_limits`] already known.
pub(crate) fn analyze_factor_with(
    problem: &Problem,
    factor: &ScaledFactor,
    opts: &IdentifiabilityOptions,
    limits: &ExperimentLimits,
) -> Result<Identifiability, IdentifiabilityError> {
    opts.validate()?;
    let forced = Forced::resolve(problem, opts)?;
    let gauge = world_gauge(problem);
    let np = problem.n_params();
    let s = sorted_singular_values(&factor.r_scaled);
    let smax = s.first().copied().unwrap_or(0.0);
    let tolerance = opts.rank_tolerance * smax;
    let rank = numerical_rank(&s, opts.rank_tolerance);
    let rank_gap = (rank > 0 && rank < s.len() && s[rank] > 0.0).then(|| s[rank - 1] / s[rank]);

    let mut free = greedy_free(problem, factor, &forced, tolerance, opts)?;
    free.sort_unstable();
    let fixed: Vec<usize> = (0..np).filter(|i| !free.contains(i)).collect();

    let free_columns = select_columns(&factor.r_scaled, &free);
    // The free set's conditioning beside the held unknowns' combinations.
    let (sf, combinations) = rayon::join(
        || sorted_singular_values(&free_columns),
        || {
            let fit = FreeColumns::new(free_columns.clone());
            fixed
                .iter()
                .map(|&f| combination(problem, factor, &free, &fit, f, opts.combination_drop))
                .collect::<Vec<Combination>>()
        },
    );
    let free_min = sf.last().copied().unwrap_or(0.0);
    let condition_number = (!free.is_empty() && free_min > 0.0).then(|| sf[0] / free_min);
    let free_min_singular_value = if smax > 0.0 { free_min / smax } else { 0.0 };

    let mut max_identifiable = crate::model::structural::max_identifiable(problem.model);
    if problem.identify_bar_offsets {
        max_identifiable += bars_used(problem);
    }

    let mut notes = analysis_notes(&NotesInput {
        limits,
        rank,
        max_identifiable,
        rank_gap,
        n_free: free.len(),
        combinations: &combinations,
        force_fixed: &forced.fixed,
        rank_tolerance: opts.rank_tolerance,
    });
    if let Some(g) = &gauge {
        notes.push(format!(
            "{} ({} directions) is never seen: {}; fixed by convention: {} ({})",
            g.what,
            g.dimension,
            g.reason,
            g.convention,
            g.fixed.join(", ")
        ));
    }

    let refs = |ix: &[usize]| -> Vec<ParamRef> {
        ix.iter()
            .map(|&i| ParamRef {
                index: i,
                name: problem.param_name(i),
            })
            .collect()
    };
    Ok(Identifiability {
        n_readings: problem.data.len(),
        n_residuals: factor.n_rows,
        n_params: np,
        column_norms: factor.column_norms.clone(),
        singular_values: s,
        rank_tolerance: opts.rank_tolerance,
        tolerance,
        rank,
        rank_gap,
        max_identifiable,
        free: refs(&free),
        fixed: refs(&fixed),
        condition_number,
        free_min_singular_value,
        combinations,
        experiment: limits.issues.clone(),
        experiment_max_identifiable: limits.max_identifiable,
        notes,
        gauge,
    })
}

/// Table I of paper.md: parameters identified from the ball-bar readings of the first `k`
/// chucks with the first `m` spheres.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairingTable {
    /// `counts[k - 1][m - 1]`: rank from chucks `0..k` with spheres `0..m`.
    pub counts: Vec<Vec<usize>>,
    /// Ball-bar readings behind each count.
    pub readings: Vec<Vec<usize>>,
}

/// Table I: for `k` = 1..(chucks) and `m` = 1..(spheres) of `fixture`, the number of parameters
/// identified by the ball-bar readings of `data` that join one of the first `k` chucks to one of
/// the first `m` spheres, at `model`'s parameter values. A pairing subset without readings
/// counts 0. Other kinds of reading are ignored. Every ball-bar row gets the same weight (the
/// default sigmas), which cannot change a rank.
pub fn pairing_table(
    model: &Model,
    fixture: &Fixture,
    data: &Dataset,
    opts: &IdentifiabilityOptions,
) -> Result<PairingTable, IdentifiabilityError> {
    opts.validate()?;
    let (nc, ns) = (fixture.chucks_mm.len(), fixture.spheres_mm.len());
    let mut counts = vec![vec![0; ns]; nc];
    let mut readings = vec![vec![0; ns]; nc];
    for k in 1..=nc {
        for m in 1..=ns {
            let subset = data.filter(|_, r| {
                matches!(r.observation, Observation::BallBar { chuck, sphere, .. }
                    if chuck < k && sphere < m)
            });
            readings[k - 1][m - 1] = subset.len();
            if subset.is_empty() {
                continue;
            }
            let problem = Problem::new(model, fixture, &subset, NoiseSigmas::default());
            counts[k - 1][m - 1] = count_identified(&problem, model.params(), opts)?;
        }
    }
    Ok(PairingTable { counts, readings })
}
