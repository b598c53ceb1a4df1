//! Wall time per stage of a calibration run, so that a user sees where the time goes, and the
//! stage a run is in, for a progress display.

use std::time::Instant;

use serde::Serialize;

/// Seconds (wall clock) spent in each stage of a calibration run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StageTimes {
    /// Reading the model, the fixture and the measurement CSV.
    pub read_s: f64,
    /// Checking the request against the problem (names, held parameters, outputs).
    pub check_s: f64,
    /// The identifiability analysis that chooses what to hold fixed (0 when it is skipped).
    pub identifiability_s: f64,
    /// Levenberg-Marquardt, with its residual statistics at the solution.
    pub solve_s: f64,
    /// The covariance, standard deviations and correlations.
    pub uncertainty_s: f64,
    /// Residual statistics before, outliers, the parameter table and the report text.
    pub report_s: f64,
    /// Writing the report and putting the calibrated model in place (the CLI writes and
    /// flushes the model file beside its path during `report_s`, and renames it here).
    pub write_s: f64,
    /// From the first stage's start to the last one's end.
    pub total_s: f64,
}

impl StageTimes {
    /// One line for people: `read 0.012 s, check 0.000 s, ...`.
    pub fn summary_line(&self) -> String {
        let stages = [
            ("read", self.read_s),
            ("check", self.check_s),
            ("identifiability", self.identifiability_s),
            ("solve", self.solve_s),
            ("uncertainty", self.uncertainty_s),
            ("report", self.report_s),
            ("write", self.write_s),
            ("total", self.total_s),
        ];
        stages
            .iter()
            .map(|(name, s)| format!("{name} {s:.3} s"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// What a calibration run is doing, told to a progress display as each step starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Progress {
    /// The identifiability analysis at the design values.
    Identifiability,
    /// Levenberg-Marquardt iteration `iteration` (from 1) starts; `cost` is `1/2 chi^2` so far.
    Iteration { iteration: usize, cost: f64 },
    /// The covariance and the report's figures.
    Report,
}

/// A progress display that shows nothing.
pub fn no_progress(_: Progress) {}

/// A stopwatch whose laps are charged to stages.
#[derive(Clone, Copy, Debug)]
pub struct StageClock {
    start: Instant,
    last: Instant,
}

impl StageClock {
    pub fn start() -> StageClock {
        let now = Instant::now();
        StageClock {
            start: now,
            last: now,
        }
    }
    /// Seconds since the previous lap (or the start); the next lap starts now.
    pub fn lap(&mut self) -> f64 {
        let now = Instant::now();
        let s = (now - self.last).as_secs_f64();
        self.last = now;
        s
    }
    /// Seconds since the start.
    pub fn total(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }
}

/// Median, least and largest of repeated timings (s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TimeSpread {
    pub median_s: f64,
    pub min_s: f64,
    pub max_s: f64,
}

impl TimeSpread {
    /// Of `times_s` (not empty).
    pub fn of(times_s: &[f64]) -> TimeSpread {
        let mut sorted = times_s.to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let median_s = if n % 2 == 1 {
            sorted[n / 2]
        } else {
            0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
        };
        TimeSpread {
            median_s,
            min_s: sorted[0],
            max_s: sorted[n - 1],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn laps_add_up_to_the_total_and_the_line_names_every_stage() {
        let mut clock = StageClock::start();
        let mut t = StageTimes::default();
        std::thread::sleep(std::time::Duration::from_millis(2));
        t.read_s = clock.lap();
        t.solve_s = clock.lap();
        t.total_s = clock.total();
        assert!(t.read_s >= 0.002, "{t:?}");
        assert!(t.read_s + t.solve_s <= t.total_s, "{t:?}");
        let line = t.summary_line();
        for name in [
            "read",
            "check",
            "identifiability",
            "solve",
            "uncertainty",
            "report",
        ] {
            assert!(line.contains(&format!("{name} ")), "{line}");
        }
        assert!(
            line.starts_with(&format!("read {:.3} s", t.read_s)),
            "{line}"
        );
    }
}
