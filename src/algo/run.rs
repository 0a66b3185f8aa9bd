//! `swarmrl train` and `swarmrl eval`: from options to a finished run directory holding
//! `config.toml`, `metrics.jsonl`, `policy.safetensors` and `eval.json`.

use std::collections::BTreeMap;
use std::path::Path;

use super::normalizer::Normalizer;
use super::offpolicy::{self, LoopConfig};
use super::ppo::{EvalSpec, Ppo, PpoConfig};
use super::sac::{Sac, SacConfig};
use super::td3::{Td3, Td3Config};
use super::{scale_actions, Agent};
use crate::backend::{Activation, Backend, CpuBackend, Device, View};
use crate::checkpoint::{Checkpointer, Snapshot};
pub use crate::env::eval::{evaluate, Policy};
use crate::env::{self, Randomization};
use crate::error::{Error, Result};
use crate::nn::{Mlp, MlpSpec};
use crate::train::{
    read_safetensors, write_safetensors, Config, EvalResult, NamedTensor, Progress, RunDir,
    TrainOptions,
};

/// Trains one run as `opts` describes, printing the device first and the evaluation last.
pub fn run_train(opts: &TrainOptions) -> Result<()> {
    // Every setting is checked before anything is created or opened, so a typo costs nothing.
    check_settings(&opts.validate()?)?;
    let (cfg, run) = opts.prepare()?;
    let (device, warning) = Device::open(opts.device)?;
    eprintln!("swarmrl: device {}", device.describe());
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    let eval = crate::with_backend!(&device, be => train_on(be, &cfg, &run))
        .map_err(|e| resume_hint(e, &run))?;
    println!("{}", serde_json::to_string(&eval).map_err(|e| Error::Other(e.to_string()))?);
    eprintln!("swarmrl: run written to {}", run.path().display());
    Ok(())
}

/// The envs' domain randomisation: `run.env_preset`, with any `[randomize]` range replacing
/// the preset's, checked (a `[min, max]` with min > max is refused by its key).
pub fn randomization(cfg: &Config) -> Result<Randomization> {
    let mut r = Randomization::preset(&cfg.string("run.env_preset")?)?;
    let pair = |name: &str| -> Result<Option<(f64, f64)>> {
        let key = format!("randomize.{name}");
        let v = cfg.get(&key)?;
        let bad = || Error::Config(format!("{key} must be [] or [min, max], got {v}"));
        let list = v.as_array().ok_or_else(bad)?;
        let num = |x: &toml::Value| x.as_float().or_else(|| x.as_integer().map(|i| i as f64));
        match list.as_slice() {
            [] => Ok(None),
            [lo, hi] => {
                let (lo, hi) = (num(lo).ok_or_else(bad)?, num(hi).ok_or_else(bad)?);
                if lo > hi {
                    return Err(Error::Config(format!("{key} = [{lo}, {hi}]: min is above max")));
                }
                Ok(Some((lo, hi)))
            }
            _ => Err(bad()),
        }
    };
    let fields: [(&str, &mut env::randomize::Range); 5] = [
        ("mass_scale", &mut r.mass_scale),
        ("friction", &mut r.friction),
        ("joint_damping", &mut r.joint_damping),
        ("actuator_gain", &mut r.actuator_gain),
        ("obs_noise_std", &mut r.obs_noise_std),
    ];
    for (name, range) in fields {
        if let Some((lo, hi)) = pair(name)? {
            *range = env::randomize::Range::new(lo as f32, hi as f32);
        }
    }
    if let Some((lo, hi)) = pair("latency")? {
        if lo < 0.0 || lo.fract() != 0.0 || hi.fract() != 0.0 {
            return Err(Error::Config(format!(
                "randomize.latency = [{lo}, {hi}] must be whole env steps, at least 0"
            )));
        }
        (r.latency_min, r.latency_max) = (lo as u32, hi as u32);
    }
    r.validate().map_err(|e| Error::Config(format!("[randomize]: {e}")))?;
    Ok(r)
}

/// Checks the algorithm's settings as training would read them, without a device or a run dir.
pub fn check_settings(cfg: &Config) -> Result<()> {
    let algo = cfg.string("algo")?;
    let num_envs = cfg.usize_at_least("run.num_envs", 1)?;
    cfg.usize_at_least("run.eval_episodes", 1)?;
    randomization(cfg)?;
    match algo.as_str() {
        "ppo" => {
            let p = PpoConfig::from_config(cfg)?;
            let batch = num_envs * p.rollout;
            if batch % p.minibatches != 0 {
                return Err(Error::Config(format!(
                    "ppo.minibatches ({}) must divide the rollout of {num_envs} envs × {} steps = {batch}",
                    p.minibatches, p.rollout
                )));
            }
        }
        "sac" => {
            SacConfig::from_config(cfg)?;
        }
        _ => {
            Td3Config::from_config(cfg, &algo)?;
        }
    }
    if algo != "ppo" {
        let k = |name: &str| format!("{algo}.{name}");
        LoopConfig {
            steps: cfg.u64("run.steps")?,
            learning_starts: cfg.u64(&k("learning_starts"))?,
            buffer_size: cfg.usize_at_least(&k("buffer_size"), 1)?,
            batch_size: cfg.usize_at_least(&k("batch_size"), 1)?,
            utd: cfg.f64(&k("utd"))?,
            train_every: cfg.u64(&k("train_every"))?,
            log_interval: 1,
            seed: 0,
            warmup_with_policy: false,
            obs_norm: None,
        }
        .validate()?;
    }
    Ok(())
}

/// The training part of [`run_train`], on an opened backend.
pub fn train_on<B: Backend>(be: &B, cfg: &Config, run: &RunDir) -> Result<EvalResult> {
    train_or_resume(be, cfg, run, None)
}

/// `swarmrl resume`: continues the run in `dir` from its newest checkpoint, on `device`, to
/// `steps` total env steps (default: the run's own `run.steps`).
pub fn run_resume(
    dir: &Path,
    device: crate::backend::DeviceChoice,
    steps: Option<u64>,
) -> Result<()> {
    let run = RunDir::open(dir)?;
    let mut cfg = run.read_config(crate::train::DEFAULTS)?;
    crate::train::pin_rapier_substeps(&mut cfg)?;
    if !cfg.string("finetune.from")?.is_empty() {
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
        return super::finetune::resume_finetune(&run, &cfg, device);
    }
    check_settings(&cfg)?;
    let path = crate::checkpoint::latest(run.path())?;
    let snap = Snapshot::read(&path)?;
    snap.expect_run(&cfg.string("algo")?, &cfg.string("env")?)?;
    let at = checkpoint_step(&snap)?;
    // The total the checkpointed run was heading for: config.toml learns of a `--steps`
    // extension only at its first log line, and a kill may come between the two.
    let planned = snap.meta("steps").ok().and_then(|s| s.parse().ok());
    let total = steps.or(planned).unwrap_or(cfg.u64("run.steps")?);
    if total < at {
        return Err(Error::Config(format!(
            "--steps {total} is before the checkpoint's step {at}; a run cannot be shortened"
        )));
    }
    if total == at && evaluated_after(&run, &path) {
        return Err(Error::Config(format!(
            "{}: the run already finished at step {at}; pass --steps N to train it further",
            run.path().display()
        )));
    }
    // The new total reaches config.toml with the first log line, once the checkpoint loaded.
    cfg.set("run.steps", total as i64)?;
    let (device, warning) = Device::open(device)?;
    eprintln!("swarmrl: device {}", device.describe());
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    eprintln!("swarmrl: resuming {} from {} (step {at})", run.path().display(), path.display());
    let eval_file = run.file(crate::train::rundir::EVAL_FILE);
    if total > at && evaluated_after(&run, &path) {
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

/// Whether `eval.json` was written after `checkpoint`: the run finished from it. An older
/// `eval.json` is that of the total a `--steps` extension went past.
pub(crate) fn evaluated_after(run: &RunDir, checkpoint: &Path) -> bool {
    let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    match (modified(&run.file(crate::train::rundir::EVAL_FILE)), modified(checkpoint)) {
        (Some(e), Some(c)) => e >= c,
        _ => false,
    }
}

/// A GPU that failed mid-run leaves the checkpoints behind; say how to go on without it.
fn resume_hint(e: Error, run: &RunDir) -> Error {
    match e {
        Error::Gpu(msg) => {
            let kept = match crate::checkpoint::latest(run.path()) {
                Ok(p) => format!("the last checkpoint, {}, is kept", p.display()),
                Err(_) => "no checkpoint was written yet".to_string(),
            };
            Error::Gpu(format!(
                "{msg}; training stopped and {kept}: continue with `swarmrl resume {} --device cpu`",
                run.path().display()
            ))
        }
        other => other,
    }
}

pub(crate) fn checkpoint_step(snap: &Snapshot) -> Result<u64> {
    snap.meta("step")?.parse().map_err(|_| snap.error("its step is not a number"))
}

/// Trains from the start, or from a checkpoint `(snapshot, its path)`.
pub fn train_or_resume<B: Backend>(
    be: &B,
    cfg: &Config,
    run: &RunDir,
    resume: Option<(&Snapshot, &Path)>,
) -> Result<EvalResult> {
    let algo = cfg.string("algo")?;
    let env_name = cfg.string("env")?;
    let seed = cfg.u64("run.seed")?;
    let steps = cfg.u64("run.steps")?;
    let num_envs = cfg.usize_at_least("run.num_envs", 1)?;
    let eval_episodes = cfg.usize_at_least("run.eval_episodes", 1)?;
    let randomization = randomization(cfg)?;
    let mut env = env::make(&env_name, num_envs, seed, &randomization)?;
    let obs_dim = env.observation_space().dim();
    let space = env.action_space().clone();
    super::check_action_space(&algo, &env_name, &space)?;
    let act_dim = space.dim();
    let from = match resume {
        Some((snap, _)) => Some(checkpoint_step(snap)?),
        None => None,
    };
    let mut ckpt = Checkpointer::new(
        run.path(),
        cfg,
        from.unwrap_or(0),
        resume.map(|(_, p)| p.to_path_buf()),
    )?;
    let snap = resume.map(|(s, _)| s);
    if algo == "ppo" {
        let mut ppo = Ppo::new(
            be,
            PpoConfig::from_config(cfg)?,
            obs_dim,
            act_dim,
            env.num_envs(),
            eval_episodes,
            seed,
        )?;
        let label = format!("ppo {env_name} ×{}", env.num_envs());
        let mut logs = RunLogs::start(run, steps, &label, "eval_return", from, cfg)?;
        let spec = EvalSpec {
            env: env_name.clone(),
            episodes: eval_episodes,
            seed: eval_seed(seed),
            randomization: randomization.clone(),
            every: cfg.u64("run.log_interval")?,
        };
        // Where the device has the env itself (Pendulum on the GPU), the whole iteration stays
        // there.
        let mut dev_env = crate::env::on_device(be, env.as_mut(), seed, &randomization)?;
        ppo.train_on(
            be,
            dev_env.as_mut(),
            steps,
            seed,
            Some(&spec),
            Some(&mut ckpt),
            snap,
            &mut |line| logs.write(line),
        )?;
        logs.finish();
        write_policy(run, "ppo", &env_name, Activation::Tanh, &ppo.export(be)?, &space)?;
        let eval = evaluate(
            &mut |obs: &[f32], n: usize| ppo.act_deterministic(be, obs, n),
            &env_name,
            eval_episodes,
            eval_seed(seed),
            &randomization,
        )?;
        run.write_eval(&eval)?;
        write_curves(run, "eval_return");
        return Ok(eval);
    }
    let k = |name: &str| format!("{algo}.{name}");
    let lc = LoopConfig {
        steps,
        learning_starts: cfg.u64(&k("learning_starts"))?,
        buffer_size: cfg.usize_at_least(&k("buffer_size"), 1)?,
        batch_size: cfg.usize_at_least(&k("batch_size"), 1)?,
        utd: cfg.f64(&k("utd"))?,
        train_every: cfg.u64(&k("train_every"))?,
        log_interval: cfg.u64("run.log_interval")?.max(1),
        seed,
        warmup_with_policy: false,
        obs_norm: None,
    };
    lc.validate()?;
    let rows = num_envs.max(eval_episodes);
    let mut agent: Box<dyn Agent<B>> = match algo.as_str() {
        "sac" => {
            Box::new(Sac::new(be, SacConfig::from_config(cfg)?, obs_dim, act_dim, rows, seed)?)
        }
        "td3" | "ddpg" => Box::new(Td3::new(
            be,
            Td3Config::from_config(cfg, &algo)?,
            obs_dim,
            act_dim,
            rows,
            seed,
        )?),
        other => {
            return Err(Error::Config(format!(
                "unknown algo '{other}'; known algos: ddpg, td3, sac"
            )))
        }
    };

    let mut logs =
        RunLogs::start(run, steps, &format!("{algo} {env_name}"), "episode_return", from, cfg)?;
    offpolicy::train(be, agent.as_mut(), env.as_mut(), &lc, Some(&mut ckpt), snap, &mut |line| {
        logs.write(line)
    })?;
    logs.finish();

    write_policy(run, &algo, &env_name, agent.hidden_activation(), &agent.export(be)?, &space)?;
    let obs_buf = be.zeros(rows * obs_dim)?;
    let eval = evaluate(
        &mut |obs: &[f32], n: usize| {
            be.write(View::new(&obs_buf, 0, obs.len()), obs)?;
            agent.act(be, View::new(&obs_buf, 0, n * obs_dim), n, false)
        },
        &env_name,
        eval_episodes,
        eval_seed(seed),
        &randomization,
    )?;
    run.write_eval(&eval)?;
    write_curves(run, "episode_return");
    Ok(eval)
}

/// The learning curves of a finished run, `<metric>_vs_steps.png` and `_vs_wall.png`. A run too
/// short to have any value of `metric` gets none, with a note; the run itself is complete.
fn write_curves(run: &RunDir, metric: &str) {
    for (x, name) in [("step", "steps"), ("wall_s", "wall")] {
        let out = run.file(&format!("{metric}_vs_{name}.png"));
        if let Err(e) =
            crate::train::plot::plot_runs(&[run.path().to_path_buf()], x, metric, &out, false)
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
    files: Option<(crate::train::MetricsWriter, crate::train::tensorboard::EventWriter)>,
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

    fn files(
        &mut self,
    ) -> Result<&mut (crate::train::MetricsWriter, crate::train::tensorboard::EventWriter)> {
        if self.files.is_none() {
            let metrics_path = self.run.file(crate::train::rundir::METRICS_FILE);
            if let Some((step, cfg)) = &self.resumed_from {
                self.run.write_config(cfg)?;
                crate::train::rundir::truncate_metrics(&metrics_path, *step)?;
            }
            let mut events = crate::train::tensorboard::EventWriter::create(self.run.path())?;
            if let Some((step, _)) = &self.resumed_from {
                events.resumed_at(step + 1)?;
            }
            self.files = Some((self.run.metrics()?, events));
        }
        Ok(self.files.as_mut().expect("just opened"))
    }

    pub(crate) fn write(&mut self, line: &offpolicy::LogLine) -> Result<()> {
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

/// Evaluation episodes start from a stream the training never touched.
pub fn eval_seed(seed: u64) -> u64 {
    seed ^ 0x5eed_e7a1_0000_0000
}

/// `policy.safetensors`' `outputs` for a network whose last layer gives μ for every action
/// dimension, then log σ for every action dimension (SAC's actor).
pub const MEAN_LOG_STD: &str = "mean,log_std";

/// A `policy.safetensors` read for acting: its tensors cut to the deterministic policy, so that
/// the Sequential's output is the pre-squash action (for SAC, the μ half of its last layer),
/// and its metadata.
pub fn read_policy(path: &Path) -> Result<(Vec<NamedTensor>, BTreeMap<String, String>)> {
    let (mut tensors, meta) = read_safetensors(path)?;
    if meta.get("outputs").map(String::as_str) == Some(MEAN_LOG_STD) {
        let bad = |why: String| Error::Config(format!("{}: {why}", path.display()));
        let scale = meta
            .get("action_scale")
            .ok_or_else(|| bad("no action_scale in its metadata".into()))?;
        let act_dim = serde_json::from_str::<Vec<f32>>(scale)
            .map_err(|_| bad(format!("its action_scale '{scale}' is not a list")))?
            .len();
        let last =
            (0..).take_while(|l| tensors.iter().any(|t| t.0 == format!("{}.weight", 2 * l))).last();
        let Some(l) = last else { return Err(bad("no 0.weight tensor: not a policy".into())) };
        for t in tensors
            .iter_mut()
            .filter(|t| t.0 == format!("{}.weight", 2 * l) || t.0 == format!("{}.bias", 2 * l))
        {
            if t.1[0] != 2 * act_dim {
                return Err(bad(format!(
                    "{} has {} outputs, but [mean, log_std] for {act_dim} actions needs {}",
                    t.0,
                    t.1[0],
                    2 * act_dim
                )));
            }
            let per_row: usize = t.1[1..].iter().product();
            t.2.truncate(act_dim * per_row);
            t.1[0] = act_dim;
        }
    }
    Ok((tensors, meta))
}

pub(crate) fn write_policy(
    run: &RunDir,
    algo: &str,
    env: &str,
    activation: Activation,
    state_dict: &[(String, Vec<usize>, Vec<f32>)],
    space: &env::BoxSpace,
) -> Result<()> {
    let scale: Vec<f32> = space.low.iter().zip(&space.high).map(|(l, h)| 0.5 * (h - l)).collect();
    let bias: Vec<f32> = space.low.iter().zip(&space.high).map(|(l, h)| 0.5 * (h + l)).collect();
    let mut meta = BTreeMap::new();
    meta.insert("algo".to_string(), algo.to_string());
    meta.insert("env".to_string(), env.to_string());
    meta.insert("activation".to_string(), activation.name().to_string());
    meta.insert("squash".to_string(), "tanh".to_string());
    meta.insert("action_scale".to_string(), format!("{scale:?}"));
    meta.insert("action_bias".to_string(), format!("{bias:?}"));
    // SAC's actor outputs [μ, log σ]; the others' outputs are the pre-squash action itself.
    let outputs = if algo == "sac" { MEAN_LOG_STD } else { "mean" };
    meta.insert("outputs".to_string(), outputs.to_string());
    let has_norm = state_dict.iter().any(|t| t.0 == "obs_mean");
    let presence = if has_norm { "present" } else { "absent" };
    meta.insert("obs_mean".to_string(), presence.to_string());
    meta.insert("obs_var".to_string(), presence.to_string());
    write_safetensors(run.file("policy.safetensors"), state_dict, &meta)
}

/// `swarmrl eval`: loads the run's `policy.safetensors` and evaluates it on the CPU backend,
/// at the Rapier substeps the run recorded unless `substeps` asks for others.
pub fn run_eval(
    run_dir: &Path,
    episodes: usize,
    seed: u64,
    substeps: Option<usize>,
) -> Result<EvalResult> {
    let run = RunDir::open(run_dir)?;
    let mut cfg = run.read_config(crate::train::DEFAULTS)?;
    if let Some(n) = substeps {
        if n == 0 {
            return Err(Error::Config("--rapier-substeps must be at least 1, got 0".into()));
        }
        cfg.set("run.rapier_substeps", n as i64)?;
    }
    crate::train::pin_rapier_substeps(&mut cfg)?;
    let policy_path = run.file("policy.safetensors");
    let (tensors, meta) = read_policy(&policy_path)?;
    let env_name = meta.get("env").cloned().unwrap_or(cfg.string("env")?);
    let act = Activation::parse(meta.get("activation").map(String::as_str).unwrap_or("relu"))?;
    let be = CpuBackend::new();
    let net = policy_from_state_dict(&be, &tensors, act, &policy_path)?;
    let randomization = randomization(&cfg)?;
    let inp = net.spec.inp();
    let out = net.spec.out();
    let mut cache = net.cache(&be, episodes)?;
    let obs_buf = be.zeros(episodes * inp)?;
    let norm = normalizer_from_state_dict(&tensors, inp);
    evaluate(
        &mut |obs: &[f32], n: usize| {
            if obs.len() != n * inp {
                return Err(Error::shape(
                    "eval",
                    format!("policy takes {inp} observations, env gives {}", obs.len() / n.max(1)),
                ));
            }
            be.write(View::new(&obs_buf, 0, obs.len()), &norm.normalize(obs))?;
            net.forward(&be, View::new(&obs_buf, 0, obs.len()), n, &mut cache)?;
            Ok(be.read(cache.output())?.into_iter().map(f32::tanh).take(n * out).collect())
        },
        &env_name,
        episodes,
        seed,
        &randomization,
    )
}

/// The observation normaliser saved beside a policy, or no transform (not even the clip) when
/// there is none, as during that policy's training.
pub fn normalizer_from_state_dict(
    tensors: &[(String, Vec<usize>, Vec<f32>)],
    dim: usize,
) -> Normalizer {
    let get = |name: &str| {
        tensors
            .iter()
            .find(|t| t.0 == name && t.2.len() == dim)
            .map(|t| t.2.iter().map(|&v| v as f64).collect())
    };
    match (get("obs_mean"), get("obs_var")) {
        (Some(mean), Some(var)) => {
            Normalizer { mean, var, count: 1.0, update: false, clip: super::normalizer::CLIP }
        }
        _ => Normalizer::none(dim),
    }
}

/// Rebuilds a policy MLP from `0.weight`, `0.bias`, `2.weight`, ... tensors.
pub fn policy_from_state_dict<B: Backend>(
    be: &B,
    tensors: &[(String, Vec<usize>, Vec<f32>)],
    act: Activation,
    path: &Path,
) -> Result<Mlp<B>> {
    let bad =
        |why: String| Error::Config(format!("{}: not a swarmrl policy ({why})", path.display()));
    let mut sizes = Vec::new();
    let mut params = Vec::new();
    for l in 0.. {
        let (w, b) = (format!("{}.weight", 2 * l), format!("{}.bias", 2 * l));
        let Some(wt) = tensors.iter().find(|t| t.0 == w) else { break };
        let bt = tensors.iter().find(|t| t.0 == b).ok_or_else(|| bad(format!("{w} has no {b}")))?;
        if wt.1.len() != 2 || bt.1 != [wt.1[0]] || sizes.last().is_some_and(|&s| s != wt.1[1]) {
            return Err(bad(format!("{w} has shape {:?}, {b} {:?}", wt.1, bt.1)));
        }
        if sizes.is_empty() {
            sizes.push(wt.1[1]);
        }
        sizes.push(wt.1[0]);
        params.extend_from_slice(&wt.2);
        params.extend_from_slice(&bt.2);
    }
    if sizes.len() < 2 {
        return Err(bad("no 0.weight tensor".into()));
    }
    Mlp::from_params(be, MlpSpec::new(&sizes, act, Activation::Identity), &params)
}

/// `swarmrl render`: a GIF of one env's rollout, random or from a saved policy.
pub fn run_render(
    env_name: &str,
    policy: Option<&Path>,
    steps: usize,
    preset: &str,
    out: &Path,
) -> Result<()> {
    let randomization = Randomization::preset(preset)?;
    let mut env = env::make(env_name, 1, 0, &randomization)?;
    let space = env.action_space().clone();
    let obs_dim = env.observation_space().dim();
    let be = CpuBackend::new();
    let loaded = match policy {
        Some(p) => {
            let (tensors, meta) = read_policy(p)?;
            let act =
                Activation::parse(meta.get("activation").map(String::as_str).unwrap_or("relu"))?;
            let net = policy_from_state_dict(&be, &tensors, act, p)?;
            if net.spec.inp() != obs_dim || net.spec.out() != space.dim() {
                return Err(Error::Config(format!(
                    "{}: the policy maps {} observations to {} actions; {env_name} has {obs_dim} and {}",
                    p.display(),
                    net.spec.inp(),
                    net.spec.out(),
                    space.dim()
                )));
            }
            Some((normalizer_from_state_dict(&tensors, obs_dim), net.cache(&be, 1)?, net))
        }
        None => None,
    };
    let obs_buf = be.zeros(obs_dim)?;
    let mut rng = crate::rng::Stream::new(0, crate::rng::stream::EXPLORE);
    let mut failure = None;
    let mut loaded = loaded;
    crate::env::render::render_gif(
        env.as_mut(),
        steps,
        &mut |obs: &[f32]| {
            let a: Result<Vec<f32>> = match &mut loaded {
                Some((norm, cache, net)) => (|| {
                    be.write(View::new(&obs_buf, 0, obs_dim), &norm.normalize(obs))?;
                    net.forward(&be, View::new(&obs_buf, 0, obs_dim), 1, cache)?;
                    Ok(be.read(cache.output())?.into_iter().map(f32::tanh).collect())
                })(),
                None => Ok((0..space.dim()).map(|_| rng.uniform(-1.0, 1.0)).collect()),
            };
            match a {
                Ok(a) => scale_actions(&a, &space),
                Err(e) => {
                    failure.get_or_insert(e);
                    vec![0.0; space.dim()]
                }
            }
        },
        out,
    )?;
    match failure {
        Some(e) => Err(e),
        None => {
            eprintln!("swarmrl: wrote {}", out.display());
            Ok(())
        }
    }
}

/// `swarmrl bench`: env steps per second with random actions on `envs` envs, and critic updates
/// per second (SAC's [256, 256] critic at batch 256) on the chosen device. A quick look at a
/// machine; `cargo bench` has the full tables.
pub fn run_bench(
    env_name: &str,
    envs: usize,
    device: crate::backend::DeviceChoice,
) -> Result<String> {
    use std::time::Instant;
    if envs == 0 {
        return Err(Error::Config("--envs must be at least 1, got 0".into()));
    }
    let mut env = env::make(env_name, envs, 0, &Randomization::none())?;
    let space = env.action_space().clone();
    let (obs_dim, act_dim) = (env.observation_space().dim(), space.dim());
    let mut rng = crate::rng::Stream::new(0, crate::rng::stream::TEST);
    let actions: Vec<f32> = (0..envs * act_dim).map(|_| rng.uniform(-1.0, 1.0)).collect();
    let actions = scale_actions(&actions, &space);
    let started = Instant::now();
    let mut steps = 0u64;
    while started.elapsed().as_secs_f64() < 2.0 {
        env.step(&actions)?;
        steps += envs as u64;
    }
    let env_rate = steps as f64 / started.elapsed().as_secs_f64();

    let (device, warning) = Device::open(device)?;
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    let updates = crate::with_backend!(&device, be => critic_updates_per_s(be, obs_dim, act_dim))?;
    Ok(format!(
        "{{\"env\":\"{env_name}\",\"envs\":{envs},\"env_steps_per_s\":{env_rate:.0},\"device\":\"{}\",\"critic_updates_per_s\":{updates:.1}}}",
        device.describe().replace('"', "'")
    ))
}

fn critic_updates_per_s<B: Backend>(be: &B, obs_dim: usize, act_dim: usize) -> Result<f64> {
    use super::nets::{ActionInput, Critic};
    let b = 256;
    let mut q = Critic::new(
        be,
        obs_dim,
        act_dim,
        &[256, 256],
        ActionInput::Input,
        crate::nn::AdamConfig::new(3e-4),
        b,
        0,
        0,
    )?;
    let obs = be.upload(&vec![0.1; b * obs_dim])?;
    let act = be.upload(&vec![0.2; b * act_dim])?;
    let y = be.upload(&vec![0.5; b])?;
    let loss = be.zeros(1)?;
    let step = |q: &mut Critic<B>| -> Result<()> {
        q.set_input(be, View::new(&obs, 0, b * obs_dim), View::new(&act, 0, b * act_dim), b)?;
        q.forward(be, b)?;
        be.mse(
            q.cache.output(),
            View::new(&y, 0, b),
            1.0,
            q.cache.output_grad(),
            View::new(&loss, 0, 1),
        )?;
        q.backward(be, b, false)?;
        q.step(be)
    };
    step(&mut q)?;
    be.read(View::new(&loss, 0, 1))?;
    let t = std::time::Instant::now();
    let mut n = 0;
    while t.elapsed().as_secs_f64() < 2.0 {
        for _ in 0..10 {
            step(&mut q)?;
        }
        be.read(View::new(&loss, 0, 1))?;
        n += 10;
    }
    Ok(n as f64 / t.elapsed().as_secs_f64())
}
