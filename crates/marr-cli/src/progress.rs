//! Progress display: an indicatif spinner on stderr, hidden when stderr is not a terminal
//! or `--json` / `--quiet` asks for clean output.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// A named stage with a spinner; prints nothing unless stderr is a terminal.
pub struct Stage {
    bar: ProgressBar,
    start: Instant,
}

impl Stage {
    /// Starts a spinner labelled `msg`.
    pub fn start(msg: &str, quiet: bool) -> Self {
        let bar = if quiet || !std::io::stderr().is_terminal() {
            ProgressBar::with_draw_target(None, ProgressDrawTarget::hidden())
        } else {
            let b = ProgressBar::new_spinner();
            b.set_style(
                ProgressStyle::with_template("{spinner} {msg} [{elapsed_precise}]")
                    .unwrap_or_else(|_| ProgressStyle::default_spinner()),
            );
            b.enable_steady_tick(Duration::from_millis(100));
            b
        };
        bar.set_message(msg.to_string());
        Self {
            bar,
            start: Instant::now(),
        }
    }

    /// Ends the spinner and returns the elapsed seconds.
    pub fn finish(self) -> f64 {
        self.bar.finish_and_clear();
        self.start.elapsed().as_secs_f64()
    }
}

/// A progress bar over a known count (points read, say); prints nothing unless stderr is a
/// terminal and output is not quiet.
pub struct Progress {
    bar: ProgressBar,
}

impl Progress {
    /// Starts a bar labelled `msg` over `total` units.
    pub fn start(msg: &str, total: u64, quiet: bool) -> Self {
        let bar = if quiet || !std::io::stderr().is_terminal() {
            ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden())
        } else {
            let b = ProgressBar::new(total);
            b.set_style(
                ProgressStyle::with_template(
                    "{msg} [{bar:30}] {human_pos}/{human_len} ({percent} %, {eta} left)",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            b
        };
        bar.set_message(msg.to_string());
        Self { bar }
    }

    /// Advances by `n` units.
    pub fn inc(&self, n: u64) {
        self.bar.inc(n);
    }

    /// Ends and clears the bar.
    pub fn finish(self) {
        self.bar.finish_and_clear();
    }
}
