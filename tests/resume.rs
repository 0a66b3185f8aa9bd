//! Checkpoints resume exactly: a run killed with SIGKILL at a random moment and resumed ends
//! with the same metrics (all but the wall-clock ones), the same parameters, optimiser state and
//! RNG counters, and the same evaluation as a run that was never interrupted, and it writes the
//! same bytes: its checkpoints, policy, evaluation and config are byte-identical files. Also: every way a
//! checkpoint can be unusable is a one-line error naming the file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use swarmrl::env::{self, Randomization};
use swarmrl::rng::{stream, Stream};
use swarmrl::train::checkpoint::Snapshot;

mod common;

use common::Scratch;

const BIN: &str = env!("CARGO_BIN_EXE_swarmrl");

fn swarmrl(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("the swarmrl binary runs")
}

fn ok(out: Output) -> Output {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    out
}

/// Exit code `code`, exactly one `error: ` line on stderr, containing `needle`, and no panic.
fn fails_with(out: &Output, code: i32, needle: &str) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(code), "stderr: {stderr}");
    assert!(!stderr.contains("panicked at"), "{stderr}");
    // Lavapipe's own harmless "error: XDG_RUNTIME_DIR is invalid" lines are not swarmrl's.
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("error: ") && !l.contains("XDG_RUNTIME_DIR"))
        .collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(lines[0].contains(needle), "expected '{needle}' in: {stderr}");
    lines[0].to_string()
}

/// Bad input: exit code 2.
fn bad_input(out: &Output, needle: &str) -> String {
    fails_with(out, 2, needle)
}

/// A pseudo-random delay, different on every run of the test (the moment of the kill).
fn random_delay(max_ms: u64) -> Duration {
    let nanos =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().subsec_nanos()
            as u64;
    let mut s = Stream::new(nanos ^ std::process::id() as u64, stream::TEST);
    Duration::from_millis(s.below(max_ms as u32) as u64)
}

/// Starts `args` (writing to `dir`), waits for its first checkpoint, waits a random moment
/// more, and kills it with SIGKILL. Returns the delay used.
fn kill_midway(args: &[&str], dir: &Path, max_delay_ms: u64) -> Duration {
    let mut child = Command::new(BIN)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("the swarmrl binary starts");
    let start = Instant::now();
    let ckpts = dir.join("checkpoints");
    // A checkpoint is written to a hidden temporary file and renamed into place: wait for the
    // renamed file, or a kill right after the temporary one appears leaves nothing to resume.
    let has_checkpoint = || {
        std::fs::read_dir(&ckpts)
            .map(|d| d.flatten().any(|e| e.path().extension().is_some_and(|x| x == "safetensors")))
            .unwrap_or(false)
    };
    while !has_checkpoint() {
        assert!(child.try_wait().unwrap().is_none(), "the run ended before its first checkpoint");
        assert!(start.elapsed() < Duration::from_secs(120), "no checkpoint after 120 s");
        std::thread::sleep(Duration::from_millis(5));
    }
    let delay = random_delay(max_delay_ms);
    std::thread::sleep(delay);
    child.kill().unwrap(); // SIGKILL on Unix.
    child.wait().unwrap();
    assert!(
        !dir.join("eval.json").exists(),
        "the run finished before the kill (after {delay:?}); the test needs a longer run"
    );
    delay
}

/// metrics.jsonl without the fields that measure wall-clock time.
fn metrics(dir: &Path) -> Vec<serde_json::Map<String, serde_json::Value>> {
    let timing = ["wall_s", "steps_per_s", "updates_per_s", "rollout_s", "update_s"];
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut row: serde_json::Map<_, _> = serde_json::from_str(l).unwrap();
            row.retain(|k, _| !timing.contains(&k.as_str()));
            row
        })
        .collect()
}

fn newest_checkpoint(dir: &Path) -> PathBuf {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "safetensors"))
        .collect();
    v.sort();
    v.pop().expect("a checkpoint")
}

/// Every tensor of a safetensors file, as raw bytes (bitwise comparison).
fn tensors(path: &Path) -> BTreeMap<String, Vec<u8>> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    st.tensors().into_iter().map(|(n, v)| (n, v.data().to_vec())).collect()
}

/// The files of `dir/checkpoints`: name and bytes, the wall-clock timing files left out.
fn checkpoint_files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "safetensors"))
        .map(|p| {
            (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap())
        })
        .collect()
}

/// The two runs are one: the same metrics but for wall-clock time, and byte for byte the same
/// checkpoints, policy, evaluation and config. Not compared: `metrics.jsonl`'s timing fields,
/// each checkpoint's `.timing.json` and the TensorBoard event files, whose format stamps every
/// event with the wall time it was written at.
fn assert_same_run(a: &Path, b: &Path) {
    let (ma, mb) = (metrics(a), metrics(b));
    assert!(ma.len() > 3, "too few log lines to compare: {}", ma.len());
    assert_eq!(ma.len(), mb.len(), "log lines");
    for (i, (x, y)) in ma.iter().zip(&mb).enumerate() {
        assert_eq!(x, y, "log line {i}");
    }
    let (ca, cb) = (newest_checkpoint(a), newest_checkpoint(b));
    assert_eq!(ca.file_name(), cb.file_name());
    let (ta, tb) = (tensors(&ca), tensors(&cb));
    assert!(ta.len() > 10, "checkpoint holds {} arrays", ta.len());
    assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
    for (name, bytes) in &ta {
        assert!(bytes == &tb[name], "checkpoint array '{name}' differs");
    }
    let (pa, pb) = (tensors(&a.join("policy.safetensors")), tensors(&b.join("policy.safetensors")));
    assert_eq!(pa, pb, "policy.safetensors");
    // Equal arrays, and equal files: metadata and layout too, so hashes of the files agree.
    let (fa, fb) = (checkpoint_files(a), checkpoint_files(b));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>(), "checkpoints");
    for (name, bytes) in &fa {
        assert!(bytes == &fb[name], "checkpoint file {name} differs byte for byte");
    }
    for file in ["policy.safetensors", "eval.json", "config.toml"] {
        let (x, y) = (std::fs::read(a.join(file)).unwrap(), std::fs::read(b.join(file)).unwrap());
        assert!(x == y, "{file} differs byte for byte");
    }
}

fn kill_and_resume(tag: &str, base: &[&str], max_delay_ms: u64) {
    let tmp = Scratch::new(tag);
    let (a, b) = (tmp.path("straight"), tmp.path("killed"));
    let with_out = |dir: &Path| -> Vec<String> {
        let mut v: Vec<String> = base.iter().map(|s| s.to_string()).collect();
        v.extend(["--out".to_string(), dir.display().to_string()]);
        v
    };
    let args_a = with_out(&a);
    ok(swarmrl(&args_a.iter().map(String::as_str).collect::<Vec<_>>()));
    let args_b = with_out(&b);
    let delay =
        kill_midway(&args_b.iter().map(String::as_str).collect::<Vec<_>>(), &b, max_delay_ms);
    let killed_at = newest_checkpoint(&b);
    // A kill after the last checkpoint (during the final evaluation) would resume nothing.
    let total: u64 = base[base.iter().position(|a| *a == "--steps").unwrap() + 1].parse().unwrap();
    let name = killed_at.file_name().unwrap().to_string_lossy().into_owned();
    let at: u64 = name["step-".len()..name.len() - ".safetensors".len()].parse().unwrap();
    assert!(at < total, "killed after the last checkpoint ({name}); the test needs a longer run");
    let out = ok(swarmrl(&["resume", b.to_str().unwrap(), "--device", "cpu"]));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("resuming"), "{stderr}");
    eprintln!(
        "{tag}: killed {delay:?} after the first checkpoint; resumed from {}",
        killed_at.display()
    );
    assert_same_run(&a, &b);
}

#[test]
fn sac_resumes_bitwise_after_sigkill() {
    kill_and_resume(
        "sac",
        &[
            "train",
            "--algo",
            "sac",
            "--env",
            "pendulum",
            "--steps",
            "6000",
            "--seed",
            "11",
            "--device",
            "cpu",
            "--set",
            "run.checkpoint_every=700",
            "--set",
            "run.log_interval=300",
            "--set",
            "sac.learning_starts=400",
            "--set",
            "sac.hidden=[32,32]",
            "--set",
            "sac.buffer_size=2500",
            "--set",
            "run.eval_episodes=3",
        ],
        1500,
    );
}

/// gSDE's log σ matrix, its optimiser, the held exploration matrices, the envs due a draw and
/// both streams are in the checkpoint: the resumed run is the uninterrupted one.
#[test]
fn sac_with_sde_resumes_bitwise_after_sigkill() {
    kill_and_resume(
        "sac-sde",
        &[
            "train",
            "--algo",
            "sac",
            "--env",
            "pendulum",
            "--steps",
            "3000",
            "--seed",
            "12",
            "--device",
            "cpu",
            "--set",
            "run.checkpoint_every=500",
            "--set",
            "run.log_interval=250",
            "--set",
            "sac.learning_starts=300",
            "--set",
            "sac.hidden=[24,24]",
            "--set",
            "sac.buffer_size=2000",
            "--set",
            "sac.use_sde=true",
            "--set",
            "run.eval_episodes=2",
        ],
        1000,
    );
}

#[test]
fn td3_with_ou_noise_resumes_bitwise_after_sigkill() {
    kill_and_resume(
        "ddpg",
        &[
            "train",
            "--algo",
            "ddpg",
            "--env",
            "pendulum",
            "--steps",
            "9000",
            "--seed",
            "12",
            "--device",
            "cpu",
            "--set",
            "run.checkpoint_every=900",
            "--set",
            "run.log_interval=250",
            "--set",
            "ddpg.learning_starts=300",
            "--set",
            "ddpg.hidden=[24,24]",
            "--set",
            "ddpg.noise=\"ou\"",
            "--set",
            "run.num_envs=3",
            "--set",
            "run.eval_episodes=3",
        ],
        // The run must outlast the longest delay on a fast machine: a release build here
        // finished 6000 steps 1.4 s after the first checkpoint, inside the old 1.5 s.
        1000,
    );
}

/// A 64-env PPO run on the pendulum from `seed`, checkpointed every 10,000 steps, with
/// `extra` settings, killed and resumed.
fn ppo_kill_and_resume(tag: &str, seed: &str, extra: &[&str]) {
    let mut args = vec![
        "ppo",
        "--env",
        "pendulum",
        "--envs",
        "64",
        "--steps",
        "204800",
        "--seed",
        seed,
        "--device",
        "cpu",
        "--set",
        "run.checkpoint_every=10000",
        "--set",
        "ppo.minibatches=4",
        "--set",
        "ppo.hidden=[32,32]",
        "--set",
        "run.eval_episodes=4",
    ];
    args.extend_from_slice(extra);
    kill_and_resume(tag, &args, 800);
}

#[test]
fn ppo_resumes_bitwise_after_sigkill() {
    ppo_kill_and_resume("ppo", "13", &[]);
}

/// Envs started part-way into their first episodes (`ppo.stagger_episodes`) keep those counts
/// in the checkpoint: the resumed run truncates where the uninterrupted one does.
#[test]
fn ppo_with_staggered_starts_resumes_bitwise_after_sigkill() {
    ppo_kill_and_resume("ppo-stagger", "14", &["--set", "ppo.stagger_episodes=true"]);
}

/// The generic `Vectorized` envs (the native and the Rapier robots) checkpoint by replaying the
/// episode from its starting stream; stepping on after a restore must match stepping on
/// without one.
#[test]
fn robot_env_state_restores_exactly() {
    for name in ["cheetah", "ant", "hopper", "hopper-rapier"] {
        let r = Randomization::preset("shifted").unwrap();
        let mut a = env::make(name, 3, 21, &r).unwrap();
        let act_dim = a.action_space().dim();
        let mut rng = Stream::new(5, stream::TEST);
        let mut actions =
            |n: usize| -> Vec<f32> { (0..n).map(|_| rng.uniform(-1.0, 1.0)).collect() };
        let mut last = Vec::new();
        for _ in 0..37 {
            last = a.step(&actions(3 * act_dim)).unwrap().obs.to_vec();
        }
        let mut snap = Snapshot::new();
        a.save_state(&mut snap, "env").unwrap();
        let mut b = env::make(name, 3, 999, &r).unwrap();
        assert_eq!(b.load_state(&snap, "env").unwrap(), last, "{name}: restored observations");
        for t in 0..40 {
            let act = actions(3 * act_dim);
            let sa = a.step(&act).unwrap();
            let (oa, ra) = (sa.obs.to_vec(), sa.reward.to_vec());
            let sb = b.step(&act).unwrap();
            assert_eq!(
                oa.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                sb.obs.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                "{name}: step {t} after restore"
            );
            assert_eq!(ra, sb.reward.to_vec());
            last = oa;
        }
        assert!(last.iter().any(|&x| x != 0.0));
    }
}

/// A PPO run small enough to be a fine-tune's source or a foreign checkpoint.
fn tiny_ppo(dir: &Path) -> Output {
    swarmrl(&[
        "ppo",
        "--env",
        "pendulum",
        "--envs",
        "16",
        "--steps",
        "1024",
        "--device",
        "cpu",
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "ppo.minibatches=2",
        "--set",
        "ppo.hidden=[16,16]",
        "--set",
        "run.eval_episodes=2",
    ])
}

fn tiny_sac(dir: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "train",
        "--algo",
        "sac",
        "--env",
        "pendulum",
        "--steps",
        "1200",
        "--seed",
        "3",
        "--device",
        "cpu",
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "run.checkpoint_every=500",
        "--set",
        "sac.learning_starts=300",
        "--set",
        "sac.hidden=[16,16]",
        "--set",
        "run.eval_episodes=2",
    ];
    args.extend_from_slice(extra);
    swarmrl(&args)
}

#[test]
fn unusable_checkpoints_are_one_line_errors_naming_the_file() {
    let tmp = Scratch::new("bad");
    let run = tmp.path("run");
    ok(tiny_sac(&run, &[]));
    let dir = run.to_str().unwrap();
    let resume = || swarmrl(&["resume", dir, "--device", "cpu"]);
    bad_input(&resume(), "already finished at step 1200");

    let newest = newest_checkpoint(&run);
    let name = newest.file_name().unwrap().to_str().unwrap().to_string();
    let good = std::fs::read(&newest).unwrap();
    std::fs::write(&newest, &good[..good.len() / 2]).unwrap();
    let line = bad_input(&resume(), "truncated");
    assert!(line.contains(&name), "{line}");

    let mut flipped = good.clone();
    let at = good.len() - 17;
    flipped[at] ^= 0x04;
    std::fs::write(&newest, &flipped).unwrap();
    let line = bad_input(&resume(), "checksum does not match");
    assert!(line.contains(&name), "{line}");

    // A policy export is a safetensors file too, but not a checkpoint.
    std::fs::copy(run.join("policy.safetensors"), &newest).unwrap();
    bad_input(&resume(), "not a swarmrl-checkpoint-1 file");
    std::fs::write(&newest, &good).unwrap();

    // Another network shape: the config asks for [24, 24], the checkpoint holds [16, 16].
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    let wider = config.replace("hidden = [16, 16]", "hidden = [24, 24]");
    assert_ne!(wider, config);
    std::fs::write(run.join("config.toml"), &wider).unwrap();
    let before = std::fs::read(run.join("metrics.jsonl")).unwrap();
    let files = std::fs::read_dir(&run).unwrap().count();
    bad_input(
        &swarmrl(&["resume", dir, "--steps", "1500", "--device", "cpu"]),
        "another network shape",
    );
    assert_eq!(
        std::fs::read(run.join("metrics.jsonl")).unwrap(),
        before,
        "a refused resume changes nothing"
    );
    assert_eq!(std::fs::read_dir(&run).unwrap().count(), files);
    std::fs::write(run.join("config.toml"), &config).unwrap();

    // Another algorithm's checkpoint.
    let ppo = tmp.path("ppo");
    ok(tiny_ppo(&ppo));
    let foreign = run.join("checkpoints/step-000000009999.safetensors");
    std::fs::copy(newest_checkpoint(&ppo), &foreign).unwrap();
    bad_input(&resume(), "written by ppo on pendulum, and this run is sac on pendulum");
    std::fs::remove_file(&foreign).unwrap();

    // The good checkpoint, extended by 300 steps, resumes.
    ok(swarmrl(&["resume", dir, "--steps", "1500", "--device", "cpu"]));
    assert_eq!(metrics(&run).last().unwrap()["step"], 1500);

    std::fs::remove_dir_all(run.join("checkpoints")).unwrap();
    bad_input(&resume(), "no checkpoint to resume from");
}

#[test]
fn nan_stops_naming_the_step_and_keeps_the_last_good_checkpoint() {
    let tmp = Scratch::new("nan");
    let run = tmp.path("run");
    let out = tiny_sac(
        &run,
        &[
            "--set",
            "sac.lr=1e25",
            "--set",
            "sac.learning_starts=1000",
            "--set",
            "run.log_interval=200",
        ],
    );
    let line = fails_with(&out, 1, "at step 1000: training stopped");
    assert!(
        line.contains("the last good checkpoint is") && line.contains("step-000000000500"),
        "{line}"
    );
    let kept = newest_checkpoint(&run);
    assert!(kept.ends_with("step-000000000500.safetensors"), "{}", kept.display());
    let snap = Snapshot::read(&kept).unwrap();
    assert_eq!(snap.first_non_finite(), None);
    assert!(metrics(&run).len() >= 2, "the metrics before the failure are kept");
}

/// SAC on the pendulum resident on the GPU loses its device after its checkpoint at step 300
/// (the 400th submission: about one a vector step during the uniform warm-up, whose actions
/// are uploaded), then resumes on the CPU in the host loop from the resident loop's checkpoint.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn a_gpu_lost_mid_run_stops_cleanly_and_resumes_on_the_cpu() {
    common::gpu();
    let tmp = Scratch::new("gpulost");
    let run = tmp.path("run");
    let out = Command::new(BIN)
        .args([
            "train",
            "--algo",
            "sac",
            "--env",
            "pendulum",
            "--steps",
            "900",
            "--seed",
            "3",
            "--device",
            "gpu",
            "--out",
            run.to_str().unwrap(),
            "--set",
            "run.checkpoint_every=300",
            "--set",
            "sac.learning_starts=500",
            "--set",
            "sac.utd=0.25",
            "--set",
            "sac.hidden=[16,16]",
            "--set",
            "run.eval_episodes=2",
        ])
        .env("SWARMRL_INJECT_GPU_LOSS", "400")
        .output()
        .unwrap();
    let line = fails_with(&out, 1, "error: GPU error: GPU device lost");
    assert!(line.contains("--device cpu"), "{line}");
    assert!(line.contains("the last checkpoint") && line.contains("is kept"), "{line}");
    assert!(!run.join("eval.json").exists());
    let before = metrics(&run).len();
    ok(swarmrl(&["resume", run.to_str().unwrap(), "--device", "cpu"]));
    let rows = metrics(&run);
    assert!(rows.len() > before && rows.last().unwrap()["step"] == 900);
    assert!(run.join("eval.json").exists());
}

/// A finished run extended with `resume --steps`, killed before its first new log line, then
/// resumed plainly: the checkpoint remembers the extended total, and the first total's
/// evaluation is kept under its step instead of standing as the run's `eval.json`.
#[test]
fn an_extension_killed_midway_resumes_to_its_new_total() {
    let tmp = Scratch::new("extend");
    let run = tmp.path("run");
    ok(tiny_sac(&run, &["--set", "run.log_interval=5000"]));
    let first_eval = std::fs::read(run.join("eval.json")).unwrap();
    let dir = run.to_str().unwrap();
    let mut child = Command::new(BIN)
        .args(["resume", dir, "--steps", "4000", "--device", "cpu"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let first_new = run.join("checkpoints/step-000000001500.safetensors");
    let start = Instant::now();
    while !first_new.exists() {
        assert!(child.try_wait().unwrap().is_none(), "the extension ended before step 1500");
        assert!(start.elapsed() < Duration::from_secs(120));
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let kept = run.join("eval-step-000000001200.json");
    assert_eq!(std::fs::read(&kept).unwrap(), first_eval, "the first total's evaluation is kept");
    assert!(!run.join("eval.json").exists(), "no eval.json claims the unfinished extension");
    ok(swarmrl(&["resume", dir, "--device", "cpu"]));
    assert_eq!(metrics(&run).last().unwrap()["step"], 4000);
    assert!(newest_checkpoint(&run).ends_with("step-000000004000.safetensors"));
    assert!(run.join("eval.json").exists() && kept.exists());
}

/// The fine-tune stage checkpoints both of its SAC runs; killed and resumed, its comparison and
/// both policies are those of an uninterrupted fine-tune.
#[test]
fn finetune_resumes_bitwise_after_sigkill() {
    let tmp = Scratch::new("finetune");
    let ppo = tmp.path("ppo");
    ok(tiny_ppo(&ppo));
    let args = |out: &Path| -> Vec<String> {
        [
            "finetune",
            "--from",
            ppo.to_str().unwrap(),
            "--preset",
            "shifted",
            "--steps",
            "2500",
            "--seed",
            "4",
            "--device",
            "cpu",
            "--out",
            out.to_str().unwrap(),
            "--set",
            "sac.hidden=[16,16]",
            "--set",
            "finetune.learning_starts=300",
            "--set",
            "finetune.critic_warmup=100",
            "--set",
            "run.checkpoint_every=300",
            "--set",
            "run.eval_episodes=2",
            "--set",
            "run.log_interval=250",
            "--set",
            "finetune.sim_steps=600",
            "--set",
            "finetune.critic_pretrain=50",
            "--set",
            "finetune.eval_every=500",
            "--set",
            "finetune.eval_episodes=2",
            // Noise on the fine-tuned agent's actions draws from a stream the checkpoint keeps.
            "--set",
            "finetune.action_noise=0.1",
            "--set",
            "finetune.sim_action_noise=0.3",
            // The calibrated conservative term: the returns to go of the replay's rows and its
            // running episodes are in the checkpoint too.
            "--set",
            "finetune.cql_weight=0.5",
            "--set",
            "finetune.cql_calibrate=true",
            // The deployed average of the actor is in the checkpoint too; `eval` below reads
            // it from the exported policy.
            "--set",
            "finetune.actor_average=0.02",
        ]
        .map(String::from)
        .to_vec()
    };
    let (a, b) = (tmp.path("straight"), tmp.path("killed"));
    let args_a = args(&a);
    ok(swarmrl(&args_a.iter().map(String::as_str).collect::<Vec<_>>()));
    let args_b = args(&b);
    let delay = kill_midway(&args_b.iter().map(String::as_str).collect::<Vec<_>>(), &b, 400);
    assert!(!b.join("comparison.json").exists(), "finished before the kill ({delay:?})");
    ok(swarmrl(&["resume", b.to_str().unwrap(), "--device", "cpu"]));
    let cmp = |p: &Path| std::fs::read_to_string(p.join("comparison.json")).unwrap();
    assert_eq!(cmp(&a), cmp(&b));
    for sub in ["", "scratch"] {
        let (pa, pb) =
            (a.join(sub).join("policy.safetensors"), b.join(sub).join("policy.safetensors"));
        assert_eq!(tensors(&pa), tensors(&pb), "{sub} policy");
        assert!(std::fs::read(&pa).unwrap() == std::fs::read(&pb).unwrap(), "{sub} policy bytes");
        assert_eq!(metrics(&a.join(sub)), metrics(&b.join(sub)), "{sub} metrics");
        let curve = |p: &Path| std::fs::read(p.join(sub).join("eval_curve.json")).unwrap();
        assert_eq!(curve(&a), curve(&b), "{sub} evaluation curve");
    }
    bad_input(&swarmrl(&["resume", b.to_str().unwrap(), "--device", "cpu"]), "already finished");
    // `swarmrl eval` of the fine-tuned run evaluates on the shifted env it was trained and
    // scored on, so it repeats the comparison's own number.
    let seed = swarmrl::env::eval_seed(4).to_string();
    let out =
        ok(swarmrl(&["eval", "--run", a.to_str().unwrap(), "--episodes", "2", "--seed", &seed]));
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let want: serde_json::Value = serde_json::from_str(&cmp(&a)).unwrap();
    let (g, w) = (got["mean"].as_f64().unwrap(), want["sac_finetuned"]["mean"].as_f64().unwrap());
    assert!((g - w).abs() <= 1e-3 * w.abs().max(1.0), "eval {g} against the comparison's {w}");
    // `--preset shifted` scores the PPO run, trained on the nominal env, where the fine-tune's
    // zero-shot number was measured.
    let args = ["eval", "--run", ppo.to_str().unwrap(), "--episodes", "2", "--seed", &seed];
    let nominal: serde_json::Value = serde_json::from_slice(&ok(swarmrl(&args)).stdout).unwrap();
    let shifted = [&args[..], &["--preset", "shifted"]].concat();
    let got: serde_json::Value = serde_json::from_slice(&ok(swarmrl(&shifted)).stdout).unwrap();
    let w = want["ppo_zero_shot"]["mean"].as_f64().unwrap();
    assert_eq!(got["mean"].as_f64().unwrap(), w, "eval --preset shifted against the zero-shot");
    assert_ne!(nominal["mean"], got["mean"], "the preset changed nothing");
    // Fine-tune settings out of range are one-line errors naming the key, before any training.
    let bad = tmp.path("bad");
    // A `--config` file is read as `--set` is: its bad value is the same one-line error.
    let file = tmp.path("bad.toml");
    std::fs::write(&file, "[finetune]\nutd = 0\n").unwrap();
    for (flag, value, key) in [
        ("--set", "finetune.sim_random_envs=17", "finetune.sim_random_envs"),
        ("--set", "finetune.sim_fraction=1.5", "finetune.sim_fraction"),
        ("--set", "finetune.eval_episodes=0", "finetune.eval_episodes"),
        ("--set", "finetune.utd=0", "finetune.utd"),
        ("--set", "finetune.critics=1", "finetune.critics"),
        ("--set", "finetune.action_noise=-0.1", "finetune.action_noise"),
        ("--set", "finetune.sim_action_noise=nan", "finetune.sim_action_noise"),
        ("--set", "finetune.cql_calibrate=true", "finetune.cql_calibrate"),
        ("--set", "finetune.actor_average=1.5", "finetune.actor_average"),
        ("--set", "finetune.actor_average=-0.01", "finetune.actor_average"),
        ("--config", file.to_str().unwrap(), "finetune.utd"),
    ] {
        let out = swarmrl(&[
            "finetune",
            "--from",
            ppo.to_str().unwrap(),
            "--device",
            "cpu",
            "--out",
            bad.to_str().unwrap(),
            "--force",
            flag,
            value,
        ]);
        bad_input(&out, key);
    }
}

/// A full disk: the run stops with one line naming the file it could not write, and what it had
/// written stays whole. It mounts a small tmpfs, so it needs root (as CI runs).
#[test]
#[ignore = "needs root (it mounts a 64 KiB tmpfs)"]
fn a_full_disk_stops_with_one_line_and_keeps_what_was_written() {
    let tmp = Scratch::new("full");
    let mnt = tmp.path("disk");
    std::fs::create_dir_all(&mnt).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=64k", "tmpfs"])
        .arg(&mnt)
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    assert!(mounted, "cannot mount a small tmpfs here; this test needs root");
    struct Unmount(PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = Command::new("umount").arg(&self.0).output();
        }
    }
    let _guard = Unmount(mnt.clone());
    let run = mnt.join("run");
    let out = swarmrl(&[
        "train",
        "--algo",
        "sac",
        "--env",
        "pendulum",
        "--steps",
        "2000",
        "--device",
        "cpu",
        "--out",
        run.to_str().unwrap(),
        "--set",
        "sac.hidden=[64,64]",
        "--set",
        "sac.learning_starts=200",
        "--set",
        "run.checkpoint_every=500",
        "--set",
        "run.log_interval=100",
    ]);
    let line = fails_with(&out, 1, "No space left on device");
    assert!(line.contains(run.to_str().unwrap()), "the message names the file: {line}");
    // What was written before is whole: the config parses, every metrics line parses, and no
    // half-written checkpoint or temporary file is left.
    std::fs::read_to_string(run.join("config.toml")).unwrap().parse::<toml::Table>().unwrap();
    let text = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    assert!(text.lines().count() >= 3);
    for line in text.lines() {
        serde_json::from_str::<serde_json::Value>(line).unwrap();
    }
    if let Ok(entries) = std::fs::read_dir(run.join("checkpoints")) {
        let names: Vec<String> =
            entries.map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        assert!(names.iter().all(|n| !n.contains(".tmp")), "{names:?}");
    }
}
