//! `Vectorized` with a counting env whose every value is known: auto-reset, `final_obs`,
//! truncation versus termination, clipping, latency.

use swarmrl::env::randomize::Sample;
use swarmrl::env::{BoxSpace, Env, Randomization, VecEnv, Vectorized};
use swarmrl::rng::Stream;

/// obs = [steps so far, episode number, last applied action]; terminates at step `stop` if set.
struct Counter {
    steps: f32,
    episode: f32,
    stop: Option<f32>,
}

impl Env for Counter {
    fn observation_space(&self) -> BoxSpace {
        BoxSpace::uniform(3, f32::NEG_INFINITY, f32::INFINITY)
    }
    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(1, -1.0, 1.0)
    }
    fn max_episode_steps(&self) -> u32 {
        5
    }
    fn set_params(&mut self, _: &Sample) {}
    fn reset(&mut self, _: &mut Stream, obs: &mut [f32]) {
        self.steps = 0.0;
        self.episode += 1.0;
        obs.copy_from_slice(&[0.0, self.episode, 0.0]);
    }
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> (f32, bool) {
        self.steps += 1.0;
        obs.copy_from_slice(&[self.steps, self.episode, action[0]]);
        (1.0, self.stop == Some(self.steps))
    }
}

fn counters(r: Randomization) -> Vectorized<Counter> {
    Vectorized::new("counter", 2, 0, r, |i| Counter {
        steps: 0.0,
        episode: 0.0,
        stop: (i == 1).then_some(3.0),
    })
    .unwrap()
}

#[test]
fn auto_reset_reports_the_true_final_observation() {
    let mut env = counters(Randomization::none());
    for t in 1..=5 {
        let step = env.step(&[0.5, 7.0]).unwrap();
        let (obs, fin) = (step.obs.to_vec(), step.final_obs.to_vec());
        let (term, trunc) = (step.terminated.to_vec(), step.truncated.to_vec());
        // Env 0 runs to the time limit: truncated at t = 5, never terminated.
        assert_eq!((term[0], trunc[0]), (false, t == 5));
        // Env 1 terminates at its third step: terminated, not truncated, even though the
        // time limit has not been reached.
        assert_eq!((term[1], trunc[1]), (t == 3, false));
        if t == 5 {
            assert_eq!(&fin[0..3], &[5.0, 1.0, 0.5]);
            assert_eq!(&obs[0..3], &[0.0, 2.0, 0.0]);
            assert_eq!(
                env.finished_episodes(),
                &[swarmrl::env::EpisodeEnd { env: 0, ret: 5.0, len: 5 }]
            );
        }
        if t == 3 {
            // The action 7 was clipped to the bound 1.
            assert_eq!(&fin[3..6], &[3.0, 1.0, 1.0]);
            assert_eq!(&obs[3..6], &[0.0, 2.0, 0.0]);
            assert_eq!(
                env.finished_episodes(),
                &[swarmrl::env::EpisodeEnd { env: 1, ret: 3.0, len: 3 }]
            );
        }
    }
}

#[test]
fn latency_delays_actions_by_whole_steps() {
    let r = Randomization { latency_min: 2, latency_max: 2, ..Randomization::none() };
    let mut env = counters(r);
    let applied: Vec<f32> =
        (1..=4).map(|t| env.step(&[t as f32 * 0.1, 0.0]).unwrap().obs[2]).collect();
    assert_eq!(applied, [0.0, 0.0, 0.1, 0.2]);
}

#[test]
fn errors_name_the_env_and_index() {
    let mut env = counters(Randomization::none());
    let err = env.step(&[0.0]).err().unwrap().to_string();
    assert!(err.contains("counter") && err.contains("got 1"), "{err}");
    let err = env.step(&[0.0, f32::NAN]).err().unwrap().to_string();
    assert!(err.contains("counter") && err.contains("env 1"), "{err}");
    let bad = Randomization { latency_min: 3, latency_max: 1, ..Randomization::none() };
    assert!(matches!(
        Vectorized::new("counter", 1, 0, bad, |_| Counter { steps: 0.0, episode: 0.0, stop: None }),
        Err(swarmrl::Error::Config(_))
    ));
    assert!(
        matches!(swarmrl::env::make("walker2d", 1, 0, &Randomization::none()), Err(swarmrl::Error::Env(ref m)) if m.contains("pendulum, cheetah, ant, hopper"))
    );
}

/// An env checkpointed by replaying its episode's actions (it has no physics state) cannot
/// count steps it did not take, so it refuses a staggered start by name rather than writing
/// checkpoints it could not restore.
#[test]
fn an_env_without_a_physics_state_refuses_a_staggered_start() {
    let mut env = counters(Randomization::none());
    env.reset(0);
    let err = env.set_episode_steps(&[1, 2]).err().unwrap().to_string();
    assert!(err.contains("counter") && err.contains("physics state"), "{err}");
    let err = env.set_episode_steps(&[1, 5]).err().unwrap().to_string();
    assert!(err.contains("counter") && err.contains("env 1") && err.contains("at most 5"), "{err}");
}

/// Each env draws its own parameters, and draws them again at every reset: over four episodes
/// of two envs, eight different masses and frictions, all inside their ranges; without
/// randomisation, the nominal robot every time.
#[test]
fn randomised_parameters_are_drawn_per_env_at_every_reset() {
    let mut r = Randomization::none();
    r.mass_scale = swarmrl::env::Range::new(0.5, 1.5);
    r.friction = swarmrl::env::Range::new(0.2, 0.4);
    let mut env = counters(r);
    let mut env_fixed = counters(Randomization::none());
    let mut seen = Vec::new();
    for t in 0..20 {
        if t % 5 == 0 {
            for i in 0..2 {
                let p = *env.params(i);
                assert!((0.5..=1.5).contains(&p.mass_scale) && (0.2..=0.4).contains(&p.friction));
                seen.push((p.mass_scale, p.friction));
                assert_eq!(*env_fixed.params(i), Sample::NOMINAL);
            }
        }
        // Env 1 terminates at step 3 and env 0 truncates at 5: step both past every reset.
        env.step(&[0.0, 0.0]).unwrap();
        env_fixed.step(&[0.0, 0.0]).unwrap();
    }
    let mut masses: Vec<f32> = seen.iter().map(|p| p.0).collect();
    masses.sort_by(f32::total_cmp);
    masses.dedup();
    assert_eq!(masses.len(), seen.len(), "a mass was drawn twice: {seen:?}");
}
