//! `swarmrl resume`: a run continued from its newest checkpoint.

use std::path::{Path, PathBuf};

use clap::Args;

use super::{open_device, parse_device, resume_hint};
use crate::algo::Algo;
use crate::checkpoint::Snapshot;
use crate::error::{Error, Result};
use crate::train::run::{check_settings, train_or_resume};
use crate::train::RunDir;

#[derive(Args)]
pub struct ResumeArgs {
    /// The run directory to continue
    #[arg(value_name = "DIR")]
    pub run: PathBuf,
    /// New total env steps [default: the run's run.steps]
    #[arg(long, value_name = "N")]
    pub steps: Option<u64>,
    #[arg(long, value_name = "auto|cpu|gpu", default_value = "auto")]
    pub device: String,
}

/// `swarmrl resume DIR`.
pub fn run(args: ResumeArgs) -> Result<()> {
    run_resume(&args.run, parse_device(&args.device)?, args.steps)
}

/// `swarmrl resume`: continues the run in `dir` from its newest checkpoint, on `device`, to
/// `steps` total env steps (default: the run's own `run.steps`).
pub fn run_resume(
    dir: &Path,
    device: crate::backend::DeviceChoice,
    steps: Option<u64>,
) -> Result<()> {
    let run = RunDir::open(dir)?;
    let mut cfg = run.read_config()?;
    crate::train::pin_rapier_substeps(&mut cfg)?;
    if !cfg.finetune.from.is_empty() {
        if steps.is_some() {
            return Err(Error::Config(
                "--steps cannot extend a fine-tune run (its budget is finetune.steps)".into(),
            ));
        }
        if run.file("comparison.json").exists() {
            return Err(Error::Config(format!(
                "{}: the fine-tune run already finished (comparison.json exists)",
                run.path().display()
            )));
        }
        return crate::train::finetune::resume_finetune(&run, &cfg, device);
    }
    check_settings(&cfg)?;
    let path = crate::checkpoint::latest(run.path())?;
    let snap = Snapshot::read(&path)?;
    snap.expect_run(Algo::from_config(&cfg)?.name(), &cfg.env)?;
    let at = snap.step()?;
    // The total the checkpointed run was heading for: config.toml learns of a `--steps`
    // extension only at its first log line, and a kill may come between the two.
    let planned = snap.meta("steps").ok().and_then(|s| s.parse().ok());
    let total = steps.or(planned).unwrap_or(cfg.run.steps);
    if total < at {
        return Err(Error::Config(format!(
            "--steps {total} is before the checkpoint's step {at}; a run cannot be shortened"
        )));
    }
    if total == at && run.evaluated_after(&path) {
        return Err(Error::Config(format!(
            "{}: the run already finished at step {at}; pass --steps N to train it further",
            run.path().display()
        )));
    }
    // The new total reaches config.toml with the first log line, once the checkpoint loaded.
    cfg.run.steps = total;
    let device = open_device(device)?;
    eprintln!("swarmrl: resuming {} from {} (step {at})", run.path().display(), path.display());
    let eval_file = run.file(crate::train::rundir::EVAL_FILE);
    if total > at && run.evaluated_after(&path) {
        // The run had finished at `at`: its evaluation is kept beside the run, under its step,
        // rather than left as eval.json where it would read as the new total's.
        let kept = run.file(&format!("eval-step-{at:012}.json"));
        std::fs::rename(&eval_file, &kept).map_err(|e| Error::io(&eval_file, e))?;
        eprintln!("swarmrl: the evaluation at step {at} is kept as {}", kept.display());
    }
    let eval =
        crate::with_backend!(&device, be => train_or_resume(be, &cfg, &run, Some((&snap, &path))))
            .map_err(|e| resume_hint(e, &run))?;
    println!("{}", serde_json::to_string(&eval).map_err(|e| Error::Other(e.to_string()))?);
    eprintln!("swarmrl: run written to {}", run.path().display());
    Ok(())
}
