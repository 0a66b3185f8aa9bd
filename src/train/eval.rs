//! The result of evaluating a policy: per-episode returns and their summary, as stored in a run's
//! `eval.json` and printed by `swarmrl eval`.

use serde::{Deserialize, Serialize};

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
