//! safetensors interop with PyTorch: a file swarmrl writes loads with
//! `safetensors.torch.load_file` as an `nn.Sequential` state dict and computes the same forward
//! pass, and a file PyTorch writes reads back here. Needs a Python with `torch` and
//! `safetensors` (`$SWARMRL_PYTHON`, else `python3`), so both tests are `#[ignore]`d: run them
//! with `cargo test -- --include-ignored`, as `.ci/run` does.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use swarmrl::train::{read_safetensors, write_safetensors, NamedTensor};

mod common;

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/py/safetensors_torch.py");

fn python() -> PathBuf {
    common::python_with(&["torch", "safetensors"])
}

/// A fresh directory, removed when the returned guard drops.
fn scratch(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("swarmrl-export-{name}-")).tempdir().unwrap()
}

/// Linear(3, 4) -> Tanh -> Linear(4, 2) with distinct, exactly representable weights.
fn mlp() -> Vec<NamedTensor> {
    let values = |n: usize, scale: f32, shift: f32| {
        (0..n).map(|i| (i as f32 - shift) * scale).collect::<Vec<_>>()
    };
    vec![
        ("0.weight".into(), vec![4, 3], values(12, 0.125, 6.0)),
        ("0.bias".into(), vec![4], values(4, 0.5, 1.5)),
        ("2.weight".into(), vec![2, 4], values(8, -0.25, 3.0)),
        ("2.bias".into(), vec![2], vec![0.75, -1.0]),
    ]
}

/// `y = W2 tanh(W1 x + b1) + b2` for each row of `x`, in f64.
fn forward(tensors: &[NamedTensor], x: &[[f32; 3]]) -> Vec<Vec<f64>> {
    let get = |name: &str| &tensors.iter().find(|t| t.0 == name).unwrap().2;
    let (w1, b1, w2, b2) = (get("0.weight"), get("0.bias"), get("2.weight"), get("2.bias"));
    x.iter()
        .map(|x| {
            let h: Vec<f64> = (0..4)
                .map(|j| {
                    (b1[j] as f64 + (0..3).map(|k| w1[j * 3 + k] as f64 * x[k] as f64).sum::<f64>())
                        .tanh()
                })
                .collect();
            (0..2)
                .map(|i| b2[i] as f64 + (0..4).map(|j| w2[i * 4 + j] as f64 * h[j]).sum::<f64>())
                .collect()
        })
        .collect()
}

fn run(python: &Path, args: &[&str]) {
    let out = Command::new(python).arg(SCRIPT).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "python {args:?} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
#[ignore = "needs a Python with torch and safetensors (SWARMRL_PYTHON)"]
fn torch_loads_our_file_as_a_sequential_state_dict() {
    let python = python();
    let tmp = scratch("to-torch");
    let dir = tmp.path();
    let tensors = mlp();
    let metadata = BTreeMap::from([
        ("format".to_string(), "pt".to_string()),
        ("env".into(), "pendulum".into()),
    ]);
    let file = dir.join("actor.safetensors");
    write_safetensors(&file, &tensors, &metadata).unwrap();

    let input = [[0.5f32, -1.0, 2.0], [0.0, 0.25, -0.75]];
    let expected = serde_json::json!({
        "tensors": tensors.iter().map(|(n, _, v)| (n.clone(), v.clone())).collect::<BTreeMap<_, _>>(),
        "input": input,
        "output": forward(&tensors, &input),
        "metadata": metadata,
    });
    let expected_file = dir.join("expected.json");
    std::fs::write(&expected_file, expected.to_string()).unwrap();
    run(&python, &["check", file.to_str().unwrap(), expected_file.to_str().unwrap()]);
}

#[test]
#[ignore = "needs a Python with torch and safetensors (SWARMRL_PYTHON)"]
fn we_read_a_file_torch_wrote() {
    let python = python();
    let tmp = scratch("from-torch");
    let dir = tmp.path();
    let file = dir.join("torch.safetensors");
    run(&python, &["write", file.to_str().unwrap()]);
    let (tensors, metadata) = read_safetensors(&file).unwrap();
    assert_eq!(metadata.get("writer").map(String::as_str), Some("torch"));
    assert_eq!(metadata.get("layers").map(String::as_str), Some("3-4-2"));
    // The script sets parameter i (in nn.Module order) to arange(n) * 0.25 - i.
    let order = ["0.weight", "0.bias", "2.weight", "2.bias"];
    let shapes = [vec![4, 3], vec![4], vec![2, 4], vec![2]];
    assert_eq!(tensors.len(), 4);
    for (i, (name, shape)) in order.iter().zip(&shapes).enumerate() {
        let (_, got_shape, values) = tensors.iter().find(|t| t.0 == *name).unwrap();
        assert_eq!(got_shape, shape, "{name}");
        let want: Vec<f32> = (0..values.len()).map(|k| k as f32 * 0.25 - i as f32).collect();
        assert_eq!(values, &want, "{name}");
    }
}
