//! The CLI's failure modes: each bad invocation exits with the right code and says what is
//! wrong in one line, without a panic. No test here trains, so the suite runs in a second.

use std::process::{Command, Output};

mod common;

use common::Scratch;

const BIN: &str = env!("CARGO_BIN_EXE_swarmrl");

fn swarmrl(args: &[&str], cwd: &Scratch) -> Output {
    Command::new(BIN).args(args).current_dir(cwd.dir()).output().expect("the swarmrl binary runs")
}

/// Asserts exit code `code` and returns the first line of stderr, checking that stderr has no
/// panic, that it starts with `error: ` and, for swarmrl's own errors, that it is one line.
fn fails(out: &Output, code: i32, one_line: bool) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(code), "stderr: {stderr}");
    assert!(!stderr.contains("panicked at"), "{stderr}");
    assert!(stderr.starts_with("error: "), "{stderr}");
    if one_line {
        assert_eq!(stderr.trim_end().lines().count(), 1, "not one line: {stderr}");
    }
    assert!(out.stdout.is_empty(), "stdout: {}", String::from_utf8_lossy(&out.stdout));
    stderr.lines().next().unwrap_or_default().to_string()
}

#[test]
fn unknown_subcommand_is_a_usage_error() {
    let tmp = Scratch::new("subcommand");
    // clap's message spans lines (usage, hint); its first line names the problem.
    let line = fails(&swarmrl(&["frobnicate"], &tmp), 2, false);
    assert!(line.contains("frobnicate"), "{line}");
}

#[test]
fn unknown_flag_is_a_usage_error() {
    let tmp = Scratch::new("flag");
    let line = fails(&swarmrl(&["train", "--stpes", "10"], &tmp), 2, false);
    assert!(line.contains("--stpes"), "{line}");
}

#[test]
fn unknown_algo_lists_the_known_ones() {
    let tmp = Scratch::new("algo");
    let line = fails(&swarmrl(&["train", "--algo", "ppo2", "--env", "pendulum"], &tmp), 2, true);
    assert_eq!(line, "error: unknown algo 'ppo2'; known algos: ddpg, td3, sac, ppo");
}

#[test]
fn unknown_env_lists_the_known_ones() {
    let tmp = Scratch::new("env");
    let line = fails(&swarmrl(&["train", "--algo", "sac", "--env", "cartpole"], &tmp), 2, true);
    assert!(line.contains("cartpole"), "{line}");
    for name in swarmrl::env::ENV_NAMES {
        assert!(line.contains(name), "{line} lacks {name}");
    }
}

#[test]
fn unknown_device_is_bad_input() {
    let tmp = Scratch::new("device");
    let line = fails(&swarmrl(&["train", "--device", "tpu"], &tmp), 2, true);
    assert!(line.contains("tpu"), "{line}");
}

#[test]
fn an_env_count_the_host_cannot_hold_is_refused_before_allocating() {
    let tmp = Scratch::new("envs");
    for env in ["pendulum", "cheetah"] {
        let args =
            ["ppo", "--env", env, "--envs", "1000000000", "--steps", "1000", "--device", "cpu"];
        let line = fails(&swarmrl(&args, &tmp), 2, true);
        assert!(line.contains("--envs 1000000000") && line.contains("at most"), "{line}");
    }
}

#[test]
fn unknown_set_key_suggests_the_nearest() {
    let tmp = Scratch::new("setkey");
    let line = fails(&swarmrl(&["train", "--set", "sac.lrr=1"], &tmp), 2, true);
    assert_eq!(line, "error: unknown config key 'sac.lrr' (did you mean 'sac.lr'?)");
}

#[test]
fn set_without_equals_is_bad_input() {
    let tmp = Scratch::new("setform");
    let line = fails(&swarmrl(&["train", "--set", "sac.lr"], &tmp), 2, true);
    assert!(line.contains("key=value"), "{line}");
}

#[test]
fn wrong_type_value_names_key_and_expectation() {
    let tmp = Scratch::new("settype");
    let line = fails(&swarmrl(&["train", "--set", "sac.lr=abc"], &tmp), 2, true);
    assert_eq!(line, "error: sac.lr must be a number, got \"abc\"");
}

#[test]
fn an_ensemble_of_one_critic_is_bad_input() {
    let tmp = Scratch::new("critics");
    let args = ["train", "--algo", "sac", "--steps", "10", "--set", "sac.critics=1"];
    let line = fails(&swarmrl(&args, &tmp), 2, true);
    assert_eq!(line, "error: sac.critics must be from 2 to 64 critics, got 1");
}

#[test]
fn gsde_without_a_hidden_layer_is_bad_input() {
    for algo in ["sac", "ppo"] {
        let tmp = Scratch::new(&format!("sde-{algo}"));
        let (sde, hidden) = (format!("{algo}.use_sde=true"), format!("{algo}.hidden=[]"));
        let args = ["train", "--algo", algo, "--steps", "10", "--set", &sde, "--set", &hidden];
        let line = fails(&swarmrl(&args, &tmp), 2, true);
        assert_eq!(line, format!("error: {algo}.use_sde needs a hidden layer for its features"));
    }
}

#[test]
fn malformed_config_file_names_file_and_position() {
    let tmp = Scratch::new("badtoml");
    let file = tmp.dir().join("bad.toml");
    std::fs::write(&file, "[sac]\nlr = 3e-4\ngamma = \n").unwrap();
    let line = fails(&swarmrl(&["train", "--config", file.to_str().unwrap()], &tmp), 2, true);
    assert!(line.starts_with(&format!("error: {}:3:", file.display())), "{line}");
    assert!(line.contains("invalid TOML"), "{line}");
}

#[test]
fn missing_config_file_names_it() {
    let tmp = Scratch::new("nofile");
    let line = fails(&swarmrl(&["train", "--config", "nope.toml"], &tmp), 1, true);
    assert!(line.starts_with("error: nope.toml: "), "{line}");
}

#[test]
fn existing_run_dir_needs_force() {
    let tmp = Scratch::new("rundir");
    let run = tmp.dir().join("run");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("config.toml"), "").unwrap();
    let line = fails(&swarmrl(&["train", "--out", run.to_str().unwrap()], &tmp), 2, true);
    let shown = run.display();
    assert_eq!(line, format!("error: run directory '{shown}' already exists (use --force to overwrite, or swarmrl resume {shown})"));
    // With --force the run gets past the check (whatever the trainer then says).
    let out = swarmrl(&["train", "--out", run.to_str().unwrap(), "--force", "--steps", "0"], &tmp);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("already exists") && !stderr.contains("panicked at"), "{stderr}");
}

#[test]
fn eval_of_a_missing_run_dir_is_bad_input() {
    let tmp = Scratch::new("evalmissing");
    let line = fails(
        &swarmrl(&["eval", "--run", "runs/does-not-exist", "--episodes", "3"], &tmp),
        2,
        true,
    );
    assert_eq!(line, "error: no run directory at 'runs/does-not-exist'");
}

#[test]
fn eval_of_a_directory_that_is_not_a_run_is_bad_input() {
    let tmp = Scratch::new("evalnotrun");
    let line = fails(&swarmrl(&["eval", "--run", "."], &tmp), 2, true);
    assert!(line.contains("is not a swarmrl run directory"), "{line}");
}

#[test]
fn resume_without_a_checkpoint_and_bench_without_envs_are_bad_input() {
    let tmp = Scratch::new("notyet");
    std::fs::create_dir_all(tmp.dir().join("r")).unwrap();
    std::fs::write(tmp.dir().join("r/config.toml"), "").unwrap();
    let line = fails(&swarmrl(&["resume", "r"], &tmp), 2, true);
    assert!(line.contains("no checkpoint to resume from"), "{line}");
    let line = fails(&swarmrl(&["bench", "--env", "pendulum", "--envs", "0"], &tmp), 2, true);
    assert!(line.contains("--envs must be at least 1"), "{line}");
}

#[test]
fn every_subcommand_has_help_with_an_example() {
    let tmp = Scratch::new("help");
    for sub in ["train", "ppo", "finetune", "resume", "eval", "render", "export", "bench", "plot"] {
        let out = swarmrl(&[sub, "--help"], &tmp);
        assert_eq!(out.status.code(), Some(0), "{sub}");
        let help = String::from_utf8_lossy(&out.stdout);
        assert!(
            (help.contains("Example:") || help.contains("Examples:"))
                && help.contains(&format!("swarmrl {sub}")),
            "{sub}: {help}"
        );
    }
    let out = swarmrl(&["train", "--help"], &tmp);
    let help = String::from_utf8_lossy(&out.stdout);
    for name in swarmrl::env::ENV_NAMES {
        assert!(help.contains(name), "train --help lacks env {name}");
    }
}

#[test]
fn a_tiny_run_evaluates_exports_and_plots() {
    let tmp = Scratch::new("tinyrun");
    let out = swarmrl(
        &[
            "train",
            "--algo",
            "sac",
            "--env",
            "pendulum",
            "--steps",
            "300",
            "--device",
            "cpu",
            "--out",
            "run",
            "--set",
            "sac.learning_starts=100",
            "--set",
            "sac.batch_size=32",
            "--set",
            "sac.hidden=[8]",
            "--set",
            "run.eval_episodes=2",
            "--set",
            "run.log_interval=100",
            "--set",
            "randomize.mass_scale=[0.9, 1.1]",
        ],
        &tmp,
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let config = std::fs::read_to_string(tmp.dir().join("run/config.toml")).unwrap();
    assert!(config.contains("mass_scale = [0.9, 1.1]"), "the run records its ranges:\n{config}");
    let eval = swarmrl(&["eval", "--run", "run", "--episodes", "3"], &tmp);
    assert!(eval.status.success());
    let json: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    assert_eq!(json["episodes"], 3);
    // Scored again as training scored it (its episode count; by default eval takes the seed of
    // the run's own evaluation), from the policy file, the return is the same.
    let again = swarmrl(&["eval", "--run", "run"], &tmp);
    let again: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    let trained: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.dir().join("run/eval.json")).unwrap()).unwrap();
    assert_eq!(again["mean"], trained["mean"], "eval of policy.safetensors vs training's eval");
    // The policy drives a rendered rollout, and a policy for another env is refused in a line.
    let gif = swarmrl(
        &[
            "render",
            "--env",
            "pendulum",
            "--policy",
            "run/policy.safetensors",
            "--steps",
            "20",
            "--out",
            "sac.gif",
        ],
        &tmp,
    );
    assert!(gif.status.success(), "{}", String::from_utf8_lossy(&gif.stderr));
    assert!(std::fs::read(tmp.dir().join("sac.gif")).unwrap().starts_with(b"GIF8"));
    let line = fails(
        &swarmrl(&["render", "--env", "cheetah", "--policy", "run/policy.safetensors"], &tmp),
        2,
        true,
    );
    assert!(line.contains("policy.safetensors") && line.contains("cheetah"), "{line}");
    let exp = swarmrl(&["export", "run", "--out", "actor.safetensors"], &tmp);
    assert!(exp.status.success(), "{}", String::from_utf8_lossy(&exp.stderr));
    assert!(tmp.dir().join("actor.safetensors").metadata().unwrap().len() > 100);
    let onnx = swarmrl(&["export", "run", "--format", "onnx", "--out", "p.onnx"], &tmp);
    assert!(onnx.status.success(), "{}", String::from_utf8_lossy(&onnx.stderr));
    assert!(tmp.dir().join("p.onnx").metadata().unwrap().len() > 100);
    let line = fails(&swarmrl(&["export", "run", "--format", "tflite"], &tmp), 2, true);
    assert!(line.contains("unknown export format"), "{line}");
    let plot = swarmrl(&["plot", "run", "--metric", "critic_loss", "--out", "p.png"], &tmp);
    assert!(plot.status.success(), "{}", String::from_utf8_lossy(&plot.stderr));
    let line = fails(&swarmrl(&["plot", "run", "--metric", "nope"], &tmp), 2, true);
    assert!(line.contains("no 'nope' values"), "{line}");
    // A run directory that exists is refused without --force, and nothing in it is touched.
    let before = std::fs::read(tmp.dir().join("run/policy.safetensors")).unwrap();
    let again = swarmrl(&["train", "--algo", "sac", "--env", "pendulum", "--out", "run"], &tmp);
    fails(&again, 2, true);
    assert_eq!(std::fs::read(tmp.dir().join("run/policy.safetensors")).unwrap(), before);
}

#[test]
fn bad_training_settings_are_one_line_errors() {
    let tmp = Scratch::new("badsettings");
    let cases: &[(&[&str], &str)] = &[
        (
            &["ppo", "--env", "pendulum", "--envs", "0", "--device", "cpu"],
            "run.num_envs must be at least 1",
        ),
        (
            &[
                "ppo",
                "--env",
                "pendulum",
                "--envs",
                "100",
                "--set",
                "ppo.minibatches=7",
                "--device",
                "cpu",
            ],
            "must divide the rollout",
        ),
        (
            &[
                "train",
                "--algo",
                "sac",
                "--set",
                "sac.batch_size=500",
                "--set",
                "sac.buffer_size=100",
                "--device",
                "cpu",
            ],
            "must not exceed buffer_size",
        ),
        (
            &[
                "train",
                "--algo",
                "sac",
                "--steps",
                "100",
                "--set",
                "sac.learning_starts=1000",
                "--device",
                "cpu",
            ],
            "must not exceed run.steps",
        ),
        (
            &["train", "--algo", "sac", "--set", "sac.lr=-1", "--device", "cpu"],
            "sac.lr must be positive",
        ),
        (
            &["train", "--algo", "td3", "--set", "td3.tau=0", "--device", "cpu"],
            "td3.tau must be in (0, 1]",
        ),
        (
            &["train", "--algo", "ddpg", "--set", "ddpg.noise=pink", "--device", "cpu"],
            "ddpg.noise must be",
        ),
        (
            &["train", "--algo", "ddpg", "--set", "ddpg.critic_action=output", "--device", "cpu"],
            "ddpg.critic_action must be",
        ),
        (
            &["train", "--algo", "sac", "--set", "sac.target_entropy_per_dim=1", "--device", "cpu"],
            "sac.target_entropy_per_dim must be finite and below ln 2",
        ),
        (&["finetune", "--from", "nowhere"], "nowhere"),
        (
            &["ppo", "--env", "pendulum", "--set", "ppo.squash=sigmoid", "--device", "cpu"],
            "ppo.squash is 'sigmoid'; expected tanh or clip",
        ),
        (
            &["ppo", "--env", "pendulum", "--set", "ppo.kl_schedule=sb3", "--device", "cpu"],
            "expected minibatch, epoch, rollout or early_stop",
        ),
        (
            &["ppo", "--env", "pendulum", "--set", "ppo.grad_clip=global", "--device", "cpu"],
            "ppo.grad_clip is 'global'; expected network or joint",
        ),
        (
            &["ppo", "--env", "pendulum", "--set", "ppo.mean_units=Nm", "--device", "cpu"],
            "ppo.mean_units is 'Nm'; expected normalised or env",
        ),
        (
            &[
                "train",
                "--algo",
                "sac",
                "--set",
                "randomize.mass_scale=[1.2, 0.8]",
                "--device",
                "cpu",
            ],
            "randomize.mass_scale = [1.2, 0.8]: min is above max",
        ),
        (
            &["train", "--algo", "td3", "--set", "td3.train_every=0", "--device", "cpu"],
            "train_every must be at least 1",
        ),
        (
            &["train", "--algo", "sac", "--set", "randomize.friction=[0.5]", "--device", "cpu"],
            "randomize.friction must be [] or [min, max]",
        ),
        (
            &["ppo", "--env", "pendulum", "--set", "randomize.latency=[0, 20]", "--device", "cpu"],
            "exceeds the supported 8 steps",
        ),
        (
            &[
                "ppo",
                "--env",
                "pendulum",
                "--set",
                "randomize.obs_last_actions=9",
                "--device",
                "cpu",
            ],
            "randomize.obs_last_actions = 9: at most 8",
        ),
    ];
    for (i, (args, want)) in cases.iter().enumerate() {
        let out_dir = format!("run{i}");
        let mut full = args.to_vec();
        full.extend(["--out", &out_dir, "--force"]);
        let line = fails(&swarmrl(&full, &tmp), 2, false);
        assert!(line.contains(want), "{args:?}: {line}");
        let stderr = String::from_utf8_lossy(&swarmrl(&full, &tmp).stderr).to_string();
        assert_eq!(
            stderr
                .lines()
                .filter(|l| l.starts_with("error: ") && !l.contains("XDG_RUNTIME_DIR"))
                .count(),
            1,
            "{stderr}"
        );
        assert!(!tmp.dir().join(&out_dir).exists(), "{args:?}: a run directory was created");
    }
}

#[test]
fn an_unwritable_run_directory_is_one_line_naming_it() {
    let tmp = Scratch::new("unwritable");
    // /proc refuses new entries even to root (CI runs as root, so permissions would not).
    let out = swarmrl(
        &["train", "--algo", "sac", "--env", "pendulum", "--steps", "100", "--device", "cpu"]
            .into_iter()
            .chain(["--out", "/proc/swarmrl-cannot-write/run"])
            .collect::<Vec<_>>(),
        &tmp,
    );
    let line = fails(&out, 1, true);
    assert!(line.contains("/proc/swarmrl-cannot-write"), "{line}");
}

#[test]
fn a_bad_rapier_substep_count_is_one_line_naming_the_variable() {
    let tmp = Scratch::new("substeps");
    for bad in ["0", "four", "1000"] {
        let out = Command::new(BIN)
            .args(["bench", "--env", "cheetah-rapier", "--envs", "1", "--device", "cpu"])
            .env(swarmrl::env::rapier::SUBSTEPS_VAR, bad)
            .current_dir(tmp.dir())
            .output()
            .expect("the swarmrl binary runs");
        let line = fails(&out, 2, true);
        assert!(line.contains("SWARMRL_RAPIER_SUBSTEPS") && line.contains(bad), "{line}");
    }
}

/// A cheetah run writes the substeps it was stepped with into config.toml, whether they came
/// from `--set run.rapier_substeps` or from the variable; `eval` steps the same physics, and
/// refuses a variable that contradicts the run.
#[test]
fn a_run_records_its_rapier_substeps_and_eval_keeps_them() {
    let tmp = Scratch::new("substeps-run");
    let var = swarmrl::env::rapier::SUBSTEPS_VAR;
    let cmd = |args: &[&str], value: Option<&str>| {
        let mut c = Command::new(BIN);
        c.args(args).current_dir(tmp.dir()).env_remove(var);
        if let Some(v) = value {
            c.env(var, v);
        }
        c.output().expect("the swarmrl binary runs")
    };
    let train = |out: &str, extra: &[&str], value: Option<&str>| {
        let mut args = vec![
            "train",
            "--algo",
            "td3",
            "--env",
            "cheetah-rapier",
            "--steps",
            "200",
            "--device",
            "cpu",
            "--out",
            out,
            "--set",
            "td3.learning_starts=100",
            "--set",
            "td3.batch_size=16",
            "--set",
            "td3.hidden=[8]",
            "--set",
            "run.eval_episodes=1",
            "--set",
            "run.log_interval=100",
        ];
        args.extend_from_slice(extra);
        cmd(&args, value)
    };
    let recorded = |out: &str| {
        let text = std::fs::read_to_string(tmp.dir().join(out).join("config.toml")).unwrap();
        text.lines().find(|l| l.starts_with("rapier_substeps")).map(str::to_string)
    };
    let ok = |o: &Output| assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    ok(&train("set", &["--set", "run.rapier_substeps=2"], None));
    assert_eq!(recorded("set").as_deref(), Some("rapier_substeps = 2"));
    ok(&train("var", &[], Some("3")));
    assert_eq!(recorded("var").as_deref(), Some("rapier_substeps = 3"));
    ok(&train("default", &[], None));
    assert_eq!(recorded("default").as_deref(), Some("rapier_substeps = 4"));

    let eval =
        |run: &str, value: Option<&str>| cmd(&["eval", "--run", run, "--episodes", "1"], value);
    let mean = |o: &Output| {
        ok(o);
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()["mean"].as_f64().unwrap()
    };
    // Without the variable, eval takes the run's 2; with it at 2, the same; at 4, it refuses.
    assert_eq!(mean(&eval("set", None)), mean(&eval("set", Some("2"))));
    let line = fails(&eval("set", Some("4")), 2, true);
    assert!(line.contains("run.rapier_substeps = 2") && line.contains(var), "{line}");
    // The same policy with the record edited to 4 scores differently: eval does use the record.
    std::fs::create_dir_all(tmp.dir().join("set4")).unwrap();
    for f in ["config.toml", "policy.safetensors"] {
        std::fs::copy(tmp.dir().join("set").join(f), tmp.dir().join("set4").join(f)).unwrap();
    }
    let text = std::fs::read_to_string(tmp.dir().join("set4/config.toml")).unwrap();
    std::fs::write(
        tmp.dir().join("set4/config.toml"),
        text.replace("rapier_substeps = 2", "rapier_substeps = 4"),
    )
    .unwrap();
    assert_ne!(mean(&eval("set", None)), mean(&eval("set4", None)));
    // `--rapier-substeps` asks for other physics explicitly: the record edited to 4 and the
    // original evaluated at 4 are the same world.
    let at4 = cmd(&["eval", "--run", "set", "--episodes", "1", "--rapier-substeps", "4"], None);
    assert_eq!(mean(&at4), mean(&eval("set4", None)));

    let line = fails(&train("bad", &["--set", "run.rapier_substeps=1000"], None), 2, true);
    assert!(line.contains("run.rapier_substeps = 1000"), "{line}");
    assert!(!tmp.dir().join("bad").exists(), "a refused run must not create its directory");
}

/// SAC's actor is the tanh-squashed Gaussian, so a fine-tune from a PPO policy that clips its
/// actions (`ppo.squash = "clip"`) is refused in one line naming the policy file, before any
/// training, rather than started from another policy than the one PPO evaluated.
#[test]
fn a_fine_tune_refuses_a_clipped_ppo_policy() {
    let tmp = Scratch::new("finetune-clip");
    let ppo = [
        "ppo",
        "--env",
        "pendulum",
        "--steps",
        "512",
        "--device",
        "cpu",
        "--out",
        "pre",
        "--set",
        "run.num_envs=16",
        "--set",
        "ppo.minibatches=4",
        "--set",
        "ppo.squash=clip",
        "--set",
        "run.eval_episodes=2",
    ];
    let out = swarmrl(&ppo, &tmp);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let ft = ["finetune", "--from", "pre", "--steps", "300", "--device", "cpu", "--out", "ft"];
    let line = fails(&swarmrl(&ft, &tmp), 2, true);
    assert!(line.contains("policy.safetensors") && line.contains("squashed by clip"), "{line}");
    assert!(!tmp.dir().join("ft").join("comparison.json").exists());
}
