//! The wgpu backend. One long-lived context holds the device, queue and every pipeline, built
//! once at start; bind groups are cached by (kernel, buffers). Each op appends a dispatch to one
//! command encoder; its scalar parameters go into one uniform arena addressed by dynamic offset,
//! uploaded with a single write at submit, so a whole training step is one submission and the
//! hot loop reads nothing back.

pub mod kernels;

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use bytemuck::Pod;

use super::check::{check_columns, check_gather, check_view};
use super::{
    AdamStep, Backend, BackendKind, Bellman, Gae, Linear, PpoPolicyLoss, PpoValueLoss, RngKey,
    TanhGaussian, View, KL_LR_MAX, KL_LR_MIN,
};
use crate::error::{Error, Result};
use kernels::*;

/// Uniform slots per submission; a step that records more flushes early.
const PARAM_SLOTS: usize = 4096;
/// Bytes each dispatch's parameter block may use (every block here is ≤ 64 bytes).
const PARAM_BLOCK: u64 = 256;
/// Cached bind groups before the cache is emptied (it keeps dropped buffers alive).
const BIND_GROUP_CACHE_MAX: usize = 4096;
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

struct Pipeline {
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
}

/// Passes that write GPU timestamps into one query set while a timed region is open.
const TIMED_PASSES: u32 = 2048;

struct Timing {
    queries: wgpu::QuerySet,
    /// Passes recorded in the open region.
    passes: u32,
}

#[derive(Default)]
struct Recording {
    timing: Option<Timing>,
    encoder: Option<wgpu::CommandEncoder>,
    params: Vec<u8>,
    bind_groups: HashMap<(Kernel, [u64; 7]), wgpu::BindGroup>,
    scratch: Option<GpuBuffer>,
    staging: Option<wgpu::Buffer>,
    dispatches: u64,
    submissions: u64,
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

impl GpuBackend {
    /// Opens `adapter` and builds every pipeline. A shader that fails to compile is an
    /// `Error::Shader` naming its file.
    pub fn from_adapter(adapter: wgpu::Adapter) -> Result<Self> {
        let info = adapter.get_info();
        let limits = adapter.limits();
        // Timestamps when the adapter has them, for benchmarks; nothing else needs a feature.
        let features = adapter.features() & wgpu::Features::TIMESTAMP_QUERY;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("swarmrl"),
            required_features: features,
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| Error::NoDevice(format!("could not open GPU adapter '{}': {e}", info.name)))?;

        let error = Arc::new(Mutex::new(None::<String>));
        {
            let slot = error.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                let mut s = slot.lock().unwrap_or_else(|p| p.into_inner());
                s.get_or_insert_with(|| e.to_string());
            }));
            let slot = error.clone();
            device.set_device_lost_callback(move |reason, msg| {
                if reason != wgpu::DeviceLostReason::Destroyed {
                    let mut s = slot.lock().unwrap_or_else(|p| p.into_inner());
                    s.get_or_insert_with(|| format!("GPU device lost: {msg}"));
                }
            });
        }

        let mut modules = HashMap::new();
        for file in ShaderFile::ALL {
            modules.insert(file, compile(&device, file.path(), &file.source())?);
        }

        let mut pipelines = HashMap::new();
        for kernel in Kernel::ALL {
            let (file, entry, storage) = kernel.spec();
            let mut entries = vec![wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: true,
                    min_binding_size: None,
                },
                count: None,
            }];
            for b in 1..=storage {
                entries.push(wgpu::BindGroupLayoutEntry {
                    binding: b,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only: false },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                });
            }
            let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
            let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(entry),
                entries: &entries,
            });
            let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(entry),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
            let constants: &[(&str, f64)] =
                if kernel.uses_wg_override() { &[("WG", WORKGROUP as f64)] } else { &[] };
            let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pl),
                module: &modules[&file],
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants,
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            });
            if let Some(e) = pollster::block_on(scope.pop()) {
                return Err(Error::Shader {
                    file: file.path(),
                    why: format!("entry point {entry}: {e}"),
                });
            }
            pipelines.insert(kernel, Pipeline { pipeline, layout });
        }

        let param_stride =
            PARAM_BLOCK.max(device.limits().min_uniform_buffer_offset_alignment as u64);
        let params = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("op parameters"),
            size: param_stride * PARAM_SLOTS as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let max_binding = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        Ok(GpuBackend {
            device,
            queue,
            info,
            pipelines,
            params,
            param_stride,
            max_binding,
            rec: Mutex::new(Recording::default()),
            error,
            next_id: AtomicU64::new(1),
            inject_loss_at: std::env::var("SWARMRL_INJECT_GPU_LOSS")
                .ok()
                .and_then(|v| v.parse().ok()),
            reads: AtomicU64::new(0),
        })
    }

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

    /// Records one dispatch of `kernel` with `params` over `buffers`.
    fn record<P: Pod>(
        &self,
        kernel: Kernel,
        params: &P,
        buffers: &[&GpuBuffer],
        groups: (u32, u32),
    ) -> Result<()> {
        let mut rec = self.lock();
        self.record_locked(&mut rec, kernel, params, buffers, groups)
    }

    fn record_locked<P: Pod>(
        &self,
        rec: &mut Recording,
        kernel: Kernel,
        params: &P,
        buffers: &[&GpuBuffer],
        groups: (u32, u32),
    ) -> Result<()> {
        if rec.params.len() as u64 >= self.param_stride * PARAM_SLOTS as u64 {
            self.submit_locked(rec)?;
        }
        let offset = rec.params.len() as u64;
        let bytes = bytemuck::bytes_of(params);
        rec.params.extend_from_slice(bytes);
        rec.params.resize((offset + self.param_stride) as usize, 0);

        let mut key = [0u64; 7];
        for (k, b) in key.iter_mut().zip(buffers) {
            *k = b.id;
        }
        if rec.bind_groups.len() >= BIND_GROUP_CACHE_MAX {
            rec.bind_groups.clear();
        }
        let pipe = &self.pipelines[&kernel];
        let bind_group = rec.bind_groups.entry((kernel, key)).or_insert_with(|| {
            let mut entries = vec![wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &self.params,
                    offset: 0,
                    size: wgpu::BufferSize::new(PARAM_BLOCK),
                }),
            }];
            for (i, b) in buffers.iter().enumerate() {
                entries.push(wgpu::BindGroupEntry {
                    binding: i as u32 + 1,
                    resource: b.buf.as_entire_binding(),
                });
            }
            self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: None,
                layout: &pipe.layout,
                entries: &entries,
            })
        });
        let bind_group = bind_group.clone();
        // Inside a timed region each pass writes its begin and end timestamps.
        let timed = match &mut rec.timing {
            Some(t) if t.passes < TIMED_PASSES => {
                t.passes += 1;
                Some((t.queries.clone(), t.passes - 1))
            }
            _ => None,
        };
        let encoder = rec.encoder.get_or_insert_with(|| {
            self.device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("step") })
        });
        {
            let timestamp_writes = timed.as_ref().map(|(q, i)| wgpu::ComputePassTimestampWrites {
                query_set: q,
                beginning_of_pass_write_index: Some(2 * i),
                end_of_pass_write_index: Some(2 * i + 1),
            });
            let mut pass = encoder
                .begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes });
            pass.set_pipeline(&pipe.pipeline);
            pass.set_bind_group(0, &bind_group, &[offset as u32]);
            pass.dispatch_workgroups(groups.0, groups.1, 1);
        }
        rec.dispatches += 1;
        Ok(())
    }

    fn submit_locked(&self, rec: &mut Recording) -> Result<()> {
        if let Some(encoder) = rec.encoder.take() {
            if !rec.params.is_empty() {
                self.queue.write_buffer(&self.params, 0, &rec.params);
            }
            self.queue.submit([encoder.finish()]);
            rec.params.clear();
            rec.submissions += 1;
            if self.inject_loss_at == Some(rec.submissions) {
                let mut e = self.error.lock().unwrap_or_else(|p| p.into_inner());
                e.get_or_insert_with(|| {
                    "GPU device lost: injected by SWARMRL_INJECT_GPU_LOSS".into()
                });
            }
        }
        self.check_error()
    }

    /// Whether GPU timestamps are available for [`Self::time_gpu`].
    pub fn has_timestamps(&self) -> bool {
        self.device.features().contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Runs `work` (which records ops) and returns the GPU time its passes took, in seconds,
    /// summed from per-pass timestamps so that submission and gaps between passes are
    /// excluded. `None` without `TIMESTAMP_QUERY`.
    pub fn time_gpu(&self, work: &mut dyn FnMut() -> Result<()>) -> Result<Option<f64>> {
        if !self.has_timestamps() {
            work()?;
            return Ok(None);
        }
        {
            let mut rec = self.lock();
            self.submit_locked(&mut rec)?;
            let queries = self.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("timing"),
                ty: wgpu::QueryType::Timestamp,
                count: 2 * TIMED_PASSES,
            });
            rec.timing = Some(Timing { queries, passes: 0 });
        }
        let result = work();
        let mut rec = self.lock();
        let timing = rec.timing.take().expect("the timed region was opened above");
        result?;
        self.submit_locked(&mut rec)?;
        let n = timing.passes;
        if n == 0 {
            return Ok(Some(0.0));
        }
        let bytes = 16 * n as u64;
        let resolve = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timestamps"),
            size: bytes,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let read = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timestamps read"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("timing") });
        enc.resolve_query_set(&timing.queries, 0..2 * n, &resolve, 0);
        enc.copy_buffer_to_buffer(&resolve, 0, &read, 0, bytes);
        self.queue.submit([enc.finish()]);
        let slice = read.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("poll failed: {e}")))?;
        rx.recv()
            .map_err(|_| Error::Gpu("buffer map was dropped".into()))?
            .map_err(|e| Error::Gpu(format!("buffer map failed: {e}")))?;
        let ticks: Vec<u64> = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("buffer map failed: {e}")))?;
            bytemuck::cast_slice::<u8, u64>(&view).to_vec()
        };
        read.unmap();
        let period = self.queue.get_timestamp_period() as f64 * 1e-9;
        let total: u64 = ticks.chunks(2).map(|p| p[1].saturating_sub(p[0])).sum();
        self.check_error()?;
        Ok(Some(total as f64 * period))
    }

    /// Waits for all submitted work; used by benchmarks to time the device.
    pub fn sync(&self) -> Result<()> {
        self.flush()?;
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("poll failed: {e}")))?;
        self.check_error()
    }

    fn linear1d<P: Pod>(
        &self,
        kernel: Kernel,
        n: usize,
        params: &P,
        bufs: &[&GpuBuffer],
    ) -> Result<()> {
        if n == 0 {
            return Ok(());
        }
        self.record(kernel, params, bufs, grid(groups_for(n, WORKGROUP)?))
    }

    /// `out[out_off] = scale · Σ (x − y)²` (mode 1) or `Σ x²` (mode 0), in two dispatches.
    fn sum_sq(
        &self,
        x: View<GpuBuffer>,
        y: Option<View<GpuBuffer>>,
        scale: f32,
        out: View<GpuBuffer>,
    ) -> Result<()> {
        let n = x.len;
        let groups = grid(groups_for(n, SUMSQ_CHUNK)?);
        let count = (groups.0 * groups.1) as usize;
        let mut rec = self.lock();
        let too_small = rec.scratch.as_ref().is_none_or(|s| s.len < count);
        if too_small {
            rec.scratch = Some(self.new_buffer(count.next_power_of_two())?);
        }
        let scratch = rec.scratch.take().expect("scratch was just ensured");
        let p = SumSqParams {
            n: u32_of("sum_squares", n)?,
            x_off: u32_of("sum_squares", x.off)?,
            y_off: y.map_or(Ok(0), |y| u32_of("sum_squares", y.off))?,
            mode: y.is_some() as u32,
        };
        let yb = y.map_or(x.buf, |y| y.buf);
        let r1 =
            self.record_locked(&mut rec, Kernel::SumSqPartial, &p, &[x.buf, yb, &scratch], groups);
        let fp = FinalParams {
            count: count as u32,
            out_off: u32_of("sum_squares", out.off)?,
            scale,
            _pad: 0,
        };
        let r2 = r1.and_then(|_| {
            self.record_locked(&mut rec, Kernel::SumFinal, &fp, &[&scratch, out.buf], (1, 1))
        });
        rec.scratch = Some(scratch);
        r2
    }

    /// Fills `x` with `scale · N(0, 1)` from the key (seed, stream, counter + i).
    pub fn normal_fill(
        &self,
        x: View<GpuBuffer>,
        scale: f32,
        seed: u64,
        stream: u32,
        counter: u32,
    ) -> Result<()> {
        check_view("normal_fill", "output", x.off, x.len, x.buf.len, x.len)?;
        let p = MapParams {
            n: u32_of("normal_fill", x.len)?,
            off: u32_of("normal_fill", x.off)?,
            a: scale,
            b: 0.0,
            seed_lo: seed as u32,
            seed_hi: (seed >> 32) as u32,
            stream,
            counter,
        };
        self.linear1d(Kernel::NormalFill, x.len, &p, &[x.buf])
    }

    /// Writes the raw hash bits for keys (seed, stream, counter + i/4), lane i % 4, as f32 bits.
    pub fn hash_fill(
        &self,
        x: View<GpuBuffer>,
        seed: u64,
        stream: u32,
        counter: u32,
    ) -> Result<()> {
        check_view("hash_fill", "output", x.off, x.len, x.buf.len, x.len)?;
        let p = MapParams {
            n: u32_of("hash_fill", x.len)?,
            off: u32_of("hash_fill", x.off)?,
            a: 0.0,
            b: 0.0,
            seed_lo: seed as u32,
            seed_hi: (seed >> 32) as u32,
            stream,
            counter,
        };
        self.linear1d(Kernel::HashFill, x.len, &p, &[x.buf])
    }

    /// Reads raw bits back (for the generator's bit-exact test).
    pub fn read_bits(&self, src: View<GpuBuffer>) -> Result<Vec<u32>> {
        Ok(self.read(src)?.into_iter().map(f32::to_bits).collect())
    }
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

fn view_ok(op: &'static str, what: &str, v: View<GpuBuffer>, want: usize) -> Result<u32> {
    check_view(op, what, v.off, v.len, v.buf.len, want)?;
    u32_of(op, v.off)
}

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
        check_view("write", "destination", dst.off, dst.len, dst.buf.len, data.len())?;
        if data.is_empty() {
            return Ok(());
        }
        // queue.write_buffer lands before the *next* submission, so work recorded so far must
        // be submitted first or it would see the new data.
        let mut rec = self.lock();
        self.submit_locked(&mut rec)?;
        self.queue.write_buffer(&dst.buf.buf, (dst.off * 4) as u64, bytemuck::cast_slice(data));
        Ok(())
    }

    fn read(&self, src: View<GpuBuffer>) -> Result<Vec<f32>> {
        check_view("read", "source", src.off, src.len, src.buf.len, src.len)?;
        if src.len == 0 {
            return Ok(Vec::new());
        }
        self.reads.fetch_add(1, Ordering::Relaxed);
        let bytes = (src.len * 4) as u64;
        let mut rec = self.lock();
        self.submit_locked(&mut rec)?;
        let too_small = rec.staging.as_ref().is_none_or(|s| s.size() < bytes);
        if too_small {
            rec.staging = Some(self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("staging"),
                size: bytes.next_power_of_two(),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }));
        }
        let staging = rec.staging.as_ref().expect("staging was just ensured");
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("read") });
        enc.copy_buffer_to_buffer(&src.buf.buf, (src.off * 4) as u64, staging, 0, bytes);
        self.queue.submit([enc.finish()]);
        let slice = staging.slice(0..bytes);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("poll failed: {e}")))?;
        rx.recv()
            .map_err(|_| Error::Gpu("buffer map was dropped".into()))?
            .map_err(|e| Error::Gpu(format!("buffer map failed: {e}")))?;
        let out = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("buffer map failed: {e}")))?;
            bytemuck::cast_slice::<u8, f32>(&view).to_vec()
        };
        staging.unmap();
        self.check_error()?;
        Ok(out)
    }

    fn copy(&self, src: View<GpuBuffer>, dst: View<GpuBuffer>) -> Result<()> {
        let s_off = view_ok("copy", "source", src, src.len)?;
        let d_off = view_ok("copy", "destination", dst, src.len)?;
        if src.buf.id == dst.buf.id && src.off < dst.off + dst.len && dst.off < src.off + src.len {
            return Err(Error::shape("copy", "source and destination overlap"));
        }
        let p = MapParams {
            n: u32_of("copy", src.len)?,
            off: s_off,
            a: f32::from_bits(d_off),
            b: 0.0,
            seed_lo: 0,
            seed_hi: 0,
            stream: 0,
            counter: 0,
        };
        self.linear1d(Kernel::Copy, src.len, &p, &[src.buf, dst.buf])
    }

    fn fill(&self, dst: View<GpuBuffer>, value: f32) -> Result<()> {
        let off = view_ok("fill", "destination", dst, dst.len)?;
        let p = MapParams {
            n: u32_of("fill", dst.len)?,
            off,
            a: value,
            b: 0.0,
            seed_lo: 0,
            seed_hi: 0,
            stream: 0,
            counter: 0,
        };
        self.linear1d(Kernel::Fill, dst.len, &p, &[dst.buf])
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
        const OP: &str = "linear_forward";
        let x_off = view_ok(OP, "input x", x, l.batch * l.inp)?;
        let w_off = view_ok(OP, "weight W", w, l.out * l.inp)?;
        let b_off = view_ok(OP, "bias b", b, l.out)?;
        let y_off = view_ok(OP, "output y", y, l.batch * l.out)?;
        let (m, n, k) = (u32_of(OP, l.batch)?, u32_of(OP, l.out)?, u32_of(OP, l.inp)?);
        let p = GemmParams {
            m,
            n,
            k,
            flags: 1 | (l.act.code() << 8),
            a_off: x_off,
            a_rs: k,
            a_cs: 1,
            // Wᵀ as [inp, out]: element (i, o) at o·inp + i.
            b_off: w_off,
            b_rs: 1,
            b_cs: k,
            c_off: y_off,
            bias_off: b_off,
        };
        self.gemm(&p, [x.buf, w.buf, y.buf, b.buf])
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
        const OP: &str = "linear_backward";
        let x_off = view_ok(OP, "input x", x, l.batch * l.inp)?;
        let w_off = view_ok(OP, "weight W", w, l.out * l.inp)?;
        let y_off = view_ok(OP, "output y", y, l.batch * l.out)?;
        let dy_off = view_ok(OP, "gradient dy", dy, l.batch * l.out)?;
        let g = match grads {
            Some((dw, db)) => Some((
                dw,
                db,
                view_ok(OP, "gradient dW", dw, l.out * l.inp)?,
                view_ok(OP, "gradient db", db, l.out)?,
            )),
            None => None,
        };
        let dx_off = match dx {
            Some(v) => Some(view_ok(OP, "gradient dx", v, l.batch * l.inp)?),
            None => None,
        };
        let (batch, inp, out) = (u32_of(OP, l.batch)?, u32_of(OP, l.inp)?, u32_of(OP, l.out)?);
        if l.act != super::Activation::Identity {
            let p =
                ActGradParams { n: u32_of(OP, l.batch * l.out)?, act: l.act.code(), y_off, dy_off };
            self.linear1d(Kernel::ActGrad, l.batch * l.out, &p, &[y.buf, dy.buf])?;
        }
        if let Some((dw, db, dw_off, db_off)) = g {
            // dW = dzᵀ x.
            let p = GemmParams {
                m: out,
                n: inp,
                k: batch,
                flags: if accumulate { 2 } else { 0 },
                a_off: dy_off,
                a_rs: 1,
                a_cs: out,
                b_off: x_off,
                b_rs: inp,
                b_cs: 1,
                c_off: dw_off,
                bias_off: 0,
            };
            self.gemm(&p, [dy.buf, x.buf, dw.buf, dw.buf])?;
            let cp = ColParams {
                rows: batch,
                cols: out,
                x_off: dy_off,
                out_off: db_off,
                scale: 1.0,
                accumulate: accumulate as u32,
                _pad: [0; 2],
            };
            self.record(Kernel::ColumnSums, &cp, &[dy.buf, db.buf], (out.div_ceil(16).max(1), 1))?;
        }
        if let (Some(dxv), Some(dx_off)) = (dx, dx_off) {
            let p = GemmParams {
                m: batch,
                n: inp,
                k: out,
                flags: 0,
                a_off: dy_off,
                a_rs: out,
                a_cs: 1,
                b_off: w_off,
                b_rs: inp,
                b_cs: 1,
                c_off: dx_off,
                bias_off: 0,
            };
            self.gemm(&p, [dy.buf, w.buf, dxv.buf, dxv.buf])?;
        }
        Ok(())
    }

    fn column_sums(
        &self,
        x: View<GpuBuffer>,
        rows: usize,
        cols: usize,
        scale: f32,
        out: View<GpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "column_sums";
        let x_off = view_ok(OP, "input", x, rows * cols)?;
        let out_off = view_ok(OP, "output", out, cols)?;
        let cp = ColParams {
            rows: u32_of(OP, rows)?,
            cols: u32_of(OP, cols)?,
            x_off,
            out_off,
            scale,
            accumulate: 0,
            _pad: [0; 2],
        };
        if cols == 0 {
            return Ok(());
        }
        self.record(Kernel::ColumnSums, &cp, &[x.buf, out.buf], (u32_of(OP, cols.div_ceil(16))?, 1))
    }

    fn sum_squares(&self, x: View<GpuBuffer>, out: View<GpuBuffer>) -> Result<()> {
        view_ok("sum_squares", "input", x, x.len)?;
        view_ok("sum_squares", "output", out, 1)?;
        self.sum_sq(x, None, 1.0, out)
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
        const OP: &str = "adam";
        let n = params.len;
        let p_off = view_ok(OP, "params", params, n)?;
        let g_off = view_ok(OP, "grads", grads, n)?;
        let m_off = view_ok(OP, "first moment m", m, n)?;
        let v_off = view_ok(OP, "second moment v", v, n)?;
        let (ss_buf, ss_off) = match (s.max_grad_norm, grad_sumsq) {
            (None, _) => (grads.buf, 0),
            (Some(_), Some(g)) => (g.buf, view_ok(OP, "grad_sumsq", g, 1)?),
            (Some(_), None) => {
                return Err(Error::shape(
                    OP,
                    "max_grad_norm is set but no grad_sumsq view was given",
                ))
            }
        };
        let t = s.t.max(1) as i32;
        let p = AdamParams {
            n: u32_of(OP, n)?,
            p_off,
            g_off,
            m_off,
            v_off,
            ss_off,
            clip: s.max_grad_norm.is_some() as u32,
            _pad: 0,
            lr_bc1: s.lr / (1.0 - s.beta1.powi(t)),
            beta1: s.beta1,
            beta2: s.beta2,
            eps: s.eps,
            weight_decay: s.weight_decay,
            bc2_sqrt: (1.0 - s.beta2.powi(t)).sqrt(),
            max_norm: s.max_grad_norm.unwrap_or(0.0),
            bc1: 1.0 - s.beta1.powi(t),
            lr_dev: lr.is_some() as u32,
            lr_off: lr.map_or(Ok(0), |l| view_ok(OP, "lr", l, 1))?,
            _pad3: [0; 2],
        };
        let lr_buf = lr.map_or(grads.buf, |l| l.buf);
        self.linear1d(Kernel::Adam, n, &p, &[params.buf, grads.buf, m.buf, v.buf, ss_buf, lr_buf])
    }

    fn polyak(&self, tau: f32, source: View<GpuBuffer>, target: View<GpuBuffer>) -> Result<()> {
        let s_off = view_ok("polyak", "source", source, source.len)?;
        let t_off = view_ok("polyak", "target", target, source.len)?;
        let p = PolyakParams { n: u32_of("polyak", source.len)?, s_off, t_off, tau };
        self.linear1d(Kernel::Polyak, source.len, &p, &[source.buf, target.buf])
    }

    fn mse(
        &self,
        pred: View<GpuBuffer>,
        target: View<GpuBuffer>,
        scale: f32,
        grad: View<GpuBuffer>,
        loss: View<GpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "mse";
        let n = pred.len;
        let p_off = view_ok(OP, "prediction", pred, n)?;
        let t_off = view_ok(OP, "target", target, n)?;
        let g_off = view_ok(OP, "gradient", grad, n)?;
        view_ok(OP, "loss", loss, 1)?;
        let p = MseParams {
            n: u32_of(OP, n)?,
            p_off,
            t_off,
            g_off,
            k: 2.0 * scale / n.max(1) as f32,
            _pad: [0; 3],
        };
        self.linear1d(Kernel::MseGrad, n, &p, &[pred.buf, target.buf, grad.buf])?;
        self.sum_sq(pred, Some(target), 1.0 / n.max(1) as f32, loss)
    }

    fn clamp(&self, x: View<GpuBuffer>, lo: f32, hi: f32) -> Result<()> {
        let off = view_ok("clamp", "input", x, x.len)?;
        let p = MapParams {
            n: u32_of("clamp", x.len)?,
            off,
            a: lo,
            b: hi,
            seed_lo: 0,
            seed_hi: 0,
            stream: 0,
            counter: 0,
        };
        self.linear1d(Kernel::Clamp, x.len, &p, &[x.buf])
    }

    fn tanh_gaussian_sample(
        &self,
        d: TanhGaussian,
        mean_log_std: View<GpuBuffer>,
        action: View<GpuBuffer>,
        log_prob: View<GpuBuffer>,
        noise: View<GpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "tanh_gaussian_sample";
        let in_off =
            view_ok(OP, "actor output [mean, log_std]", mean_log_std, d.batch * 2 * d.dim)?;
        let a_off = view_ok(OP, "action", action, d.batch * d.dim)?;
        let lp_off = view_ok(OP, "log_prob", log_prob, d.batch)?;
        let xi_off = view_ok(OP, "noise", noise, d.batch * d.dim)?;
        let p = TgParams {
            batch: u32_of(OP, d.batch)?,
            dim: u32_of(OP, d.dim)?,
            in_off,
            a_off,
            lp_off,
            xi_off,
            ga_off: 0,
            gl_off: 0,
            out_off: 0,
            seed_lo: d.seed as u32,
            seed_hi: (d.seed >> 32) as u32,
            stream: d.stream,
            counter: d.counter,
            ls_min: d.log_std_min,
            ls_max: d.log_std_max,
            _pad: 0,
        };
        let bufs = [mean_log_std.buf, action.buf, log_prob.buf, noise.buf];
        self.linear1d(Kernel::TanhGaussianSample, d.batch, &p, &bufs)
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
        const OP: &str = "gather_rows";
        check_gather(filled, cols, src.len)?;
        let s_off = view_ok(OP, "source", src, src.len)?;
        let d_off = view_ok(OP, "destination", dst, rows * cols)?;
        let mut p = keyed(key);
        p.n = u32_of(OP, rows * cols)?;
        p.cols = u32_of(OP, cols)?;
        p.filled = u32_of(OP, filled)?;
        p.o[0] = s_off;
        p.o[1] = d_off;
        self.linear1d(Kernel::GatherRows, rows * cols, &p, &[src.buf, dst.buf])
    }

    fn copy_cols(
        &self,
        rows: usize,
        width: usize,
        src: View<GpuBuffer>,
        src_cols: usize,
        src_col: usize,
        dst: View<GpuBuffer>,
        dst_cols: usize,
        dst_col: usize,
        accumulate: bool,
    ) -> Result<()> {
        const OP: &str = "copy_cols";
        check_columns(width, src_cols, src_col, dst_cols, dst_col)?;
        let s_off = view_ok(OP, "source", src, rows * src_cols)?;
        let d_off = view_ok(OP, "destination", dst, rows * dst_cols)?;
        let p = RlParams {
            n: u32_of(OP, rows * width)?,
            cols: u32_of(OP, src_cols)?,
            width: u32_of(OP, width)?,
            dst_cols: u32_of(OP, dst_cols)?,
            dst_col: u32_of(OP, dst_col)?,
            src_col: u32_of(OP, src_col)?,
            flags: accumulate as u32,
            o: [s_off, d_off, 0, 0, 0, 0, 0],
            ..Default::default()
        };
        self.linear1d(Kernel::CopyCols, rows * width, &p, &[src.buf, dst.buf])
    }

    fn bellman_target(
        &self,
        b: Bellman,
        reward: View<GpuBuffer>,
        terminated: View<GpuBuffer>,
        q1_next: View<GpuBuffer>,
        q2_next: Option<View<GpuBuffer>>,
        log_prob_next: Option<View<GpuBuffer>>,
        log_alpha: Option<View<GpuBuffer>>,
        target: View<GpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "bellman_target";
        let n = reward.len;
        let required = |what: &str, want: bool, v: Option<View<'_, GpuBuffer>>| -> Result<()> {
            if want && v.is_none() {
                return Err(Error::shape(OP, format!("{what} is required by this target")));
            }
            Ok(())
        };
        required("Q2'", b.twin, q2_next)?;
        required("log π'", b.entropy, log_prob_next)?;
        required("log α", b.entropy, log_alpha)?;
        let q2 = if b.twin { q2_next } else { None }.unwrap_or(q1_next);
        let lp = if b.entropy { log_prob_next } else { None }.unwrap_or(q1_next);
        let la = if b.entropy { log_alpha } else { None }.unwrap_or(q1_next);
        let p = RlParams {
            n: u32_of(OP, n)?,
            flags: b.twin as u32 | (b.entropy as u32) << 1,
            o: [
                view_ok(OP, "reward", reward, n)?,
                view_ok(OP, "terminated", terminated, n)?,
                view_ok(OP, "Q1'", q1_next, n)?,
                view_ok(OP, "Q2'", q2, n)?,
                view_ok(OP, "log π'", lp, n)?,
                view_ok(OP, "log α", la, if b.entropy { 1 } else { la.len })?,
                view_ok(OP, "target", target, n)?,
            ],
            f: [b.gamma, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        let bufs = [reward.buf, terminated.buf, q1_next.buf, q2.buf, lp.buf, la.buf, target.buf];
        self.linear1d(Kernel::Bellman, n, &p, &bufs)
    }

    fn min_q_grad(
        &self,
        scale: f32,
        q1: View<GpuBuffer>,
        q2: Option<View<GpuBuffer>>,
        g1: View<GpuBuffer>,
        g2: Option<View<GpuBuffer>>,
    ) -> Result<()> {
        const OP: &str = "min_q_grad";
        let n = q1.len;
        if q2.is_some() && g2.is_none() {
            return Err(Error::shape(OP, "Q2 given without g2"));
        }
        let twin = q2.is_some();
        let (q2v, g2v) = (q2.unwrap_or(q1), g2.unwrap_or(g1));
        let p = RlParams {
            n: u32_of(OP, n)?,
            flags: twin as u32,
            o: [
                view_ok(OP, "Q1", q1, n)?,
                view_ok(OP, "Q2", q2v, n)?,
                view_ok(OP, "g1", g1, n)?,
                view_ok(OP, "g2", g2v, n)?,
                0,
                0,
                0,
            ],
            f: [scale, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        self.linear1d(Kernel::MinQGrad, n, &p, &[q1.buf, q2v.buf, g1.buf, g2v.buf])
    }

    fn affine(&self, a: f32, b: f32, x: View<GpuBuffer>, y: View<GpuBuffer>) -> Result<()> {
        let p = RlParams {
            n: u32_of("affine", x.len)?,
            o: [
                view_ok("affine", "input", x, x.len)?,
                view_ok("affine", "output", y, x.len)?,
                0,
                0,
                0,
                0,
                0,
            ],
            f: [a, b, 0.0, 0.0],
            ..Default::default()
        };
        self.linear1d(Kernel::Affine, x.len, &p, &[x.buf, y.buf])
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
        let mut p = keyed(key);
        p.n = u32_of("add_noise", x.len)?;
        p.o[0] = view_ok("add_noise", "input", x, x.len)?;
        p.f = [sigma, noise_clip, lo, hi];
        self.linear1d(Kernel::AddNoise, x.len, &p, &[x.buf])
    }

    fn fill_exp(&self, scale: f32, x: View<GpuBuffer>, y: View<GpuBuffer>) -> Result<()> {
        let p = RlParams {
            n: u32_of("fill_exp", y.len)?,
            o: [
                view_ok("fill_exp", "scalar", x, 1)?,
                view_ok("fill_exp", "output", y, y.len)?,
                0,
                0,
                0,
                0,
                0,
            ],
            f: [scale, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        self.linear1d(Kernel::FillExp, y.len, &p, &[x.buf, y.buf])
    }

    fn scalar_stats(&self, x: View<GpuBuffer>, acc: View<GpuBuffer>) -> Result<()> {
        let p = RlParams {
            n: 1,
            o: [
                view_ok("scalar_stats", "scalar", x, 1)?,
                view_ok("scalar_stats", "accumulator", acc, 3)?,
                0,
                0,
                0,
                0,
                0,
            ],
            ..Default::default()
        };
        self.record(Kernel::ScalarStats, &p, &[x.buf, acc.buf], (1, 1))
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
        const OP: &str = "tanh_gaussian_backward";
        let in_off =
            view_ok(OP, "actor output [mean, log_std]", mean_log_std, d.batch * 2 * d.dim)?;
        let xi_off = view_ok(OP, "noise", noise, d.batch * d.dim)?;
        let a_off = view_ok(OP, "action", action, d.batch * d.dim)?;
        let ga_off = view_ok(OP, "d_action", d_action, d.batch * d.dim)?;
        let gl_off = view_ok(OP, "d_log_prob", d_log_prob, d.batch)?;
        let out_off = view_ok(OP, "d_mean_log_std", d_mean_log_std, d.batch * 2 * d.dim)?;
        let p = TgParams {
            batch: u32_of(OP, d.batch)?,
            dim: u32_of(OP, d.dim)?,
            in_off,
            a_off,
            lp_off: 0,
            xi_off,
            ga_off,
            gl_off,
            out_off,
            seed_lo: 0,
            seed_hi: 0,
            stream: 0,
            counter: 0,
            ls_min: d.log_std_min,
            ls_max: d.log_std_max,
            _pad: 0,
        };
        let bufs = [
            mean_log_std.buf,
            noise.buf,
            action.buf,
            d_action.buf,
            d_log_prob.buf,
            d_mean_log_std.buf,
        ];
        self.linear1d(Kernel::TanhGaussianBackward, d.batch * d.dim, &p, &bufs)
    }

    fn gather_index(
        &self,
        cols: usize,
        idx: View<GpuBuffer>,
        src: View<GpuBuffer>,
        dst: View<GpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "gather_index";
        let rows = idx.len;
        if cols == 0 || !src.len.is_multiple_of(cols) {
            return Err(Error::shape(OP, format!("a source of {} is not rows of {cols}", src.len)));
        }
        let p = RlParams {
            n: u32_of(OP, rows * cols)?,
            cols: u32_of(OP, cols)?,
            filled: u32_of(OP, src.len / cols)?,
            o: [
                view_ok(OP, "idx", idx, rows)?,
                view_ok(OP, "src", src, src.len)?,
                view_ok(OP, "dst", dst, rows * cols)?,
                0,
                0,
                0,
                0,
            ],
            ..Default::default()
        };
        self.linear1d(Kernel::GatherIndex, rows * cols, &p, &[idx.buf, src.buf, dst.buf])
    }

    fn standardize(&self, x: View<GpuBuffer>) -> Result<()> {
        const OP: &str = "standardize";
        if x.len == 0 {
            return Ok(());
        }
        let p = RlParams {
            n: u32_of(OP, x.len)?,
            o: [view_ok(OP, "x", x, x.len)?, 0, 0, 0, 0, 0, 0],
            ..Default::default()
        };
        self.record(Kernel::Standardize, &p, &[x.buf], (1, 1))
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
        const OP: &str = "gae";
        let (n, total) = (g.envs, reward.len);
        if n == 0 || !total.is_multiple_of(n) {
            return Err(Error::shape(OP, format!("{total} rewards are not [T, {n}]")));
        }
        let p = RlParams {
            n: u32_of(OP, n)?,
            filled: u32_of(OP, total / n)?,
            o: [
                view_ok(OP, "reward", reward, total)?,
                view_ok(OP, "value", value, total)?,
                view_ok(OP, "done", done, total)?,
                view_ok(OP, "last_value", last_value, n)?,
                view_ok(OP, "adv", adv, total)?,
                view_ok(OP, "ret", ret, total)?,
                0,
            ],
            f: [g.gamma, g.lambda, 0.0, 0.0],
            ..Default::default()
        };
        let bufs = [reward.buf, value.buf, done.buf, last_value.buf, adv.buf, ret.buf];
        self.linear1d(Kernel::Gae, n, &p, &bufs)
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
        const OP: &str = "ppo_policy_loss";
        let (rows, a) = (p.rows, p.dim);
        let q = RlParams {
            n: u32_of(OP, rows)?,
            cols: u32_of(OP, a)?,
            o: [
                view_ok(OP, "heads", heads, rows * 2 * a)?,
                view_ok(OP, "old_heads", old_heads, rows * 2 * a)?,
                view_ok(OP, "noise", noise, rows * a)?,
                view_ok(OP, "adv", adv, rows)?,
                view_ok(OP, "grad", grad, rows * 2 * a)?,
                view_ok(OP, "stats", stats, rows * 3)?,
                0,
            ],
            f: [p.clip, p.ent_coef, 0.0, 0.0],
            ..Default::default()
        };
        let bufs = [heads.buf, old_heads.buf, noise.buf, adv.buf, grad.buf, stats.buf];
        self.linear1d(Kernel::PolicyLoss, rows, &q, &bufs)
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
        const OP: &str = "ppo_value_loss";
        let n = p.rows;
        let q = RlParams {
            n: u32_of(OP, n)?,
            flags: p.clip.is_some() as u32,
            o: [
                view_ok(OP, "value", value, n)?,
                view_ok(OP, "ret", ret, n)?,
                view_ok(OP, "old_value", old_value, n)?,
                view_ok(OP, "grad", grad, n)?,
                view_ok(OP, "loss", loss, n)?,
                0,
                0,
            ],
            f: [p.clip.unwrap_or(0.0), p.coef, 0.0, 0.0],
            ..Default::default()
        };
        let bufs = [value.buf, ret.buf, old_value.buf, grad.buf, loss.buf];
        self.linear1d(Kernel::ValueLoss, n, &q, &bufs)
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
        const OP: &str = "bootstrap_reward";
        let n = reward.len;
        let q = RlParams {
            n: u32_of(OP, n)?,
            o: [
                view_ok(OP, "reward", reward, n)?,
                view_ok(OP, "terminated", terminated, n)?,
                view_ok(OP, "truncated", truncated, n)?,
                view_ok(OP, "final_value", final_value, n)?,
                view_ok(OP, "out_reward", out_reward, n)?,
                view_ok(OP, "out_done", out_done, n)?,
                0,
            ],
            f: [gamma, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        let bufs = [
            reward.buf,
            terminated.buf,
            truncated.buf,
            final_value.buf,
            out_reward.buf,
            out_done.buf,
        ];
        self.linear1d(Kernel::Bootstrap, n, &q, &bufs)
    }

    fn moments_update(
        &self,
        rows: usize,
        cols: usize,
        x: View<GpuBuffer>,
        state: View<GpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "moments_update";
        let q = RlParams {
            n: u32_of(OP, rows)?,
            cols: u32_of(OP, cols)?,
            o: [
                view_ok(OP, "x", x, rows * cols)?,
                view_ok(OP, "state", state, 1 + 2 * cols)?,
                0,
                0,
                0,
                0,
                0,
            ],
            ..Default::default()
        };
        if rows == 0 || cols == 0 {
            return Ok(());
        }
        let groups = u32_of(OP, cols)?;
        if groups > MAX_GROUPS {
            return Err(Error::shape(OP, format!("{cols} columns exceed the dispatch grid")));
        }
        self.record(Kernel::MomentsUpdate, &q, &[x.buf, state.buf], (groups, 1))?;
        self.record(Kernel::MomentsCount, &q, &[x.buf, state.buf], (1, 1))
    }

    fn normalize_rows(
        &self,
        cols: usize,
        clip: f32,
        state: View<GpuBuffer>,
        x: View<GpuBuffer>,
        y: View<GpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "normalize_rows";
        if cols == 0 || !x.len.is_multiple_of(cols) {
            return Err(Error::shape(OP, format!("{} values are not rows of {cols}", x.len)));
        }
        let q = RlParams {
            n: u32_of(OP, x.len)?,
            cols: u32_of(OP, cols)?,
            o: [
                view_ok(OP, "state", state, 1 + 2 * cols)?,
                view_ok(OP, "x", x, x.len)?,
                view_ok(OP, "y", y, x.len)?,
                0,
                0,
                0,
                0,
            ],
            f: [clip, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        self.linear1d(Kernel::NormalizeRows, x.len, &q, &[state.buf, x.buf, y.buf])
    }

    fn kl_adapt(&self, target: f32, kl: View<GpuBuffer>, lr: View<GpuBuffer>) -> Result<()> {
        const OP: &str = "kl_adapt";
        let q = RlParams {
            o: [view_ok(OP, "kl", kl, 1)?, view_ok(OP, "lr", lr, 1)?, 0, 0, 0, 0, 0],
            f: [target, KL_LR_MIN, KL_LR_MAX, 0.0],
            ..Default::default()
        };
        self.record(Kernel::KlAdapt, &q, &[kl.buf, lr.buf], (1, 1))
    }
}

impl GpuBackend {
    fn gemm(&self, p: &GemmParams, bufs: [&GpuBuffer; 4]) -> Result<()> {
        if p.m == 0 || p.n == 0 {
            return Ok(());
        }
        let gx = p.n.div_ceil(GEMM_TILE);
        let gy = p.m.div_ceil(GEMM_TILE);
        if gx > MAX_GROUPS || gy > MAX_GROUPS {
            return Err(Error::shape(
                "gemm",
                format!("{}×{} output exceeds the dispatch grid", p.m, p.n),
            ));
        }
        self.record(Kernel::Gemm, p, &bufs, (gx, gy))
    }
}

/// Compiles one WGSL file; a compile or validation error names the file and says why.
fn compile(device: &wgpu::Device, path: &'static str, source: &str) -> Result<wgpu::ShaderModule> {
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(path),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    match pollster::block_on(scope.pop()) {
        Some(e) => Err(Error::Shader { file: path, why: e.to_string() }),
        None => Ok(module),
    }
}

#[cfg(test)]
mod compile_tests {
    #[test]
    #[ignore = "needs a GPU adapter (lavapipe will do)"]
    fn a_shader_that_fails_to_compile_names_its_file_and_why() {
        let gpu = crate::backend::device::open_gpu()
            .expect("the adapter query runs")
            .expect("this test needs a GPU adapter and none opens");
        let ok = "@compute @workgroup_size(1) fn main() {}";
        assert!(super::compile(&gpu.device, "shaders/fine.wgsl", ok).is_ok());
        let broken = "@compute @workgroup_size(1) fn main() { let x: f32 = undefined_name; }";
        let e = super::compile(&gpu.device, "shaders/broken.wgsl", broken).unwrap_err().to_string();
        assert!(e.contains("shaders/broken.wgsl") && e.contains("undefined_name"), "{e}");
    }
}
