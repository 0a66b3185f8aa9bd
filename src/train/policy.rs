//! A run's `policy.safetensors`: the policy network as a PyTorch `nn.Sequential` state dict
//! (`0.weight`, `0.bias`, `2.weight`, ...), the observation normaliser beside it, and the
//! metadata that says how to act with it.

use std::collections::BTreeMap;
use std::path::Path;

use super::{read_safetensors, write_safetensors, NamedTensor, RunDir};
use crate::algo::normalizer::Normalizer;
use crate::algo::Algo;
use crate::backend::{Activation, Backend, Squash};
use crate::env;
use crate::error::{Error, Result};
use crate::nn::{Mlp, MlpSpec};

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

/// Writes the run's `policy.safetensors`: the state dict and the metadata that says how to act
/// with it (activation, squash, action scale and bias, outputs, normaliser presence, and how
/// many of the last sent actions end the observation).
#[allow(clippy::too_many_arguments)]
pub(crate) fn write_policy(
    run: &RunDir,
    algo: Algo,
    env: &str,
    activation: Activation,
    squash: Squash,
    state_dict: &[(String, Vec<usize>, Vec<f32>)],
    space: &env::BoxSpace,
    obs_last_actions: u32,
) -> Result<()> {
    let scale: Vec<f32> = space.low.iter().zip(&space.high).map(|(l, h)| 0.5 * (h - l)).collect();
    let bias: Vec<f32> = space.low.iter().zip(&space.high).map(|(l, h)| 0.5 * (h + l)).collect();
    let mut meta = BTreeMap::new();
    meta.insert("algo".to_string(), algo.name().to_string());
    meta.insert("env".to_string(), env.to_string());
    meta.insert("activation".to_string(), activation.name().to_string());
    meta.insert("squash".to_string(), squash.name().to_string());
    meta.insert("action_scale".to_string(), format!("{scale:?}"));
    meta.insert("action_bias".to_string(), format!("{bias:?}"));
    // SAC's actor outputs [μ, log σ]; the others' outputs are the pre-squash action itself.
    let outputs = if algo == Algo::Sac { MEAN_LOG_STD } else { "mean" };
    meta.insert("outputs".to_string(), outputs.to_string());
    let has_norm = state_dict.iter().any(|t| t.0 == "obs_mean");
    let presence = if has_norm { "present" } else { "absent" };
    meta.insert("obs_mean".to_string(), presence.to_string());
    meta.insert("obs_var".to_string(), presence.to_string());
    meta.insert("obs_last_actions".to_string(), obs_last_actions.to_string());
    write_safetensors(run.file("policy.safetensors"), state_dict, &meta)
}

/// How the policy at `path` turns its output into an action in [−1, 1], from its metadata
/// (tanh where the metadata predates the key); another value is an error naming the file.
pub fn squash_of(path: &Path, meta: &BTreeMap<String, String>) -> Result<Squash> {
    let Some(text) = meta.get("squash") else { return Ok(Squash::Tanh) };
    Squash::parse(&format!("{}: its squash", path.display()), text)
}

/// How many of the last sent actions end the observation of the policy at `path`, from its
/// metadata (0 where the metadata predates the key); a value that is not a count up to
/// `MAX_LATENCY` is an error naming the file.
pub fn obs_last_actions(path: &Path, meta: &BTreeMap<String, String>) -> Result<u32> {
    let Some(text) = meta.get("obs_last_actions") else { return Ok(0) };
    match text.parse::<u32>() {
        Ok(k) if k <= env::randomize::MAX_LATENCY => Ok(k),
        _ => Err(Error::Config(format!(
            "{}: its obs_last_actions '{text}' is not a count from 0 to {}",
            path.display(),
            env::randomize::MAX_LATENCY
        ))),
    }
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
            Normalizer { mean, var, count: 1.0, update: false, clip: crate::algo::normalizer::CLIP }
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
