//! A run's TensorBoard events load in TensorBoard's own reader, when a Python with the
//! `tensorboard` package is at hand (the peer venv of shared/peers/setup.sh); the format itself
//! is unit-tested in src/train/tensorboard.rs.

use std::process::Command;

#[test]
fn tensorboard_reads_the_run() {
    let python =
        std::env::var("PEER_PYTHON").unwrap_or_else(|_| "/tmp/peer-venv/bin/python".into());
    let has_tb = Command::new(&python)
        .args(["-c", "import tensorboard"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !has_tb {
        eprintln!("skipping: no Python with tensorboard at {python}");
        return;
    }
    let dir = std::env::temp_dir().join(format!("swarmrl-tb-run-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_swarmrl"))
        .args(["train", "--algo", "td3", "--env", "pendulum", "--steps", "800", "--device", "cpu"])
        .args(["--set", "td3.learning_starts=200", "--set", "run.log_interval=200"])
        .args(["--set", "td3.hidden=[8]", "--set", "run.eval_episodes=1", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let script = "import sys\n\
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator\n\
ea = EventAccumulator(sys.argv[1]); ea.Reload()\n\
print(' '.join(str(e.step) for e in ea.Scalars('critic_loss')))\n";
    let read = Command::new(&python).args(["-c", script]).arg(&dir).output().unwrap();
    assert!(read.status.success(), "{}", String::from_utf8_lossy(&read.stderr));
    let steps = String::from_utf8_lossy(&read.stdout).trim().to_string();
    assert_eq!(steps, "200 400 600 800", "critic_loss steps as TensorBoard reads them");
    std::fs::remove_dir_all(&dir).ok();
}
