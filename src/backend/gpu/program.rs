//! Compute programs built by the backend's callers (a resident env's step), recorded into the
//! same command encoder as the backend's own ops, with the same uniform arena and bind-group
//! cache: a rollout that interleaves a policy forward and an env step stays one submission.
//!
//! The backend knows nothing of what a program computes. Its layout is the ops' layout: the
//! parameter block at binding 0 (a uniform with a dynamic offset), then storage buffers at
//! bindings 1.., each read-only or read-write as the program declares them.

use std::sync::atomic::Ordering;

use bytemuck::Pod;

use super::pipelines::{compile, Pipeline};
use super::recorder::{PipelineKey, MAX_BOUND};
use super::{grid, groups_for, GpuBackend, GpuBuffer};
use crate::error::{Error, Result};

/// How a program uses one of its storage bindings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    Read,
    ReadWrite,
}

/// A compiled compute program: one entry point of one WGSL source.
pub struct Program {
    id: u64,
    label: &'static str,
    pipeline: Pipeline,
    bindings: usize,
    workgroup: u32,
}

impl Program {
    pub fn label(&self) -> &'static str {
        self.label
    }
    /// Threads per workgroup (the source's `override WG`).
    pub fn workgroup(&self) -> u32 {
        self.workgroup
    }
}

impl GpuBackend {
    /// Compiles `source` and builds a pipeline for `entry`, whose storage bindings 1.. are
    /// used as `storage` says and whose `override WG` is `workgroup`. A source that fails to
    /// compile or validate is `Error::Shader` naming `path`.
    pub fn build_program(
        &self,
        path: &'static str,
        source: &str,
        entry: &'static str,
        storage: &[Access],
        workgroup: u32,
    ) -> Result<Program> {
        if storage.len() > MAX_BOUND {
            return Err(Error::Shader {
                file: path,
                why: format!("{} storage bindings, at most {MAX_BOUND}", storage.len()),
            });
        }
        let module = compile(&self.device, path, source)?;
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
        for (b, access) in storage.iter().enumerate() {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding: b as u32 + 1,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only: *access == Access::Read },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            });
        }
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let layout = self.device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(entry),
            entries: &entries,
        });
        let pl = self.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(entry),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(entry),
            layout: Some(&pl),
            module: &module,
            entry_point: Some(entry),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: &[("WG", workgroup as f64)],
                zero_initialize_workgroup_memory: false,
            },
            cache: None,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Shader { file: path, why: format!("entry point {entry}: {e}") });
        }
        Ok(Program {
            id: self.next_id.fetch_add(1, Ordering::Relaxed),
            label: path,
            pipeline: Pipeline { pipeline, layout },
            bindings: storage.len(),
            workgroup,
        })
    }

    /// Records one dispatch of `program` over `threads` invocations (one per world, say) into
    /// the backend's encoder, with `params` as its parameter block and `buffers` bound in order.
    /// Nothing is submitted: the next read, or [`crate::backend::Backend::flush`], sends it
    /// with the ops recorded around it. Grids past 65535 workgroups spill into y; the program
    /// rebuilds its index from `num_workgroups`.
    pub fn dispatch<P: Pod>(
        &self,
        program: &Program,
        params: &P,
        buffers: &[&GpuBuffer],
        threads: usize,
    ) -> Result<()> {
        if buffers.len() != program.bindings {
            return Err(Error::shape(
                "dispatch",
                format!(
                    "{} binds {} storage buffers, given {}",
                    program.label,
                    program.bindings,
                    buffers.len()
                ),
            ));
        }
        if threads == 0 {
            return Ok(());
        }
        let groups = grid(groups_for(threads, program.workgroup)?);
        let mut rec = self.lock();
        self.record_pipeline(
            &mut rec,
            PipelineKey::Program(program.id),
            &program.pipeline,
            params,
            buffers,
            groups,
        )
    }
}
