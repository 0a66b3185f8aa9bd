//! `swarmrl train` and `swarmrl ppo`: options resolved over the config, then one run.

use std::path::{Path, PathBuf};

use clap::Args;

use super::{env_help, open_device, parse_device, resume_hint};
use crate::algo::{Algo, ALGO_NAMES};
use crate::backend::DeviceChoice;
use crate::error::{Error, Result};
use crate::train::run::{check_settings, train_on};
use crate::train::{self, TrainOptions};

/// The flags every training subcommand shares.
#[derive(Args)]
pub struct RunArgs {
    #[arg(long, value_name = "NAME", help = env_help())]
    pub env: Option<String>,
    /// Total env steps over all parallel envs [default: run.steps of the config]
    #[arg(long, value_name = "N")]
    pub steps: Option<u64>,
    /// Seed of every random stream [default: run.seed of the config]
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    /// Where to compute: auto (a hardware GPU if there is one, else the CPU), cpu or gpu
    #[arg(long, value_name = "auto|cpu|gpu", default_value = "auto")]
    pub device: String,
    /// Run directory [default: runs/<env>-<algo>-<seed>]
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// TOML file merged over the defaults (same sections and keys as a run's config.toml)
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one config key, e.g. --set sac.lr=3e-4 --set sac.hidden=[64,64]; repeatable
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Parallel envs (run.num_envs)
    #[arg(long, value_name = "N")]
    pub envs: Option<u64>,
    /// Replace an existing run directory
    #[arg(long)]
    pub force: bool,
}

#[derive(Args)]
pub struct TrainArgs {
    #[arg(long, value_name = "NAME", help = format!("Algorithm: {} [default: algo of the config]", ALGO_NAMES.join(", ")))]
    pub algo: Option<String>,
    #[command(flatten)]
    pub run: RunArgs,
}

/// `swarmrl train`.
pub fn train(args: TrainArgs) -> Result<()> {
    let opts = train_options(args.algo, args.run)?;
    opts.validate()?;
    run_train(&opts)
}

/// `swarmrl ppo`: `train` with the algorithm fixed.
pub fn ppo(args: RunArgs) -> Result<()> {
    let opts = train_options(Some(Algo::Ppo.name().into()), args)?;
    opts.validate()?;
    run_train(&opts)
}

/// Trains one run as `opts` describes, printing the device first and the evaluation last.
pub fn run_train(opts: &TrainOptions) -> Result<()> {
    // Every setting is checked before anything is created or opened, so a typo costs nothing.
    check_settings(&opts.validate()?)?;
    let (cfg, run) = opts.prepare()?;
    let device = open_device(opts.device)?;
    let eval = crate::with_backend!(&device, be => train_on(be, &cfg, &run))
        .map_err(|e| resume_hint(e, &run))?;
    println!("{}", serde_json::to_string(&eval).map_err(|e| Error::Other(e.to_string()))?);
    eprintln!("swarmrl: run written to {}", run.path().display());
    Ok(())
}

/// Resolves flags over the config: a flag that was given wins, otherwise the config's value.
/// The algorithm is `algo` (the `--algo` flag) or the config's, parsed here once.
fn train_options(algo: Option<String>, mut args: RunArgs) -> Result<TrainOptions> {
    if let Some(n) = args.envs {
        args.sets.push(format!("run.num_envs={n}"));
    }
    let config = train::load_config(args.config.as_deref(), &args.sets)?;
    let algo: Algo = match algo {
        Some(a) => a.parse()?,
        None => Algo::from_config(&config)?,
    };
    let env = match args.env {
        Some(e) => e,
        None => config.env.clone(),
    };
    // Steps and seed fall back to the config as the env's recipe shapes it.
    let probe = TrainOptions {
        algo,
        env: env.clone(),
        steps: 1,
        seed: 0,
        device: DeviceChoice::Cpu,
        out: PathBuf::new(),
        config: args.config.clone(),
        sets: args.sets.clone(),
        force: false,
    };
    let resolved = if train::check_env(&env).is_ok() {
        train::layered_steps_seed(&probe)?
    } else {
        (config.run.steps, config.run.seed)
    };
    let steps = args.steps.unwrap_or(resolved.0);
    let seed = args.seed.unwrap_or(resolved.1);
    let out = args.out.unwrap_or_else(|| default_run_dir(&env, algo, seed));
    Ok(TrainOptions {
        algo,
        env,
        steps,
        seed,
        device: parse_device(&args.device)?,
        out,
        config: args.config,
        sets: args.sets,
        force: args.force,
    })
}

fn default_run_dir(env: &str, algo: Algo, seed: u64) -> PathBuf {
    Path::new("runs").join(format!("{env}-{algo}-{seed}"))
}
