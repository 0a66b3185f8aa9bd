//! The `swarmrl` command line.
//!
//! Every failure ends as one line on stderr, `error: <message>`, with exit code 2 for bad input
//! (an unknown name or key, a value of the wrong type or range, a shape mismatch; clap's own
//! usage errors also exit 2) and 1 for everything else (I/O, GPU). A panic is a bug and says so
//! in one line instead of a backtrace.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

use swarmrl::backend::DeviceChoice;
use swarmrl::env::ENV_NAMES;
use swarmrl::train::finetune::FinetuneOptions;
use swarmrl::train::{self, Algo, RunDir, TrainOptions, ALGO_NAMES};
use swarmrl::{Error, Result};

#[derive(Parser)]
#[command(
    name = "swarmrl",
    version,
    about = "Massively parallel deep RL for continuous control, on any GPU or the CPU"
)]
struct Cli {
    /// With no subcommand: the main job (PPO with 4096 envs, then the SAC fine-tune stage on the
    /// shifted env, then a report in runs/<timestamp>/). SWARMRL_QUICK=1 runs it on a tiny budget.
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Train an off-policy agent (DDPG, TD3 or SAC) and write a run directory.
    #[command(
        after_help = "Example:\n  swarmrl train --algo sac --env pendulum --steps 50000 --set sac.lr=1e-3 --out runs/pendulum-sac"
    )]
    Train(TrainArgs),
    /// Train with PPO (on-policy, thousands of parallel envs in lockstep).
    #[command(
        after_help = "Example:\n  swarmrl ppo --env pendulum --envs 4096 --steps 2000000 --out runs/pendulum-ppo"
    )]
    Ppo(RunArgs),
    /// Fine-tune a PPO run's policy with SAC on the env's `shifted` preset ("the real robot"),
    /// and compare it with PPO zero-shot and SAC from scratch at the same budget.
    #[command(
        after_help = "Example:\n  swarmrl finetune --from runs/pendulum-ppo-1 --preset shifted --steps 6000 --out runs/pendulum-ft"
    )]
    Finetune(FinetuneArgs),
    /// Continue an interrupted run from its last checkpoint.
    #[command(after_help = "Example:\n  swarmrl resume runs/pendulum-sac")]
    Resume(ResumeArgs),
    /// Evaluate a run's policy deterministically and print the returns as JSON.
    #[command(
        after_help = "Example:\n  swarmrl eval --run runs/pendulum-sac --episodes 10 --seed 0"
    )]
    Eval(EvalArgs),
    /// Render a rollout (random, or of a saved policy) to a GIF.
    #[command(
        after_help = "Example:\n  swarmrl render --env pendulum --policy runs/pendulum-ppo-1/policy.safetensors --out pendulum.gif"
    )]
    Render(RenderArgs),
    /// Export a run's deterministic policy as ONNX (normaliser and action scaling inside) or safetensors.
    #[command(
        after_help = "Examples:\n  swarmrl export runs/pendulum-sac --format onnx --out policy.onnx\n  swarmrl export runs/pendulum-sac --format safetensors --out actor.safetensors"
    )]
    Export(ExportArgs),
    /// Measure env steps/s and update throughput on a device.
    #[command(after_help = "Example:\n  swarmrl bench --env cheetah --envs 4096 --device gpu")]
    Bench(BenchArgs),
    /// Plot a metric of one or more runs against env steps.
    #[command(
        after_help = "Example:\n  swarmrl plot runs/pendulum-sac-1 runs/pendulum-sac-2 --metric episode_return --out return.png"
    )]
    Plot(PlotArgs),
}

/// The flags every training subcommand shares.
#[derive(Args)]
struct RunArgs {
    #[arg(long, value_name = "NAME", help = env_help())]
    env: Option<String>,
    /// Total env steps over all parallel envs [default: run.steps of the config]
    #[arg(long, value_name = "N")]
    steps: Option<u64>,
    /// Seed of every random stream [default: run.seed of the config]
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    /// Where to compute: auto (a hardware GPU if there is one, else the CPU), cpu or gpu
    #[arg(long, value_name = "auto|cpu|gpu", default_value = "auto")]
    device: String,
    /// Run directory [default: runs/<env>-<algo>-<seed>]
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// TOML file merged over the defaults (same sections and keys as a run's config.toml)
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override one config key, e.g. --set sac.lr=3e-4 --set sac.hidden=[64,64]; repeatable
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// Parallel envs (run.num_envs)
    #[arg(long, value_name = "N")]
    envs: Option<u64>,
    /// Replace an existing run directory
    #[arg(long)]
    force: bool,
}

#[derive(Args)]
struct TrainArgs {
    #[arg(long, value_name = "NAME", help = format!("Algorithm: {} [default: algo of the config]", ALGO_NAMES.join(", ")))]
    algo: Option<String>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Args)]
struct FinetuneArgs {
    /// The PPO run whose policy to start from
    #[arg(long, value_name = "DIR")]
    from: PathBuf,
    /// Domain-randomisation preset of the target env: none, default or shifted
    #[arg(long, value_name = "NAME")]
    preset: Option<String>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Args)]
struct ResumeArgs {
    /// The run directory to continue
    #[arg(value_name = "DIR")]
    run: PathBuf,
    /// New total env steps [default: the run's run.steps]
    #[arg(long, value_name = "N")]
    steps: Option<u64>,
    #[arg(long, value_name = "auto|cpu|gpu", default_value = "auto")]
    device: String,
}

#[derive(Args)]
struct EvalArgs {
    /// The run directory to evaluate
    #[arg(long, value_name = "DIR")]
    run: PathBuf,
    /// Episodes to run [default: run.eval_episodes of the run's config]
    #[arg(long, value_name = "N")]
    episodes: Option<usize>,
    /// Seed of the evaluation envs [default: the seed of the run's own final evaluation, so that
    /// with its episode count eval.json repeats]
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    /// Rapier solver substeps to evaluate at, instead of the run's run.rapier_substeps (for
    /// measuring how a result depends on the solver)
    #[arg(long, value_name = "N")]
    rapier_substeps: Option<usize>,
}

#[derive(Args)]
struct RenderArgs {
    #[arg(long, value_name = "NAME", help = env_help())]
    env: String,
    /// A policy.safetensors to act with [default: random actions]
    #[arg(long, value_name = "FILE")]
    policy: Option<PathBuf>,
    /// Env steps to draw
    #[arg(long, value_name = "N", default_value_t = 200)]
    steps: usize,
    /// Domain-randomisation preset: none, default or shifted
    #[arg(long, value_name = "NAME", default_value = "none")]
    preset: String,
    /// Output GIF
    #[arg(long, value_name = "FILE", default_value = "render.gif")]
    out: PathBuf,
}

// Some fields are read only once the subcommand is backed by the library.
#[allow(dead_code)]
#[derive(Args)]
struct ExportArgs {
    /// The run directory whose policy to export
    #[arg(value_name = "DIR")]
    run: PathBuf,
    /// safetensors (the nn.Sequential state_dict with its metadata) or onnx
    #[arg(long, value_name = "FORMAT", default_value = "safetensors")]
    format: String,
    /// Output file [default: <run>/policy.<format>]
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

#[derive(Args)]
struct BenchArgs {
    #[arg(long, value_name = "NAME", help = env_help())]
    env: Option<String>,
    /// Parallel envs
    #[arg(long, value_name = "N", default_value_t = 1024)]
    envs: usize,
    #[arg(long, value_name = "auto|cpu|gpu", default_value = "auto")]
    device: String,
}

// Some fields are read only once the subcommand is backed by the library.
#[allow(dead_code)]
#[derive(Args)]
struct PlotArgs {
    /// Run directories to plot together
    #[arg(value_name = "DIR", required = true)]
    runs: Vec<PathBuf>,
    /// A column of metrics.jsonl
    #[arg(long, default_value = "episode_return")]
    metric: String,
    /// The x axis: step or wall_s
    #[arg(long, default_value = "step")]
    x: String,
    #[arg(long, value_name = "FILE", default_value = "plot.png")]
    out: PathBuf,
    /// The runs are different configurations, not seeds of one: no mean ± std band
    #[arg(long)]
    compare: bool,
}

fn env_help() -> String {
    format!("Environment: {} [default: env of the config]", ENV_NAMES.join(", "))
}

fn main() -> ExitCode {
    install_panic_hook();
    swarmrl::backend::init_thread_pool();
    // clap prints its own usage errors and exits 2, and prints --help/--version and exits 0.
    let cli = Cli::parse();
    let result = match cli.command {
        Some(command) => run(command),
        None => main_job(),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line, whatever the source put in the message (wgpu errors span lines).
            let message = e.to_string().split_whitespace().collect::<Vec<_>>().join(" ");
            eprintln!("error: {message}");
            ExitCode::from(exit_code(&e))
        }
    }
}

/// 2 for input the user can fix by changing the command or config, 1 otherwise.
fn exit_code(e: &Error) -> u8 {
    match e {
        Error::Config(_) | Error::Shape { .. } | Error::Env(_) => 2,
        _ => 1,
    }
}

fn install_panic_hook() {
    std::panic::set_hook(Box::new(|info| {
        let payload = info.payload();
        let message = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "panic".to_string());
        let message = message.split_whitespace().collect::<Vec<_>>().join(" ");
        let at =
            info.location().map(|l| format!(" at {}:{}", l.file(), l.line())).unwrap_or_default();
        eprintln!("error: internal error: {message}{at} (please report)");
    }));
}

fn run(command: Command) -> Result<()> {
    match command {
        Command::Train(args) => {
            let opts = train_options(args.algo, args.run)?;
            opts.validate()?;
            swarmrl::train::run::run_train(&opts)
        }
        Command::Eval(args) => {
            let run = RunDir::open(&args.run)?;
            let cfg = run.read_config()?;
            let episodes = match args.episodes {
                Some(n) => n,
                None => cfg.run.eval_episodes,
            };
            if episodes == 0 {
                return Err(Error::Config("--episodes must be at least 1, got 0".into()));
            }
            let seed = match args.seed {
                Some(s) => s,
                None => swarmrl::env::eval_seed(cfg.run.seed),
            };
            let result =
                swarmrl::train::run::run_eval(run.path(), episodes, seed, args.rapier_substeps)?;
            // Invariant: an EvalResult (numbers and a list of numbers) always serialises.
            println!("{}", serde_json::to_string_pretty(&result).expect("EvalResult serialises"));
            Ok(())
        }
        Command::Ppo(args) => {
            let opts = train_options(Some(Algo::Ppo.name().into()), args)?;
            opts.validate()?;
            swarmrl::train::run::run_train(&opts)
        }
        Command::Finetune(args) => {
            RunDir::open(&args.from)?;
            let r = args.run;
            let mut sets = r.sets;
            if let Some(n) = r.envs {
                sets.push(format!("finetune.num_envs={n}"));
            }
            let seed = r.seed.unwrap_or(1);
            let opts = FinetuneOptions {
                out: r.out.unwrap_or_else(|| Path::new("runs").join(format!("finetune-{seed}"))),
                from: args.from,
                env: r.env,
                preset: args.preset,
                steps: r.steps,
                seed,
                device: parse_device(&r.device)?,
                sets,
                force: r.force,
            };
            let report = swarmrl::train::finetune::run_finetune(&opts)?;
            println!(
                "{}",
                serde_json::to_string_pretty(&report).map_err(|e| Error::Other(e.to_string()))?
            );
            Ok(())
        }
        Command::Resume(args) => {
            let device = parse_device(&args.device)?;
            swarmrl::train::run::run_resume(&args.run, device, args.steps)
        }
        Command::Render(args) => swarmrl::train::run::run_render(
            &args.env,
            args.policy.as_deref(),
            args.steps,
            &args.preset,
            &args.out,
        ),
        Command::Export(args) => {
            let run = RunDir::open(&args.run)?;
            match args.format.as_str() {
                "safetensors" => {
                    let out = args.out.unwrap_or_else(|| run.file("policy.safetensors"));
                    let src = run.file("policy.safetensors");
                    let bytes = std::fs::read(&src).map_err(|e| Error::io(&src, e))?;
                    // Reading it back first: a truncated or corrupt policy is not copied.
                    train::read_safetensors(&src)?;
                    if out != src {
                        train::write_atomic(&out, &bytes)?;
                    }
                    eprintln!("swarmrl: wrote {}", out.display());
                    Ok(())
                }
                "onnx" => {
                    let out = args.out.unwrap_or_else(|| run.file("policy.onnx"));
                    train::onnx::export_run(&run, &out)?;
                    eprintln!("swarmrl: wrote {}", out.display());
                    Ok(())
                }
                other => Err(Error::Config(format!(
                    "unknown export format '{other}' (expected safetensors or onnx)"
                ))),
            }
        }
        Command::Bench(args) => {
            let env = args.env.unwrap_or_else(|| "pendulum".into());
            train::check_env(&env)?;
            let report =
                swarmrl::train::run::run_bench(&env, args.envs, parse_device(&args.device)?)?;
            println!("{report}");
            Ok(())
        }
        Command::Plot(args) => swarmrl::train::plot::plot_runs(
            &args.runs,
            &args.x,
            &args.metric,
            &args.out,
            args.compare,
        ),
    }
}

/// Resolves flags over the config: a flag that was given wins, otherwise the config's value.
/// The algorithm is `algo` (the `--algo` flag) or the config's, parsed here once.
fn train_options(algo: Option<String>, mut args: RunArgs) -> Result<TrainOptions> {
    if let Some(n) = args.envs {
        args.sets.push(format!("run.num_envs={n}"));
    }
    let config = train::load_config(args.config.as_deref(), &args.sets)?;
    let algo: Algo = match algo {
        Some(a) => a.parse()?,
        None => Algo::from_config(&config)?,
    };
    let env = match args.env {
        Some(e) => e,
        None => config.env.clone(),
    };
    // Steps and seed fall back to the config as the env's recipe shapes it.
    let probe = TrainOptions {
        algo,
        env: env.clone(),
        steps: 1,
        seed: 0,
        device: DeviceChoice::Cpu,
        out: PathBuf::new(),
        config: args.config.clone(),
        sets: args.sets.clone(),
        force: false,
    };
    let resolved = if train::check_env(&env).is_ok() {
        train::layered_steps_seed(&probe)?
    } else {
        (config.run.steps, config.run.seed)
    };
    let steps = args.steps.unwrap_or(resolved.0);
    let seed = args.seed.unwrap_or(resolved.1);
    let out = args.out.unwrap_or_else(|| default_run_dir(&env, algo, seed));
    Ok(TrainOptions {
        algo,
        env,
        steps,
        seed,
        device: parse_device(&args.device)?,
        out,
        config: args.config,
        sets: args.sets,
        force: args.force,
    })
}

fn default_run_dir(env: &str, algo: Algo, seed: u64) -> PathBuf {
    Path::new("runs").join(format!("{env}-{algo}-{seed}"))
}

fn parse_device(s: &str) -> Result<DeviceChoice> {
    s.parse()
}

/// `swarmrl` with no subcommand.
fn main_job() -> Result<()> {
    let job = swarmrl::train::main_job::MainJob::from_env();
    let dir = job.run()?;
    println!("report: {}", dir.join("summary.md").display());
    Ok(())
}
