//! The resident robots on the GPU alone: env steps per second of `cheetah` and `ant` stepped by
//! `shaders/robot.wgsl` (physics, observation, reward and auto-reset on the device) at 1024,
//! 4096 and 16384 worlds, under fixed random actions, nothing read back between steps.
//! `cargo bench --bench robots_gpu [-- worlds...]`; on lavapipe only the smallest size is
//! meaningful as a check that it runs.

use std::time::Instant;

use swarmrl::backend::{Backend, View};
use swarmrl::env::locomotion::Task;
use swarmrl::env::robot_gpu::RobotGpu;
use swarmrl::env::{DeviceEnv, Randomization};
use swarmrl::rng::{stream, Stream};

fn main() {
    let gpu = match swarmrl::backend::device::open_gpu() {
        Ok(Some(g)) => g,
        Ok(None) => return println!("robots_gpu: no GPU adapter, skipped"),
        Err(e) => return println!("robots_gpu: skipped ({e})"),
    };
    let sizes: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let sizes = if sizes.is_empty() { vec![1024, 4096, 16384] } else { sizes };
    println!("robots_gpu on {}", gpu.describe());
    println!("{:<8} {:>8} {:>10} {:>16}", "robot", "worlds", "env steps", "env-steps/s");
    for task in [Task::Cheetah, Task::Ant] {
        for &n in &sizes {
            let mut env = match RobotGpu::new(&gpu, task, n, 0, &Randomization::none()) {
                Ok(e) => e,
                Err(e) => {
                    println!("{:<8} {n:>8} skipped: {e}", task.name());
                    continue;
                }
            };
            let nu = env.action_space().dim();
            let mut rng = Stream::new(1, stream::TEST);
            let actions: Vec<f32> = (0..n * nu).map(|_| rng.uniform(-1.0, 1.0)).collect();
            let a = gpu.upload(&actions).expect("upload");
            let view = View::new(&a, 0, n * nu);
            // Warm-up: pipeline compilation and the first dispatch.
            env.step(&gpu, view).expect("step");
            gpu.read(View::new(&a, 0, 1)).expect("sync");
            let steps =
                if gpu.adapter_info().device_type == wgpu::DeviceType::Cpu { 2 } else { 50 };
            let t = Instant::now();
            for _ in 0..steps {
                env.step(&gpu, view).expect("step");
            }
            gpu.read(env.reward().sub(0, 1)).expect("sync");
            let s = t.elapsed().as_secs_f64();
            println!("{:<8} {n:>8} {steps:>10} {:>16.3e}", task.name(), (steps * n) as f64 / s);
        }
    }
}
