//! Staggered starts (`env::staggered_steps`, `ppo.stagger_episodes`): envs begun part-way into
//! their first episodes are truncated after the steps they have left, on every env kind and
//! both backends, and bad step counts are one-line errors. Each check is written once and run
//! on the CPU (the host env through `HostEnv`) and on the GPU (the resident env).

mod common;

use swarmrl::env::{on_device, staggered_steps, Randomization, Resident};

/// The draw is the seed's alone, every value is a step of the episode, and the values cover
/// the episode evenly: 4000 draws over 200 steps put 400 ± 3.5σ in each tenth.
#[test]
fn staggered_steps_are_seeded_in_range_and_spread() {
    let a = staggered_steps(4000, 200, 5);
    assert_eq!(a, staggered_steps(4000, 200, 5), "the same seed draws the same starts");
    let b = staggered_steps(4000, 200, 6);
    let same = a.iter().zip(&b).filter(|(x, y)| x == y).count();
    assert!(same < 60, "seeds 5 and 6 agree on {same} of 4000 starts");
    assert!(a.iter().all(|&k| k < 200), "a start past the time limit");
    let mut tenths = [0usize; 10];
    for &k in &a {
        tenths[k as usize / 20] += 1;
    }
    assert!(tenths.iter().all(|&c| (330..=470).contains(&c)), "uneven starts: {tenths:?}");
    assert!(a.contains(&0) && a.contains(&199), "the ends of the range are drawn");
    assert_eq!(staggered_steps(7, 1, 3), vec![0; 7], "a one-step episode has one start");
}

/// Steps `name`'s envs with zero actions for `steps` steps after starting env i `start[i]`
/// steps into its episode, and returns the step (1-based) of each env's first truncation and
/// the episode length it reported then.
fn first_truncations<B: Resident>(
    be: &B,
    name: &str,
    start: &[u32],
    steps: usize,
) -> Vec<Option<(usize, f32)>> {
    let (n, seed) = (start.len(), 11);
    let r = Randomization::none();
    let mut host = swarmrl::env::make(name, n, seed, &r).unwrap();
    let mut env = on_device(be, host.as_mut(), seed, &r).unwrap();
    env.reset(be, seed).unwrap();
    env.set_episode_steps(be, start).unwrap();
    let actions = be.zeros(n * env.action_space().dim()).unwrap();
    let mut first = vec![None; n];
    for t in 1..=steps {
        env.step(be, swarmrl::backend::view(&actions, be.len(&actions))).unwrap();
        let truncated = be.read(env.truncated()).unwrap();
        let ends = be.read(env.episode_end()).unwrap();
        for i in 0..n {
            if truncated[i] == 1.0 && first[i].is_none() {
                first[i] = Some((t, ends[2 * i + 1]));
            }
        }
    }
    first
}

/// Env i started k steps in is truncated at step T − k, with its length counted from the
/// staggered start (T); an env started at 0 runs the whole T. A step count at or past T, or
/// one count too few, is refused by name.
fn staggered_envs_truncate_after_the_steps_they_have_left<B: Resident>(be: &B) {
    // The pendulum over its whole 200 steps; the cheetah (no early termination) near the end
    // of its 1000.
    let cases: [(&str, u32, Vec<u32>); 2] = [
        ("pendulum", 200, vec![0, 199, 37, 150, 1, 37, 120]),
        ("cheetah", 1000, vec![999, 990, 996, 993, 998]),
    ];
    for (name, max, start) in cases {
        let steps = (max - start.iter().min().unwrap()) as usize;
        let got = first_truncations(be, name, &start, steps);
        for (i, (&k, g)) in start.iter().zip(&got).enumerate() {
            assert_eq!(*g, Some(((max - k) as usize, max as f32)), "{name} env {i} started at {k}");
        }

        let r = Randomization::none();
        let mut host = swarmrl::env::make(name, 3, 1, &r).unwrap();
        let mut env = on_device(be, host.as_mut(), 1, &r).unwrap();
        env.reset(be, 1).unwrap();
        let e = env.set_episode_steps(be, &[0, max, 2]).unwrap_err().to_string();
        assert!(e.contains(name) && e.contains("env 1") && e.contains(&max.to_string()), "{e}");
        let e = env.set_episode_steps(be, &[0, 1]).unwrap_err().to_string();
        assert!(e.contains("expected 3") && !e.contains('\n'), "{e}");
    }
}

#[test]
fn staggered_envs_truncate_after_the_steps_they_have_left_on_the_cpu() {
    staggered_envs_truncate_after_the_steps_they_have_left(&common::cpu());
}

#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn staggered_envs_truncate_after_the_steps_they_have_left_on_the_gpu() {
    staggered_envs_truncate_after_the_steps_they_have_left(common::gpu());
}
