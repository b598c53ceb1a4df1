//! Residual diagnostics: statistics of the physical residuals per kind, and the outlier report.
//! Rows map back to readings through [`Problem::row_blocks`].

use serde::Serialize;

use crate::measure::measurement::{ObservationKind, ReadingRef};
use crate::measure::problem::{Problem, RowBlock};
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
    /// Ball-in-socket, per axis (mm).
    Socket,
    /// Known distance between sockets (mm).
    Distance,
    /// Prior on an unknown (in the unknown's unit).
    Prior,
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
            ObservationKind::Socket => ResidualKind::Socket,
            ObservationKind::Distance => ResidualKind::Distance,
            ObservationKind::Prior => ResidualKind::Prior,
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

/// The weighted residuals of every reading of a problem at one set of unknowns (as
/// [`Problem::evaluate_rows`] gives them, no loss applied), from one pass over the data: every
/// residual figure of a report derives from them.
pub struct Residuals<'p> {
    problem: &'p Problem<'p>,
    weighted: Vec<f64>,
}

impl<'p> Residuals<'p> {
    /// The residuals of `problem` at unknowns `params`.
    pub fn at(problem: &'p Problem<'p>, params: &[f64]) -> Residuals<'p> {
        Residuals {
            problem,
            weighted: all_residuals(problem, params),
        }
    }

    /// Residuals already evaluated: `weighted` holds every row of `problem` in order.
    pub fn from_weighted(problem: &'p Problem<'p>, weighted: Vec<f64>) -> Residuals<'p> {
        assert_eq!(
            weighted.len(),
            problem.n_residuals(),
            "one value per residual row"
        );
        Residuals { problem, weighted }
    }

    /// The weighted residuals, given back.
    pub fn into_weighted(self) -> Vec<f64> {
        self.weighted
    }

    /// Every weighted residual row (in sigma), in reading order.
    pub fn weighted(&self) -> &[f64] {
        &self.weighted
    }

    /// The problem they are residuals of.
    pub fn problem(&self) -> &'p Problem<'p> {
        self.problem
    }

    /// Physical residuals grouped by kind (in [`ResidualKind`] order; kinds without data are
    /// left out).
    pub fn statistics(&self) -> Vec<ResidualStats> {
        let problem = self.problem;
        let mut groups: [Vec<f64>; 7] = Default::default();
        for b in problem.row_blocks() {
            let obs = &problem.data.reading(b.reading).observation;
            for k in 0..b.rows {
                let rk = ResidualKind::of(obs.kind(), k);
                groups[rk as usize]
                    .push(self.weighted[b.first_row + k] * problem.sigmas.row_sigma(obs, k));
            }
        }
        let kinds = [
            ResidualKind::BallBar,
            ResidualKind::Position,
            ResidualKind::PosePosition,
            ResidualKind::PoseOrientation,
            ResidualKind::Socket,
            ResidualKind::Distance,
            ResidualKind::Prior,
        ];
        kinds
            .into_iter()
            .zip(groups)
            .filter(|(_, v)| !v.is_empty())
            .map(|(k, v)| ResidualStats::from_values(k, v))
            .collect()
    }

    /// Readings whose weighted residual norm exceeds `threshold_sigma`, largest first.
    pub fn outliers(&self, threshold_sigma: f64) -> Vec<Outlier> {
        find_outliers(self.problem, &self.weighted, threshold_sigma)
    }

    /// Row `k` of block `b` (a reading of `kind`) in its physical unit (mm or deg).
    fn physical(&self, b: &RowBlock, kind: ObservationKind, k: usize) -> f64 {
        self.weighted[b.first_row + k] * self.problem.sigmas.sigma(kind, k)
    }

    /// Every scalar residual in its physical unit, in reading order.
    pub fn rows(&self) -> Vec<RowResidual> {
        let problem = self.problem;
        let mut out = Vec::with_capacity(self.weighted.len());
        for b in problem.row_blocks() {
            let kind = problem.data.reading(b.reading).observation.kind();
            for k in 0..b.rows {
                out.push(RowResidual {
                    reading: b.reading,
                    kind: ResidualKind::of(kind, k),
                    value: self.physical(&b, kind, k),
                });
            }
        }
        out
    }
}

/// Physical residuals of every reading at unknowns `params`, grouped by kind (in
/// [`ResidualKind`] order; kinds without data are left out).
pub fn residual_statistics(problem: &Problem, params: &[f64]) -> Vec<ResidualStats> {
    Residuals::at(problem, params).statistics()
}

/// The sigma of every scalar residual row of `problem`'s data, in order.
pub fn row_sigmas(problem: &Problem) -> Vec<f64> {
    let mut out = Vec::with_capacity(problem.n_residuals());
    for reading in problem.data.readings() {
        for k in 0..reading.observation.dim() {
            out.push(problem.sigmas.row_sigma(&reading.observation, k));
        }
    }
    out
}

/// One reading whose weighted residual is beyond the outlier threshold.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Outlier {
    /// Position of the reading in the data set (0-based, for code; not in the JSON).
    #[serde(skip)]
    pub index: usize,
    /// The reading as a user finds it: its CSV line, else its 1-based number.
    pub reading: ReadingRef,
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
    Residuals::at(problem, params).outliers(threshold_sigma)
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
            let size_mm = (0..b.rows)
                .map(|k| (block[k] * problem.sigmas.row_sigma(&reading.observation, k)).powi(2))
                .sum::<f64>()
                .sqrt();
            out.push(Outlier {
                index: b.reading,
                reading: problem.data.reading_ref(b.reading),
                pose_id: reading.pose_id,
                size_sigma,
                size_mm,
            });
        }
    }
    out.sort_by(|a, b| b.size_sigma.total_cmp(&a.size_sigma));
    out
}

/// A robust fit judged on its inliers: the readings within the loss scale, where the loss is
/// plain least squares. The outliers it down-weighted would otherwise dominate the chi-square of
/// a fit that has set them aside.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct InlierFit {
    /// Readings whose weighted residual norm is within the loss scale.
    pub inliers: usize,
    /// Readings beyond it, which the loss down-weighted.
    pub downweighted: usize,
    /// `sum r^2 / (inlier rows - rank)` over the inliers' weighted residuals (0 when no degree of
    /// freedom is left). Truncating at the scale lowers it a little (to 0.97 at 3 sigma for
    /// Gaussian noise).
    pub reduced_chi_square: f64,
}

/// [`InlierFit`] of `problem` at `params` for a loss of scale `scale_sigma`, with `rank` the
/// rank of the free Jacobian.
pub fn inlier_fit(problem: &Problem, params: &[f64], scale_sigma: f64, rank: usize) -> InlierFit {
    Residuals::at(problem, params).inlier_fit(scale_sigma, rank)
}

impl Residuals<'_> {
    /// [`InlierFit`] for a loss of scale `scale_sigma`, with `rank` the rank of the free
    /// Jacobian.
    pub fn inlier_fit(&self, scale_sigma: f64, rank: usize) -> InlierFit {
        let (problem, weighted) = (self.problem, &self.weighted);
        let (mut inliers, mut rows, mut sum) = (0, 0, 0.0);
        let mut downweighted = 0;
        for b in problem.row_blocks() {
            let s: f64 = weighted[b.first_row..b.first_row + b.rows]
                .iter()
                .map(|r| r * r)
                .sum();
            if s <= scale_sigma * scale_sigma {
                inliers += 1;
                rows += b.rows;
                sum += s;
            } else {
                downweighted += 1;
            }
        }
        let dof = rows.saturating_sub(rank);
        InlierFit {
            inliers,
            downweighted,
            reduced_chi_square: if dof > 0 { sum / dof as f64 } else { 0.0 },
        }
    }
}

/// One scalar residual row at the solution, in its physical unit, with the reading it came from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RowResidual {
    /// Position of the reading in the data set (0-based, for code; not in the JSON).
    #[serde(skip)]
    pub reading: usize,
    pub kind: ResidualKind,
    /// `measured - computed` (mm or deg).
    pub value: f64,
}

/// Every scalar residual of `problem`'s data at unknowns `params`, in reading order.
pub fn row_residuals(problem: &Problem, params: &[f64]) -> Vec<RowResidual> {
    Residuals::at(problem, params).rows()
}

/// A histogram whose bins cover every value (none is dropped), with the Gaussian of the same
/// mean and standard deviation to draw over it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Histogram {
    /// Left edge of the first bin.
    pub lo: f64,
    /// Bin width (same unit as the values).
    pub width: f64,
    /// Counts per bin; they sum to `n`.
    pub counts: Vec<usize>,
    pub n: usize,
    pub mean: f64,
    /// Population standard deviation.
    pub sd: f64,
}

impl Histogram {
    /// Right edge of the last bin.
    pub fn hi(&self) -> f64 {
        self.lo + self.width * self.counts.len() as f64
    }
    /// The Gaussian of `mean` and `sd` at `x`, scaled to the histogram's area (readings per bin).
    pub fn gaussian(&self, x: f64) -> f64 {
        let sd = self.sd.max(1e-300);
        self.n as f64 * self.width * (-(x - self.mean).powi(2) / (2.0 * sd * sd)).exp()
            / (sd * (2.0 * std::f64::consts::PI).sqrt())
    }
}

/// `bins` equal bins (at least 1) symmetric about the mean, wide enough for the farthest value
/// and at least +-4 sd (so the Gaussian's tails show). Empty input gives an empty histogram.
pub fn histogram(values: &[f64], bins: usize) -> Histogram {
    let bins = bins.max(1);
    let n = values.len();
    let mean = values.iter().sum::<f64>() / n.max(1) as f64;
    let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n.max(1) as f64).sqrt();
    let far = values.iter().fold(0.0f64, |m, v| m.max((v - mean).abs()));
    // A hair beyond the farthest value, so that it falls inside the last bin, not on its edge.
    let half = (4.0 * sd).max(far * (1.0 + 1e-9)).max(1e-12);
    let lo = mean - half;
    let width = 2.0 * half / bins as f64;
    let mut counts = vec![0usize; if n == 0 { 0 } else { bins }];
    for &v in values {
        let k = (((v - lo) / width).floor().max(0.0) as usize).min(bins - 1);
        counts[k] += 1;
    }
    Histogram {
        lo,
        width,
        counts,
        n,
        mean,
        sd,
    }
}

/// The 3-D position error per measured point (laser-tracker or pose readings): one distance per
/// reading, `|measured - computed|`, not per coordinate.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PointErrorStats {
    /// [`ResidualKind::Position`] or [`ResidualKind::PosePosition`].
    pub kind: ResidualKind,
    /// Number of points (readings).
    pub points: usize,
    pub rms_mm: f64,
    pub mean_mm: f64,
    pub max_mm: f64,
    /// Percentiles of the distance (nearest rank).
    pub p50_mm: f64,
    pub p90_mm: f64,
    pub p95_mm: f64,
    pub p99_mm: f64,
}

/// Nearest-rank percentiles `ps` of `v` (reordered in place).
fn percentiles<const N: usize>(v: &mut [f64], ps: [f64; N]) -> [f64; N] {
    let n = v.len();
    ps.map(|p| {
        let k = ((p * n as f64).ceil() as usize).clamp(1, n) - 1;
        *v.select_nth_unstable_by(k, f64::total_cmp).1
    })
}

/// Per-point 3-D position errors of every position and pose reading at unknowns `params`.
pub fn point_error_statistics(problem: &Problem, params: &[f64]) -> Vec<PointErrorStats> {
    Residuals::at(problem, params).point_errors()
}

impl Residuals<'_> {
    /// Per-point 3-D position errors of every position and pose reading.
    pub fn point_errors(&self) -> Vec<PointErrorStats> {
        let problem = self.problem;
        let mut groups: [Vec<f64>; 2] = Default::default();
        // The first three rows of a position or pose reading are its position (mm).
        for b in problem.row_blocks() {
            let kind = problem.data.reading(b.reading).observation.kind();
            let g = match ResidualKind::of(kind, 0) {
                ResidualKind::Position => 0,
                ResidualKind::PosePosition => 1,
                _ => continue,
            };
            let d = (0..3)
                .map(|k| self.physical(&b, kind, k))
                .map(|v| v * v)
                .sum::<f64>();
            groups[g].push(d.sqrt());
        }
        [ResidualKind::Position, ResidualKind::PosePosition]
            .into_iter()
            .zip(groups)
            .filter(|(_, v)| !v.is_empty())
            .map(|(kind, mut v)| {
                let n = v.len() as f64;
                let rms_mm = (v.iter().map(|d| d * d).sum::<f64>() / n).sqrt();
                let mean_mm = v.iter().sum::<f64>() / n;
                let [p50_mm, p90_mm, p95_mm, p99_mm, max_mm] =
                    percentiles(&mut v, [0.5, 0.9, 0.95, 0.99, 1.0]);
                PointErrorStats {
                    kind,
                    points: v.len(),
                    rms_mm,
                    mean_mm,
                    max_mm,
                    p50_mm,
                    p90_mm,
                    p95_mm,
                    p99_mm,
                }
            })
            .collect()
    }
}

/// Residual statistics of one pairing (chuck, sphere, bar), one tracked sphere, or the pose
/// readings: a bar set wrong or a loose chuck shows as one group off the others.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GroupStats {
    /// `"chuck 1 / sphere 2 / bar460"`, `"sphere 2 (position)"` or `"pose"` (1-based).
    pub label: String,
    pub kind: ResidualKind,
    pub unit: &'static str,
    pub readings: usize,
    /// Mean signed length residual (ball-bar groups only; a bar offset shows here).
    pub mean: Option<f64>,
    /// RMS of the per-reading residual (length, or 3-D distance for positions).
    pub rms: f64,
    pub max_abs: f64,
}

/// Residual statistics per pairing at unknowns `params`, in order of first appearance.
pub fn group_statistics(problem: &Problem, params: &[f64]) -> Vec<GroupStats> {
    Residuals::at(problem, params).groups()
}

impl Residuals<'_> {
    /// Residual statistics per pairing, in order of first appearance.
    pub fn groups(&self) -> Vec<GroupStats> {
        use crate::measure::measurement::Observation;
        let problem = self.problem;
        let mut labels: Vec<(String, ResidualKind)> = Vec::new();
        let mut sums: Vec<(usize, f64, f64, f64)> = Vec::new();
        // The group of each distinct key; a label is made once per key, not per reading.
        let mut keys: Vec<((u8, usize, usize, usize), usize)> = Vec::new();
        for b in problem.row_blocks() {
            let obs = problem.data.reading(b.reading).observation;
            let key = match obs {
                Observation::BallBar {
                    chuck, sphere, bar, ..
                } => (0, chuck, sphere, bar),
                Observation::Position { sphere, .. } => (1, sphere, 0, 0),
                Observation::Pose { .. } => (2, 0, 0, 0),
                Observation::Socket { socket, .. } => {
                    (3, socket, problem.data.station(b.reading), 0)
                }
                Observation::Distance { a, b: s, .. } => (4, a, s, 0),
                Observation::Prior { .. } => (5, 0, 0, 0),
            };
            let g = match keys.iter().find(|(k, _)| *k == key) {
                Some(&(_, g)) => g,
                None => {
                    let (label, kind) = group_label(problem, b.reading, &obs);
                    let g = match labels.iter().position(|(l, _)| *l == label) {
                        Some(g) => g,
                        None => {
                            labels.push((label, kind));
                            sums.push((0, 0.0, 0.0, 0.0));
                            labels.len() - 1
                        }
                    };
                    keys.push((key, g));
                    g
                }
            };
            let kind = obs.kind();
            let value = |k: usize| self.physical(&b, kind, k);
            let signed = value(0);
            let size = (0..b.rows.min(3))
                .map(|k| value(k) * value(k))
                .sum::<f64>()
                .sqrt();
            let s = &mut sums[g];
            s.0 += 1;
            s.1 += signed;
            s.2 += size * size;
            s.3 = s.3.max(size);
        }
        labels
            .into_iter()
            .zip(sums)
            .map(|((label, kind), (n, sum, sq, max))| GroupStats {
                label,
                kind,
                unit: "mm",
                readings: n,
                mean: (kind == ResidualKind::BallBar).then(|| sum / n as f64),
                rms: (sq / n as f64).sqrt(),
                max_abs: max,
            })
            .collect()
    }
}

/// The label and kind of the group reading `i` (observation `obs`) belongs to.
fn group_label(
    problem: &Problem,
    i: usize,
    obs: &crate::measure::measurement::Observation,
) -> (String, ResidualKind) {
    use crate::measure::measurement::Observation;
    match *obs {
        Observation::BallBar {
            chuck, sphere, bar, ..
        } => (
            format!(
                "chuck {} / sphere {} / {}",
                chuck + 1,
                sphere + 1,
                problem
                    .fixture
                    .bars
                    .get(bar)
                    .map_or("?", |b| b.name.as_str())
            ),
            ResidualKind::BallBar,
        ),
        Observation::Position { sphere, .. } => (
            format!("sphere {} (position)", sphere + 1),
            ResidualKind::Position,
        ),
        Observation::Pose { .. } => ("pose".to_string(), ResidualKind::PosePosition),
        Observation::Socket { socket, .. } => (
            format!(
                "station {} / socket {socket}",
                problem
                    .data
                    .station_names
                    .get(problem.data.station(i))
                    .map_or("?", String::as_str)
            ),
            ResidualKind::Socket,
        ),
        Observation::Distance { a, b: s, .. } => (
            format!("distance socket {a} - socket {s}"),
            ResidualKind::Distance,
        ),
        Observation::Prior { .. } => ("prior".to_string(), ResidualKind::Prior),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_bins_hold_every_value_even_far_ones() {
        // 200 values near 0 and one 40 sd out: a +-4 sd axis would drop it.
        let mut v: Vec<f64> = (0..200)
            .map(|i| ((i * 37) % 21) as f64 * 0.001 - 0.01)
            .collect();
        v.push(0.3);
        let h = histogram(&v, 40);
        assert_eq!(h.counts.iter().sum::<usize>(), v.len());
        assert_eq!(h.n, v.len());
        assert!(h.lo <= -0.01 && h.hi() > 0.3, "{} .. {}", h.lo, h.hi());
        assert_eq!(
            *h.counts.last().unwrap(),
            1,
            "the far value is in the last bin"
        );
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        assert!((h.mean - mean).abs() < 1e-15);
        // The Gaussian's area over the bins is close to n.
        let area: f64 = (0..4000)
            .map(|i| h.gaussian(h.lo + (h.hi() - h.lo) * (i as f64 + 0.5) / 4000.0))
            .sum::<f64>()
            * (h.hi() - h.lo)
            / 4000.0
            / h.width;
        assert!(
            (area - v.len() as f64).abs() < 0.01 * v.len() as f64,
            "{area}"
        );
        assert!(histogram(&[], 10).counts.is_empty());
    }
}
