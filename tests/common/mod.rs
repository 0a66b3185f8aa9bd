//! Shared by the test suites: one suite, instantiated per backend, and scratch directories.
#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::OnceLock;

use swarmrl::backend::{CpuBackend, GpuBackend};
use swarmrl::rng::{self, Stream};

/// The GPU backend shared by all tests of a binary, or `None` (which fails the test instead
/// when `SWARMRL_REQUIRE_GPU=1`, as CI sets it).
pub fn gpu() -> Option<&'static GpuBackend> {
    static GPU: OnceLock<Option<GpuBackend>> = OnceLock::new();
    let g = GPU.get_or_init(|| match swarmrl::backend::device::open_gpu() {
        Ok(g) => g,
        Err(e) => {
            eprintln!("GPU backend unavailable: {e}");
            None
        }
    });
    if g.is_none() && std::env::var("SWARMRL_REQUIRE_GPU").as_deref() == Ok("1") {
        panic!("SWARMRL_REQUIRE_GPU=1 but no GPU adapter could be opened");
    }
    if g.is_none() {
        eprintln!("skipping: no GPU adapter (set SWARMRL_REQUIRE_GPU=1 to fail instead)");
    }
    g.as_ref()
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
            $( #[test] fn $name() { if let Some(be) = $crate::common::gpu() { super::$name(be); } } )*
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

/// A fresh directory for one test, `swarmrl-<suite>-<name>-<pid>` under the system temp dir,
/// removed on drop. The suite is the test crate's name, so tests of different suites never meet.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(name: &str) -> Scratch {
        let suite = env!("CARGO_CRATE_NAME");
        let dir =
            std::env::temp_dir().join(format!("swarmrl-{suite}-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }

    /// `name` inside the directory.
    pub fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
