//! Envs by name, for the CLI and configs.

use super::locomotion::{Robot, Task};
use super::pendulum::PendulumVec;
use super::rapier::{ant::Ant, cheetah::Cheetah, hopper::Hopper};
use super::{Randomization, VecEnv, Vectorized};
use crate::error::{Error, Result};

/// Every name [`make`] accepts: `cheetah`, `hopper` and `ant` on swarmrl's own MuJoCo-faithful
/// physics, and their Rapier counterparts, the CPU fallback, as `<robot>-rapier`.
pub const ENV_NAMES: &[&str] =
    &["pendulum", "cheetah", "ant", "hopper", "cheetah-rapier", "ant-rapier", "hopper-rapier"];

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
        "cheetah" | "ant" | "hopper" => {
            let task = Task::from_name(name).expect("matched above");
            Box::new(Vectorized::new(name, num_envs, seed, r, |_| Robot::new(task))?)
        }
        "cheetah-rapier" => Box::new(Vectorized::new(name, num_envs, seed, r, |_| Cheetah::new())?),
        "ant-rapier" => Box::new(Vectorized::new(name, num_envs, seed, r, |_| Ant::new())?),
        "hopper-rapier" => Box::new(Vectorized::new(name, num_envs, seed, r, |_| Hopper::new())?),
        _ => {
            return Err(Error::Env(format!(
                "unknown env `{name}`; known envs: {}",
                ENV_NAMES.join(", ")
            )))
        }
    })
}
