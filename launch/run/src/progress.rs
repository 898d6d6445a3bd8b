//! Progress of long commands (`train`, `sweep`, `experiment`, `eval`): a bar with its ETA and
//! the latest figures (env steps/s, recent RT) when stderr is a terminal; the plain lines as
//! before when it is not (a log file, CI), so nothing a log held is lost.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;

/// What a bar counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Seconds of a wall-time budget.
    Seconds,
    /// Env steps of an env-step budget.
    EnvSteps,
    /// Items: runs, episodes, evaluation cells.
    Items,
}

/// A bar on a terminal, or the lines it would show.
pub struct Progress {
    bar: Option<ProgressBar>,
    /// Print the lines (no bar, not quiet).
    lines: bool,
}

impl Progress {
    /// A bar of `total` `unit`s, unless `quiet` (nothing shown) or stderr is not a terminal
    /// (the lines go to stderr as they come).
    pub fn new(total: u64, unit: Unit, quiet: bool) -> Self {
        Self::with_terminal(total, unit, quiet, std::io::stderr().is_terminal())
    }

    /// A bar on a terminal, and nothing otherwise: for commands whose output off a terminal
    /// stays as it was (`eval`).
    pub fn bar_only(total: u64, unit: Unit) -> Self {
        let mut p = Self::new(total, unit, false);
        p.lines = false;
        p
    }

    fn with_terminal(total: u64, unit: Unit, quiet: bool, terminal: bool) -> Self {
        if quiet || !terminal {
            return Self { bar: None, lines: !quiet };
        }
        let count = match unit {
            Unit::Seconds => "{elapsed_precise}",
            Unit::EnvSteps => "{human_pos}/{human_len} env steps",
            Unit::Items => "{pos}/{len}",
        };
        let template = format!("{count} [{{wide_bar}}] {{percent}}% ETA {{eta}}\n{{msg}}");
        let style = ProgressStyle::with_template(&template).expect("a valid template");
        let bar = ProgressBar::with_draw_target(Some(total.max(1)), ProgressDrawTarget::stderr())
            .with_style(style.progress_chars("=> "));
        Self { bar: Some(bar), lines: false }
    }

    /// Whether a bar is shown.
    pub fn is_bar(&self) -> bool {
        self.bar.is_some()
    }

    /// The bar's position and latest figures; without a bar `line` is printed as it was.
    pub fn update(&self, position: u64, line: &str) {
        match &self.bar {
            Some(b) => {
                b.set_position(position.min(b.length().unwrap_or(u64::MAX)));
                b.set_message(line.to_string());
            }
            None if self.lines => eprintln!("{line}"),
            None => {}
        }
    }

    /// A line that stays (an event: a run done, a stage started), above the bar.
    pub fn println(&self, line: &str) {
        match &self.bar {
            Some(b) => b.println(line),
            None if self.lines => eprintln!("{line}"),
            None => {}
        }
    }

    /// Leave the bar as it ended.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish();
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_a_terminal_there_is_no_bar_and_quiet_shows_nothing() {
        let lines = Progress::with_terminal(10, Unit::Items, false, false);
        assert!(!lines.is_bar() && lines.lines, "a log gets the lines");
        let quiet = Progress::with_terminal(10, Unit::Items, true, true);
        assert!(!quiet.is_bar() && !quiet.lines, "quiet: nothing");
        let p = Progress::with_terminal(100, Unit::EnvSteps, false, true);
        assert!(p.is_bar());
        p.update(250, "past the end is clamped");
        assert_eq!(p.bar.as_ref().unwrap().position(), 100);
    }
}
