//! Native physics throughput: env steps per second (each `frame_skip` physics steps at the
//! model's own timestep) for cheetah, hopper and ant, on 1 and 2 threads, from 1 world to
//! 16384, with uniform random controls redrawn every env step. Every world first runs 20 env
//! steps (1 s of simulated time for cheetah and ant), so that the timed steps are the robots'
//! steady contact-rich motion rather than the contact-free fall from the reset pose, which
//! MuJoCo's timed loop also leaves behind in its first second. `benches/sim_vs_mujoco.sh`
//! runs MuJoCo's raw `mj_step` loop and Gymnasium's v5 envs beside it and prints the ratios.
//!
//! `cargo bench --bench sim [-- <robot>...] [--max-worlds N] [--seconds S]`

use std::time::{Duration, Instant};

use swarmrl::rng::Stream;
use swarmrl::sim::{self, Batch, Stepper};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let mut robots: Vec<String> = Vec::new();
    let (mut max_worlds, mut seconds) = (16384usize, 1.0f64);
    let mut i = 0;
    while i < args.len() {
        match args[i].as_str() {
            "--max-worlds" => {
                max_worlds = args[i + 1].parse().expect("--max-worlds takes an integer");
                i += 1;
            }
            "--seconds" => {
                seconds = args[i + 1].parse().expect("--seconds takes a number");
                i += 1;
            }
            name => robots.push(name.to_string()),
        }
        i += 1;
    }
    if robots.is_empty() {
        robots = vec!["cheetah".into(), "hopper".into(), "ant".into()];
    }
    println!(
        "{:<8} {:>7} {:>7} {:>14} {:>18} {:>7}",
        "robot", "threads", "worlds", "env-steps/s", "env-steps/s/core", "faults"
    );
    for name in &robots {
        let m = sim::builtin_model(name).unwrap_or_else(|e| panic!("{e}"));
        for threads in [1usize, 2] {
            let pool =
                rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool");
            for n in [1usize, 16, 256, 4096, 16384].into_iter().filter(|&n| n <= max_worlds) {
                let (rate, faults) =
                    pool.install(|| measure(&m, n, threads, Duration::from_secs_f64(seconds)));
                println!(
                    "{:<8} {:>7} {:>7} {:>14.0} {:>18.0} {:>7}",
                    name,
                    threads,
                    n,
                    rate,
                    rate / threads.min(n) as f64,
                    faults
                );
            }
        }
    }
}

/// Env steps every world takes before the timing starts.
const WARMUP_STEPS: usize = 20;
/// Env steps timed at least, whatever the budget.
const MIN_STEPS: usize = 3;

/// Env steps per second over at least `budget`, and the worlds that faulted.
fn measure(m: &sim::Model, n: usize, threads: usize, budget: Duration) -> (f64, usize) {
    let mut batch = Batch::new(m, n);
    let mut rng = Stream::new(1, 0);
    // Gymnasium's reset noise scale for these robots, so worlds do not move in lockstep.
    for x in batch.qpos.iter_mut() {
        *x += rng.uniform(-0.1, 0.1) as f64;
    }
    let mut stepper = Stepper::new(m, threads * 4);
    for _ in 0..WARMUP_STEPS {
        for u in batch.ctrl.iter_mut() {
            *u = rng.uniform(-1.0, 1.0) as f64;
        }
        stepper.step(m, &mut batch, m.opt.frame_skip);
    }
    let mut steps = 0usize;
    let start = Instant::now();
    while steps < MIN_STEPS || start.elapsed() < budget {
        for u in batch.ctrl.iter_mut() {
            *u = rng.uniform(-1.0, 1.0) as f64;
        }
        stepper.step(m, &mut batch, m.opt.frame_skip);
        steps += 1;
    }
    let rate = (steps * n) as f64 / start.elapsed().as_secs_f64();
    (rate, batch.fault.iter().filter(|f| **f).count())
}
