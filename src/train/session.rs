//! The one training loop, for every family: an iteration ([`Learner::iterate`]), then a log
//! line when one is due (the NaN stop, the rates, the family's metrics), then a checkpoint when
//! one is due or the run ends. The final evaluation is written once, by [`finish`].

use std::time::Instant;

use super::logs::write_curves;
use super::policy::write_policy;
use super::{EvalResult, RunDir};
use crate::algo::{Algo, Learner};
use crate::backend::{Activation, Backend, Squash};
use crate::checkpoint::{Checkpointer, Snapshot};
use crate::env::{evaluate, BoxSpace, Randomization};
use crate::error::{Error, Result};

/// One log line: the step, wall time and every metric.
pub struct LogLine {
    pub step: u64,
    pub wall_s: f64,
    pub metrics: Vec<(&'static str, f64)>,
}

/// What the loop needs besides the learner.
pub struct Session<'a> {
    /// Train until this many env steps (all envs together).
    pub steps: u64,
    /// Writes a checkpoint after the iterations it asks for, and after the last.
    pub ckpt: Option<&'a mut Checkpointer>,
    /// Continue from this checkpoint.
    pub resume: Option<&'a Snapshot>,
    pub on_log: &'a mut dyn FnMut(&LogLine) -> Result<()>,
}

impl<'a> Session<'a> {
    /// A fresh run to `steps` without checkpoints.
    pub fn new(steps: u64, on_log: &'a mut dyn FnMut(&LogLine) -> Result<()>) -> Self {
        Session { steps, ckpt: None, resume: None, on_log }
    }
}

/// Trains `learner` to `s.steps`. A non-finite diagnostic stops the run with a one-line error
/// naming the metric, the step and the last good checkpoint. `steps_per_s` (and
/// `updates_per_s`, where the family counts updates) cover the time from the end of the last
/// line to this one, so an evaluation or a checkpoint is not counted as training.
pub fn train<B: Backend>(be: &B, learner: &mut dyn Learner<B>, s: Session) -> Result<()> {
    let Session { steps, mut ckpt, resume, on_log } = s;
    let mut wall_before = 0.0;
    if let Some(snap) = resume {
        learner.load(be, snap)?;
        wall_before = snap.wall_s;
    }
    let started = Instant::now();
    let mut last_line = (Instant::now(), learner.step(), learner.updates());
    while learner.step() < steps {
        learner.iterate(be)?;
        let step = learner.step();
        let last = step >= steps;
        let wall_s = wall_before + started.elapsed().as_secs_f64();
        if learner.log_due(last) {
            let mut m = learner.diagnostics(be)?;
            if let Some((name, v)) = m.iter().find(|(_, v)| !v.is_finite()) {
                let good = ckpt.as_ref().map(|c| c.last_good()).unwrap_or_default();
                return Err(Error::Other(format!(
                    "{name} became {v} at step {step}: training stopped{}{good}",
                    learner.nan_hint()
                )));
            }
            let dt = last_line.0.elapsed().as_secs_f64().max(1e-9);
            m.push(("steps_per_s", (step - last_line.1) as f64 / dt));
            if let (Some(now), Some(before)) = (learner.updates(), last_line.2) {
                m.push(("updates_per_s", (now - before) as f64 / dt));
            }
            learner.line_metrics(be, last, &mut m)?;
            on_log(&LogLine { step, wall_s, metrics: m })?;
            last_line = (Instant::now(), step, learner.updates());
        }
        if let Some(c) = ckpt.as_deref_mut() {
            if c.due(step) || last {
                let mut snap = Snapshot::new();
                learner.save(be, &mut snap, c.replay)?;
                snap.wall_s = wall_s;
                c.save(step, snap)?;
            }
        }
    }
    Ok(())
}

/// Where a finished run's policy is written and how it is scored.
pub struct Finish<'a> {
    pub algo: Algo,
    pub env: &'a str,
    pub activation: Activation,
    /// How the policy's output becomes an action.
    pub squash: Squash,
    pub space: &'a BoxSpace,
    pub episodes: usize,
    pub seed: u64,
    pub randomization: &'a Randomization,
    /// The metric whose learning curves are drawn, if any.
    pub curves: Option<&'a str>,
}

/// Writes `policy.safetensors` from `state_dict`, evaluates the deterministic policy `act` on
/// `f.episodes` episodes, writes `eval.json` and draws the learning curves.
pub fn finish(
    run: &RunDir,
    f: &Finish,
    state_dict: &crate::nn::StateDict,
    act: &mut dyn FnMut(&[f32], usize) -> Result<Vec<f32>>,
) -> Result<EvalResult> {
    write_policy(
        run,
        f.algo,
        f.env,
        f.activation,
        f.squash,
        state_dict,
        f.space,
        f.randomization.obs_last_actions,
    )?;
    let eval = evaluate(act, f.env, f.episodes, f.seed, f.randomization)?;
    run.write_eval(&eval)?;
    if let Some(metric) = f.curves {
        write_curves(run, metric);
    }
    Ok(eval)
}
