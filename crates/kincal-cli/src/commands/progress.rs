//! Progress on long work: a spinner on stderr, drawn only when stderr is a terminal (indicatif
//! hides it otherwise, so pipes and logs stay clean).

use std::path::Path;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};
use kincal::solve::timing::Progress;

/// Measurement files above this size (about 10^5 readings) get a progress display.
pub const LARGE_DATA_BYTES: u64 = 7_000_000;

/// A ticking spinner with the elapsed time and a message.
pub fn spinner() -> ProgressBar {
    let bar = ProgressBar::new_spinner();
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed:>3}] {msg}").expect("valid template"),
    );
    bar.enable_steady_tick(Duration::from_millis(100));
    bar
}

/// [`spinner`] for a measurement file of more than [`LARGE_DATA_BYTES`], else a hidden one.
pub fn spinner_for_data(data: &Path) -> ProgressBar {
    let large = std::fs::metadata(data).is_ok_and(|m| m.len() > LARGE_DATA_BYTES);
    if large {
        let bar = spinner();
        bar.set_message(format!("reading {}", data.display()));
        bar
    } else {
        ProgressBar::hidden()
    }
}

/// The line a calibration stage shows.
pub fn progress_text(p: Progress) -> String {
    match p {
        Progress::Identifiability => "identifiability analysis at the design values".to_string(),
        Progress::Iteration { iteration, cost } => {
            format!("Levenberg-Marquardt iteration {iteration} (cost {cost:.6e})")
        }
        Progress::Report => "covariance and report".to_string(),
    }
}
