//! Provides the A/B run's progress bar: the frames done over all runs of the report (timed
//! runs, reference, equal rays, sweep), with the elapsed time and an estimate of the rest.

use std::io::{IsTerminal, Write};
use std::time::Instant;

/// A progress bar on standard error: redrawn in place on a terminal, else one line per tenth.
pub(super) struct Bar {
    total: u64,
    done: u64,
    start: Instant,
    what: String,
    tty: bool,
    last_tenth: u64,
    quiet: bool,
}

impl Bar {
    /// A bar over `total` frames of work.
    pub fn new(total: u64, quiet: bool) -> Bar {
        Bar {
            total: total.max(1),
            done: 0,
            start: Instant::now(),
            what: String::new(),
            tty: std::io::stderr().is_terminal(),
            last_tenth: 0,
            quiet,
        }
    }

    /// Names the run in progress (shown beside the bar).
    pub fn stage(&mut self, what: &str) {
        what.clone_into(&mut self.what);
        if !self.tty && !self.quiet {
            eprintln!("ab: {what}");
        }
        self.draw();
    }

    /// Adds `frames` done.
    pub fn advance(&mut self, frames: u64) {
        self.done = (self.done + frames).min(self.total);
        self.draw();
    }

    /// The line the bar shows: fraction, elapsed time and remaining time at the pace so far.
    pub fn line(&self) -> String {
        let fraction = self.done as f64 / self.total as f64;
        let elapsed = self.start.elapsed().as_secs_f64();
        let eta = if self.done > 0 {
            format!("{} left", clock(elapsed / fraction - elapsed))
        } else {
            "estimating".to_string()
        };
        let width = 30;
        let full = ((fraction * width as f64) as usize).min(width);
        format!(
            "[{}{}] {:>3.0}% {} elapsed, {eta}  {}",
            "#".repeat(full),
            ".".repeat(width - full),
            fraction * 100.0,
            clock(elapsed),
            self.what
        )
    }

    fn draw(&mut self) {
        if self.quiet {
            return;
        }
        if self.tty {
            let mut err = std::io::stderr();
            let _ = write!(err, "\r\x1b[2K{}", self.line());
            let _ = err.flush();
        } else {
            let tenth = self.done * 10 / self.total;
            if tenth > self.last_tenth {
                self.last_tenth = tenth;
                eprintln!("ab: {}", self.line());
            }
        }
    }

    /// Ends the bar's line.
    pub fn finish(&mut self) {
        if self.tty && !self.quiet {
            eprintln!();
        }
    }
}

/// `secs` as `1h02m`, `3m05s` or `12s`.
pub(super) fn clock(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, s % 3600 / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_reads_hours_minutes_or_seconds() {
        assert_eq!(clock(12.4), "12s");
        assert_eq!(clock(185.0), "3m05s");
        assert_eq!(clock(3720.0), "1h02m");
    }

    #[test]
    fn the_bar_shows_the_fraction_done() {
        let mut bar = Bar::new(200, true);
        assert!(bar.line().contains("  0%"), "{}", bar.line());
        assert!(bar.line().contains("estimating"));
        bar.advance(50);
        let line = bar.line();
        assert!(line.contains(" 25%") && line.contains("left"), "{line}");
        assert!(line.starts_with(&format!("[{}{}]", "#".repeat(7), ".".repeat(23))));
        bar.advance(1000);
        assert!(bar.line().contains("100%"));
    }
}
