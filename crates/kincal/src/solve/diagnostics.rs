//! Residual diagnostics: statistics of the physical residuals per kind, and the outlier report.
//! Rows map back to readings through [`Problem::row_blocks`].

use serde::Serialize;

use crate::measure::measurement::ObservationKind;
use crate::measure::problem::Problem;
use crate::solve::normal::all_residuals;

/// A kind of scalar residual, with its physical unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ResidualKind {
    /// Ball-bar length (mm).
    BallBar,
    /// Laser-tracker position, per axis (mm).
    Position,
    /// Pose measurement, position part per axis (mm).
    PosePosition,
    /// Pose measurement, orientation part per axis (deg).
    PoseOrientation,
}

impl ResidualKind {
    /// `"mm"` or `"deg"`.
    pub fn unit(self) -> &'static str {
        match self {
            ResidualKind::PoseOrientation => "deg",
            _ => "mm",
        }
    }
    fn of(kind: ObservationKind, component: usize) -> ResidualKind {
        match kind {
            ObservationKind::BallBar => ResidualKind::BallBar,
            ObservationKind::Position => ResidualKind::Position,
            ObservationKind::Pose if component < 3 => ResidualKind::PosePosition,
            ObservationKind::Pose => ResidualKind::PoseOrientation,
        }
    }
}

/// Statistics of the physical residuals (measured - computed) of one kind.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ResidualStats {
    pub kind: ResidualKind,
    /// `"mm"` or `"deg"`: the unit of every figure below.
    pub unit: &'static str,
    /// Number of scalar residuals.
    pub count: usize,
    pub mean: f64,
    pub rms: f64,
    pub max_abs: f64,
    /// Percentiles of |r| (nearest rank).
    pub p50_abs: f64,
    pub p90_abs: f64,
    pub p99_abs: f64,
}

impl ResidualStats {
    pub(crate) fn from_values(kind: ResidualKind, mut v: Vec<f64>) -> ResidualStats {
        let n = v.len();
        let mean = v.iter().sum::<f64>() / n as f64;
        let rms = (v.iter().map(|x| x * x).sum::<f64>() / n as f64).sqrt();
        v.iter_mut().for_each(|x| *x = x.abs());
        // Nearest-rank percentiles by selection: O(n), no full sort of a 10^6-long vector.
        let mut pct = |p: f64| {
            let k = ((p * n as f64).ceil() as usize).clamp(1, n) - 1;
            *v.select_nth_unstable_by(k, f64::total_cmp).1
        };
        let (p50_abs, p90_abs, p99_abs, max_abs) = (pct(0.5), pct(0.9), pct(0.99), pct(1.0));
        ResidualStats {
            kind,
            unit: kind.unit(),
            count: n,
            mean,
            rms,
            max_abs,
            p50_abs,
            p90_abs,
            p99_abs,
        }
    }
}

/// Physical residuals of every reading at unknowns `params`, grouped by kind (in
/// [`ResidualKind`] order; kinds without data are left out).
pub fn residual_statistics(problem: &Problem, params: &[f64]) -> Vec<ResidualStats> {
    let weighted = all_residuals(problem, params);
    let mut groups: [Vec<f64>; 4] = Default::default();
    for b in problem.row_blocks() {
        let kind = problem.data.reading(b.reading).observation.kind();
        for k in 0..b.rows {
            let rk = ResidualKind::of(kind, k);
            groups[rk as usize].push(weighted[b.first_row + k] * problem.sigmas.sigma(kind, k));
        }
    }
    let kinds = [
        ResidualKind::BallBar,
        ResidualKind::Position,
        ResidualKind::PosePosition,
        ResidualKind::PoseOrientation,
    ];
    kinds
        .into_iter()
        .zip(groups)
        .filter(|(_, v)| !v.is_empty())
        .map(|(k, v)| ResidualStats::from_values(k, v))
        .collect()
}

/// The sigma of every scalar residual row of `problem`'s data, in order.
pub fn row_sigmas(problem: &Problem) -> Vec<f64> {
    let mut out = Vec::with_capacity(problem.n_residuals());
    for reading in problem.data.readings() {
        let kind = reading.observation.kind();
        for k in 0..reading.observation.dim() {
            out.push(problem.sigmas.sigma(kind, k));
        }
    }
    out
}

/// One reading whose weighted residual is beyond the outlier threshold.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Outlier {
    /// Index of the reading in the data set.
    pub reading: usize,
    /// The planned pose the reading belongs to.
    pub pose_id: u64,
    /// Norm of the weighted residual block (in sigma).
    pub size_sigma: f64,
    /// Norm of the physical residual block (mm; for a pose, the position part's mm and the
    /// orientation part's deg are mixed as they stand).
    pub size_mm: f64,
}

/// Readings of `problem` whose weighted residual norm at unknowns `params` exceeds
/// `threshold_sigma`, largest first.
pub fn outlier_report(problem: &Problem, params: &[f64], threshold_sigma: f64) -> Vec<Outlier> {
    let weighted = all_residuals(problem, params);
    find_outliers(problem, &weighted, threshold_sigma)
}

/// Readings whose weighted residual norm exceeds `threshold_sigma`, largest first. `weighted`
/// are the weighted residuals of every reading of `problem` in order (as
/// [`Problem::evaluate_rows`] gives them).
pub fn find_outliers(problem: &Problem, weighted: &[f64], threshold_sigma: f64) -> Vec<Outlier> {
    let mut out = Vec::new();
    for b in problem.row_blocks() {
        if b.first_row + b.rows > weighted.len() {
            break;
        }
        let block = &weighted[b.first_row..b.first_row + b.rows];
        let size_sigma = block.iter().map(|v| v * v).sum::<f64>().sqrt();
        if size_sigma > threshold_sigma {
            let reading = problem.data.reading(b.reading);
            let kind = reading.observation.kind();
            let size_mm = (0..b.rows)
                .map(|k| (block[k] * problem.sigmas.sigma(kind, k)).powi(2))
                .sum::<f64>()
                .sqrt();
            out.push(Outlier {
                reading: b.reading,
                pose_id: reading.pose_id,
                size_sigma,
                size_mm,
            });
        }
    }
    out.sort_by(|a, b| b.size_sigma.total_cmp(&a.size_sigma));
    out
}
