//! Env throughput: env-steps/s against the number of envs, on this machine's rayon pool.
//! Run: `cargo bench --bench envs`.

use std::time::{Duration, Instant};

use swarmrl::backend::{device, Backend};
use swarmrl::env::pendulum_gpu::PendulumGpu;
use swarmrl::env::{make, Randomization, VecEnv};
use swarmrl::rng::{stream, Stream};

/// Steps `env` with fixed random actions for at least `budget`; returns env-steps/s.
fn throughput(env: &mut dyn VecEnv, budget: Duration) -> f64 {
    let n = env.num_envs();
    let space = env.action_space().clone();
    let mut rng = Stream::new(0, stream::TEST);
    let actions: Vec<f32> = (0..n)
        .flat_map(|_| {
            space.low.iter().zip(&space.high).map(|(&l, &h)| rng.uniform(l, h)).collect::<Vec<_>>()
        })
        .collect();
    for _ in 0..3 {
        env.step(&actions).expect("bench actions are valid");
    }
    let start = Instant::now();
    let mut steps = 0u64;
    while start.elapsed() < budget {
        env.step(&actions).expect("bench actions are valid");
        steps += n as u64;
    }
    steps as f64 / start.elapsed().as_secs_f64()
}

/// Steps the GPU pendulum for at least `budget`, waiting for the device every 64 steps and at
/// the end; returns env-steps/s including that wait.
fn gpu_throughput(gpu: &swarmrl::backend::GpuBackend, n: usize, budget: Duration) -> f64 {
    let mut env = PendulumGpu::new(gpu, n, 0).expect("the GPU pendulum builds");
    let mut rng = Stream::new(0, stream::TEST);
    let actions: Vec<f32> = (0..n).map(|_| rng.uniform(-2.0, 2.0)).collect();
    let actions = gpu.upload(&actions).expect("actions upload");
    for _ in 0..3 {
        env.step(&actions).expect("bench actions are valid");
    }
    gpu.sync().expect("the device finishes");
    let start = Instant::now();
    let mut steps = 0u64;
    while start.elapsed() < budget {
        for _ in 0..64 {
            env.step(&actions).expect("bench actions are valid");
        }
        gpu.sync().expect("the device finishes");
        steps += 64 * n as u64;
    }
    steps as f64 / start.elapsed().as_secs_f64()
}

/// GPU pendulum rows: a sweep over `num_envs` on a hardware adapter, one small row on a
/// software one (lavapipe), where larger sizes only measure the CPU again.
fn gpu_rows() {
    let gpu = match device::open_gpu() {
        Ok(Some(gpu)) => gpu,
        Ok(None) => return println!("pendulum_gpu: no GPU adapter, skipped"),
        Err(e) => return println!("pendulum_gpu: skipped ({e})"),
    };
    let info = gpu.adapter_info();
    let software = info.device_type == wgpu::DeviceType::Cpu;
    println!(
        "pendulum_gpu on {} ({:?}{})",
        info.name,
        info.backend,
        if software { ", software" } else { "" }
    );
    let sizes: &[usize] =
        if software { &[1024] } else { &[1024, 16384, 262_144, 1 << 20, 1 << 22] };
    for &n in sizes {
        let sps = gpu_throughput(&gpu, n, Duration::from_millis(700));
        println!("{:<12} {:>8} {:>16.3e} {:>22}", "pendulum_gpu", n, sps, "-");
    }
}

fn main() {
    swarmrl::backend::init_thread_pool();
    let threads = rayon::current_num_threads();
    println!("rayon threads: {threads}");
    println!(
        "{:<10} {:>8} {:>16} {:>22}",
        "env", "num_envs", "env-steps/s", "physics steps/s/core"
    );
    for n in [1, 16, 256, 1024, 4096, 16384] {
        let mut env = make("pendulum", n, 0, &Randomization::none()).expect("pendulum builds");
        let sps = throughput(env.as_mut(), Duration::from_millis(700));
        println!("{:<10} {:>8} {:>16.3e} {:>22}", "pendulum", n, sps, "-");
    }
    gpu_rows();
    for (name, frame_skip) in [
        ("cheetah", 5.0),
        ("ant", 5.0),
        ("hopper", 4.0),
        ("cheetah-rapier", 5.0),
        ("ant-rapier", 5.0),
        ("hopper-rapier", 4.0),
    ] {
        for n in [1, 16, 64, 256] {
            let mut env = make(name, n, 0, &Randomization::none()).expect("robot builds");
            let sps = throughput(env.as_mut(), Duration::from_millis(1500));
            let per_core = sps * frame_skip / threads.min(n) as f64;
            println!("{:<10} {:>8} {:>16.0} {:>22.0}", name, n, sps, per_core);
        }
    }
}
