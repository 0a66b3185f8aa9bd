//! Evaluating a policy: one episode in each of a batch of envs with a deterministic policy, and
//! the summary of the returns, as stored in a run's `eval.json` and printed by `swarmrl eval`.

use serde::{Deserialize, Serialize};

use super::{make, scale_actions, Randomization};
use crate::error::{Error, Result};

/// Undiscounted returns of `episodes` evaluation episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalResult {
    /// Mean episode return.
    pub mean: f64,
    /// Population standard deviation of the returns (NumPy's default `ddof = 0`, as in SB3's
    /// `evaluate_policy`, so the numbers compare directly).
    pub std: f64,
    /// Number of episodes, `returns.len()`.
    pub episodes: usize,
    /// Every episode's return, in the order the episodes finished.
    pub returns: Vec<f64>,
}

impl EvalResult {
    /// Summarises `returns`; with no episodes, mean and std are 0.
    pub fn from_returns(returns: Vec<f64>) -> EvalResult {
        let n = returns.len();
        let mean = if n == 0 { 0.0 } else { returns.iter().sum::<f64>() / n as f64 };
        let var = if n == 0 {
            0.0
        } else {
            returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n as f64
        };
        EvalResult { mean, std: var.sqrt(), episodes: n, returns }
    }
}

/// A deterministic policy over a batch: (observations, rows) → actions in [−1, 1].
pub type Policy<'a> = dyn FnMut(&[f32], usize) -> Result<Vec<f32>> + 'a;

/// Runs `episodes` envs of `env_name` side by side for one episode each with the deterministic
/// `policy` (observations in, actions in [−1, 1] out) and summarises the returns.
pub fn evaluate(
    policy: &mut Policy,
    env_name: &str,
    episodes: usize,
    seed: u64,
    randomization: &Randomization,
) -> Result<EvalResult> {
    let mut env = make(env_name, episodes, seed, randomization)?;
    let space = env.action_space().clone();
    let mut obs = env.reset(seed).to_vec();
    let mut returns: Vec<Option<f64>> = vec![None; episodes];
    let limit = env.max_episode_steps() as usize + 1;
    for _ in 0..limit {
        let a = policy(&obs, episodes)?;
        let st = env.step(&scale_actions(&a, &space))?;
        obs.copy_from_slice(st.obs);
        for e in env.finished_episodes() {
            returns[e.env].get_or_insert(e.ret);
        }
        if returns.iter().all(Option::is_some) {
            break;
        }
    }
    let done: Vec<f64> = returns.into_iter().flatten().collect();
    if done.len() < episodes {
        return Err(Error::Other(format!(
            "evaluation: only {} of {episodes} episodes ended within the time limit",
            done.len()
        )));
    }
    Ok(EvalResult::from_returns(done))
}

/// Evaluation episodes start from a stream the training never touched.
pub fn eval_seed(seed: u64) -> u64 {
    seed ^ 0x5eed_e7a1_0000_0000
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_matches_numpy() {
        // np.mean([1, 2, 3, 4]) = 2.5, np.std([1, 2, 3, 4]) = sqrt(1.25)
        let r = EvalResult::from_returns(vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!(r.mean, 2.5);
        assert!((r.std - 1.25f64.sqrt()).abs() < 1e-15);
        assert_eq!(r.episodes, 4);
        assert_eq!(EvalResult::from_returns(vec![]).mean, 0.0);
    }
}
