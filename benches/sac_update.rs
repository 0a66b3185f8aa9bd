//! Time of one SAC update (two critics, their targets, the actor and α) at Pendulum's shapes
//! with SAC's default network and batch, on the CPU backend: the cost that bounds SAC's env
//! steps per second at one update per step.
//!
//! Beside it, the rate of the update's dominant product (batch × hidden × hidden) run two at once,
//! one per core, as the update's joined halves run them: with the update's FLOP count, that rate
//! gives the time the update would take if it did nothing but GEMMs at that rate.
//!
//! `cargo bench --bench sac_update`

use std::time::Instant;

use swarmrl::algo::replay::{Batch, Replay};
use swarmrl::algo::sac::{Sac, SacConfig};
use swarmrl::algo::Agent;
use swarmrl::backend::{join, Activation, Backend, CpuBackend, View};
use swarmrl::nn::{Init, Mlp, MlpSpec};
use swarmrl::rng::{stream, Stream};

/// Multiply-adds of one SAC update per batch row, pass by pass as `Sac::update` runs them.
fn update_macs_per_row(obs: usize, act: usize, hidden: &[usize]) -> usize {
    let layers =
        |sizes: Vec<usize>| -> Vec<usize> { sizes.windows(2).map(|w| w[0] * w[1]).collect() };
    let mut actor = vec![obs];
    actor.extend_from_slice(hidden);
    actor.push(2 * act);
    let mut critic = vec![obs + act];
    critic.extend_from_slice(hidden);
    critic.push(1);
    let (actor, critic) = (layers(actor), layers(critic));
    let fwd = |l: &[usize]| l.iter().sum::<usize>();
    // dW of every layer and dx of every layer but the first.
    let bwd = |l: &[usize]| 2 * fwd(l) - l[0];
    // The actor over s and s', both target critics over s', both critics' regression, both
    // critics over the policy's actions and dx back through all their layers, the actor's backward.
    2 * fwd(&actor)
        + 2 * fwd(&critic)
        + 2 * (fwd(&critic) + bwd(&critic))
        + 2 * fwd(&critic)
        + 2 * fwd(&critic)
        + bwd(&actor)
}

/// GFLOP/s of two batch × width × width ReLU layers' forward passes at once, one per core.
fn two_at_once_gflops(be: &CpuBackend, batch: usize, width: usize) -> f64 {
    let spec = MlpSpec::new(&[width, width], Activation::Relu, Activation::Identity);
    let nets: Vec<Mlp<CpuBackend>> = (0..2)
        .map(|s| Mlp::new(be, spec.clone(), Init::TorchDefault, s, stream::INIT).unwrap())
        .collect();
    let x = be.upload(&vec![0.3; batch * width]).unwrap();
    let xv = View::new(&x, 0, batch * width);
    let run = |net: &Mlp<CpuBackend>, iters: usize| {
        let mut cache = net.cache(be, batch).unwrap();
        for _ in 0..iters {
            net.forward(be, xv, batch, &mut cache).unwrap();
        }
    };
    join(be, || run(&nets[0], 50), || run(&nets[1], 50));
    let iters = 1000;
    let t = Instant::now();
    join(be, || run(&nets[0], iters), || run(&nets[1], iters));
    let flops = 2.0 * 2.0 * (batch * width * width) as f64 * iters as f64;
    flops / t.elapsed().as_secs_f64() / 1e9
}

fn main() {
    swarmrl::backend::init_thread_pool();
    let be = CpuBackend::new();
    for (obs, act, hidden) in [(3usize, 1usize, vec![256usize, 256]), (17, 6, vec![256, 256])] {
        let cfg = SacConfig {
            lr: 3e-4,
            actor_lr: None,
            actor_lr_warmup: 0,
            actor_average: 0.0,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            hidden: hidden.clone(),
            autotune: true,
            target_entropy_per_dim: -1.0,
            init_alpha: 1.0,
            log_std_bounds: (-20.0, 2.0),
            actor_activation: swarmrl::backend::Activation::Relu,
            actor_warmup: 0,
            bc_weight: 0.0,
            bc_decay: 0,
            cql_weight: 0.0,
            cql_decay: 0,
            cql_calibrated: false,
            cql_weight_end: 0.0,
            cql_calibrate_after: 0,
            critic_layer_norm: false,
            critics: 2,
            sde_sample_freq: None,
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
        let flops = 2.0 * 256.0 * update_macs_per_row(obs, act, &hidden) as f64;
        let rate = two_at_once_gflops(&be, 256, hidden[0]);
        println!(
            "sac update obs={obs} act={act} hidden={hidden:?} batch=256 on {}: {:.0} us ({:.0} updates/s), {:.0} MFLOP at {:.0} GFLOP/s; two 256x{h}x{h} products at once, one per core: {rate:.0} GFLOP/s, so {:.0} us of GEMMs at that rate ({:.0}% of the update)",
            be.describe(),
            dt * 1e6,
            1.0 / dt,
            flops / 1e6,
            flops / dt / 1e9,
            flops / rate / 1e3,
            flops / rate / 1e3 / (dt * 1e6) * 100.0,
            h = hidden[0],
        );
    }
}
