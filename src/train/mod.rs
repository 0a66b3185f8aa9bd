//! Everything around the training loop that is not the algorithm: the per-env recipes, the
//! run directory and what goes in it (config, metrics, evaluation, exported weights) and
//! progress. The configuration (its sections, defaults and parser) and the checkpoint format
//! live below every layer, in [`crate::config`] and [`crate::checkpoint`], since algorithms and
//! envs read and write them.
//!
//! A run is described by [`TrainOptions`] (what the CLI parsed). [`TrainOptions::validate`]
//! checks all of it without side effects, so a typo fails in milliseconds rather than after a
//! GPU was opened; [`TrainOptions::prepare`] then creates the run directory and writes the
//! effective `config.toml`.

pub mod cmd;
pub mod export;
pub mod finetune;
pub mod logs;
pub mod main_job;
pub mod onnx;
pub mod plot;
pub mod policy;
pub mod progress;
pub mod run;
pub mod rundir;
pub mod session;
pub mod tensorboard;

use std::path::{Path, PathBuf};

pub use crate::checkpoint;
pub use crate::config::{self, Config};
pub use crate::env::eval::{self, EvalResult};
pub use export::{read_safetensors, write_safetensors, NamedTensor};
pub use progress::Progress;
pub use rundir::{write_atomic, MetricsWriter, RunDir};

pub use crate::algo::{Algo, ALGO_NAMES};
use crate::backend::DeviceChoice;
use crate::env::ENV_NAMES;
use crate::error::{Error, Result};

/// One training run as the CLI resolved it: flags win over `--set`, which wins over the
/// `--config` file, which wins over the recipe, which wins over [`Config::default`].
#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub algo: Algo,
    /// One of [`ENV_NAMES`].
    pub env: String,
    /// Total env steps (`run.steps`).
    pub steps: u64,
    /// Seed of every random stream of the run (`run.seed`).
    pub seed: u64,
    pub device: DeviceChoice,
    /// The run directory.
    pub out: PathBuf,
    /// A TOML file merged over the defaults.
    pub config: Option<PathBuf>,
    /// `key=value` overrides applied after the file.
    pub sets: Vec<String>,
    /// Replace an existing run in `out`.
    pub force: bool,
}

impl TrainOptions {
    /// The effective configuration: [`Config::default`] ← the env's recipe for the algo (see
    /// [`recipe`]) ← `config` ← `sets` ← `algo`, `env`, `steps`, `seed` (written to `algo`,
    /// `env`, `run.steps`, `run.seed`).
    pub fn config(&self) -> Result<Config> {
        let mut config = self.layers()?;
        config.algo = self.algo.name().into();
        config.env = self.env.clone();
        config.run.steps = to_toml_int("run.steps", self.steps)?;
        config.run.seed = to_toml_int("run.seed", self.seed)?;
        Ok(config)
    }

    /// Checks the env name, the configuration and that the run directory can be created,
    /// touching nothing. Returns the effective configuration.
    pub fn validate(&self) -> Result<Config> {
        check_env(&self.env)?;
        let config = self.config()?;
        config::at_least("run.steps", config.run.steps, 1)?;
        config::at_least("run.log_interval", config.run.log_interval, 1)?;
        RunDir::check_create(&self.out, self.force)?;
        Ok(config)
    }

    /// [`validate`](Self::validate)s, creates the run directory and writes `config.toml`.
    pub fn prepare(&self) -> Result<(Config, RunDir)> {
        let mut config = self.validate()?;
        pin_rapier_substeps(&mut config)?;
        let run = RunDir::create(&self.out, self.force)?;
        run.write_config(&config)?;
        Ok((config, run))
    }
}

/// Fixes this process's Rapier solver substeps to the run's `run.rapier_substeps` (0: the
/// process's choice, see [`crate::env::rapier::solver_substeps`]) and writes the value used
/// back, so that `config.toml` records it and `eval` and `resume` step the same physics. Runs
/// on envs without a Rapier world are left as they are.
pub fn pin_rapier_substeps(config: &mut Config) -> Result<()> {
    if !crate::env::rapier::ROBOTS.contains(&config.env.as_str()) {
        return Ok(());
    }
    let asked = config.run.rapier_substeps;
    config.run.rapier_substeps =
        crate::env::rapier::use_solver_substeps((asked != 0).then_some(asked))?;
    Ok(())
}

/// The well-known per-env recipes, in `configs/`: RL Zoo's Pendulum hyper-parameters. Envs
/// without one (the MuJoCo-style robots) use [`Config::default`], the papers' settings.
pub const RECIPES: &[(Algo, &str, &str, &str)] = &[
    (
        Algo::Sac,
        "pendulum",
        "configs/pendulum_sac.toml",
        include_str!("../../configs/pendulum_sac.toml"),
    ),
    (
        Algo::Td3,
        "pendulum",
        "configs/pendulum_td3.toml",
        include_str!("../../configs/pendulum_td3.toml"),
    ),
    (
        Algo::Ddpg,
        "pendulum",
        "configs/pendulum_ddpg.toml",
        include_str!("../../configs/pendulum_ddpg.toml"),
    ),
    (
        Algo::Ppo,
        "pendulum",
        "configs/pendulum_ppo.toml",
        include_str!("../../configs/pendulum_ppo.toml"),
    ),
];

/// `run.steps` and `run.seed` as the defaults, the recipe, the file and the sets give them,
/// before any flag: what `train` uses when `--steps` or `--seed` is not given.
pub fn layered_steps_seed(opts: &TrainOptions) -> Result<(u64, u64)> {
    let config = opts.layers()?;
    Ok((config.run.steps, config.run.seed))
}

impl TrainOptions {
    /// [`Config::default`] ← recipe ← `config` file ← `sets`, without the flags.
    fn layers(&self) -> Result<Config> {
        let mut config = Config::default();
        if let Some((name, text)) = recipe(self.algo, &self.env) {
            config.merge_str(text, name)?;
        }
        if let Some(file) = &self.config {
            config.merge_file(file)?;
        }
        config.apply_sets(&self.sets)?;
        Ok(config)
    }
}

/// The recipe (file name, text) for `algo` on `env`, if there is one.
pub fn recipe(algo: Algo, env: &str) -> Option<(&'static str, &'static str)> {
    RECIPES.iter().find(|r| r.0 == algo && r.1 == env).map(|r| (r.2, r.3))
}

/// [`Config::default`] with the TOML file `file` merged over it, then the `key=value` `sets`.
pub fn load_config(file: Option<&Path>, sets: &[String]) -> Result<Config> {
    let mut config = Config::default();
    if let Some(file) = file {
        config.merge_file(file)?;
    }
    config.apply_sets(sets)?;
    Ok(config)
}

/// `name` is one of [`ENV_NAMES`]; the message is the one `env::registry::make` gives.
pub fn check_env(name: &str) -> Result<()> {
    if ENV_NAMES.contains(&name) {
        Ok(())
    } else {
        Err(Error::Env(format!("unknown env `{name}`; known envs: {}", ENV_NAMES.join(", "))))
    }
}

/// `x` when TOML, whose integers are `i64`, can hold it.
fn to_toml_int(key: &str, x: u64) -> Result<u64> {
    if i64::try_from(x).is_ok() {
        Ok(x)
    } else {
        Err(Error::Config(format!("{key} must be at most {}, got {x}", i64::MAX)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(out: PathBuf) -> TrainOptions {
        TrainOptions {
            algo: Algo::Td3,
            env: "pendulum".into(),
            steps: 5000,
            seed: 7,
            device: DeviceChoice::Cpu,
            out,
            config: None,
            sets: vec!["td3.lr=1e-3".into(), "run.steps=1".into()],
            force: false,
        }
    }

    #[test]
    fn defaults_have_a_section_per_algo_with_the_common_keys() {
        let config = Config::default();
        let doc = toml::Table::try_from(&config).unwrap();
        for algo in Algo::ALL {
            let keys: &[&str] = if !algo.is_off_policy() {
                &["lr", "gamma", "gae_lambda", "clip", "epochs", "minibatches", "rollout"]
            } else {
                &[
                    "lr",
                    "gamma",
                    "tau",
                    "batch_size",
                    "buffer_size",
                    "learning_starts",
                    "utd",
                    "train_every",
                ]
            };
            let section = doc[algo.name()].as_table().unwrap();
            for key in keys {
                assert!(section.contains_key(*key), "{algo}.{key}");
            }
            assert!(!section["hidden"].as_array().unwrap().is_empty());
        }
        check_env(&config.env).unwrap();
        Algo::from_config(&config).unwrap();
    }

    #[test]
    fn flags_win_over_sets() {
        let tmp = tempfile::Builder::new().prefix("swarmrl-train-opts-").tempdir().unwrap();
        let dir = tmp.path().join("opts");
        let opts = options(dir.join("run"));
        let config = opts.validate().unwrap();
        assert_eq!(config.run.steps, 5000);
        assert_eq!(config.run.seed, 7);
        assert_eq!(config.algo, "td3");
        assert_eq!(config.td3.lr as f32, 1e-3);
        assert!(!dir.exists(), "validate touches nothing");

        let (config, run) = opts.prepare().unwrap();
        assert_eq!(run.read_config().unwrap(), config);
        let e = opts.validate().unwrap_err().to_string();
        assert!(e.contains("already exists"), "{e}");
    }

    #[test]
    fn unknown_names_list_the_known_ones() {
        let mut opts = options(PathBuf::from("unused"));
        opts.env = "cartpole".into();
        let e = opts.validate().unwrap_err();
        assert!(matches!(e, Error::Env(_)));
        assert!(e.to_string().contains(&ENV_NAMES.join(", ")));
    }
}
