//! The main job, `cargo run --release` with no arguments: massively parallel PPO on the default
//! env, then the SAC fine-tune stage on its `shifted` preset, then a report in
//! `runs/<timestamp>/`: learning-curve PNGs, a GIF of the final policy and `summary.md`.
//!
//! Pendulum is the env on the CPU, because on the 2-core reference machine every stage shows real
//! learning within the 5-minute budget, where the robot's do not. With a hardware GPU the job
//! runs the cheetah instead; `SWARMRL_MAIN_ENV=pendulum|cheetah` picks either. `SWARMRL_QUICK=1`
//! shrinks every budget to seconds (CI).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::cmd::render::RenderArgs;
use super::plot::{line_chart, metric_series, Series};
use super::{Algo, RunDir, TrainOptions};
use crate::backend::DeviceChoice;
use crate::error::Result;
use crate::train::finetune::{run_finetune, FinetuneOptions, FinetuneReport};

pub const DEFAULT_ENV: &str = "pendulum";
/// The robot the job runs where it fits its time (a hardware GPU).
pub const ROBOT_ENV: &str = "cheetah";
/// The randomisation preset of the pretraining, whose ranges cover `shifted`.
pub const PRETRAIN_PRESET: &str = "default";

pub struct MainJob {
    pub root: PathBuf,
    pub device: DeviceChoice,
    pub quick: bool,
    pub seed: u64,
    /// The env, when `SWARMRL_MAIN_ENV` names one; else chosen by the device.
    pub env: Option<String>,
}

/// One env's budgets and settings for the job.
/// `configs/cheetah_finetune.toml`'s `[finetune]` keys as `--set` overrides.
fn robot_recipe() -> Result<Vec<String>> {
    let text = include_str!("../../configs/cheetah_finetune.toml");
    let bad =
        |why: String| crate::error::Error::Config(format!("configs/cheetah_finetune.toml: {why}"));
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| bad(e.to_string()))?;
    let Some(toml::Value::Table(ft)) = table.get("finetune") else {
        return Err(bad("no [finetune] table".into()));
    };
    Ok(ft.iter().map(|(k, v)| format!("finetune.{k}={v}")).collect())
}

struct Plan {
    env: String,
    ppo_steps: u64,
    ppo_sets: Vec<String>,
    ft_sets: Vec<String>,
    /// The return the report times PPO to, where the env has a customary one.
    threshold: Option<f64>,
}

impl Plan {
    fn new(env: &str, quick: bool) -> Result<Plan> {
        let sets = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let quick_ft = [
            "finetune.steps=400",
            "finetune.learning_starts=200",
            "finetune.critic_warmup=50",
            "sac.batch_size=64",
            "sac.learning_starts=200",
            "run.eval_episodes=3",
            "finetune.sim_steps=400",
            "finetune.critic_pretrain=20",
            "finetune.eval_every=200",
            "finetune.eval_episodes=3",
        ];
        match env {
            DEFAULT_ENV => {
                let ppo_sets = if quick {
                    sets(&["run.num_envs=256", "ppo.minibatches=8", "run.log_interval=4096"])
                } else {
                    Vec::new()
                };
                let ppo_steps = if quick {
                    256 * 16 * 6
                } else {
                    super::layered_steps_seed(&probe(env, &ppo_sets))?.0
                };
                let ft_sets = if quick { sets(&quick_ft) } else { Vec::new() };
                Ok(Plan { env: env.into(), ppo_steps, ppo_sets, ft_sets, threshold: Some(-200.0) })
            }
            ROBOT_ENV => {
                // PPO at benches/ppo_locomotion.sh's settings on 4096 robots, and the fine-tune
                // with the robot's recipe, as benches/finetune_cheetah.sh runs them.
                let envs = if quick { "run.num_envs=64" } else { "run.num_envs=4096" };
                let mut ppo_sets = sets(&[
                    envs,
                    "ppo.rollout=32",
                    "ppo.epochs=5",
                    "ppo.minibatches=4",
                    "ppo.hidden=[128,128]",
                    "ppo.gamma=0.99",
                    "ppo.lr=3e-4",
                    "run.eval_episodes=5",
                    "run.checkpoint_every=0",
                    // The robot's recipe fine-tunes a policy that observes its last action.
                    "randomize.obs_last_actions=1",
                ]);
                ppo_sets.push(format!("run.log_interval={}", if quick { 2048 } else { 131_072 }));
                let ppo_steps = if quick { 64 * 32 * 3 } else { 10_000_000 };
                // The robot's fine-tune recipe, then the main job's budget over it.
                let mut ft_sets = robot_recipe()?;
                ft_sets.extend(sets(&["run.eval_episodes=10"]));
                if quick {
                    ft_sets.extend(sets(&quick_ft));
                } else {
                    ft_sets.extend(sets(&[
                        "finetune.steps=20000",
                        "finetune.eval_every=2000",
                        "finetune.eval_episodes=10",
                        "run.log_interval=2000",
                    ]));
                }
                Ok(Plan { env: env.into(), ppo_steps, ppo_sets, ft_sets, threshold: None })
            }
            _ => Err(crate::error::Error::Config(format!(
                "SWARMRL_MAIN_ENV must be {DEFAULT_ENV} or {ROBOT_ENV}, got '{env}'"
            ))),
        }
    }
}

impl MainJob {
    pub fn from_env() -> Self {
        MainJob {
            root: Path::new("runs").join(timestamp()),
            device: DeviceChoice::Auto,
            quick: std::env::var("SWARMRL_QUICK").as_deref() == Ok("1"),
            seed: 1,
            env: std::env::var("SWARMRL_MAIN_ENV").ok(),
        }
    }

    /// The env to run: the one asked for, else the robot on a hardware GPU and the pendulum on
    /// the CPU.
    fn env(&self) -> Result<String> {
        if let Some(e) = &self.env {
            return Ok(e.clone());
        }
        let (device, _) = crate::backend::Device::open(self.device)?;
        Ok(if device.is_hardware_gpu() { ROBOT_ENV } else { DEFAULT_ENV }.into())
    }

    pub fn run(&self) -> Result<PathBuf> {
        let started = Instant::now();
        let ppo_dir = self.root.join("ppo");
        let plan = Plan::new(&self.env()?, self.quick)?;
        let env = plan.env.as_str();
        eprintln!("swarmrl: stage 1/4, PPO on {env} (massively parallel)");
        let ppo = TrainOptions {
            algo: Algo::Ppo,
            env: env.into(),
            steps: plan.ppo_steps,
            seed: self.seed,
            device: self.device,
            out: ppo_dir.clone(),
            config: None,
            sets: plan.ppo_sets.clone(),
            force: false,
        };
        let ppo_started = Instant::now();
        crate::train::cmd::train::run_train(&ppo)?;
        let ppo_wall = ppo_started.elapsed().as_secs_f64();

        // The pretraining the fine-tune starts from: the same PPO over randomised physics whose
        // ranges cover the shifted preset.
        eprintln!("swarmrl: stage 2/4, PPO on {env} with domain randomisation");
        let randomized_dir = self.root.join("ppo_randomized");
        let mut randomized = ppo.clone();
        randomized.out = randomized_dir.clone();
        randomized.sets.push(format!("run.env_preset={PRETRAIN_PRESET}"));
        crate::train::cmd::train::run_train(&randomized)?;

        eprintln!("swarmrl: stage 3/4, SAC fine-tune on the shifted {env}");
        let ft = FinetuneOptions {
            from: randomized_dir.clone(),
            env: None,
            preset: Some("shifted".into()),
            steps: None,
            seed: self.seed,
            device: self.device,
            out: self.root.join("finetune"),
            config: None,
            sets: plan.ft_sets.clone(),
            force: false,
        };
        let report = run_finetune(&ft)?;

        eprintln!("swarmrl: stage 4/4, report");
        self.write_report(&plan, &ppo_dir, ppo_wall, &report, started.elapsed().as_secs_f64())?;
        Ok(self.root.clone())
    }

    fn write_report(
        &self,
        plan: &Plan,
        ppo_dir: &Path,
        ppo_wall: f64,
        ft: &FinetuneReport,
        total_wall: f64,
    ) -> Result<()> {
        let env = plan.env.as_str();
        let line = plan.threshold.map(|t| ("threshold", t));
        let ppo_run = RunDir::open(ppo_dir)?;
        let rows = ppo_run.read_metrics()?;
        let eval_curve = metric_series(&rows, "step", "eval_return");
        let wall_curve = metric_series(&rows, "wall_s", "eval_return");
        line_chart(
            &self.root.join("ppo_return_vs_steps.png"),
            &format!("PPO on {env}: deterministic return"),
            "env steps",
            "return",
            &[Series { label: "PPO".into(), points: eval_curve.clone() }],
            None,
            line,
        )?;
        line_chart(
            &self.root.join("ppo_return_vs_wall.png"),
            &format!("PPO on {env}: return against wall-clock"),
            "seconds",
            "return",
            &[Series { label: "PPO".into(), points: wall_curve.clone() }],
            None,
            line,
        )?;

        let ft_dir = self.root.join("finetune");
        let curve = |c: &[super::finetune::CurveRow]| -> Vec<(f64, f64)> {
            c.iter().map(|r| (r.step as f64, r.mean)).collect()
        };
        let mut series = vec![Series {
            label: "SAC fine-tuned from PPO".into(),
            points: curve(&ft.finetuned_curve),
        }];
        if ft.sac_scratch.is_some() {
            series.push(Series {
                label: "SAC from scratch".into(),
                points: curve(&ft.scratch_curve),
            });
        }
        line_chart(
            &self.root.join("finetune_return.png"),
            &format!("Shifted {env}: deterministic evaluation during SAC"),
            "real env steps",
            "evaluation return",
            &series,
            None,
            Some(("PPO zero-shot", ft.ppo_zero_shot.mean)),
        )?;
        let gif = self.root.join("final_policy.gif");
        self.render_gif(env, &ft_dir.join("policy.safetensors"), &gif)?;

        let ppo_eval = ppo_run.read_eval()?;
        let threshold = plan.threshold.map(|t| {
            let first = eval_curve.iter().zip(&wall_curve).find(|((_, r), _)| *r > t);
            (t, first.map(|((s, _), (w, _))| (*s, *w)))
        });
        let sps =
            rows.last().and_then(|r| r.get("step")?.as_f64()).unwrap_or(0.0) / ppo_wall.max(1e-9);
        let mut md = String::new();
        let _ = writeln!(md, "# swarmrl main job\n");
        let _ = writeln!(
            md,
            "{}Total wall-clock: {total_wall:.0} s. Device: `{:?}`.\n",
            if self.quick {
                "**Quick budget (SWARMRL_QUICK=1): the numbers below are a smoke test, not results.**\n\n"
            } else {
                ""
            },
            self.device
        );
        let _ = writeln!(md, "## Stage 1: PPO on `{env}`\n");
        let _ = writeln!(md, "| | value |\n|---|---|");
        let _ = writeln!(
            md,
            "| deterministic eval ({} episodes) | {:.1} ± {:.1} |",
            ppo_eval.episodes, ppo_eval.mean, ppo_eval.std
        );
        let _ = writeln!(md, "| env steps/s, end to end | {sps:.0} |");
        match threshold {
            Some((t, Some((s, w)))) => {
                let _ = writeln!(md, "| time to return > {t} | {w:.1} s, {s:.0} env steps |");
            }
            Some((t, None)) => {
                let _ = writeln!(md, "| time to return > {t} | not reached |");
            }
            None => {}
        }
        let _ = writeln!(md, "\n![PPO return](ppo_return_vs_steps.png)\n![PPO return, wall-clock](ppo_return_vs_wall.png)\n");
        let _ = writeln!(
            md,
            "## Stages 2 and 3: PPO over randomised physics, then SAC fine-tune on `{}` (preset `{}`), {} real steps each\n",
            ft.env, ft.preset, ft.steps
        );
        let _ = writeln!(md, "| policy | deterministic eval |\n|---|---|");
        // The nominal PPO's zero-shot return beside the randomised one's, on the same episodes.
        let nominal = super::finetune::load_pretrained(ppo_dir)?;
        let shifted =
            crate::env::Randomization::preset(&ft.preset)?.observing_as(&nominal.randomization);
        let z = &ft.ppo_zero_shot;
        let seed = crate::env::eval_seed(self.seed);
        let nominal_zero_shot = super::finetune::zero_shot(&nominal, z.episodes, seed, &shifted)?;
        let zero_shot = format!("PPO zero-shot (pretrained on preset `{}`)", ft.pretrain_preset);
        let nominal_name = format!("PPO zero-shot (pretrained on preset `{}`)", nominal.preset);
        for (name, r) in [
            (nominal_name.as_str(), Some(&nominal_zero_shot)),
            (zero_shot.as_str(), Some(&ft.ppo_zero_shot)),
            ("SAC from scratch", ft.sac_scratch.as_ref()),
            ("SAC fine-tuned from PPO", Some(&ft.sac_finetuned)),
        ] {
            if let Some(r) = r {
                let _ = writeln!(md, "| {name} | {:.1} ± {:.1} |", r.mean, r.std);
            }
        }
        let _ = writeln!(
            md,
            "\n![fine-tune](finetune_return.png)\n\n![final policy](final_policy.gif)\n"
        );
        let _ = writeln!(md, "Run directories: `ppo/` (nominal), `ppo_randomized/` (the pretraining), `finetune/` (SAC fine-tuned) and `finetune/scratch/`; each holds `config.toml`, `metrics.jsonl`, `eval.json` and `policy.safetensors`.");
        super::write_atomic(self.root.join("summary.md"), md.as_bytes())
    }

    fn render_gif(&self, env: &str, policy: &Path, out: &Path) -> Result<()> {
        let args = RenderArgs {
            env: env.into(),
            policy: Some(policy.to_path_buf()),
            steps: 200,
            preset: "shifted".into(),
            out: out.to_path_buf(),
        };
        super::cmd::render::render(&args, self.seed)
    }
}

fn probe(env: &str, sets: &[String]) -> TrainOptions {
    TrainOptions {
        algo: Algo::Ppo,
        env: env.into(),
        steps: 1,
        seed: 1,
        device: DeviceChoice::Cpu,
        out: PathBuf::new(),
        config: None,
        sets: sets.to_vec(),
        force: false,
    }
}

/// `YYYYmmdd-HHMMSS` in UTC, from the system clock (civil-from-days, H. Hinnant's algorithm).
fn timestamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!("{y:04}{m:02}{d:02}-{:02}{:02}{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The robot's plan carries the recipe file's settings, and they apply to a config.
    #[test]
    fn the_robot_plan_takes_the_cheetah_recipe() {
        let recipe = robot_recipe().unwrap();
        assert!(recipe.contains(&"finetune.cql_weight=5.0".to_string()), "{recipe:?}");
        let plan = Plan::new(ROBOT_ENV, false).unwrap();
        let mut c = crate::config::Config::default();
        c.apply_sets(&plan.ft_sets).unwrap();
        assert_eq!((c.finetune.critic_pretrain, c.finetune.critic_warmup), (50_000, 5000));
        assert_eq!((c.finetune.init_alpha, c.finetune.lr), (0.001, 3e-4));
        assert_eq!((c.finetune.action_noise, c.finetune.sim_action_noise), (0.2, 0.2));
        assert_eq!((c.finetune.sim_steps, c.finetune.sim_random_envs), (200_000, 0));
        assert_eq!(c.finetune.actor_average, 1e-4);
        // The main job's own budget overrides the recipe's evaluation settings.
        assert_eq!(
            (c.finetune.steps, c.finetune.eval_every, c.finetune.eval_episodes),
            (20_000, 2000, 10)
        );
    }
}
