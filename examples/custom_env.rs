//! Your own env in one `Env` impl: a point mass on a line that should reach the origin.
//! `Vectorized` adds clipping, the time limit, auto-reset, episode statistics and, if asked,
//! domain randomisation. Run: `cargo run --example custom_env`.

use swarmrl::env::randomize::Sample;
use swarmrl::env::{BoxSpace, Env, Randomization, VecEnv, Vectorized};
use swarmrl::rng::Stream;

/// x'' = gain·a / mass, dt = 0.1 s; reward −x²; terminated when |x| < 0.05 at rest-ish speed.
struct PointMass {
    x: f32,
    v: f32,
    mass: f32,
    gain: f32,
}

impl Env for PointMass {
    fn observation_space(&self) -> BoxSpace {
        BoxSpace::uniform(2, f32::NEG_INFINITY, f32::INFINITY)
    }
    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(1, -1.0, 1.0)
    }
    fn max_episode_steps(&self) -> u32 {
        100
    }
    fn set_params(&mut self, p: &Sample) {
        self.mass = p.mass_scale;
        self.gain = p.actuator_gain;
    }
    fn reset(&mut self, rng: &mut Stream, obs: &mut [f32]) {
        self.x = rng.uniform(-2.0, 2.0);
        self.v = 0.0;
        obs.copy_from_slice(&[self.x, self.v]);
    }
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> (f32, bool) {
        self.v += 0.1 * self.gain * action[0] / self.mass;
        self.x += 0.1 * self.v;
        obs.copy_from_slice(&[self.x, self.v]);
        (-self.x * self.x, self.x.abs() < 0.05 && self.v.abs() < 0.1)
    }
}

fn main() -> swarmrl::Result<()> {
    let randomization = Randomization::preset("default")?;
    let mut env = Vectorized::new("point_mass", 64, 42, randomization, |_| PointMass {
        x: 0.0,
        v: 0.0,
        mass: 1.0,
        gain: 1.0,
    })?;
    let mut obs = env.reset(42).to_vec();
    let mut finished = 0;
    let mut total_return = 0.0;
    for _ in 0..1000 {
        // A PD controller as the "policy".
        let actions: Vec<f32> = obs.chunks(2).map(|o| -2.0 * o[0] - 3.0 * o[1]).collect();
        let step = env.step(&actions)?;
        obs = step.obs.to_vec();
        for e in env.finished_episodes() {
            finished += 1;
            total_return += e.ret;
        }
    }
    println!("{finished} episodes finished, mean return {:.2}", total_return / finished as f64);
    Ok(())
}
