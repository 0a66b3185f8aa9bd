//! The wgpu backend. One long-lived context holds the device, queue and every pipeline, built
//! once at start; bind groups are cached by (kernel, buffers). Each op appends a dispatch to one
//! command encoder; its scalar parameters go into one uniform arena addressed by dynamic offset,
//! uploaded with a single write at submit, so a whole training step is one submission and the
//! hot loop reads nothing back.

mod buffers;
mod dense;
pub mod kernels;
mod offpolicy;
mod optim;
mod pipelines;
mod policy;
mod ppo;
mod program;
mod recorder;
mod timing;

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use super::check::Region;
use super::{
    AdamBuffers, AdamStep, Backend, BackendKind, Bellman, BellmanNext, ClippedNoise, Columns, Gae,
    KlRule, LayerNorm, LayerNormBackward, Linear, LinearBackward, PpoPolicyLoss, PpoValueLoss,
    ReplayDraw, RngKey, Sde, Squash, TanhGaussian, View,
};
use crate::error::{Error, Result};
use kernels::{Kernel, RlParams};
use pipelines::Pipeline;
use recorder::Recording;

pub use program::{Access, Program};

/// The largest workgroup count in one dimension that every adapter accepts.
const MAX_GROUPS: u32 = 65535;

pub struct GpuBuffer {
    id: u64,
    buf: Arc<wgpu::Buffer>,
    len: usize,
}

impl GpuBuffer {
    pub fn raw(&self) -> &wgpu::Buffer {
        &self.buf
    }
    /// A second handle to the same buffer.
    pub(crate) fn clone_handle(&self) -> GpuBuffer {
        GpuBuffer { id: self.id, buf: self.buf.clone(), len: self.len }
    }
}

impl Region for GpuBuffer {
    fn buffer_id(&self) -> u64 {
        self.id
    }
    fn elements(&self) -> usize {
        self.len
    }
}

pub struct GpuBackend {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    pipelines: HashMap<Kernel, Pipeline>,
    params: wgpu::Buffer,
    param_stride: u64,
    max_binding: u64,
    rec: Mutex<Recording>,
    error: Arc<Mutex<Option<String>>>,
    next_id: AtomicU64,
    /// `SWARMRL_INJECT_GPU_LOSS=N`: report the device lost at the N-th submission, through the
    /// same path as a real loss, so the tests can check that a run stops cleanly and resumes.
    inject_loss_at: Option<u64>,
    /// Reads back to the host since start: the tests check that an on-device PPO iteration
    /// makes one.
    reads: AtomicU64,
}

/// Splits a workgroup count over x and y when it exceeds the per-dimension limit; kernels
/// rebuild the linear index from `num_workgroups`.
fn grid(groups: u32) -> (u32, u32) {
    if groups <= MAX_GROUPS {
        (groups.max(1), 1)
    } else {
        (MAX_GROUPS, groups.div_ceil(MAX_GROUPS))
    }
}

fn groups_for(n: usize, per_group: u32) -> Result<u32> {
    let g = (n as u64).div_ceil(per_group as u64);
    u32::try_from(g).map_err(|_| Error::shape("dispatch", format!("{n} elements is too many")))
}

fn u32_of(what: &'static str, v: usize) -> Result<u32> {
    u32::try_from(v)
        .map_err(|_| Error::shape(what, format!("{v} exceeds the GPU's 32-bit indexing")))
}

/// A view's offset as the shaders take it; its op's check has already bounded the view.
fn off(op: &'static str, v: View<GpuBuffer>) -> Result<u32> {
    u32_of(op, v.off)
}

fn keyed(key: RngKey) -> RlParams {
    RlParams {
        seed_lo: key.seed as u32,
        seed_hi: (key.seed >> 32) as u32,
        stream: key.stream,
        counter: key.counter,
        ..Default::default()
    }
}

impl GpuBackend {
    /// Reads back to the host since start.
    pub fn read_backs(&self) -> u64 {
        self.reads.load(Ordering::Relaxed)
    }

    /// The largest buffer one binding may hold, in bytes.
    pub fn max_binding_bytes(&self) -> u64 {
        self.max_binding
    }

    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// (dispatches recorded, submissions made) since start, for benchmarks and tests.
    pub fn counters(&self) -> (u64, u64) {
        let r = self.lock();
        (r.dispatches, r.submissions)
    }

    fn lock(&self) -> MutexGuard<'_, Recording> {
        self.rec.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn check_error(&self) -> Result<()> {
        match self.error.lock().unwrap_or_else(|p| p.into_inner()).take() {
            Some(e) => Err(Error::Gpu(e)),
            None => Ok(()),
        }
    }

    fn new_buffer(&self, len: usize) -> Result<GpuBuffer> {
        // Bindings must be non-empty, so even an empty buffer holds a few elements.
        let bytes = (len.max(4) * 4) as u64;
        if bytes > self.max_binding {
            return Err(Error::shape(
                "alloc",
                format!(
                    "{len} elements exceed the adapter's largest binding of {} bytes",
                    self.max_binding
                ),
            ));
        }
        let buf = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: bytes,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(GpuBuffer { id: self.next_id.fetch_add(1, Ordering::Relaxed), buf: Arc::new(buf), len })
    }
}

/// The trait's methods, each the op of the same name in its family's file.
impl Backend for GpuBackend {
    type Buffer = GpuBuffer;

    fn kind(&self) -> BackendKind {
        BackendKind::Gpu
    }

    fn describe(&self) -> String {
        format!(
            "gpu: {} ({:?}, {:?}, driver {})",
            self.info.name, self.info.backend, self.info.device_type, self.info.driver
        )
    }

    fn zeros(&self, len: usize) -> Result<GpuBuffer> {
        // wgpu zero-initialises new buffers.
        self.new_buffer(len)
    }

    fn upload(&self, data: &[f32]) -> Result<GpuBuffer> {
        let b = self.new_buffer(data.len())?;
        self.write(View::new(&b, 0, data.len()), data)?;
        Ok(b)
    }

    fn len(&self, buf: &GpuBuffer) -> usize {
        buf.len
    }

    fn write(&self, dst: View<GpuBuffer>, data: &[f32]) -> Result<()> {
        buffers::write(self, dst, data)
    }

    fn read(&self, src: View<GpuBuffer>) -> Result<Vec<f32>> {
        buffers::read(self, src)
    }

    fn copy(&self, src: View<GpuBuffer>, dst: View<GpuBuffer>) -> Result<()> {
        buffers::copy(self, src, dst)
    }

    fn fill(&self, dst: View<GpuBuffer>, value: f32) -> Result<()> {
        buffers::fill(self, dst, value)
    }

    fn flush(&self) -> Result<()> {
        let mut rec = self.lock();
        self.submit_locked(&mut rec)
    }

    backend_ops!(forward_ops!(gpu));
}
