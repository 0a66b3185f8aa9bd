//! Shared by the test suites: one suite, instantiated per backend, and scratch directories.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use swarmrl::backend::{CpuBackend, GpuBackend};
use swarmrl::rng::{self, Stream};

/// The GPU backend shared by all tests of a binary. Panics when no adapter opens: a test that
/// needs one is `#[ignore = "needs a GPU adapter ..."]`, so it runs only when asked for
/// (`cargo test -- --include-ignored`), and then fails rather than passes unchecked.
pub fn gpu() -> &'static GpuBackend {
    static GPU: OnceLock<Option<GpuBackend>> = OnceLock::new();
    let g = GPU.get_or_init(|| match swarmrl::backend::device::open_gpu() {
        Ok(g) => g,
        Err(e) => {
            eprintln!("GPU backend unavailable: {e}");
            None
        }
    });
    g.as_ref().expect(
        "this test needs a GPU adapter and none opens (without a GPU, Mesa's lavapipe serves: \
         apt-get install mesa-vulkan-drivers libvulkan1)",
    )
}

/// `$SWARMRL_PYTHON`, else `python3`, checked to import every one of `modules`. Panics naming
/// the missing module: a test that needs a Python is `#[ignore = "needs a Python with ..."]`,
/// so it runs only when asked for, and then fails rather than passes unchecked.
pub fn python_with(modules: &[&str]) -> PathBuf {
    let python =
        std::env::var_os("SWARMRL_PYTHON").map(PathBuf::from).unwrap_or_else(|| "python3".into());
    let import = format!("import {}", modules.join(", "));
    let why = match Command::new(&python).args(["-c", &import]).output() {
        Ok(out) if out.status.success() => return python,
        Ok(out) => String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("").to_string(),
        Err(e) => e.to_string(),
    };
    panic!(
        "this test needs a Python that can `{import}`; {} cannot ({why}). Set SWARMRL_PYTHON to \
         one (.ci/run builds a venv with every module the tests use)",
        python.display()
    )
}

pub fn cpu() -> CpuBackend {
    CpuBackend::new()
}

/// Runs each listed generic test `fn name<B: Backend>(be: &B)` once per backend.
#[macro_export]
macro_rules! backend_suite {
    ($($name:ident),* $(,)?) => {
        mod cpu {
            $( #[test] fn $name() { super::$name(&$crate::common::cpu()); } )*
        }
        mod gpu {
            $(
                #[test]
                #[ignore = "needs a GPU adapter (lavapipe will do)"]
                fn $name() { super::$name($crate::common::gpu()); }
            )*
        }
    };
}

/// Fresh uniform values in [lo, hi), keyed by a test-local tag so each call site differs.
pub fn rand_vec(n: usize, lo: f32, hi: f32, tag: u32) -> Vec<f32> {
    let mut s = Stream::new(0x5eed ^ tag as u64, rng::stream::TEST + tag);
    (0..n).map(|_| s.uniform(lo, hi)).collect()
}

/// |a − b| ≤ tol · max(1, |b|) elementwise, with a message naming the first failure; also
/// asserts the reference is not trivially zero, so a zeroed buffer cannot pass.
pub fn assert_close(what: &str, got: &[f32], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let nonzero = want.iter().filter(|v| v.abs() > 1e-6).count();
    assert!(want.is_empty() || nonzero * 2 >= want.len().min(4), "{what}: reference is trivial");
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let err = (g as f64 - w).abs();
        assert!(
            err <= tol * w.abs().max(1.0) && g.is_finite(),
            "{what}[{i}]: got {g}, want {w} (err {err:.3e})"
        );
    }
}

pub fn to_f64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

/// A fresh directory for one test, `swarmrl-<suite>-<name>-<random>` under the system temp dir,
/// removed on drop. The suite is the test crate's name, so a leftover directory names its test.
pub struct Scratch(tempfile::TempDir);

impl Scratch {
    pub fn new(name: &str) -> Scratch {
        let prefix = format!("swarmrl-{}-{name}-", env!("CARGO_CRATE_NAME"));
        Scratch(
            tempfile::Builder::new().prefix(&prefix).tempdir().expect("the temp dir is writable"),
        )
    }

    /// The directory itself.
    pub fn dir(&self) -> &Path {
        self.0.path()
    }

    /// `name` inside the directory.
    pub fn path(&self, name: &str) -> PathBuf {
        self.0.path().join(name)
    }
}

/// Runs the torch generator `script` (it prints its fixture with the argument `-`) and compares
/// what it prints with the `committed` fixture, `name`, as [`assert_same_fixture`] does.
pub fn assert_generator_prints(script: &str, committed: &str, name: &str) {
    let py = python_with(&["torch", "numpy"]);
    let out = Command::new(py)
        .args([script, "-"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{script}: {}", String::from_utf8_lossy(&out.stderr));
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let committed: serde_json::Value = serde_json::from_str(committed).unwrap();
    assert_same_fixture(&printed, &committed, name);
}

/// A fixture `printed` by its generator against the `committed` one: the same keys, strings,
/// shapes and inputs, and every number within `1e-12 · max(1, |x|)`. Torch's float64 results
/// move in the last bits with the BLAS kernels of the machine that runs it (MKL takes other
/// summation orders on AVX2 than on AVX-512), so equality to the bit would test the machine; a
/// hand edit, or a generator that changed what it computes, moves a value by far more.
fn assert_same_fixture(printed: &serde_json::Value, committed: &serde_json::Value, name: &str) {
    use serde_json::Value;
    fn walk(a: &Value, b: &Value, at: &str, name: &str) {
        match (a, b) {
            (Value::Object(x), Value::Object(y)) => {
                let (mut kx, mut ky): (Vec<_>, Vec<_>) = (x.keys().collect(), y.keys().collect());
                kx.sort();
                ky.sort();
                assert_eq!(kx, ky, "{name}{at}: keys differ; regenerate the fixture");
                for k in kx {
                    walk(&x[k], &y[k], &format!("{at}.{k}"), name);
                }
            }
            (Value::Array(x), Value::Array(y)) => {
                assert_eq!(x.len(), y.len(), "{name}{at}: lengths differ; regenerate the fixture");
                for (i, (u, v)) in x.iter().zip(y).enumerate() {
                    walk(u, v, &format!("{at}[{i}]"), name);
                }
            }
            (Value::Number(x), Value::Number(y)) => {
                let (u, v) = (x.as_f64().unwrap(), y.as_f64().unwrap());
                assert!(
                    (u - v).abs() <= 1e-12 * v.abs().max(1.0),
                    "{name}{at}: printed {u}, committed {v}; regenerate the fixture"
                );
            }
            _ => assert_eq!(a, b, "{name}{at}: regenerate the fixture"),
        }
    }
    walk(printed, committed, "", name);
}

/// A committed fixture's numbers: a JSON array as f64s (a scalar as one), for the suites that
/// check against generated oracles.
pub fn f64s(v: &serde_json::Value) -> Vec<f64> {
    match v {
        serde_json::Value::Array(a) => {
            a.iter().map(|x| x.as_f64().expect("fixture arrays hold numbers")).collect()
        }
        x => vec![x.as_f64().expect("fixture scalars are numbers")],
    }
}

/// [`f64s`] rounded to f32.
pub fn f32s(v: &serde_json::Value) -> Vec<f32> {
    f64s(v).into_iter().map(|x| x as f32).collect()
}
