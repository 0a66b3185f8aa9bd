//! `swarmrl render`: a GIF of one env's rollout.

use std::path::PathBuf;

use clap::Args;

use super::env_help;
use crate::backend::{Activation, Backend, CpuBackend, View};
use crate::env::{self, scale_actions, Randomization};
use crate::error::{Error, Result};
use crate::train::policy::{
    normalizer_from_state_dict, obs_last_actions, policy_from_state_dict, read_policy, squash_of,
};

#[derive(Args)]
pub struct RenderArgs {
    #[arg(long, value_name = "NAME", help = env_help())]
    pub env: String,
    /// A policy.safetensors to act with [default: random actions]
    #[arg(long, value_name = "FILE")]
    pub policy: Option<PathBuf>,
    /// Env steps to draw
    #[arg(long, value_name = "N", default_value_t = 200)]
    pub steps: usize,
    /// Domain-randomisation preset: none, default or shifted
    #[arg(long, value_name = "NAME", default_value = "none")]
    pub preset: String,
    /// Output GIF
    #[arg(long, value_name = "FILE", default_value = "render.gif")]
    pub out: PathBuf,
}

/// `swarmrl render`: from the env's reset with seed 0.
pub fn run(args: RenderArgs) -> Result<()> {
    render(&args, 0)?;
    eprintln!("swarmrl: wrote {}", args.out.display());
    Ok(())
}

/// A GIF of one env's rollout from its reset with `seed`, random or from a saved policy.
pub fn render(args: &RenderArgs, seed: u64) -> Result<()> {
    let (env_name, policy, steps, out) =
        (args.env.as_str(), args.policy.as_deref(), args.steps, args.out.as_path());
    let mut randomization = Randomization::preset(&args.preset)?;
    let read = policy.map(|p| read_policy(p).map(|t| (p, t))).transpose()?;
    // The env shows the policy the last actions it was trained to observe.
    if let Some((p, (_, meta))) = &read {
        randomization.obs_last_actions = obs_last_actions(p, meta)?;
    }
    let mut env = env::make(env_name, 1, seed, &randomization)?;
    let space = env.action_space().clone();
    let obs_dim = env.observation_space().dim();
    let be = CpuBackend::new();
    let loaded = match read {
        Some((p, (tensors, meta))) => {
            let act =
                Activation::parse(meta.get("activation").map(String::as_str).unwrap_or("relu"))?;
            let net = policy_from_state_dict(&be, &tensors, act, p)?;
            let squash = squash_of(p, &meta)?;
            if net.spec.inp() != obs_dim || net.spec.out() != space.dim() {
                return Err(Error::Config(format!(
                    "{}: the policy maps {} observations to {} actions; {env_name} has {obs_dim} and {}",
                    p.display(),
                    net.spec.inp(),
                    net.spec.out(),
                    space.dim()
                )));
            }
            Some((normalizer_from_state_dict(&tensors, obs_dim), net.cache(&be, 1)?, net, squash))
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
                Some((norm, cache, net, squash)) => (|| {
                    be.write(View::new(&obs_buf, 0, obs_dim), &norm.normalize(obs))?;
                    net.forward(&be, View::new(&obs_buf, 0, obs_dim), 1, cache)?;
                    Ok(be.read(cache.output())?.into_iter().map(|u| squash.apply(u)).collect())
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
        None => Ok(()),
    }
}
