//! Opening the adapter and building every pipeline once, at start: one compute pipeline per
//! [`Kernel`], each with an explicit bind-group layout (the parameter uniform at binding 0, then
//! its storage buffers).

use std::collections::HashMap;
use std::sync::atomic::AtomicU64;
use std::sync::{Arc, Mutex};

use super::kernels::{Kernel, ShaderFile, WORKGROUP};
use super::recorder::{Recording, PARAM_BLOCK, PARAM_SLOTS};
use super::GpuBackend;
use crate::error::{Error, Result};

pub(super) struct Pipeline {
    pub(super) pipeline: wgpu::ComputePipeline,
    pub(super) layout: wgpu::BindGroupLayout,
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
}

/// Compiles one WGSL file; a compile or validation error names the file and says why.
pub(super) fn compile(
    device: &wgpu::Device,
    path: &'static str,
    source: &str,
) -> Result<wgpu::ShaderModule> {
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
