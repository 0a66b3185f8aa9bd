//! Time of one SAC update (two critics, their targets, the actor and α) at Pendulum's shapes
//! with SAC's default network and batch, on the CPU backend: the cost that bounds SAC's env
//! steps per second at one update per step.
//!
//! `cargo bench --bench sac_update`

use std::time::Instant;

use swarmrl::algo::replay::{Batch, Replay};
use swarmrl::algo::sac::{Sac, SacConfig};
use swarmrl::algo::Agent;
use swarmrl::backend::{Backend, CpuBackend};
use swarmrl::rng::{stream, Stream};

fn main() {
    swarmrl::backend::init_thread_pool();
    let be = CpuBackend::new();
    for (obs, act, hidden) in [(3usize, 1usize, vec![256usize, 256]), (17, 6, vec![256, 256])] {
        let cfg = SacConfig {
            lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            hidden: hidden.clone(),
            autotune: true,
            init_alpha: 1.0,
            log_std_bounds: (-20.0, 2.0),
            actor_activation: swarmrl::backend::Activation::Relu,
            actor_warmup: 0,
            actor_hidden: None,
        };
        let mut sac = Sac::new(&be, cfg, obs, act, 1, 0).unwrap();
        let mut replay = Replay::new(&be, 10_000, obs, act).unwrap();
        let mut s = Stream::new(1, stream::TEST);
        let n = 10_000;
        let mut r = |k: usize| (0..k).map(|_| s.uniform(-1.0, 1.0)).collect::<Vec<f32>>();
        let (o, a, rew, o2) = (r(n * obs), r(n * act), r(n), r(n * obs));
        replay.push(&be, &o, &a, &rew, &vec![0.0; n], &o2).unwrap();
        let mut batch = Batch::new(&be, 256, obs, act).unwrap();
        let mut step = || {
            replay.sample(&be, 0, &mut batch).unwrap();
            sac.update(&be, &batch).unwrap();
        };
        for _ in 0..20 {
            step();
        }
        let iters = 300;
        let t = Instant::now();
        for _ in 0..iters {
            step();
        }
        let dt = t.elapsed().as_secs_f64() / iters as f64;
        println!("sac update obs={obs} act={act} hidden={hidden:?} batch=256 on {}: {:.0} us ({:.0} updates/s)", be.describe(), dt * 1e6, 1.0 / dt);
    }
}
