//! The `swarmrl` command line.
//!
//! Every failure ends as one line on stderr, `error: <message>`, with exit code 2 for bad input
//! (an unknown name or key, a value of the wrong type or range, a shape mismatch; clap's own
//! usage errors also exit 2) and 1 for everything else (I/O, GPU). A panic is a bug and says so
//! in one line instead of a backtrace.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use swarmrl::train::cmd::{
    self, bench::BenchArgs, eval::EvalArgs, export::ExportArgs, finetune::FinetuneArgs,
    plot::PlotArgs, render::RenderArgs, resume::ResumeArgs, train::RunArgs, train::TrainArgs,
};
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
        Command::Train(args) => cmd::train::train(args),
        Command::Ppo(args) => cmd::train::ppo(args),
        Command::Finetune(args) => cmd::finetune::run(args),
        Command::Resume(args) => cmd::resume::run(args),
        Command::Eval(args) => cmd::eval::run(args),
        Command::Render(args) => cmd::render::run(args),
        Command::Export(args) => cmd::export::run(args),
        Command::Bench(args) => cmd::bench::run(args),
        Command::Plot(args) => cmd::plot::run(args),
    }
}

/// `swarmrl` with no subcommand.
fn main_job() -> Result<()> {
    let job = swarmrl::train::main_job::MainJob::from_env();
    let dir = job.run()?;
    println!("report: {}", dir.join("summary.md").display());
    Ok(())
}
