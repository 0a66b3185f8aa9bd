//! Choosing where to compute: `--device auto|cpu|gpu`.
//!
//! `gpu` takes a hardware adapter (Vulkan, Metal or DX12) and falls back to Mesa's software
//! Vulkan adapter (lavapipe) with a warning: lavapipe is correct but runs a tiled 512³ matmul at
//! about 0.6 GFLOP/s on the 2-core development machine, against ~240 GFLOP/s for the CPU
//! backend, so it is for tests only. `auto` takes a hardware GPU when there is one, else the CPU
//! backend. `WGPU_BACKEND` (e.g. `vulkan`, `metal`, `dx12`) restricts the APIs searched and
//! `WGPU_ADAPTER_NAME` picks an adapter by a substring of its name.

use super::{CpuBackend, GpuBackend};
use crate::error::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeviceChoice {
    Auto,
    Cpu,
    Gpu,
}

impl std::str::FromStr for DeviceChoice {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "auto" => Ok(DeviceChoice::Auto),
            "cpu" => Ok(DeviceChoice::Cpu),
            "gpu" => Ok(DeviceChoice::Gpu),
            _ => Err(Error::Config(format!("unknown device '{s}' (expected auto, cpu or gpu)"))),
        }
    }
}

/// An opened backend. Generic code runs on either through [`with_backend!`](crate::with_backend).
pub enum Device {
    Cpu(CpuBackend),
    Gpu(GpuBackend),
}

/// Runs a generic expression on whichever backend `device` holds:
/// `with_backend!(device, be => train(be, &cfg))`.
#[macro_export]
macro_rules! with_backend {
    ($device:expr, $be:ident => $body:expr) => {
        match $device {
            $crate::backend::Device::Cpu($be) => $body,
            $crate::backend::Device::Gpu($be) => $body,
        }
    };
}

impl Device {
    /// Opens the device `choice` asks for. Also returns a warning to print, if any.
    pub fn open(choice: DeviceChoice) -> Result<(Device, Option<String>)> {
        match choice {
            DeviceChoice::Cpu => Ok((Device::Cpu(CpuBackend::new()), None)),
            DeviceChoice::Auto => match find_adapter(false)? {
                Some(a) => Ok((Device::Gpu(GpuBackend::from_adapter(a)?), None)),
                None => Ok((Device::Cpu(CpuBackend::new()), None)),
            },
            DeviceChoice::Gpu => match find_adapter(true)? {
                Some(a) => {
                    let warn = (a.get_info().device_type == wgpu::DeviceType::Cpu).then(|| {
                        format!(
                            "warning: '{}' is a software adapter, correct but far slower than \
                             --device cpu; use it for tests only",
                            a.get_info().name
                        )
                    });
                    Ok((Device::Gpu(GpuBackend::from_adapter(a)?), warn))
                }
                None => Err(Error::NoDevice(no_gpu_message())),
            },
        }
    }

    pub fn describe(&self) -> String {
        use super::Backend;
        match self {
            Device::Cpu(b) => b.describe(),
            Device::Gpu(b) => b.describe(),
        }
    }
}

/// Opens a GPU backend directly (tests and benchmarks). `None` when no adapter exists.
pub fn open_gpu() -> Result<Option<GpuBackend>> {
    match find_adapter(true)? {
        Some(a) => Ok(Some(GpuBackend::from_adapter(a)?)),
        None => Ok(None),
    }
}

fn no_gpu_message() -> String {
    "no GPU adapter found: install a Vulkan driver for your GPU, or Mesa's software adapter for \
     tests (`apt-get install mesa-vulkan-drivers libvulkan1`), or run with --device cpu"
        .to_string()
}

fn rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// The best adapter, or `None`. With `allow_software` false, CPU adapters do not count.
fn find_adapter(allow_software: bool) -> Result<Option<wgpu::Adapter>> {
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let mut adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
    // GL adapters lack the compute features the kernels need.
    adapters.retain(|a| a.get_info().backend != wgpu::Backend::Gl);
    if let Ok(want) = std::env::var("WGPU_ADAPTER_NAME") {
        let want_lc = want.to_lowercase();
        let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
        return match adapters
            .into_iter()
            .find(|a| a.get_info().name.to_lowercase().contains(&want_lc))
        {
            Some(a) => Ok(Some(a)),
            None => Err(Error::NoDevice(format!(
                "WGPU_ADAPTER_NAME='{want}' matches no adapter (found: {})",
                if names.is_empty() { "none".to_string() } else { names.join(", ") }
            ))),
        };
    }
    if !allow_software {
        adapters.retain(|a| a.get_info().device_type != wgpu::DeviceType::Cpu);
    }
    adapters.sort_by_key(|a| rank(a.get_info().device_type));
    Ok(adapters.into_iter().next())
}
