//! Where a run's log lines go while it trains, and the learning curves drawn when it ends.

use super::{Config, Progress, RunDir};
use crate::error::Result;

/// The learning curves of a finished run, `<metric>_vs_steps.png` and `_vs_wall.png`. A run too
/// short to have any value of `metric` gets none, with a note; the run itself is complete.
pub(crate) fn write_curves(run: &RunDir, metric: &str) {
    for (x, name) in [("step", "steps"), ("wall_s", "wall")] {
        let out = run.file(&format!("{metric}_vs_{name}.png"));
        if let Err(e) = super::plot::plot_runs(&[run.path().to_path_buf()], x, metric, &out, false)
        {
            eprintln!("swarmrl: no learning curve drawn ({e})");
            return;
        }
    }
}

/// Where a run's log lines go: `metrics.jsonl`, TensorBoard events and the progress display.
pub(crate) struct RunLogs {
    run: RunDir,
    /// Opened at the first line, so that a resume refused while loading its checkpoint leaves
    /// the run directory exactly as it was.
    files: Option<(super::MetricsWriter, super::tensorboard::EventWriter)>,
    /// The checkpoint step and the effective config of a resumed run.
    resumed_from: Option<(u64, Config)>,
    progress: Progress,
    shown: &'static str,
}

impl RunLogs {
    /// The logs of a fresh run (`from` is `None`), or of one resumed from the checkpoint at step
    /// `from` with the effective `cfg`: the lines a killed run wrote after that checkpoint are
    /// dropped from `metrics.jsonl` (the resumed run writes them again, identically), and
    /// TensorBoard is told of the restart.
    pub(crate) fn start(
        run: &RunDir,
        steps: u64,
        label: &str,
        shown: &'static str,
        from: Option<u64>,
        cfg: &Config,
    ) -> Result<Self> {
        let mut logs = RunLogs {
            run: run.clone(),
            files: None,
            resumed_from: from.map(|s| (s, cfg.clone())),
            progress: match from {
                Some(step) => Progress::new(steps, label).resumed_at(step),
                None => Progress::new(steps, label),
            },
            shown,
        };
        if from.is_none() {
            logs.files()?;
        }
        Ok(logs)
    }

    fn files(&mut self) -> Result<&mut (super::MetricsWriter, super::tensorboard::EventWriter)> {
        if self.files.is_none() {
            let metrics_path = self.run.file(super::rundir::METRICS_FILE);
            if let Some((step, cfg)) = &self.resumed_from {
                self.run.write_config(cfg)?;
                super::rundir::truncate_metrics(&metrics_path, *step)?;
            }
            let mut events = super::tensorboard::EventWriter::create(self.run.path())?;
            if let Some((step, _)) = &self.resumed_from {
                events.resumed_at(step + 1)?;
            }
            self.files = Some((self.run.metrics()?, events));
        }
        Ok(self.files.as_mut().expect("just opened"))
    }

    pub(crate) fn write(&mut self, line: &super::session::LogLine) -> Result<()> {
        let (metrics, events) = self.files()?;
        metrics.write(line.step, line.wall_s, &line.metrics)?;
        events.scalars(line.step, &line.metrics)?;
        let shown: Vec<(&str, f64)> = line
            .metrics
            .iter()
            .filter(|(n, _)| *n == self.shown || *n == "steps_per_s")
            .copied()
            .collect();
        self.progress.update(line.step, &shown);
        Ok(())
    }

    pub(crate) fn finish(&mut self) {
        self.progress.finish();
    }
}
