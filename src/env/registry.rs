//! Envs by name, for the CLI and configs.

use super::pendulum::PendulumVec;
use super::rapier::{ant::Ant, cheetah::Cheetah, hopper::Hopper};
use super::{Randomization, VecEnv, Vectorized};
use crate::error::{Error, Result};

/// Every name [`make`] accepts.
pub const ENV_NAMES: &[&str] = &["pendulum", "cheetah", "ant", "hopper"];

/// `num_envs` copies of the env `name`, randomised by `randomization` and already reset with
/// `seed`. An unknown name, zero envs or an invalid randomisation range is an error.
pub fn make(
    name: &str,
    num_envs: usize,
    seed: u64,
    randomization: &Randomization,
) -> Result<Box<dyn VecEnv>> {
    let r = randomization.clone();
    if super::rapier::ROBOTS.contains(&name) {
        super::rapier::solver_substeps()?;
    }
    Ok(match name {
        "pendulum" => Box::new(PendulumVec::new(num_envs, seed, r)?),
        "cheetah" => Box::new(Vectorized::new(name, num_envs, seed, r, |_| Cheetah::new())?),
        "ant" => Box::new(Vectorized::new(name, num_envs, seed, r, |_| Ant::new())?),
        "hopper" => Box::new(Vectorized::new(name, num_envs, seed, r, |_| Hopper::new())?),
        _ => {
            return Err(Error::Env(format!(
                "unknown env `{name}`; known envs: {}",
                ENV_NAMES.join(", ")
            )))
        }
    })
}
