//! The SAC fine-tune stage: a policy pretrained by PPO in simulation continues learning with SAC
//! on "the real robot" (the env's `shifted` preset) from a small budget of real steps.
//!
//! PPO's policy is a tanh-squashed Gaussian with a [μ, log σ] head, the same family as SAC's
//! actor, so the pretrained actor *is* SAC's starting actor: the mean network is copied and the
//! log σ head appended, and its frozen observation normaliser is applied to everything SAC sees.
//! The loaded policy then collects `learning_starts` steps, and the critics alone learn for
//! `critic_warmup` updates before the actor and α move.
//!
//! Three numbers come out at the same budget of real steps: PPO zero-shot, SAC from scratch and
//! SAC fine-tuned, each evaluated deterministically on the shifted env.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::logs::RunLogs;
use super::policy::{normalizer_from_state_dict, policy_from_state_dict};
use super::session::{self, Finish, LogLine, Session};
use super::{read_safetensors, Config, EvalResult, RunDir};
use crate::algo::normalizer::Normalizer;
use crate::algo::offpolicy::{collect, CurvePoint, EvalPlan, LoopConfig, OffPolicyLearner};
use crate::algo::replay::Replay;
use crate::algo::sac::{critic_count, target_entropy_per_dim, Sac, SacConfig};
use crate::algo::{Agent, Algo};
use crate::backend::{view, Activation, Backend, CpuBackend, Device, DeviceChoice, Squash, View};
use crate::checkpoint::{Checkpointer, Snapshot};
use crate::config::{at_least, f32_in, positive_f32};
use crate::config::{f64_unit, non_negative_f32, positive_f64};
use crate::env::{self, eval_seed, evaluate, Randomization};
use crate::error::{Error, Result};

#[derive(Clone, Debug)]
pub struct FinetuneOptions {
    /// A PPO run directory.
    pub from: PathBuf,
    /// Must match the PPO run's env when given.
    pub env: Option<String>,
    pub preset: Option<String>,
    pub steps: Option<u64>,
    pub seed: u64,
    pub device: DeviceChoice,
    pub out: PathBuf,
    /// A TOML file merged over the env's recipe, before `sets`.
    pub config: Option<PathBuf>,
    pub sets: Vec<String>,
    pub force: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct FinetuneReport {
    pub env: String,
    pub preset: String,
    pub steps: u64,
    /// The randomisation preset the PPO policy was trained on.
    pub pretrain_preset: String,
    pub ppo_zero_shot: EvalResult,
    /// Absent with `finetune.scratch = false`.
    pub sac_scratch: Option<EvalResult>,
    pub sac_finetuned: EvalResult,
    /// The deterministic evaluations every `finetune.eval_every` real steps.
    pub scratch_curve: Vec<CurveRow>,
    pub finetuned_curve: Vec<CurveRow>,
}

/// The pretrained PPO policy as read from its run directory.
pub struct Pretrained {
    pub env: String,
    pub activation: Activation,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub hidden: Vec<usize>,
    /// SAC's actor parameters: PPO's layers with the [μ; log σ] head.
    pub actor_params: Vec<f32>,
    pub norm: Normalizer,
    pub mean_net: crate::nn::Mlp<CpuBackend>,
    /// The PPO run's randomisation preset and its ranges: the simulation it trained in.
    pub preset: String,
    pub randomization: Randomization,
}

pub fn load_pretrained(from: &Path) -> Result<Pretrained> {
    let run = RunDir::open(from)?;
    let path = run.file("policy.safetensors");
    let (tensors, meta) = read_safetensors(&path)?;
    let algo = meta.get("algo").map(String::as_str).unwrap_or("?");
    if algo != Algo::Ppo.name() {
        return Err(Error::Config(format!(
            "{} holds a {algo} run, not a PPO run (train one with swarmrl ppo)",
            from.display()
        )));
    }
    let env = meta
        .get("env")
        .cloned()
        .ok_or_else(|| Error::Config(format!("{}: no env in its metadata", path.display())))?;
    let activation =
        Activation::parse(meta.get("activation").map(String::as_str).unwrap_or("tanh"))?;
    // SAC's actor is the tanh-squashed Gaussian; a clipped one would start from another policy.
    let squash = super::policy::squash_of(&path, &meta)?;
    if squash != Squash::Tanh {
        return Err(Error::Config(format!(
            "{}: its actions are squashed by {}, and the fine-tune's SAC actor by tanh (pretrain \
             with ppo.squash = \"tanh\")",
            path.display(),
            squash.name()
        )));
    }
    let be = CpuBackend::new();
    let mean_net = policy_from_state_dict(&be, &tensors, activation, &path)?;
    let sizes = mean_net.spec.sizes.clone();
    let (obs_dim, act_dim) = (sizes[0], *sizes.last().expect("an MLP has sizes"));
    let find = |name: &str| {
        tensors
            .iter()
            .find(|t| t.0 == name)
            .ok_or_else(|| Error::Config(format!("{}: no {name} tensor", path.display())))
    };
    let (lw, lb) = (find("log_std_head.weight")?, find("log_std_head.bias")?);
    let inp = sizes[sizes.len() - 2];
    if lw.1 != [act_dim, inp] || lb.1 != [act_dim] {
        return Err(Error::Config(format!(
            "{}: log_std_head has shape {:?}, expected [{act_dim}, {inp}]",
            path.display(),
            lw.1
        )));
    }
    let mut actor_params = be.read(mean_net.params_view())?;
    let last = *mean_net.layers.last().expect("an MLP has a layer");
    let mean_b = actor_params.split_off(last.b_off);
    actor_params.extend_from_slice(&lw.2);
    actor_params.extend_from_slice(&mean_b);
    actor_params.extend_from_slice(&lb.2);
    let ppo_cfg = run.read_config()?;
    Ok(Pretrained {
        preset: ppo_cfg.run.env_preset.clone(),
        randomization: super::run::randomization(&ppo_cfg)?,
        norm: normalizer_from_state_dict(&tensors, obs_dim),
        env,
        activation,
        obs_dim,
        act_dim,
        hidden: sizes[1..sizes.len() - 1].to_vec(),
        actor_params,
        mean_net,
    })
}

pub fn run_finetune(opts: &FinetuneOptions) -> Result<FinetuneReport> {
    let pre = load_pretrained(&opts.from)?;
    if let Some(e) = &opts.env {
        if *e != pre.env {
            return Err(Error::Config(format!(
                "{} is a PPO run on {}, not on {e}",
                opts.from.display(),
                pre.env
            )));
        }
    }
    let mut cfg = Config::default();
    if let Some((name, text)) = super::recipe(Algo::Sac, &pre.env) {
        cfg.merge_str(text, name)?;
    }
    if let Some(file) = &opts.config {
        cfg.merge_file(file)?;
    }
    cfg.apply_sets(&opts.sets)?;
    if let Some(p) = &opts.preset {
        cfg.finetune.preset = p.clone();
    }
    if let Some(s) = opts.steps {
        cfg.finetune.steps = s;
    }
    cfg.algo = Algo::Sac.name().into();
    cfg.env = pre.env.clone();
    cfg.run.seed = opts.seed;
    // What `swarmrl resume` needs to tell a fine-tune run from a plain SAC run and redo it.
    let from = std::fs::canonicalize(&opts.from).unwrap_or_else(|_| opts.from.clone());
    cfg.finetune.from = from.display().to_string();
    cfg.run.steps = cfg.finetune.steps;
    // The run trains and is evaluated on the target preset; `swarmrl eval --run` reads it here,
    // and evaluated a fine-tune run on the unshifted env before it was written.
    cfg.run.env_preset = cfg.finetune.preset.clone();
    super::pin_rapier_substeps(&mut cfg)?;
    let run = RunDir::create(&opts.out, opts.force)?;
    run.write_config(&cfg)?;
    let (device, warning) = Device::open(opts.device)?;
    eprintln!("swarmrl: device {}", device.describe());
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    let report = crate::with_backend!(&device, be => finetune_on(be, &cfg, &run, &pre, false))?;
    super::write_atomic(
        run.file("comparison.json"),
        serde_json::to_string_pretty(&report).map_err(|e| Error::Other(e.to_string()))?.as_bytes(),
    )?;
    Ok(report)
}

/// Runs the three-way comparison in `run`; with `resuming`, each SAC stage continues from its
/// newest checkpoint (or keeps its result if it had finished).
pub fn finetune_on<B: Backend>(
    be: &B,
    cfg: &Config,
    run: &RunDir,
    pre: &Pretrained,
    resuming: bool,
) -> Result<FinetuneReport> {
    let seed = cfg.run.seed;
    let steps = cfg.finetune.steps;
    let num_envs = at_least("finetune.num_envs", cfg.finetune.num_envs, 1)?;
    let preset = cfg.finetune.preset.clone();
    // The target robot, seen by the policy as it was in its simulation.
    let randomization = Randomization::preset(&preset)?.observing_as(&pre.randomization);
    let episodes = at_least("run.eval_episodes", cfg.run.eval_episodes, 1)?;
    let mut probe = env::make(&pre.env, 1, seed, &randomization)?;
    if probe.observation_space().dim() != pre.obs_dim || probe.action_space().dim() != pre.act_dim {
        return Err(Error::Config(format!(
            "the PPO policy takes {} observations and gives {} actions; {} has {} and {}",
            pre.obs_dim,
            pre.act_dim,
            pre.env,
            probe.observation_space().dim(),
            probe.action_space().dim()
        )));
    }
    let _ = probe.reset(seed);

    // PPO zero-shot on the shifted env.
    let ppo_zero_shot = zero_shot(pre, episodes, eval_seed(seed), &randomization)?;
    eprintln!(
        "swarmrl: PPO zero-shot on {preset}: {:.1} ± {:.1}",
        ppo_zero_shot.mean, ppo_zero_shot.std
    );

    let base = SacConfig::from_config(cfg)?;
    let f = &cfg.finetune;
    let eval_episodes = at_least("finetune.eval_episodes", f.eval_episodes, 1)?;
    let sim_envs = at_least("finetune.sim_envs", f.sim_envs, 1)?;
    // Every fine-tune setting is checked here, before SAC from scratch trains.
    let init_alpha = positive_f32("finetune.init_alpha", f.init_alpha)?;
    let target_entropy =
        target_entropy_per_dim("finetune.target_entropy_per_dim", f.target_entropy_per_dim)?;
    let lr = positive_f32("finetune.lr", f.lr)?;
    let bc_weight = non_negative_f32("finetune.bc_weight", f.bc_weight)?;
    let cql_weight = non_negative_f32("finetune.cql_weight", f.cql_weight)?;
    let cql_weight_end = non_negative_f32("finetune.cql_weight_end", f.cql_weight_end)?;
    let sim_fraction = f64_unit("finetune.sim_fraction", f.sim_fraction)?;
    let utd = positive_f64("finetune.utd", f.utd)?;
    let action_noise = non_negative_f32("finetune.action_noise", f.action_noise)?;
    let sim_action_noise = non_negative_f32("finetune.sim_action_noise", f.sim_action_noise)?;
    let critics = critic_count("finetune.critics", f.critics)?;
    if f.cql_calibrate && cql_weight == 0.0 {
        return Err(Error::Config(
            "finetune.cql_calibrate calibrates the conservative term, which finetune.cql_weight = 0 \
             leaves off"
                .into(),
        ));
    }
    // The returns to go that calibrate it, with the critics' own discount.
    let returns_gamma = f.cql_calibrate.then_some(base.gamma);
    if f.sim_random_envs > sim_envs {
        return Err(Error::Config(format!(
            "finetune.sim_random_envs ({}) must not exceed finetune.sim_envs ({sim_envs})",
            f.sim_random_envs
        )));
    }
    let eval_every = f.eval_every.min(steps.max(1));
    let eval_plan = |every: u64| EvalPlan {
        every: if every == 0 { steps.max(1) } else { every },
        episodes: eval_episodes,
        env: pre.env.clone(),
        randomization: randomization.clone(),
        seed: eval_seed(seed),
    };
    let batch_size = base.batch_size;
    let lc = |warm: bool, norm: Option<Normalizer>, starts: u64, utd: f64, prior: f64| LoopConfig {
        steps,
        learning_starts: starts,
        buffer_size: at_least("sac.buffer_size", cfg.sac.buffer_size, 1).unwrap_or(1_000_000),
        batch_size,
        utd,
        train_every: cfg.sac.train_every,
        log_interval: cfg.run.log_interval.max(1),
        seed,
        warmup_with_policy: warm,
        obs_norm: norm,
        prior_fraction: prior,
        action_noise: 0.0,
        returns_gamma: None,
        eval: Some(eval_plan(eval_every)),
    };
    let rows = num_envs.max(episodes).max(f.eval_episodes).max(f.sim_envs);

    // SAC from scratch, with its own recipe, in a sub-directory.
    let (sac_scratch, scratch_curve) = if f.scratch {
        let scratch_dir = run.path().join("scratch");
        let scratch_run = if resuming && scratch_dir.join("config.toml").exists() {
            RunDir::open(&scratch_dir)?
        } else {
            let r = RunDir::create(&scratch_dir, true)?;
            r.write_config(cfg)?;
            r
        };
        let mut scratch = Sac::new(be, base.clone(), pre.obs_dim, pre.act_dim, rows, seed)?;
        let scratch_lc = lc(false, None, cfg.sac.learning_starts.min(steps), cfg.sac.utd, 0.0);
        let stage = Stage { run: &scratch_run, lc: &scratch_lc, envs: num_envs, prior: None };
        let (eval, curve) =
            train_and_eval(be, &mut scratch, stage, pre, &randomization, cfg, resuming)?;
        eprintln!("swarmrl: SAC from scratch, {steps} steps: {:.1} ± {:.1}", eval.mean, eval.std);
        (Some(eval), curve)
    } else {
        (None, Vec::new())
    };

    // SAC fine-tuned from the PPO policy: the critics learn first, on the sim data and then on
    // the first real steps, so that the actor's first steps follow a critic that knows both.
    let mut ft_cfg = base;
    ft_cfg.actor_hidden = Some(pre.hidden.clone());
    ft_cfg.actor_activation = pre.activation;
    ft_cfg.init_alpha = init_alpha;
    ft_cfg.target_entropy_per_dim = target_entropy;
    ft_cfg.lr = lr;
    ft_cfg.actor_lr = match f.actor_lr {
        0.0 => None,
        x => Some(positive_f32("finetune.actor_lr", x)?),
    };
    ft_cfg.critics = critics;
    let sim_data = f.sim_steps > 0;
    let pretrain = if sim_data { f.critic_pretrain } else { 0 };
    ft_cfg.actor_warmup = pretrain + f.critic_warmup;
    ft_cfg.bc_weight = bc_weight;
    ft_cfg.bc_decay = f.bc_decay;
    ft_cfg.cql_weight = cql_weight;
    ft_cfg.cql_decay = f.cql_decay;
    ft_cfg.cql_calibrated = f.cql_calibrate;
    ft_cfg.actor_lr_warmup = f.actor_lr_warmup;
    ft_cfg.actor_average = match f.actor_average {
        0.0 => 0.0,
        x => f32_in("finetune.actor_average", x, 0.0, 1.0)?,
    };
    ft_cfg.cql_weight_end = cql_weight_end;
    ft_cfg.cql_calibrate_after = f.cql_calibrate_after;
    let mut tuned = Sac::new(be, ft_cfg, pre.obs_dim, pre.act_dim, rows, seed)?;
    tuned.set_actor_params(be, &pre.actor_params)?;
    if bc_weight > 0.0 {
        tuned.set_anchor(be)?;
    }
    let tuned_lc = LoopConfig {
        action_noise,
        returns_gamma,
        ..lc(
            true,
            Some(pre.norm.clone()),
            f.learning_starts.min(steps),
            utd,
            if sim_data { sim_fraction } else { 0.0 },
        )
    };
    let prior = sim_data.then(|| Prior {
        steps: f.sim_steps,
        envs: sim_envs,
        random_envs: f.sim_random_envs,
        action_noise: sim_action_noise,
        returns_gamma,
        randomization: pre.randomization.clone(),
        pretrain,
    });
    let stage = Stage { run, lc: &tuned_lc, envs: num_envs, prior: prior.as_ref() };
    let (sac_finetuned, finetuned_curve) =
        train_and_eval(be, &mut tuned, stage, pre, &randomization, cfg, resuming)?;
    eprintln!(
        "swarmrl: SAC fine-tuned, {steps} steps: {:.1} ± {:.1}",
        sac_finetuned.mean, sac_finetuned.std
    );

    Ok(FinetuneReport {
        env: pre.env.clone(),
        preset,
        steps,
        pretrain_preset: pre.preset.clone(),
        ppo_zero_shot,
        sac_scratch,
        sac_finetuned,
        scratch_curve: scratch_curve.into_iter().map(CurveRow::from).collect(),
        finetuned_curve: finetuned_curve.into_iter().map(CurveRow::from).collect(),
    })
}

/// The pretrained policy's deterministic return on `randomization`, untouched (zero-shot).
pub fn zero_shot(
    pre: &Pretrained,
    episodes: usize,
    seed: u64,
    randomization: &Randomization,
) -> Result<EvalResult> {
    let cpu = CpuBackend::new();
    let mut cache = pre.mean_net.cache(&cpu, episodes)?;
    let obs_buf = cpu.zeros(episodes * pre.obs_dim)?;
    evaluate(
        &mut |obs: &[f32], n: usize| {
            cpu.write(view(&obs_buf, obs.len()), &pre.norm.normalize(obs))?;
            pre.mean_net.forward(&cpu, view(&obs_buf, obs.len()), n, &mut cache)?;
            Ok(cpu.read(cache.output())?.into_iter().map(f32::tanh).collect())
        },
        &pre.env,
        episodes,
        seed,
        randomization,
    )
}

/// The sim data a fine-tuned stage collects before its first real step.
struct Prior {
    steps: u64,
    envs: usize,
    /// Sim envs acting uniformly at random.
    random_envs: usize,
    /// The std of the noise on the other sim envs' actions.
    action_noise: f32,
    /// Keep the sim rows' returns to go, with this discount.
    returns_gamma: Option<f32>,
    /// The PPO run's own simulation.
    randomization: Randomization,
    /// Critic-only updates on it before the first real step.
    pretrain: u64,
}

/// One SAC stage of the comparison: its run directory, loop and prior data.
struct Stage<'a> {
    run: &'a RunDir,
    lc: &'a LoopConfig,
    /// Real envs in parallel (`finetune.num_envs`).
    envs: usize,
    prior: Option<&'a Prior>,
}

/// `swarmrl resume` of a fine-tune run: the pretrained policy is loaded again from
/// `finetune.from`, and each stage continues where it stopped.
pub fn resume_finetune(run: &RunDir, cfg: &Config, device: DeviceChoice) -> Result<()> {
    let from = PathBuf::from(&cfg.finetune.from);
    let pre = load_pretrained(&from)?;
    let (device, warning) = Device::open(device)?;
    eprintln!("swarmrl: device {}", device.describe());
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    eprintln!(
        "swarmrl: resuming the fine-tune run {} (from {})",
        run.path().display(),
        from.display()
    );
    let report = crate::with_backend!(&device, be => finetune_on(be, cfg, run, &pre, true))?;
    let json = serde_json::to_string_pretty(&report).map_err(|e| Error::Other(e.to_string()))?;
    super::write_atomic(run.file("comparison.json"), json.as_bytes())?;
    println!("{json}");
    Ok(())
}

/// Trains one SAC stage on the target preset and evaluates it: the final evaluation and the
/// curve of evaluations during training (also written to `eval_curve.json`).
fn train_and_eval<B: Backend>(
    be: &B,
    agent: &mut Sac<B>,
    stage: Stage,
    pre: &Pretrained,
    randomization: &Randomization,
    cfg: &Config,
    resuming: bool,
) -> Result<(EvalResult, Vec<CurvePoint>)> {
    let Stage { run, lc, envs, prior } = stage;
    let env_name = pre.env.as_str();
    let norm = lc.obs_norm.as_ref();
    let episodes = at_least("run.eval_episodes", cfg.run.eval_episodes, 1)?;
    // A resumed stage that had finished keeps its result; one that had a checkpoint continues
    // from it; one killed before its first checkpoint starts again (its log lines are dropped).
    let latest = if resuming { crate::checkpoint::latest(run.path()).ok() } else { None };
    if resuming {
        if let Some(p) = &latest {
            if run.evaluated_after(p) {
                return Ok((run.read_eval()?, read_curve(run)?));
            }
        }
    }
    let snap = match &latest {
        Some(p) => {
            let s = Snapshot::read(p)?;
            s.expect_run(Algo::Sac.name(), env_name)?;
            Some(s)
        }
        None => None,
    };
    let from = match &snap {
        Some(s) => Some(s.step()?),
        None if resuming => Some(0),
        None => None,
    };
    // The sim data is drawn before the learner takes the agent; a resumed stage reads it back
    // from its checkpoint instead.
    let prior_data = match prior {
        Some(p) if snap.is_none() => {
            let mut sim = env::make(env_name, p.envs, sim_seed(lc.seed), &p.randomization)?;
            let seed = sim_seed(lc.seed);
            let (noise, rg) = (p.action_noise, p.returns_gamma);
            let data =
                collect(be, agent, sim.as_mut(), p.steps, seed, norm, p.random_envs, noise, rg)?;
            eprintln!(
                "swarmrl: {} sim transitions collected by the pretrained policy",
                data.filled
            );
            Some(data)
        }
        Some(p) => {
            let rows = (p.steps as usize).div_ceil(p.envs) * p.envs;
            let data = Replay::new(be, rows, pre.obs_dim, pre.act_dim)?;
            Some(match p.returns_gamma {
                Some(gamma) => data.with_returns(be, gamma)?,
                None => data,
            })
        }
        None => None,
    };
    let mut ckpt = Checkpointer::new(run.path(), cfg, from.unwrap_or(0), latest.clone())?;
    let mut env = env::make(env_name, envs, lc.seed, randomization)?;
    let obs_dim = env.observation_space().dim();
    let space = env.action_space().clone();
    let label = format!("sac {env_name} ({})", run.path().display());
    let mut logs = RunLogs::start(run, lc.steps, &label, "episode_return", from, cfg)?;
    let mut learner = OffPolicyLearner::new(be, &mut *agent, env.as_mut(), lc)?;
    if let Some(data) = prior_data {
        learner.set_prior(data)?;
        let updates = prior.map_or(0, |p| p.pretrain);
        if snap.is_none() && updates > 0 {
            learner.pretrain(be, updates)?;
            eprintln!("swarmrl: {updates} critic updates on the sim data");
        }
    }
    let on_log = &mut |line: &LogLine| logs.write(line);
    let session = Session { steps: lc.steps, ckpt: Some(&mut ckpt), resume: snap.as_ref(), on_log };
    session::train(be, &mut learner, session)?;
    let curve = learner.curve().to_vec();
    drop(learner);
    logs.finish();
    write_curve(run, &curve)?;
    let mut sd = agent.export(be)?;
    if let Some(n) = norm {
        sd.push(("obs_mean".into(), vec![obs_dim], n.mean.iter().map(|&v| v as f32).collect()));
        sd.push(("obs_var".into(), vec![obs_dim], n.var.iter().map(|&v| v as f32).collect()));
    }
    let finish = Finish {
        algo: Algo::Sac,
        env: env_name,
        activation: agent.hidden_activation(),
        squash: Squash::Tanh,
        space: &space,
        episodes,
        seed: eval_seed(lc.seed),
        randomization,
        curves: None,
    };
    let obs_buf = be.zeros(episodes * obs_dim)?;
    let eval = session::finish(run, &finish, &sd, &mut |obs, n| {
        let o = norm.map_or_else(|| obs.to_vec(), |m| m.normalize(obs));
        be.write(View::new(&obs_buf, 0, o.len()), &o)?;
        agent.act(be, View::new(&obs_buf, 0, n * obs_dim), n, false)
    })?;
    Ok((eval, curve))
}

/// The sim envs' seed, apart from the real env's (`seed`) and the evaluations' (`eval_seed`).
fn sim_seed(seed: u64) -> u64 {
    seed ^ 0x5349_4D00
}

/// One evaluation during training, as `eval_curve.json` and the report hold it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    pub step: u64,
    pub mean: f64,
    pub std: f64,
}

impl From<CurvePoint> for CurveRow {
    fn from(c: CurvePoint) -> Self {
        CurveRow { step: c.0, mean: c.1, std: c.2 }
    }
}

fn write_curve(run: &RunDir, curve: &[CurvePoint]) -> Result<()> {
    let rows: Vec<CurveRow> = curve.iter().copied().map(CurveRow::from).collect();
    let json = serde_json::to_string_pretty(&rows).map_err(|e| Error::Other(e.to_string()))?;
    super::write_atomic(run.file("eval_curve.json"), json.as_bytes())
}

fn read_curve(run: &RunDir) -> Result<Vec<CurvePoint>> {
    let path = run.file("eval_curve.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
    let rows: Vec<CurveRow> = serde_json::from_str(&text)
        .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
    Ok(rows.into_iter().map(|r| (r.step, r.mean, r.std)).collect())
}
