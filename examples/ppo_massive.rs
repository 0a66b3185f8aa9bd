//! PPO over 4096 pendulums in lockstep, through the library: the API behind `swarmrl ppo`.
//! On a GPU the pendulums live on the device (`env::on_device`) and an iteration reads nothing
//! back but its report; elsewhere the host env is stepped through `env::HostEnv`.
//!
//! `cargo run --release --example ppo_massive`

use swarmrl::algo::ppo::{EvalSpec, Ppo, PpoConfig, PpoLearner};
use swarmrl::algo::Algo;
use swarmrl::backend::{Device, DeviceChoice};
use swarmrl::env::eval_seed;
use swarmrl::env::{self, Randomization};
use swarmrl::train::session::{self, LogLine, Session};
use swarmrl::train::Config;

fn main() -> swarmrl::Result<()> {
    swarmrl::backend::init_thread_pool();
    // The defaults with the Pendulum recipe (γ 0.9, lr 1e-3, 16 steps × 32 minibatches).
    let mut cfg = Config::default();
    let (name, recipe) =
        swarmrl::train::recipe(Algo::Ppo, "pendulum").expect("pendulum has a recipe");
    cfg.merge_str(recipe, name)?;
    let ppo_cfg = PpoConfig::from_config(&cfg)?;

    let (device, _warning) = Device::open(DeviceChoice::Auto)?;
    println!("device: {}", device.describe());
    let seed = 1;
    let envs = 4096;
    let mut vec_env = env::make("pendulum", envs, seed, &Randomization::none())?;
    let eval = EvalSpec {
        env: "pendulum".into(),
        episodes: 10,
        seed: eval_seed(seed),
        randomization: Randomization::none(),
        every: 1,
    };
    swarmrl::with_backend!(&device, be => {
        let mut ppo = Ppo::new(be, ppo_cfg, 3, 1, envs, 10, seed)?;
        let mut env = env::on_device(be, vec_env.as_mut(), seed, &Randomization::none())?;
        let mut learner = PpoLearner::new(be, &mut ppo, env.as_mut(), seed, Some(&eval))?;
        let on_log = &mut |line: &LogLine| {
            let get = |k: &str| line.metrics.iter().find(|m| m.0 == k).map_or(f64::NAN, |m| m.1);
            println!("step {:>8}  eval {:>7.1}  {:>6.0} env-steps/s", line.step, get("eval_return"), get("steps_per_s"));
            Ok(())
        };
        session::train(be, &mut learner, Session::new(1_000_000, on_log))
    })
}
