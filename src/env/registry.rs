//! Envs by name, for the CLI and configs.

use super::locomotion::{Robot, Task};
use super::pendulum::PendulumVec;
use super::rapier::{ant::Ant, cheetah::Cheetah, hopper::Hopper};
use super::{LastActions, Randomization, VecEnv, Vectorized};
use crate::error::{Error, Result};

/// Every name [`make`] accepts: `cheetah`, `hopper` and `ant` on swarmrl's own MuJoCo-faithful
/// physics, and their Rapier counterparts, the CPU fallback, as `<robot>-rapier`.
pub const ENV_NAMES: &[&str] =
    &["pendulum", "cheetah", "ant", "hopper", "cheetah-rapier", "ant-rapier", "hopper-rapier"];

/// `num_envs` copies of the env `name`, randomised by `randomization` and already reset with
/// `seed`, observing the last actions `randomization` asks for ([`LastActions`]). An unknown
/// name, zero envs or an invalid randomisation range is an error.
pub fn make(
    name: &str,
    num_envs: usize,
    seed: u64,
    randomization: &Randomization,
) -> Result<Box<dyn VecEnv>> {
    let r = randomization.clone();
    check_host_memory(name, num_envs)?;
    if super::rapier::ROBOTS.contains(&name) {
        super::rapier::solver_substeps()?;
    }
    let env: Box<dyn VecEnv> = match name {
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
    };
    Ok(match randomization.obs_last_actions {
        0 => env,
        k => Box::new(LastActions::new(env, k as usize, seed)),
    })
}

/// Host bytes one env of `name` holds at most (its state, scratch and step buffers), rounded up.
fn bytes_per_env(name: &str) -> u64 {
    match name {
        "pendulum" => 1 << 10,
        n if n.ends_with("-rapier") => 256 << 10,
        _ => 64 << 10,
    }
}

/// The host memory available to this process, from `/proc/meminfo` (`None` where unreadable).
fn available_bytes() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Refuses an env count whose state the host cannot hold, before anything is allocated.
pub fn check_host_memory(name: &str, num_envs: usize) -> Result<()> {
    let per = bytes_per_env(name);
    let need = (num_envs as u64).saturating_mul(per);
    let have = available_bytes().unwrap_or(u64::MAX);
    if need > have {
        let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
        return Err(Error::Config(format!(
            "--envs {num_envs}: {name} needs about {:.1} GiB of host memory for that many envs, \
             and {:.1} GiB is available (at most {} envs)",
            gib(need),
            gib(have),
            have / per
        )));
    }
    Ok(())
}
