//! `swarmrl bench`: a quick look at a machine's env and update throughput.

use clap::Args;

use super::{env_help, parse_device};
use crate::backend::{Backend, Device, View};
use crate::env::{self, scale_actions, Randomization};
use crate::error::{Error, Result};

#[derive(Args)]
pub struct BenchArgs {
    #[arg(long, value_name = "NAME", help = env_help())]
    pub env: Option<String>,
    /// Parallel envs
    #[arg(long, value_name = "N", default_value_t = 1024)]
    pub envs: usize,
    #[arg(long, value_name = "auto|cpu|gpu", default_value = "auto")]
    pub device: String,
}

/// `swarmrl bench`: prints one JSON object.
pub fn run(args: BenchArgs) -> Result<()> {
    let env = args.env.unwrap_or_else(|| "pendulum".into());
    crate::train::check_env(&env)?;
    println!("{}", run_bench(&env, args.envs, parse_device(&args.device)?)?);
    Ok(())
}

/// `swarmrl bench`: env steps per second with random actions on `envs` envs, and critic updates
/// per second (SAC's [256, 256] critic at batch 256) on the chosen device. A quick look at a
/// machine; `cargo bench` has the full tables.
pub fn run_bench(
    env_name: &str,
    envs: usize,
    device: crate::backend::DeviceChoice,
) -> Result<String> {
    use std::time::Instant;
    if envs == 0 {
        return Err(Error::Config("--envs must be at least 1, got 0".into()));
    }
    let mut env = env::make(env_name, envs, 0, &Randomization::none())?;
    let space = env.action_space().clone();
    let (obs_dim, act_dim) = (env.observation_space().dim(), space.dim());
    let mut rng = crate::rng::Stream::new(0, crate::rng::stream::TEST);
    let actions: Vec<f32> = (0..envs * act_dim).map(|_| rng.uniform(-1.0, 1.0)).collect();
    let actions = scale_actions(&actions, &space);
    let started = Instant::now();
    let mut steps = 0u64;
    while started.elapsed().as_secs_f64() < 2.0 {
        env.step(&actions)?;
        steps += envs as u64;
    }
    let env_rate = steps as f64 / started.elapsed().as_secs_f64();

    let (device, warning) = Device::open(device)?;
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    let updates = crate::with_backend!(&device, be => critic_updates_per_s(be, obs_dim, act_dim))?;
    let report = BenchReport {
        env: env_name,
        envs,
        env_steps_per_s: env_rate.round() as u64,
        device: device.describe(),
        // One decimal: the nearest f64 to a tenth prints as that tenth.
        critic_updates_per_s: (updates * 10.0).round() / 10.0,
    };
    serde_json::to_string(&report).map_err(|e| Error::Other(e.to_string()))
}

/// What `swarmrl bench` prints, as one JSON object with the keys in this order.
#[derive(serde::Serialize)]
struct BenchReport<'a> {
    env: &'a str,
    envs: usize,
    /// Rounded to a whole step.
    env_steps_per_s: u64,
    device: String,
    critic_updates_per_s: f64,
}

fn critic_updates_per_s<B: Backend>(be: &B, obs_dim: usize, act_dim: usize) -> Result<f64> {
    use crate::algo::nets::{ActionInput, Critic};
    let b = 256;
    let mut q = Critic::new(
        be,
        obs_dim,
        act_dim,
        &[256, 256],
        ActionInput::Input,
        false,
        crate::nn::AdamConfig::new(3e-4),
        b,
        0,
        0,
    )?;
    let obs = be.upload(&vec![0.1; b * obs_dim])?;
    let act = be.upload(&vec![0.2; b * act_dim])?;
    let y = be.upload(&vec![0.5; b])?;
    let loss = be.zeros(1)?;
    let step = |q: &mut Critic<B>| -> Result<()> {
        q.set_input(be, View::new(&obs, 0, b * obs_dim), View::new(&act, 0, b * act_dim), b)?;
        q.forward(be, b)?;
        be.mse(
            q.cache.output(),
            View::new(&y, 0, b),
            1.0,
            q.cache.output_grad(),
            View::new(&loss, 0, 1),
        )?;
        q.backward(be, b, false)?;
        q.step(be)
    };
    step(&mut q)?;
    be.read(View::new(&loss, 0, 1))?;
    let t = std::time::Instant::now();
    let mut n = 0;
    while t.elapsed().as_secs_f64() < 2.0 {
        for _ in 0..10 {
            step(&mut q)?;
        }
        be.read(View::new(&loss, 0, 1))?;
        n += 10;
    }
    Ok(n as f64 / t.elapsed().as_secs_f64())
}
