//! A run's TensorBoard events load in TensorBoard's own reader. Needs a Python with the
//! `tensorboard` package (`$SWARMRL_PYTHON`, else `python3`), so the tests are `#[ignore]`d: run
//! them with `cargo test -- --include-ignored`, as `.ci/run` does. The format itself is
//! unit-tested in src/train/tensorboard.rs.

use std::path::PathBuf;
use std::process::Command;

mod common;
use common::Scratch;

/// A Python with the `tensorboard` package.
fn tensorboard_python() -> PathBuf {
    common::python_with(&["tensorboard"])
}

/// The steps of `tag` as TensorBoard's `EventAccumulator` reads the run directory `dir`.
fn steps_read(python: &std::path::Path, dir: &std::path::Path, tag: &str) -> String {
    let script = "import sys\n\
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator\n\
ea = EventAccumulator(sys.argv[1]); ea.Reload()\n\
print(' '.join(str(e.step) for e in ea.Scalars(sys.argv[2])))\n";
    let read = Command::new(python).args(["-c", script]).arg(dir).arg(tag).output().unwrap();
    assert!(read.status.success(), "{}", String::from_utf8_lossy(&read.stderr));
    String::from_utf8_lossy(&read.stdout).trim().to_string()
}

/// A resumed run repeats the steps after its checkpoint in a second event file; TensorBoard
/// must show each step once.
#[test]
#[ignore = "needs a Python with tensorboard (SWARMRL_PYTHON)"]
fn tensorboard_shows_a_resumed_run_once() {
    let python = tensorboard_python();
    let tmp = Scratch::new("resume");
    let dir = tmp.path("run");
    let bin = env!("CARGO_BIN_EXE_swarmrl");
    let out = Command::new(bin)
        .args(["train", "--algo", "td3", "--env", "pendulum", "--steps", "800", "--device", "cpu"])
        .args(["--set", "td3.learning_starts=200", "--set", "run.log_interval=200"])
        .args(["--set", "run.checkpoint_every=400", "--set", "run.checkpoint_keep=2"])
        .args(["--set", "td3.hidden=[8]", "--set", "run.eval_episodes=1", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // As if killed after writing the last lines but before the last checkpoint.
    std::fs::remove_file(dir.join("checkpoints/step-000000000800.safetensors")).unwrap();
    std::fs::remove_file(dir.join("eval.json")).unwrap();
    let out = Command::new(bin).args(["resume", "--device", "cpu"]).arg(&dir).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let files = std::fs::read_dir(&dir)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().contains("tfevents"))
        .count();
    assert_eq!(files, 2, "the resumed run adds an event file");
    assert_eq!(steps_read(&python, &dir, "critic_loss"), "200 400 600 800");
}

#[test]
#[ignore = "needs a Python with tensorboard (SWARMRL_PYTHON)"]
fn tensorboard_reads_the_run() {
    let python = tensorboard_python();
    let tmp = Scratch::new("run");
    let dir = tmp.path("run");
    let out = Command::new(env!("CARGO_BIN_EXE_swarmrl"))
        .args(["train", "--algo", "td3", "--env", "pendulum", "--steps", "800", "--device", "cpu"])
        .args(["--set", "td3.learning_starts=200", "--set", "run.log_interval=200"])
        .args(["--set", "td3.hidden=[8]", "--set", "run.eval_episodes=1", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let steps = steps_read(&python, &dir, "critic_loss");
    assert_eq!(steps, "200 400 600 800", "critic_loss steps as TensorBoard reads them");
}
