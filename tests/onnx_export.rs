//! `swarmrl export --format onnx`: the exported graph computes the trainer's own actions.
//!
//! Each test trains a tiny run through the CLI, exports it, and computes the actions of a fixed
//! batch of observations the way `swarmrl eval` does (the library's MLP, normaliser, tanh and
//! `scale_actions`). The graph's structure is checked against the policy, and the file is
//! decoded and evaluated node by node by the interpreter below. Each test's `_in_onnxruntime`
//! twin also runs the file in onnxruntime; it needs a Python with `onnxruntime` and `numpy`
//! (`$SWARMRL_PYTHON`, else `python3`), so it is `#[ignore]`d: run it with
//! `cargo test -- --include-ignored`, as `.ci/run` does.

use std::path::Path;
use std::process::{Command, Output};

use swarmrl::algo::scale_actions;
use swarmrl::backend::{Activation, Backend, CpuBackend, View};
use swarmrl::env::Randomization;
use swarmrl::train::onnx::proto::tensor_shape_proto::dimension;
use swarmrl::train::onnx::proto::{type_proto, ModelProto, NodeProto, TensorProto, ValueInfoProto};
use swarmrl::train::onnx::{decode_model, BATCH_DIM, INPUT_NAME, OUTPUT_NAME};
use swarmrl::train::policy::{
    normalizer_from_state_dict, policy_from_state_dict, read_policy, squash_of,
};
use swarmrl::train::{read_safetensors, NamedTensor};

mod common;

use common::Scratch;

const BIN: &str = env!("CARGO_BIN_EXE_swarmrl");
const TOL: f32 = 1e-5;

/// Runs the model given as argv[1] on the `[n, d]` little-endian f32 observations in argv[2]
/// and writes the actions to argv[5]; prints what it checked.
const ORT_SCRIPT: &str = r#"
import sys
import numpy as np
import onnxruntime as ort
model, obs, n, d, out = sys.argv[1:]
x = np.fromfile(obs, dtype="<f4").reshape(int(n), int(d))
s = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
i, o = s.get_inputs()[0], s.get_outputs()[0]
assert (i.name, i.shape, o.name) == ("obs", ["batch", int(d)], "action"), (i.name, i.shape, o.name)
y = s.run(["action"], {"obs": x})[0]
assert y.dtype == np.float32 and y.shape[0] == int(n), (y.dtype, y.shape)
y.astype("<f4").tofile(out)
try:
    import onnx
    onnx.checker.check_model(onnx.load(model), full_check=True)
    checker = "onnx.checker ok"
except ImportError:
    checker = "no onnx package for onnx.checker"
print(f"onnxruntime {ort.__version__}, {checker}")
"#;

fn swarmrl(args: &[&str], cwd: &Path) -> Output {
    let out = Command::new(BIN).args(args).current_dir(cwd).output().expect("swarmrl runs");
    assert!(
        out.status.success(),
        "swarmrl {args:?} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `n` observations of `env`: half from its reset states, half spread over [−10, 10] (the
/// trainer's `swarmrl eval` clips raw observations to ±10 even without a normaliser, so values
/// beyond it would test that clip rather than the export).
fn observations(env: &str, n: usize) -> (Vec<f32>, usize) {
    let mut e =
        swarmrl::env::make(env, n / 2, 11, &Randomization::preset("none").unwrap()).unwrap();
    let d = e.observation_space().dim();
    let mut obs = e.reset(11).to_vec();
    obs.extend((0..(n - n / 2) * d).map(|i| ((i * 37 % 101) as f32 / 50.0 - 1.0) * 10.0));
    (obs, d)
}

/// The actions `swarmrl eval` takes on `obs` with the run's policy, and the action dim.
fn trainer_actions(run: &Path, obs: &[f32], n: usize) -> (Vec<f32>, usize) {
    let path = run.join("policy.safetensors");
    let (tensors, meta) = read_policy(&path).unwrap();
    let act =
        Activation::parse(meta.get("activation").map(String::as_str).unwrap_or("relu")).unwrap();
    let be = CpuBackend::new();
    let net = policy_from_state_dict(&be, &tensors, act, &path).unwrap();
    let squash = squash_of(&path, &meta).unwrap();
    let (inp, out) = (net.spec.inp(), net.spec.out());
    let x = be.upload(&normalizer_from_state_dict(&tensors, inp).normalize(obs)).unwrap();
    let mut cache = net.cache(&be, n).unwrap();
    net.forward(&be, View::new(&x, 0, n * inp), n, &mut cache).unwrap();
    let out_rows = be.read(cache.output()).unwrap();
    let squashed: Vec<f32> = out_rows.into_iter().map(|u| squash.apply(u)).collect();
    let env =
        swarmrl::env::make(&meta["env"], 1, 0, &Randomization::preset("none").unwrap()).unwrap();
    (scale_actions(&squashed[..n * out], env.action_space()), out)
}

fn floats(t: &TensorProto) -> Vec<f32> {
    assert_eq!(t.data_type, Some(1), "{:?} is float32", t.name);
    let raw = t.raw_data.as_deref().unwrap_or_default();
    raw.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect()
}

/// `[batch, width]` float32, as a graph input or output must be.
fn check_io(v: &ValueInfoProto, name: &str, width: usize) {
    assert_eq!(v.name.as_deref(), Some(name));
    let Some(type_proto::Value::TensorType(t)) = v.r#type.as_ref().and_then(|t| t.value.as_ref())
    else {
        panic!("{name} is not a tensor");
    };
    assert_eq!(t.elem_type, Some(1), "{name} is float32");
    let dims: Vec<_> = t.shape.as_ref().unwrap().dim.iter().map(|d| d.value.clone()).collect();
    assert_eq!(
        dims,
        [
            Some(dimension::Value::DimParam(BATCH_DIM.into())),
            Some(dimension::Value::DimValue(width as i64))
        ],
        "{name}'s shape"
    );
}

/// The model is the run's policy: its inputs, outputs, opset, op sequence and initializers.
fn check_structure(
    model: &ModelProto,
    tensors: &[NamedTensor],
    activation: &str,
    squash: &str,
    d: usize,
) {
    assert_eq!(model.ir_version, Some(8));
    assert_eq!(model.opset_import.len(), 1);
    assert_eq!(model.opset_import[0].domain.as_deref().unwrap_or(""), "");
    assert_eq!(model.opset_import[0].version, Some(17));
    let graph = model.graph.as_ref().unwrap();
    let get = |name: &str| tensors.iter().find(|t| t.0 == name);
    let layers = (0..).take_while(|l| get(&format!("{}.weight", 2 * l)).is_some()).count();
    let act_dim = get(&format!("{}.bias", 2 * (layers - 1))).unwrap().1[0];
    assert_eq!(graph.input.len(), 1);
    assert_eq!(graph.output.len(), 1);
    check_io(&graph.input[0], INPUT_NAME, d);
    check_io(&graph.output[0], OUTPUT_NAME, act_dim);

    let norm = get("obs_mean").is_some();
    let mut want: Vec<&str> = if norm { vec!["Sub", "Div", "Clip"] } else { vec![] };
    let hidden = match activation {
        "relu" => Some("Relu"),
        "tanh" => Some("Tanh"),
        "elu" => Some("Elu"),
        _ => None,
    };
    for l in 0..layers {
        want.push("Gemm");
        if l + 1 < layers {
            want.extend(hidden);
        }
    }
    want.extend([if squash == "clip" { "Clip" } else { "Tanh" }, "Mul", "Add"]);
    let ops: Vec<&str> = graph.node.iter().map(|n| n.op_type.as_deref().unwrap()).collect();
    assert_eq!(ops, want);

    let init = |name: &str| graph.initializer.iter().find(|i| i.name.as_deref() == Some(name));
    for (name, shape, data) in tensors {
        let Some(t) = init(name) else {
            assert!(name.starts_with("log_std_head") || name == "obs_var", "{name} missing");
            continue;
        };
        assert_eq!(t.dims, shape.iter().map(|&s| s as i64).collect::<Vec<_>>(), "{name}");
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&floats(t)), bits(data), "{name} is stored bit for bit");
    }
    if let Some((_, _, var)) = get("obs_var") {
        let std = floats(init("obs_std").expect("obs_std"));
        for (s, v) in std.iter().zip(var) {
            assert!((s - (v + 1e-8).sqrt()).abs() <= 1e-6 * s.max(1.0), "obs_std {s} for var {v}");
        }
    }
}

/// Evaluates the graph on `[n, d]` observations: the operators the exporter writes, with
/// ONNX's broadcasting of a `[d]` or scalar second operand over the rows.
fn interpret(model: &ModelProto, obs: &[f32], n: usize) -> Vec<f32> {
    let graph = model.graph.as_ref().unwrap();
    let mut values: Vec<(String, Vec<f32>)> =
        graph.initializer.iter().map(|t| (t.name.clone().unwrap(), floats(t))).collect();
    values.push((INPUT_NAME.into(), obs.to_vec()));
    let attr = |node: &NodeProto, name: &str| {
        node.attribute.iter().find(|a| a.name.as_deref() == Some(name)).cloned()
    };
    for node in &graph.node {
        let arg = |i: usize| {
            let name = &node.input[i];
            values.iter().find(|v| &v.0 == name).unwrap_or_else(|| panic!("no {name}")).1.clone()
        };
        let x = arg(0);
        let map2 = |f: fn(f32, f32) -> f32| {
            let b = arg(1);
            x.iter().enumerate().map(|(i, &a)| f(a, b[i % b.len()])).collect::<Vec<_>>()
        };
        let y = match node.op_type.as_deref().unwrap() {
            "Sub" => map2(|a, b| a - b),
            "Div" => map2(|a, b| a / b),
            "Mul" => map2(|a, b| a * b),
            "Add" => map2(|a, b| a + b),
            "Clip" => {
                let (lo, hi) = (arg(1)[0], arg(2)[0]);
                x.iter().map(|v| v.clamp(lo, hi)).collect()
            }
            "Relu" => x.iter().map(|v| v.max(0.0)).collect(),
            "Tanh" => x.iter().map(|v| v.tanh()).collect(),
            "Elu" => {
                assert_eq!(attr(node, "alpha").and_then(|a| a.f), Some(1.0));
                x.iter().map(|&v| if v > 0.0 { v } else { v.exp_m1() }).collect()
            }
            "Gemm" => {
                assert_eq!(attr(node, "transB").and_then(|a| a.i), Some(1));
                let (w, c) = (arg(1), arg(2));
                let (out, inp) = (c.len(), x.len() / n);
                assert_eq!(w.len(), out * inp);
                (0..n * out)
                    .map(|k| {
                        let (r, j) = (k / out, k % out);
                        let dot: f64 =
                            (0..inp).map(|i| x[r * inp + i] as f64 * w[j * inp + i] as f64).sum();
                        (dot + c[j] as f64) as f32
                    })
                    .collect()
            }
            op => panic!("the interpreter does not know {op}"),
        };
        values.push((node.output[0].clone(), y));
    }
    values.into_iter().find(|v| v.0 == OUTPUT_NAME).expect("an action output").1
}

fn onnxruntime_actions(python: &Path, model: &Path, obs: &[f32], n: usize, d: usize) -> Vec<f32> {
    let dir = model.parent().unwrap();
    let (obs_file, out_file) = (dir.join("obs.f32"), dir.join("actions.f32"));
    std::fs::write(&obs_file, obs.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<_>>())
        .unwrap();
    let out = Command::new(python)
        .args(["-c", ORT_SCRIPT])
        .arg(model)
        .arg(&obs_file)
        .args([n.to_string(), d.to_string()])
        .arg(&out_file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "onnxruntime failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("  {}", String::from_utf8_lossy(&out.stdout).trim());
    let bytes = std::fs::read(&out_file).unwrap();
    bytes.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// Trains with `train_args`, exports to ONNX and checks the file against the trainer: its
/// structure, the interpreted graph, and with `onnxruntime` the runtime's own actions.
fn exported_policy_matches_the_trainer(name: &str, train_args: &[&str], onnxruntime: bool) {
    let tmp = Scratch::new(name);
    let mut args = vec!["train", "--out", "run", "--device", "cpu"];
    args.extend_from_slice(train_args);
    swarmrl(&args, tmp.dir());
    swarmrl(&["export", "run", "--format", "onnx", "--out", "policy.onnx"], tmp.dir());

    let run = tmp.dir().join("run");
    // The file as written: SAC's whole actor, [μ, log σ] per action dimension.
    let (raw, meta) = read_safetensors(run.join("policy.safetensors")).unwrap();
    let sac = meta["algo"] == "sac";
    let clipped = train_args.contains(&"ppo.squash=clip");
    assert_eq!(meta["squash"], if clipped { "clip" } else { "tanh" });
    assert_eq!(meta["outputs"], if sac { "mean,log_std" } else { "mean" });
    // Outputs of the Sequential's last Linear layer.
    let rows = |t: &[NamedTensor]| {
        let layer = |t: &NamedTensor| t.0.strip_suffix(".bias")?.parse::<usize>().ok();
        t.iter().filter_map(|t| Some((layer(t)?, t.1[0]))).max().unwrap().1
    };
    // What acting uses: the deterministic head, μ alone.
    let (tensors, _) = read_policy(&run.join("policy.safetensors")).unwrap();
    assert_eq!(rows(&raw), if sac { 2 * rows(&tensors) } else { rows(&tensors) });
    let env = meta["env"].clone();
    let n = 64;
    let (obs, d) = observations(&env, n);
    let (want, act_dim) = trainer_actions(&run, &obs, n);
    assert_eq!(want.len(), n * act_dim);

    let model_path = tmp.dir().join("policy.onnx");
    let model = decode_model(&std::fs::read(&model_path).unwrap()).unwrap();
    check_structure(&model, &tensors, &meta["activation"], &meta["squash"], d);
    let interpreted = interpret(&model, &obs, n);
    let err = max_abs_diff(&interpreted, &want);
    eprintln!("{name}: structure ok; the test's interpreter vs the trainer: max |Δ| {err:.2e}");
    assert!(err <= TOL, "interpreted ONNX graph differs from the trainer by {err}");

    if onnxruntime {
        let python = common::python_with(&["onnxruntime", "numpy"]);
        let got = onnxruntime_actions(&python, &model_path, &obs, n, d);
        let err = max_abs_diff(&got, &want);
        eprintln!("{name}: onnxruntime ({}) vs the trainer: max |Δ| {err:.2e}", python.display());
        assert!(err <= TOL, "onnxruntime's actions differ from the trainer's by {err}");
    }
}

/// SAC's whole actor, [μ, log σ], without a normaliser.
const SAC_RUN: &[&str] = &[
    "--algo",
    "sac",
    "--env",
    "pendulum",
    "--steps",
    "600",
    "--seed",
    "3",
    "--set",
    "sac.learning_starts=200",
    "--set",
    "sac.hidden=[16,16]",
    "--set",
    "run.eval_episodes=2",
];

/// PPO saves its observation normaliser and a `log_std_head` the deterministic export leaves out.
const PPO_RUN: &[&str] = &[
    "--algo",
    "ppo",
    "--env",
    "pendulum",
    "--steps",
    "512",
    "--seed",
    "3",
    "--set",
    "run.num_envs=16",
    "--set",
    "ppo.hidden=[16,16]",
    "--set",
    "ppo.minibatches=4",
    "--set",
    "run.eval_episodes=2",
    "--set",
    "run.log_interval=256",
];

#[test]
fn sac_policy_without_normaliser() {
    exported_policy_matches_the_trainer("sac", SAC_RUN, false);
}

/// gSDE changes only the exploration: the export is the deterministic tanh(μ(s)) all the same.
#[test]
fn sac_policy_trained_with_sde() {
    let args: Vec<&str> = SAC_RUN.iter().copied().chain(["--set", "sac.use_sde=true"]).collect();
    exported_policy_matches_the_trainer("sac-sde", &args, false);
}

#[test]
#[ignore = "needs a Python with onnxruntime and numpy (SWARMRL_PYTHON)"]
fn sac_policy_without_normaliser_in_onnxruntime() {
    exported_policy_matches_the_trainer("sac-ort", SAC_RUN, true);
}

#[test]
fn ppo_policy_with_normaliser() {
    exported_policy_matches_the_trainer("ppo", PPO_RUN, false);
}

/// A PPO policy with SB3's clipped Gaussian exports Clip(−1, 1) where the others have tanh.
#[test]
fn ppo_policy_with_the_clip_squash() {
    let args: Vec<&str> = PPO_RUN.iter().copied().chain(["--set", "ppo.squash=clip"]).collect();
    exported_policy_matches_the_trainer("ppo-clip", &args, false);
}

#[test]
#[ignore = "needs a Python with onnxruntime and numpy (SWARMRL_PYTHON)"]
fn ppo_policy_with_the_clip_squash_in_onnxruntime() {
    let args: Vec<&str> = PPO_RUN.iter().copied().chain(["--set", "ppo.squash=clip"]).collect();
    exported_policy_matches_the_trainer("ppo-clip-ort", &args, true);
}

#[test]
#[ignore = "needs a Python with onnxruntime and numpy (SWARMRL_PYTHON)"]
fn ppo_policy_with_normaliser_in_onnxruntime() {
    exported_policy_matches_the_trainer("ppo-ort", PPO_RUN, true);
}
