//! The keeper that holds a second rayon worker awake (`backend::awake`) must run the work it is
//! given and then stand down, so that an idle process stops burning a core. This file is its
//! own test binary: no other test posts keepers into the same process.

use std::time::{Duration, Instant};

use swarmrl::backend::awake;

#[test]
fn the_keeper_runs_joins_and_stands_down_when_idle() {
    // Called from this thread, outside rayon's pool, so that the keeper lands on a pool worker
    // and spins there (a worker that took back its own keeper would stand it down at once).
    // Two workers at least, so that a one-core machine checks the keeper too: with one worker
    // `keep_awake` has no second worker to hold awake and posts nothing.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    rayon::ThreadPoolBuilder::new()
        .num_threads(cores.max(2))
        .build_global()
        .expect("this test binary builds rayon's global pool first");
    awake::keep_awake();
    assert!(awake::keeper_running(), "keep_awake posted no keeper");
    // Many small joins, as a training step makes, each checked.
    let sums: u64 = (0..200u64)
        .map(|i| {
            let (a, b) = awake::join(|| (0..=i).sum::<u64>(), || (0..=2 * i).sum::<u64>());
            assert_eq!((a, b), (i * (i + 1) / 2, i * (2 * i + 1)));
            a + b
        })
        .sum();
    assert_eq!(sums, (0..200u64).map(|i| i * (i + 1) / 2 + i * (2 * i + 1)).sum::<u64>());
    let t = Instant::now();
    while awake::keeper_running() {
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "the keeper still runs 10 s after the last job (it should stop after 2 ms)"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}
