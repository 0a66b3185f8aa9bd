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
mod recorder;
mod timing;

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use super::check::Region;
use super::{
    AdamStep, Backend, BackendKind, Bellman, BellmanNext, Columns, Gae, Linear, PpoPolicyLoss,
    PpoValueLoss, RngKey, TanhGaussian, View,
};
use crate::error::{Error, Result};
use kernels::{Kernel, RlParams};
use pipelines::Pipeline;
use recorder::Recording;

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

    fn resident_env<'a>(
        &'a self,
        name: &str,
        num_envs: usize,
        seed: u64,
    ) -> Result<Option<Box<dyn crate::env::DeviceEnv<Self> + 'a>>> {
        Ok(match name {
            "pendulum" => {
                Some(Box::new(crate::env::pendulum_gpu::PendulumGpu::new(self, num_envs, seed)?))
            }
            _ => None,
        })
    }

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

    fn linear_forward(
        &self,
        l: Linear,
        x: View<GpuBuffer>,
        w: View<GpuBuffer>,
        b: View<GpuBuffer>,
        y: View<GpuBuffer>,
    ) -> Result<()> {
        dense::linear_forward(self, l, x, w, b, y)
    }

    fn linear_backward(
        &self,
        l: Linear,
        x: View<GpuBuffer>,
        w: View<GpuBuffer>,
        y: View<GpuBuffer>,
        dy: View<GpuBuffer>,
        dx: Option<View<GpuBuffer>>,
        grads: Option<(View<GpuBuffer>, View<GpuBuffer>)>,
        accumulate: bool,
    ) -> Result<()> {
        dense::linear_backward(self, l, x, w, y, dy, dx, grads, accumulate)
    }

    fn column_sums(
        &self,
        x: View<GpuBuffer>,
        rows: usize,
        cols: usize,
        scale: f32,
        out: View<GpuBuffer>,
    ) -> Result<()> {
        dense::column_sums(self, x, rows, cols, scale, out)
    }

    fn sum_squares(&self, x: View<GpuBuffer>, out: View<GpuBuffer>) -> Result<()> {
        dense::sum_squares(self, x, out)
    }

    fn adam(
        &self,
        s: AdamStep,
        params: View<GpuBuffer>,
        grads: View<GpuBuffer>,
        m: View<GpuBuffer>,
        v: View<GpuBuffer>,
        grad_sumsq: Option<View<GpuBuffer>>,
        lr: Option<View<GpuBuffer>>,
    ) -> Result<()> {
        optim::adam(self, s, params, grads, m, v, grad_sumsq, lr)
    }

    fn polyak(&self, tau: f32, source: View<GpuBuffer>, target: View<GpuBuffer>) -> Result<()> {
        optim::polyak(self, tau, source, target)
    }

    fn mse(
        &self,
        pred: View<GpuBuffer>,
        target: View<GpuBuffer>,
        scale: f32,
        grad: View<GpuBuffer>,
        loss: View<GpuBuffer>,
    ) -> Result<()> {
        dense::mse(self, pred, target, scale, grad, loss)
    }

    fn clamp(&self, x: View<GpuBuffer>, lo: f32, hi: f32) -> Result<()> {
        offpolicy::clamp(self, x, lo, hi)
    }

    fn tanh_gaussian_sample(
        &self,
        d: TanhGaussian,
        mean_log_std: View<GpuBuffer>,
        action: View<GpuBuffer>,
        log_prob: View<GpuBuffer>,
        noise: View<GpuBuffer>,
    ) -> Result<()> {
        policy::tanh_gaussian_sample(self, d, mean_log_std, action, log_prob, noise)
    }

    fn gather_rows(
        &self,
        key: RngKey,
        filled: usize,
        cols: usize,
        src: View<GpuBuffer>,
        rows: usize,
        dst: View<GpuBuffer>,
    ) -> Result<()> {
        offpolicy::gather_rows(self, key, filled, cols, src, rows, dst)
    }

    fn copy_cols(&self, c: Columns, src: View<GpuBuffer>, dst: View<GpuBuffer>) -> Result<()> {
        offpolicy::copy_cols(self, c, src, dst)
    }

    fn bellman_target(
        &self,
        b: Bellman,
        reward: View<GpuBuffer>,
        terminated: View<GpuBuffer>,
        next: BellmanNext<GpuBuffer>,
        target: View<GpuBuffer>,
    ) -> Result<()> {
        offpolicy::bellman_target(self, b, reward, terminated, next, target)
    }

    fn min_q_grad(
        &self,
        scale: f32,
        q1: View<GpuBuffer>,
        q2: Option<View<GpuBuffer>>,
        g1: View<GpuBuffer>,
        g2: Option<View<GpuBuffer>>,
    ) -> Result<()> {
        offpolicy::min_q_grad(self, scale, q1, q2, g1, g2)
    }

    fn affine(&self, a: f32, b: f32, x: View<GpuBuffer>, y: View<GpuBuffer>) -> Result<()> {
        offpolicy::affine(self, a, b, x, y)
    }

    fn add_noise(
        &self,
        key: RngKey,
        sigma: f32,
        noise_clip: f32,
        lo: f32,
        hi: f32,
        x: View<GpuBuffer>,
    ) -> Result<()> {
        offpolicy::add_noise(self, key, sigma, noise_clip, lo, hi, x)
    }

    fn fill_exp(&self, scale: f32, x: View<GpuBuffer>, y: View<GpuBuffer>) -> Result<()> {
        offpolicy::fill_exp(self, scale, x, y)
    }

    fn scalar_stats(&self, x: View<GpuBuffer>, acc: View<GpuBuffer>) -> Result<()> {
        offpolicy::scalar_stats(self, x, acc)
    }

    fn tanh_gaussian_backward(
        &self,
        d: TanhGaussian,
        mean_log_std: View<GpuBuffer>,
        noise: View<GpuBuffer>,
        action: View<GpuBuffer>,
        d_action: View<GpuBuffer>,
        d_log_prob: View<GpuBuffer>,
        d_mean_log_std: View<GpuBuffer>,
    ) -> Result<()> {
        policy::tanh_gaussian_backward(
            self,
            d,
            mean_log_std,
            noise,
            action,
            d_action,
            d_log_prob,
            d_mean_log_std,
        )
    }

    fn gather_index(
        &self,
        cols: usize,
        idx: View<GpuBuffer>,
        src: View<GpuBuffer>,
        dst: View<GpuBuffer>,
    ) -> Result<()> {
        ppo::gather_index(self, cols, idx, src, dst)
    }

    fn standardize(&self, x: View<GpuBuffer>) -> Result<()> {
        ppo::standardize(self, x)
    }

    fn gae(
        &self,
        g: Gae,
        reward: View<GpuBuffer>,
        value: View<GpuBuffer>,
        done: View<GpuBuffer>,
        last_value: View<GpuBuffer>,
        adv: View<GpuBuffer>,
        ret: View<GpuBuffer>,
    ) -> Result<()> {
        ppo::gae(self, g, reward, value, done, last_value, adv, ret)
    }

    fn ppo_policy_loss(
        &self,
        p: PpoPolicyLoss,
        heads: View<GpuBuffer>,
        old_heads: View<GpuBuffer>,
        noise: View<GpuBuffer>,
        adv: View<GpuBuffer>,
        grad: View<GpuBuffer>,
        stats: View<GpuBuffer>,
    ) -> Result<()> {
        ppo::ppo_policy_loss(self, p, heads, old_heads, noise, adv, grad, stats)
    }

    fn ppo_value_loss(
        &self,
        p: PpoValueLoss,
        value: View<GpuBuffer>,
        ret: View<GpuBuffer>,
        old_value: View<GpuBuffer>,
        grad: View<GpuBuffer>,
        loss: View<GpuBuffer>,
    ) -> Result<()> {
        ppo::ppo_value_loss(self, p, value, ret, old_value, grad, loss)
    }

    fn bootstrap_reward(
        &self,
        gamma: f32,
        reward: View<GpuBuffer>,
        terminated: View<GpuBuffer>,
        truncated: View<GpuBuffer>,
        final_value: View<GpuBuffer>,
        out_reward: View<GpuBuffer>,
        out_done: View<GpuBuffer>,
    ) -> Result<()> {
        ppo::bootstrap_reward(
            self,
            gamma,
            reward,
            terminated,
            truncated,
            final_value,
            out_reward,
            out_done,
        )
    }

    fn moments_update(
        &self,
        rows: usize,
        cols: usize,
        x: View<GpuBuffer>,
        state: View<GpuBuffer>,
    ) -> Result<()> {
        ppo::moments_update(self, rows, cols, x, state)
    }

    fn normalize_rows(
        &self,
        cols: usize,
        clip: f32,
        state: View<GpuBuffer>,
        x: View<GpuBuffer>,
        y: View<GpuBuffer>,
    ) -> Result<()> {
        ppo::normalize_rows(self, cols, clip, state, x, y)
    }

    fn kl_adapt(&self, target: f32, kl: View<GpuBuffer>, lr: View<GpuBuffer>) -> Result<()> {
        ppo::kl_adapt(self, target, kl, lr)
    }
}
