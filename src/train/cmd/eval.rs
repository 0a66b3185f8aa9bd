//! `swarmrl eval`: a run's policy scored deterministically, printed as JSON.

use std::path::{Path, PathBuf};

use clap::Args;

use crate::backend::{Activation, Backend, CpuBackend, View};
use crate::env::evaluate;
use crate::error::{Error, Result};
use crate::train::policy::{
    normalizer_from_state_dict, policy_from_state_dict, read_policy, squash_of,
};
use crate::train::run::randomization;
use crate::train::{EvalResult, RunDir};

#[derive(Args)]
pub struct EvalArgs {
    /// The run directory to evaluate
    #[arg(long, value_name = "DIR")]
    pub run: PathBuf,
    /// Episodes to run [default: run.eval_episodes of the run's config]
    #[arg(long, value_name = "N")]
    pub episodes: Option<usize>,
    /// Seed of the evaluation envs [default: the seed of the run's own final evaluation, so that
    /// with its episode count eval.json repeats]
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    /// Rapier solver substeps to evaluate at, instead of the run's run.rapier_substeps (for
    /// measuring how a result depends on the solver)
    #[arg(long, value_name = "N")]
    pub rapier_substeps: Option<usize>,
    /// Randomisation preset to evaluate on, instead of the run's own (none, default, shifted):
    /// a policy trained in simulation scored on `shifted`, "the real robot"
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
}

/// `swarmrl eval --run DIR`: by default with the run's own episode count and evaluation seed,
/// so that eval.json repeats.
pub fn run(args: EvalArgs) -> Result<()> {
    let run = RunDir::open(&args.run)?;
    let cfg = run.read_config()?;
    let episodes = args.episodes.unwrap_or(cfg.run.eval_episodes);
    if episodes == 0 {
        return Err(Error::Config("--episodes must be at least 1, got 0".into()));
    }
    let seed = args.seed.unwrap_or_else(|| crate::env::eval_seed(cfg.run.seed));
    let result =
        run_eval(run.path(), episodes, seed, args.rapier_substeps, args.preset.as_deref())?;
    // Invariant: an EvalResult (numbers and a list of numbers) always serialises.
    println!("{}", serde_json::to_string_pretty(&result).expect("EvalResult serialises"));
    Ok(())
}

/// `swarmrl eval`: loads the run's `policy.safetensors` and evaluates it on the CPU backend,
/// at the Rapier substeps the run recorded unless `substeps` asks for others, and on the run's
/// randomisation unless `preset` names another.
pub fn run_eval(
    run_dir: &Path,
    episodes: usize,
    seed: u64,
    substeps: Option<usize>,
    preset: Option<&str>,
) -> Result<EvalResult> {
    let run = RunDir::open(run_dir)?;
    let mut cfg = run.read_config()?;
    if let Some(p) = preset {
        crate::env::Randomization::preset(p)?;
        // The run's own ranges refine its own preset, not this one; the policy still observes
        // what it was trained to.
        cfg.run.env_preset = p.to_string();
        cfg.randomize = crate::config::Randomize {
            obs_last_actions: cfg.randomize.obs_last_actions,
            ..Default::default()
        };
    }
    if let Some(n) = substeps {
        if n == 0 {
            return Err(Error::Config("--rapier-substeps must be at least 1, got 0".into()));
        }
        cfg.run.rapier_substeps = n;
    }
    crate::train::pin_rapier_substeps(&mut cfg)?;
    let policy_path = run.file("policy.safetensors");
    let (tensors, meta) = read_policy(&policy_path)?;
    let env_name = meta.get("env").cloned().unwrap_or(cfg.env.clone());
    let act = Activation::parse(meta.get("activation").map(String::as_str).unwrap_or("relu"))?;
    let be = CpuBackend::new();
    let net = policy_from_state_dict(&be, &tensors, act, &policy_path)?;
    let squash = squash_of(&policy_path, &meta)?;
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
            Ok(be
                .read(cache.output())?
                .into_iter()
                .map(|u| squash.apply(u))
                .take(n * out)
                .collect())
        },
        &env_name,
        episodes,
        seed,
        &randomization,
    )
}
