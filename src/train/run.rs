//! The `train`, `resume`, `eval`, `render` and `bench` commands: from options to a finished run
//! directory holding `config.toml`, `metrics.jsonl`, `policy.safetensors` and `eval.json`.

use std::path::Path;

use super::logs::RunLogs;
use super::policy::{normalizer_from_state_dict, policy_from_state_dict, read_policy};
use super::session::{self, Finish, LogLine, Session};
use super::{Config, EvalResult, RunDir, TrainOptions};
use crate::algo::offpolicy::{LoopConfig, OffPolicyLearner};
use crate::algo::ppo::{EvalSpec, Ppo, PpoConfig, PpoLearner};
use crate::algo::sac::{Sac, SacConfig};
use crate::algo::td3::{Td3, Td3Config};
use crate::algo::{Agent, Algo};
use crate::backend::{Activation, Backend, CpuBackend, Device, View};
use crate::checkpoint::{Checkpointer, Snapshot};
use crate::config::at_least;
use crate::env::{self, eval_seed, evaluate, scale_actions, Randomization};
use crate::error::{Error, Result};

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
    let mut r = Randomization::preset(&cfg.run.env_preset)?;
    let ranges = &cfg.randomize;
    let pair = |name: &str, list: &[f64]| -> Result<Option<(f64, f64)>> {
        let key = format!("randomize.{name}");
        match *list {
            [] => Ok(None),
            [lo, hi] => {
                if lo > hi {
                    return Err(Error::Config(format!("{key} = [{lo}, {hi}]: min is above max")));
                }
                Ok(Some((lo, hi)))
            }
            _ => {
                let got = toml::Value::Array(list.iter().map(|&x| x.into()).collect());
                Err(Error::Config(format!("{key} must be [] or [min, max], got {got}")))
            }
        }
    };
    let fields: [(&str, &[f64], &mut env::randomize::Range); 5] = [
        ("mass_scale", &ranges.mass_scale, &mut r.mass_scale),
        ("friction", &ranges.friction, &mut r.friction),
        ("joint_damping", &ranges.joint_damping, &mut r.joint_damping),
        ("actuator_gain", &ranges.actuator_gain, &mut r.actuator_gain),
        ("obs_noise_std", &ranges.obs_noise_std, &mut r.obs_noise_std),
    ];
    for (name, list, range) in fields {
        if let Some((lo, hi)) = pair(name, list)? {
            *range = env::randomize::Range::new(lo as f32, hi as f32);
        }
    }
    if let Some((lo, hi)) = pair("latency", &ranges.latency)? {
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
    let algo = Algo::from_config(cfg)?;
    let num_envs = at_least("run.num_envs", cfg.run.num_envs, 1)?;
    at_least("run.eval_episodes", cfg.run.eval_episodes, 1)?;
    randomization(cfg)?;
    match algo {
        Algo::Ppo => {
            let p = PpoConfig::from_config(cfg)?;
            let batch = num_envs * p.rollout;
            if batch % p.minibatches != 0 {
                return Err(Error::Config(format!(
                    "ppo.minibatches ({}) must divide the rollout of {num_envs} envs × {} steps = {batch}",
                    p.minibatches, p.rollout
                )));
            }
        }
        Algo::Sac => {
            SacConfig::from_config(cfg)?;
        }
        Algo::Td3 | Algo::Ddpg => {
            Td3Config::from_config(cfg, algo.name())?;
        }
    }
    if algo.is_off_policy() {
        loop_config(cfg, algo)?.validate()?;
    }
    Ok(())
}

/// The off-policy loop's settings: `run`'s and those of `algo`'s section.
fn loop_config(cfg: &Config, algo: Algo) -> Result<LoopConfig> {
    let k = |name: &str| format!("{algo}.{name}");
    let (learning_starts, buffer_size, batch_size, utd, train_every) = match algo {
        Algo::Sac => {
            let s = &cfg.sac;
            (s.learning_starts, s.buffer_size, s.batch_size, s.utd, s.train_every)
        }
        Algo::Td3 | Algo::Ddpg => {
            let s = if algo == Algo::Ddpg { &cfg.ddpg } else { &cfg.td3 };
            (s.learning_starts, s.buffer_size, s.batch_size, s.utd, s.train_every)
        }
        Algo::Ppo => return Err(Error::Config("ppo trains on-policy, without a replay".into())),
    };
    Ok(LoopConfig {
        steps: cfg.run.steps,
        learning_starts,
        buffer_size: at_least(&k("buffer_size"), buffer_size, 1)?,
        batch_size: at_least(&k("batch_size"), batch_size, 1)?,
        utd,
        train_every,
        log_interval: cfg.run.log_interval.max(1),
        seed: cfg.run.seed,
        warmup_with_policy: false,
        obs_norm: None,
    })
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
    let mut cfg = run.read_config()?;
    super::pin_rapier_substeps(&mut cfg)?;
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
        return super::finetune::resume_finetune(&run, &cfg, device);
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
    let (device, warning) = Device::open(device)?;
    eprintln!("swarmrl: device {}", device.describe());
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    eprintln!("swarmrl: resuming {} from {} (step {at})", run.path().display(), path.display());
    let eval_file = run.file(super::rundir::EVAL_FILE);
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

/// Trains from the start, or from a checkpoint `(snapshot, its path)`.
pub fn train_or_resume<B: Backend>(
    be: &B,
    cfg: &Config,
    run: &RunDir,
    resume: Option<(&Snapshot, &Path)>,
) -> Result<EvalResult> {
    let algo = Algo::from_config(cfg)?;
    let env_name = cfg.env.clone();
    let seed = cfg.run.seed;
    let steps = cfg.run.steps;
    let num_envs = at_least("run.num_envs", cfg.run.num_envs, 1)?;
    let eval_episodes = at_least("run.eval_episodes", cfg.run.eval_episodes, 1)?;
    let randomization = randomization(cfg)?;
    let mut env = env::make(&env_name, num_envs, seed, &randomization)?;
    let obs_dim = env.observation_space().dim();
    let space = env.action_space().clone();
    crate::algo::check_action_space(algo, &env_name, &space)?;
    let act_dim = space.dim();
    let from = match resume {
        Some((snap, _)) => Some(snap.step()?),
        None => None,
    };
    let mut ckpt = Checkpointer::new(
        run.path(),
        cfg,
        from.unwrap_or(0),
        resume.map(|(_, p)| p.to_path_buf()),
    )?;
    let snap = resume.map(|(s, _)| s);
    let rows = num_envs.max(eval_episodes);
    let finish = Finish {
        algo,
        env: &env_name,
        activation: Activation::Relu,
        space: &space,
        episodes: eval_episodes,
        seed: eval_seed(seed),
        randomization: &randomization,
        curves: Some("episode_return"),
    };
    let mut agent: Box<dyn Agent<B>> = match algo {
        Algo::Sac => {
            Box::new(Sac::new(be, SacConfig::from_config(cfg)?, obs_dim, act_dim, rows, seed)?)
        }
        Algo::Td3 | Algo::Ddpg => Box::new(Td3::new(
            be,
            Td3Config::from_config(cfg, algo.name())?,
            obs_dim,
            act_dim,
            rows,
            seed,
        )?),
        Algo::Ppo => {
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
                every: cfg.run.log_interval,
            };
            // Where the device has the env itself (Pendulum on the GPU), the whole iteration stays
            // there.
            let mut dev_env = crate::env::on_device(be, env.as_mut(), seed, &randomization)?;
            let mut learner = PpoLearner::new(be, &mut ppo, dev_env.as_mut(), seed, Some(&spec))?;
            let on_log = &mut |line: &LogLine| logs.write(line);
            session::train(
                be,
                &mut learner,
                Session { steps, ckpt: Some(&mut ckpt), resume: snap, on_log },
            )?;
            logs.finish();
            let finish =
                Finish { activation: Activation::Tanh, curves: Some("eval_return"), ..finish };
            let sd = ppo.export(be)?;
            return session::finish(run, &finish, &sd, &mut |obs, n| {
                ppo.act_deterministic(be, obs, n)
            });
        }
    };
    let lc = loop_config(cfg, algo)?;
    lc.validate()?;

    let mut logs =
        RunLogs::start(run, steps, &format!("{algo} {env_name}"), "episode_return", from, cfg)?;
    let mut learner = OffPolicyLearner::new(be, agent.as_mut(), env.as_mut(), &lc)?;
    let on_log = &mut |line: &LogLine| logs.write(line);
    session::train(
        be,
        &mut learner,
        Session { steps, ckpt: Some(&mut ckpt), resume: snap, on_log },
    )?;
    logs.finish();

    let finish = Finish { activation: agent.hidden_activation(), ..finish };
    let sd = agent.export(be)?;
    let obs_buf = be.zeros(rows * obs_dim)?;
    session::finish(run, &finish, &sd, &mut |obs, n| {
        be.write(View::new(&obs_buf, 0, obs.len()), obs)?;
        agent.act(be, View::new(&obs_buf, 0, n * obs_dim), n, false)
    })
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
    let mut cfg = run.read_config()?;
    if let Some(n) = substeps {
        if n == 0 {
            return Err(Error::Config("--rapier-substeps must be at least 1, got 0".into()));
        }
        cfg.run.rapier_substeps = n;
    }
    super::pin_rapier_substeps(&mut cfg)?;
    let policy_path = run.file("policy.safetensors");
    let (tensors, meta) = read_policy(&policy_path)?;
    let env_name = meta.get("env").cloned().unwrap_or(cfg.env.clone());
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
    let report = BenchReport {
        env: env_name,
        envs,
        env_steps_per_s: env_rate.round() as u64,
        device: device.describe(),
        // One decimal: the nearest f64 to a tenth prints as that tenth.
        critic_updates_per_s: (updates * 10.0).round() / 10.0,
    };
    serde_json::to_string(&report).map_err(|e| Error::Other(e.to_string()))
}

/// What `swarmrl bench` prints, as one JSON object with the keys in this order.
#[derive(serde::Serialize)]
struct BenchReport<'a> {
    env: &'a str,
    envs: usize,
    /// Rounded to a whole step.
    env_steps_per_s: u64,
    device: String,
    critic_updates_per_s: f64,
}

fn critic_updates_per_s<B: Backend>(be: &B, obs_dim: usize, act_dim: usize) -> Result<f64> {
    use crate::algo::nets::{ActionInput, Critic};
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
