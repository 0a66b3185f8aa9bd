//! Recording ops: each appends one compute pass to the open command encoder, its parameter
//! block to the uniform arena (one slot per dispatch, addressed by dynamic offset, uploaded with
//! one write at submit) and reuses a cached bind group; submitting sends the whole encoder.

use std::collections::HashMap;

use bytemuck::Pod;

use super::kernels::{GemmParams, Kernel, GEMM_TILE, WORKGROUP};
use super::pipelines::Pipeline;
use super::timing::{Timing, TIMED_PASSES};
use super::{grid, groups_for, GpuBackend, GpuBuffer, MAX_GROUPS};
use crate::error::{Error, Result};

/// Uniform slots per submission; a step that records more flushes early.
pub(super) const PARAM_SLOTS: usize = 4096;
/// Bytes each dispatch's parameter block may use (every block here is ≤ 64 bytes).
pub(super) const PARAM_BLOCK: u64 = 256;
/// Cached bind groups before the cache is emptied (it keeps dropped buffers alive).
const BIND_GROUP_CACHE_MAX: usize = 4096;

/// Storage buffers one dispatch may bind, besides its parameter block.
pub(super) const MAX_BOUND: usize = 8;

/// Which pipeline a cached bind group belongs to: one of the backend's own ops, or a
/// [`super::Program`] built for a caller (a resident env's step).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(super) enum PipelineKey {
    Op(Kernel),
    Program(u64),
}

#[derive(Default)]
pub(super) struct Recording {
    pub(super) timing: Option<Timing>,
    pub(super) encoder: Option<wgpu::CommandEncoder>,
    pub(super) params: Vec<u8>,
    pub(super) bind_groups: HashMap<(PipelineKey, [u64; MAX_BOUND]), wgpu::BindGroup>,
    pub(super) scratch: Option<GpuBuffer>,
    pub(super) staging: Option<wgpu::Buffer>,
    pub(super) dispatches: u64,
    pub(super) submissions: u64,
}

impl GpuBackend {
    /// Records one dispatch of `kernel` with `params` over `buffers`.
    pub(super) fn record<P: Pod>(
        &self,
        kernel: Kernel,
        params: &P,
        buffers: &[&GpuBuffer],
        groups: (u32, u32),
    ) -> Result<()> {
        let mut rec = self.lock();
        self.record_locked(&mut rec, kernel, params, buffers, groups)
    }

    pub(super) fn record_locked<P: Pod>(
        &self,
        rec: &mut Recording,
        kernel: Kernel,
        params: &P,
        buffers: &[&GpuBuffer],
        groups: (u32, u32),
    ) -> Result<()> {
        self.record_pipeline(
            rec,
            PipelineKey::Op(kernel),
            &self.pipelines[&kernel],
            params,
            buffers,
            groups,
        )
    }

    /// Records one dispatch of `pipe` (cached under `key`) with `params` over `buffers`.
    pub(super) fn record_pipeline<P: Pod>(
        &self,
        rec: &mut Recording,
        key: PipelineKey,
        pipe: &Pipeline,
        params: &P,
        buffers: &[&GpuBuffer],
        groups: (u32, u32),
    ) -> Result<()> {
        if buffers.len() > MAX_BOUND {
            return Err(Error::shape(
                "dispatch",
                format!("{} buffers bound, at most {MAX_BOUND}", buffers.len()),
            ));
        }
        if rec.params.len() as u64 >= self.param_stride * PARAM_SLOTS as u64 {
            self.submit_locked(rec)?;
        }
        let bytes = bytemuck::bytes_of(params);
        if bytes.len() as u64 > PARAM_BLOCK {
            return Err(Error::shape(
                "dispatch",
                format!("a {}-byte parameter block exceeds {PARAM_BLOCK}", bytes.len()),
            ));
        }
        let offset = rec.params.len() as u64;
        rec.params.extend_from_slice(bytes);
        rec.params.resize((offset + self.param_stride) as usize, 0);

        let mut ids = [0u64; MAX_BOUND];
        for (k, b) in ids.iter_mut().zip(buffers) {
            *k = b.id;
        }
        if rec.bind_groups.len() >= BIND_GROUP_CACHE_MAX {
            rec.bind_groups.clear();
        }
        let bind_group = rec.bind_groups.entry((key, ids)).or_insert_with(|| {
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

    pub(super) fn submit_locked(&self, rec: &mut Recording) -> Result<()> {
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

    pub(super) fn linear1d<P: Pod>(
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

    pub(super) fn gemm(&self, p: &GemmParams, bufs: [&GpuBuffer; 4]) -> Result<()> {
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
