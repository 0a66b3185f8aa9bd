//! Env throughput: env-steps/s against the number of envs, on this machine's rayon pool.
//! Run: `cargo bench --bench envs`.

use std::time::{Duration, Instant};

use swarmrl::env::{make, Randomization, VecEnv};
use swarmrl::rng::{stream, Stream};

/// Steps `env` with fixed random actions for at least `budget`; returns env-steps/s.
fn throughput(env: &mut dyn VecEnv, budget: Duration) -> f64 {
    let n = env.num_envs();
    let space = env.action_space().clone();
    let mut rng = Stream::new(0, stream::TEST);
    let actions: Vec<f32> =
        (0..n).flat_map(|_| space.low.iter().zip(&space.high).map(|(&l, &h)| rng.uniform(l, h)).collect::<Vec<_>>()).collect();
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

fn main() {
    let threads = rayon::current_num_threads();
    println!("rayon threads: {threads}");
    println!("{:<10} {:>8} {:>16} {:>22}", "env", "num_envs", "env-steps/s", "physics steps/s/core");
    for n in [1, 16, 256, 1024, 4096, 16384] {
        let mut env = make("pendulum", n, 0, &Randomization::none()).expect("pendulum builds");
        let sps = throughput(env.as_mut(), Duration::from_millis(700));
        println!("{:<10} {:>8} {:>16.3e} {:>22}", "pendulum", n, sps, "-");
    }
    for (name, frame_skip) in [("cheetah", 5.0), ("ant", 5.0)] {
        for n in [1, 16, 64, 256] {
            let mut env = make(name, n, 0, &Randomization::none()).expect("robot builds");
            let sps = throughput(env.as_mut(), Duration::from_millis(1500));
            let per_core = sps * frame_skip / threads.min(n) as f64;
            println!("{:<10} {:>8} {:>16.0} {:>22.0}", name, n, sps, per_core);
        }
    }
}
