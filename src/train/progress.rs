//! Training progress on stderr: a live bar on a terminal, sparse plain lines in logs.
//!
//! On a terminal an indicatif bar shows steps, steps/s, the recent mean return and the ETA.
//! When stderr is a file or a pipe (CI, `nohup`, a cluster job) a bar would fill the log with
//! carriage returns, so a plain line is printed instead, at most every [`PLAIN_INTERVAL`] unless
//! another tenth of the run has been completed since the last line. A run of zero steps shows
//! nothing.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// The longest gap between two plain lines while progress is below the next 10% mark.
pub const PLAIN_INTERVAL: Duration = Duration::from_secs(5);

/// Reports training progress. `update` is cheap enough to call every iteration.
pub struct Progress {
    total: u64,
    label: String,
    started: Instant,
    /// The first step reported and when: a resumed run starts far from 0, and its rate and ETA
    /// count only the steps run since.
    origin: Option<(u64, Instant)>,
    /// The checkpoint step a resumed run started from, for the closing line. Not the first
    /// step reported: a fresh PPO run first reports after its first rollout.
    resumed: Option<u64>,
    sink: Sink,
}

enum Sink {
    /// `total == 0`: nothing to show.
    Silent,
    Bar(ProgressBar),
    Plain {
        out: Box<dyn Write + Send>,
        throttle: Throttle,
        last_step: u64,
    },
}

impl Progress {
    /// Progress towards `total_steps` env steps, lines prefixed with `label` (e.g. `"sac
    /// pendulum"`).
    pub fn new(total_steps: u64, label: &str) -> Progress {
        let sink = if total_steps == 0 {
            Sink::Silent
        } else if std::io::stderr().is_terminal() {
            let bar =
                ProgressBar::with_draw_target(Some(total_steps), ProgressDrawTarget::stderr());
            // Invariant: the template is a constant that indicatif accepts (tested below).
            bar.set_style(
                ProgressStyle::with_template(BAR_TEMPLATE)
                    .expect("valid template")
                    .progress_chars("=> "),
            );
            bar.set_prefix(label.to_string());
            Sink::Bar(bar)
        } else {
            return Progress::plain(total_steps, label, Box::new(std::io::stderr()));
        };
        Progress::with_sink(total_steps, label, sink)
    }

    /// Plain-line progress written to `out` (the non-terminal mode, for tests and logs).
    fn plain(total_steps: u64, label: &str, out: Box<dyn Write + Send>) -> Progress {
        let sink = if total_steps == 0 {
            Sink::Silent
        } else {
            Sink::Plain { out, throttle: Throttle::new(Instant::now()), last_step: 0 }
        };
        Progress::with_sink(total_steps, label, sink)
    }

    fn with_sink(total: u64, label: &str, sink: Sink) -> Progress {
        Progress {
            total,
            label: label.to_string(),
            started: Instant::now(),
            origin: None,
            resumed: None,
            sink,
        }
    }

    /// Marks the run as resumed from the checkpoint at `step`, which the closing line names.
    pub fn resumed_at(mut self, step: u64) -> Progress {
        self.resumed = Some(step);
        self
    }

    /// Reports that `step` env steps are done, with the latest metrics: `"return"` or
    /// `"episode_return"` (the caller's recent mean episode return; NaN before the first episode
    /// ends, shown as `-`) and `"sps"` or `"steps_per_s"` (env steps per second) are shown
    /// specially, any other metric as `name value`.
    pub fn update(&mut self, step: u64, metrics: &[(&str, f64)]) {
        let first = self.origin.is_none();
        let (from, since) = *self.origin.get_or_insert((step, Instant::now()));
        match &mut self.sink {
            Sink::Silent => {}
            Sink::Bar(bar) => {
                bar.set_position(step.min(self.total));
                if first {
                    // The jump to a resumed run's step is not progress made at some rate.
                    bar.reset_eta();
                }
                bar.set_message(format_metrics(metrics));
            }
            Sink::Plain { out, throttle, last_step } => {
                *last_step = step;
                if throttle.due(Instant::now(), step, self.total) {
                    let run = (step.saturating_sub(from), since.elapsed());
                    let line = plain_line(&self.label, step, self.total, run, metrics);
                    // Progress is best effort: a closed stderr must not stop training.
                    let _ = writeln!(out, "{line}");
                }
            }
        }
    }

    /// Ends the display: the bar stays on screen at its final position; in plain mode one last
    /// line says how long the run took.
    pub fn finish(&mut self) {
        let elapsed = self.started.elapsed();
        match &mut self.sink {
            Sink::Silent => {}
            Sink::Bar(bar) => bar.finish(),
            Sink::Plain { out, last_step, .. } => {
                let resumed = match self.resumed {
                    Some(from) => {
                        format!(" ({} since the resume at {from})", last_step.saturating_sub(from))
                    }
                    None => String::new(),
                };
                let _ = writeln!(
                    out,
                    "{}: done, {} steps{resumed} in {}",
                    self.label,
                    last_step,
                    format_duration(elapsed)
                );
            }
        }
        self.sink = Sink::Silent;
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        // An error return mid-run leaves the bar where it stopped instead of erasing it.
        if let Sink::Bar(bar) = &self.sink {
            bar.abandon();
        }
    }
}

const BAR_TEMPLATE: &str = "{prefix} [{bar:30}] {human_pos}/{human_len} {msg} ETA {eta}";

/// When the next plain line is due.
struct Throttle {
    last_print: Instant,
    /// The last tenth of the run reported (0..=10).
    last_decile: u64,
}

impl Throttle {
    fn new(now: Instant) -> Throttle {
        Throttle { last_print: now, last_decile: 0 }
    }

    fn due(&mut self, now: Instant, step: u64, total: u64) -> bool {
        let decile = (step.min(total) as u128 * 10 / total.max(1) as u128) as u64;
        let due =
            decile > self.last_decile || now.duration_since(self.last_print) >= PLAIN_INTERVAL;
        if due {
            self.last_print = now;
            self.last_decile = self.last_decile.max(decile);
        }
        due
    }
}

/// `sac pendulum: 12000/100000 (12%), 4.1k steps/s, return -812.3, ETA 21s`. The ETA extrapolates
/// `run`: the steps made since the first report and the time they took.
fn plain_line(
    label: &str,
    step: u64,
    total: u64,
    run: (u64, Duration),
    metrics: &[(&str, f64)],
) -> String {
    let pct = step.min(total) as f64 * 100.0 / total as f64;
    let mut line = format!("{label}: {step}/{total} ({pct:.0}%)");
    let shown = format_metrics(metrics);
    if !shown.is_empty() {
        line.push_str(", ");
        line.push_str(&shown);
    }
    if run.0 > 0 && step < total {
        let eta = run.1.mul_f64((total - step) as f64 / run.0 as f64);
        line.push_str(&format!(", ETA {}", format_duration(eta)));
    }
    line
}

fn format_metrics(metrics: &[(&str, f64)]) -> String {
    metrics
        .iter()
        .map(|(name, v)| match *name {
            "sps" | "steps_per_s" => format!("{} steps/s", format_count(*v)),
            _ if !v.is_finite() => format!("{} -", display_name(name)),
            "return" | "episode_return" => format!("return {v:.1}"),
            _ => format!("{name} {v:.4}"),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The name a metric is shown under (the trainer logs `episode_return`; the bar says `return`).
fn display_name(name: &str) -> &str {
    if name == "episode_return" {
        "return"
    } else {
        name
    }
}

/// `950`, `4.1k`, `2.3M`.
fn format_count(x: f64) -> String {
    if !x.is_finite() {
        "-".to_string()
    } else if x.abs() >= 1e6 {
        format!("{:.1}M", x / 1e6)
    } else if x.abs() >= 1e3 {
        format!("{:.1}k", x / 1e3)
    } else {
        format!("{x:.0}")
    }
}

/// `42s`, `3m05s`, `1h02m`.
fn format_duration(d: Duration) -> String {
    let s = d.as_secs();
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
    use std::sync::{Arc, Mutex};

    /// A `Write` whose contents the test can read after the `Progress` has it.
    #[derive(Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);
    impl Write for Shared {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    impl Shared {
        fn text(&self) -> String {
            String::from_utf8(self.0.lock().unwrap().clone()).unwrap()
        }
    }

    #[test]
    fn bar_template_is_valid() {
        ProgressStyle::with_template(BAR_TEMPLATE).unwrap();
    }

    #[test]
    fn throttle_prints_each_tenth_or_after_the_interval() {
        let t0 = Instant::now();
        let mut t = Throttle::new(t0);
        assert!(!t.due(t0, 5, 100), "below 10% and before the interval");
        assert!(t.due(t0, 10, 100), "10% reached");
        assert!(!t.due(t0, 15, 100));
        assert!(t.due(t0 + PLAIN_INTERVAL, 16, 100), "interval passed");
        assert!(!t.due(t0 + PLAIN_INTERVAL, 17, 100));
        assert!(t.due(t0 + PLAIN_INTERVAL, 100, 100));
        assert!(!t.due(t0 + PLAIN_INTERVAL, 120, 100), "past the end is still 100%");
    }

    #[test]
    fn plain_mode_writes_sparse_lines() {
        let out = Shared::default();
        let mut p = Progress::plain(1000, "sac pendulum", Box::new(out.clone()));
        for step in (0..=1000).step_by(10) {
            p.update(step, &[("return", -812.34), ("sps", 4123.0)]);
        }
        p.finish();
        let text = out.text();
        let lines: Vec<&str> = text.lines().collect();
        // One line per tenth (the loop runs in well under 5 s) and the final one.
        assert_eq!(lines.len(), 11, "{text}");
        assert!(
            lines[0].starts_with("sac pendulum: 100/1000 (10%), return -812.3, 4.1k steps/s, ETA"),
            "{}",
            lines[0]
        );
        assert!(
            lines[9].starts_with("sac pendulum: 1000/1000 (100%)") && !lines[9].contains("ETA")
        );
        assert!(lines[10].starts_with("sac pendulum: done, 1000 steps in"), "{}", lines[10]);
    }

    #[test]
    fn a_resumed_run_estimates_from_the_steps_since_the_resume() {
        // 100 steps in 10 s after resuming at 5000 of 10000: 4900 to go, 490 s, not the
        // 10 s × 4900 / 5100 that counting from step 0 would give.
        let line = plain_line("sac ant", 5100, 10_000, (100, Duration::from_secs(10)), &[]);
        assert!(
            line.ends_with(&format!("ETA {}", format_duration(Duration::from_secs(490)))),
            "{line}"
        );
        let out = Shared::default();
        let mut p = Progress::plain(1000, "sac ant", Box::new(out.clone())).resumed_at(400);
        p.update(400, &[]);
        p.update(1000, &[]);
        p.finish();
        let text = out.text();
        assert!(!text.lines().next().unwrap().contains("ETA"), "no rate yet: {text}");
        assert!(text.contains("done, 1000 steps (600 since the resume at 400) in"), "{text}");
    }

    #[test]
    fn a_fresh_run_whose_first_report_is_late_is_not_called_resumed() {
        // PPO first reports after a whole rollout (64 envs × 32 steps).
        let out = Shared::default();
        let mut p = Progress::plain(10_000, "ppo ant", Box::new(out.clone()));
        p.update(2048, &[]);
        p.update(10_000, &[]);
        p.finish();
        let text = out.text();
        assert!(text.contains("ppo ant: done, 10000 steps in"), "{text}");
    }

    #[test]
    fn zero_total_shows_nothing() {
        let out = Shared::default();
        let mut p = Progress::plain(0, "x", Box::new(out.clone()));
        p.update(0, &[("return", 1.0)]);
        p.finish();
        assert_eq!(out.text(), "");
    }

    #[test]
    fn formatting() {
        assert_eq!(
            format_metrics(&[("return", f64::NAN), ("sps", 950.0), ("alpha", 0.2)]),
            "return -, 950 steps/s, alpha 0.2000"
        );
        assert_eq!(
            format_metrics(&[("episode_return", -3.21), ("steps_per_s", 4.1e4)]),
            "return -3.2, 41.0k steps/s"
        );
        assert_eq!(
            format_metrics(&[("episode_return", f64::NAN), ("loss", f64::INFINITY)]),
            "return -, loss -"
        );
        assert_eq!(format_count(2.345e6), "2.3M");
        assert_eq!(format_duration(Duration::from_secs(185)), "3m05s");
        assert_eq!(format_duration(Duration::from_secs(3725)), "1h02m");
        assert_eq!(format_duration(Duration::from_secs(42)), "42s");
    }
}
