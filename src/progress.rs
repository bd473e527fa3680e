//! The one progress-bar style of every long stage (runs, specimen building, calibration): steps
//! done of the total, rate and time left, on stderr; hidden when the user asked for quiet.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `steps` steps, labelled `prefix` (may be empty), or a hidden one when `!show`.
pub fn step_bar(show: bool, steps: u64, prefix: &str) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(steps);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} {elapsed_precise} [{bar:32}] {pos}/{len} steps ({per_sec}, eta {eta}) {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_prefix(prefix.to_string());
    bar
}
