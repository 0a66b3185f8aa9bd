//! One full critic update (forward, MSE, backward, Adam) at the shapes of
//! `benches/peers/torch_mlp.py`, on the CPU backend. `benches/torch_compare.sh` runs this beside
//! PyTorch and prints the ratio. FLOPs are counted as the peer script counts them: 6·B·Σ in·out.
//!
//! `cargo bench --bench critic_update [-- SHAPE] [--twin-only]`
//!
//! `SHAPE` keeps the shapes whose name contains it; `--twin-only` times only the twin critics,
//! 3000 updates, for a profiler (`perf record -g target/release/deps/critic_update-* 17-400
//! --twin-only`). `SWARMRL_GEMM_RHS_PACK=N` and `SWARMRL_GEMM_LHS_PACK=N` set `gemm`'s packing
//! thresholds (`set_rhs_packing_threshold`, `set_lhs_packing_threshold_single_thread`), to
//! check that its defaults suit these shapes.

use std::time::Instant;

use swarmrl::backend::{Activation, Backend, CpuBackend, View};
use swarmrl::nn::{Adam, AdamConfig, Init, Mlp, MlpSpec};
use swarmrl::rng;

fn bench<B: Backend>(be: &B, sizes: &[usize], batch: usize, iters: usize) -> Timing {
    let spec = MlpSpec::new(sizes, Activation::Relu, Activation::Identity);
    let net = Mlp::new(be, spec.clone(), Init::TorchDefault, 0, rng::stream::INIT).unwrap();
    let mut opt = Adam::new(be, AdamConfig::new(3e-4), net.num_params()).unwrap();
    let x = be.upload(&vec![0.3; batch * spec.inp()]).unwrap();
    let y = be.upload(&vec![0.1; batch * spec.out()]).unwrap();
    let loss = be.zeros(1).unwrap();
    let mut cache = net.cache(be, batch).unwrap();
    let mut step = || {
        let xv = View::new(&x, 0, batch * spec.inp());
        net.forward(be, xv, batch, &mut cache).unwrap();
        be.mse(
            cache.output(),
            View::new(&y, 0, batch * spec.out()),
            1.0,
            cache.output_grad(),
            View::new(&loss, 0, 1),
        )
        .unwrap();
        net.backward(be, xv, &mut cache, None, false).unwrap();
        opt.step(be, net.params_view(), net.grads_view()).unwrap();
    };
    for _ in 0..5 {
        step();
    }
    be.read(View::new(&loss, 0, 1)).unwrap();
    // The CPU backend runs synchronously, so each step can be timed alone. The mean is what
    // the PyTorch script reports; the median also shows, as it ignores the bursts of a
    // shared machine that the mean takes in.
    let mut times: Vec<f64> = (0..iters)
        .map(|_| {
            let t = Instant::now();
            step();
            t.elapsed().as_secs_f64()
        })
        .collect();
    be.read(View::new(&loss, 0, 1)).unwrap();
    let mean = times.iter().sum::<f64>() / iters as f64;
    times.sort_by(f64::total_cmp);
    let median = times[iters / 2];
    let flops: f64 = sizes.windows(2).map(|w| 6.0 * batch as f64 * w[0] as f64 * w[1] as f64).sum();
    Timing {
        mean_ms: mean * 1e3,
        gflops: flops / mean / 1e9,
        median_ms: median * 1e3,
        median_gflops: flops / median / 1e9,
    }
}

struct Timing {
    mean_ms: f64,
    gflops: f64,
    median_ms: f64,
    median_gflops: f64,
}

/// Two independent critic updates (SAC's and TD3's twin critics), one per core through
/// `backend::join`; returns the time per update (half the pair's time) and the GFLOP/s of both.
fn bench_twin(be: &CpuBackend, sizes: &[usize], batch: usize, iters: usize) -> (f64, f64) {
    let t = Instant::now();
    let (a, b) = swarmrl::backend::join(
        be,
        || bench(be, sizes, batch, iters),
        || bench(be, sizes, batch, iters),
    );
    let _ = (a, b);
    let dt = t.elapsed().as_secs_f64() / iters as f64;
    let flops: f64 = sizes.windows(2).map(|w| 6.0 * batch as f64 * w[0] as f64 * w[1] as f64).sum();
    (dt * 1e3 / 2.0, 2.0 * flops / dt / 1e9)
}

fn main() {
    swarmrl::backend::init_thread_pool();
    for (var, set) in [
        ("SWARMRL_GEMM_RHS_PACK", gemm::set_rhs_packing_threshold as fn(usize)),
        ("SWARMRL_GEMM_LHS_PACK", gemm::set_lhs_packing_threshold_single_thread),
    ] {
        if let Ok(v) = std::env::var(var) {
            let Ok(n) = v.parse() else {
                eprintln!("error: {var} must be a count, got {v:?}");
                std::process::exit(2);
            };
            set(n);
            println!("# {var}={n}");
        }
    }
    let twin_only = std::env::args().any(|a| a == "--twin-only");
    let be = CpuBackend::new();
    println!("# swarmrl critic update on {}", be.describe());
    // `cargo bench --bench critic_update -- 17-400` runs only the shapes whose name contains it.
    let filter = std::env::args().skip(1).find(|a| !a.starts_with('-')).unwrap_or_default();
    for (sizes, batch, iters) in [
        (vec![4, 256, 256, 1], 256, 300),
        (vec![23, 256, 256, 1], 256, 300),
        (vec![17, 400, 300, 6], 256, 300),
        (vec![64, 1024, 1024, 1024, 1], 4096, 21),
        // PPO's [64, 64] networks on a 2048-sample minibatch.
        (vec![3, 64, 64, 2], 2048, 300),
    ] {
        let name: Vec<String> = sizes.iter().map(|s| s.to_string()).collect();
        if !name.join("-").contains(&filter) {
            continue;
        }
        if twin_only {
            if batch == 256 {
                let (ms, gf) = bench_twin(&be, &sizes, batch, 3000);
                println!(
                    "swarmrl twin mlp {} batch={batch}: {:.0} us/step, {gf:.1} GFLOP/s",
                    name.join("-"),
                    ms * 1e3
                );
            }
            continue;
        }
        let t = bench(&be, &sizes, batch, iters);
        println!(
            "swarmrl mlp {} batch={batch}: {:.0} us/step, {:.1} GFLOP/s (median step {:.0} us, {:.1} GFLOP/s)",
            name.join("-"),
            t.mean_ms * 1e3,
            t.gflops,
            t.median_ms * 1e3,
            t.median_gflops
        );
        if batch == 256 {
            let (ms, gf) = bench_twin(&be, &sizes, batch, iters);
            println!(
                "swarmrl twin mlp {} batch={batch}: {:.0} us/step, {gf:.1} GFLOP/s",
                name.join("-"),
                ms * 1e3
            );
        }
    }
}
