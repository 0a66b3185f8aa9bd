//! The CPU backend: the oracle every GPU kernel is tested against, and fast in its own right.
//! Matrix products go through the `gemm` crate (0.19 with its `x86-v4` AVX-512 kernels), which
//! takes arbitrary strides, so the transposes of the backward pass cost nothing. Measured
//! against `matrixmultiply` 0.3 on the 2-core AVX-512 reference machine, one thread each: 165 vs
//! 134 GFLOP/s at 256³, 38 vs 4.3 for a 256×256 matrix-vector product (a critic's output layer),
//! 156 vs 113 for PPO's 2048×64×64; with both threads at 4096×1024², 245 against 113 for one. Elementwise work splits over rayon when large.
//!
//! Results are a pure function of the inputs on one machine: no op reduces in a
//! thread-dependent order, so reruns with the same seed are bitwise identical. (The GEMM's
//! blocking follows the CPU's caches and instruction set, so another machine may round
//! differently: a checkpoint resumes bitwise on the machine that wrote it.)

mod dense;
mod gemm;
mod offpolicy;
mod optim;
mod policy;
mod ppo;
mod simd;

use std::cell::UnsafeCell;
use std::sync::Arc;

use super::check::{self, Region};
use super::{
    AdamBuffers, AdamStep, Backend, BackendKind, Bellman, BellmanNext, ClippedNoise, Columns, Gae,
    KlRule, LayerNorm, LayerNormBackward, Linear, LinearBackward, PpoPolicyLoss, PpoValueLoss,
    ReplayDraw, Sde, Squash, TanhGaussian, View,
};
use crate::error::{Error, Result};

/// Below this many elements, elementwise loops stay on one thread: a 2048×64 activation is
/// cheaper to sweep on one core than to split.
const PAR_MIN: usize = 1 << 17;

/// A host buffer with GPU-like aliasing rules: ops get raw access, and each op checks that its
/// output views do not overlap its other views before touching memory.
pub struct CpuBuffer(Arc<Storage>);

struct Storage(UnsafeCell<Vec<f32>>);
// SAFETY: access goes only through ops that check their views for overlap first; concurrent ops
// on the same buffer from different threads are the caller's responsibility, as on a GPU queue.
unsafe impl Sync for Storage {}
unsafe impl Send for Storage {}

impl CpuBuffer {
    fn ptr(&self) -> *mut f32 {
        unsafe { (*self.0 .0.get()).as_mut_ptr() }
    }
    fn len(&self) -> usize {
        unsafe { (*self.0 .0.get()).len() }
    }
    fn id(&self) -> usize {
        Arc::as_ptr(&self.0) as usize
    }
}

impl Region for CpuBuffer {
    fn buffer_id(&self) -> u64 {
        self.id() as u64
    }
    fn elements(&self) -> usize {
        self.len()
    }
}

pub struct CpuBackend {
    threads: usize,
}

impl Default for CpuBackend {
    fn default() -> Self {
        Self::new()
    }
}

/// Makes the calling thread one of rayon's workers, and the pool's size the machine's cores.
/// Call it first thing on the thread that drives training (the binary, the benches and the
/// examples do). The algorithms run independent work (twin critics, PPO's policy and value
/// updates) through [`super::join`]; from a thread outside the pool each join is injected
/// into it and the caller sleeps on a latch, three thread wake-ups per join. Measured on the
/// 2-core reference machine: PPO's update (320 minibatch joins) went from 161 to 140 ms an
/// iteration, and a 3000-step SAC run (2000 updates) from 13.5 to 11.2 s. Later calls, or a
/// pool already built, leave things as they are.
pub fn init_thread_pool() {
    let _ = rayon::ThreadPoolBuilder::new().use_current_thread().build_global();
}

impl CpuBackend {
    pub fn new() -> Self {
        CpuBackend { threads: rayon::current_num_threads() }
    }
}

/// A view whose bounds and overlaps its op has checked (`backend::check`), ready to be turned
/// into a slice.
struct Raw {
    ptr: *mut f32,
    off: usize,
    len: usize,
}

// SAFETY: a Raw is a view that ops turn into slices only after `backend::check` has verified its
// bounds and that no output aliases another view of the call; sharing it between the two halves
// of a join is then no different from sharing the slices.
unsafe impl Sync for Raw {}

impl Raw {
    /// A view its op's check has passed.
    fn new(v: View<CpuBuffer>) -> Raw {
        Raw { ptr: v.buf.ptr(), off: v.off, len: v.len }
    }
    /// SAFETY: the op's check has verified that no mutable view aliases this one.
    unsafe fn slice<'a>(&self) -> &'a [f32] {
        std::slice::from_raw_parts(self.at(), self.len)
    }
    /// The view's first element, through `&self` so that closures capture the whole view.
    unsafe fn at(&self) -> *mut f32 {
        self.ptr.add(self.off)
    }
    unsafe fn slice_mut<'a>(&self) -> &'a mut [f32] {
        std::slice::from_raw_parts_mut(self.at(), self.len)
    }
}

/// The trait's methods, each the op of the same name in its family's file.
impl Backend for CpuBackend {
    type Buffer = CpuBuffer;

    fn kind(&self) -> BackendKind {
        BackendKind::Cpu
    }

    fn describe(&self) -> String {
        format!("cpu ({} threads, gemm sgemm on rayon)", self.threads)
    }

    fn zeros(&self, len: usize) -> Result<CpuBuffer> {
        // A size the host cannot hold is an error, not an abort.
        let mut v = Vec::new();
        v.try_reserve_exact(len)
            .map_err(|_| Error::shape("alloc", format!("{len} floats exceed the host's memory")))?;
        v.resize(len, 0.0);
        Ok(CpuBuffer(Arc::new(Storage(UnsafeCell::new(v)))))
    }

    fn upload(&self, data: &[f32]) -> Result<CpuBuffer> {
        Ok(CpuBuffer(Arc::new(Storage(UnsafeCell::new(data.to_vec())))))
    }

    fn len(&self, buf: &CpuBuffer) -> usize {
        buf.len()
    }

    fn write(&self, dst: View<CpuBuffer>, data: &[f32]) -> Result<()> {
        check::write(dst, data.len())?;
        unsafe { Raw::new(dst).slice_mut() }.copy_from_slice(data);
        Ok(())
    }

    fn read(&self, src: View<CpuBuffer>) -> Result<Vec<f32>> {
        check::read(src)?;
        Ok(unsafe { Raw::new(src).slice() }.to_vec())
    }

    fn copy(&self, src: View<CpuBuffer>, dst: View<CpuBuffer>) -> Result<()> {
        check::copy(src, dst)?;
        unsafe { Raw::new(dst).slice_mut().copy_from_slice(Raw::new(src).slice()) };
        Ok(())
    }

    fn fill(&self, dst: View<CpuBuffer>, value: f32) -> Result<()> {
        check::fill(dst)?;
        unsafe { Raw::new(dst).slice_mut() }.fill(value);
        Ok(())
    }

    fn flush(&self) -> Result<()> {
        Ok(())
    }

    backend_ops!(forward_ops!(cpu));
}
