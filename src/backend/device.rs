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
// One per process, so the GPU variant's size costs nothing, and boxing it would make
// `with_backend!` hand generic code a `Box` instead of the backend.
#[allow(clippy::large_enum_variant)]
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
                // Only a software adapter named by WGPU_ADAPTER_NAME gets here; it is warned of.
                Some(a) => {
                    let warn = software_warning(&a);
                    Ok((Device::Gpu(GpuBackend::from_adapter(a)?), warn))
                }
                None => Ok((Device::Cpu(CpuBackend::new()), None)),
            },
            DeviceChoice::Gpu => match find_adapter(true)? {
                Some(a) => {
                    let warn = software_warning(&a);
                    Ok((Device::Gpu(GpuBackend::from_adapter(a)?), warn))
                }
                None => Err(Error::NoDevice(no_gpu_message())),
            },
        }
    }

    /// A GPU that is not a software adapter.
    pub fn is_hardware_gpu(&self) -> bool {
        matches!(self, Device::Gpu(g) if g.adapter_info().device_type != wgpu::DeviceType::Cpu)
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

fn software_warning(a: &wgpu::Adapter) -> Option<String> {
    (a.get_info().device_type == wgpu::DeviceType::Cpu).then(|| {
        format!(
            "warning: '{}' is a software adapter, correct but far slower than --device cpu; use \
             it for tests only",
            a.get_info().name
        )
    })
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
    let infos: Vec<(String, wgpu::DeviceType, wgpu::Backend)> = adapters
        .iter()
        .map(|a| {
            let i = a.get_info();
            (i.name, i.device_type, i.backend)
        })
        .collect();
    let want = std::env::var("WGPU_ADAPTER_NAME").ok();
    Ok(pick(&infos, want.as_deref(), allow_software)?.map(|i| adapters.swap_remove(i)))
}

/// Which of the adapters `infos` (name, type, backend) to open: the first whose name contains
/// `want` (any case) when given, else the best-ranked one, software ones only when allowed.
fn pick(
    infos: &[(String, wgpu::DeviceType, wgpu::Backend)],
    want: Option<&str>,
    allow_software: bool,
) -> Result<Option<usize>> {
    // GL adapters lack the compute features the kernels need.
    let usable = |i: &usize| infos[*i].2 != wgpu::Backend::Gl;
    if let Some(want) = want {
        let want_lc = want.to_lowercase();
        let names: Vec<&str> =
            (0..infos.len()).filter(usable).map(|i| infos[i].0.as_str()).collect();
        return match (0..infos.len())
            .filter(usable)
            .find(|&i| infos[i].0.to_lowercase().contains(&want_lc))
        {
            Some(i) => Ok(Some(i)),
            None => Err(Error::NoDevice(format!(
                "WGPU_ADAPTER_NAME='{want}' matches no adapter (found: {})",
                if names.is_empty() { "none".to_string() } else { names.join(", ") }
            ))),
        };
    }
    Ok((0..infos.len())
        .filter(usable)
        .filter(|&i| allow_software || infos[i].1 != wgpu::DeviceType::Cpu)
        .min_by_key(|&i| rank(infos[i].1)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use wgpu::{Backend as Api, DeviceType as T};

    fn infos() -> Vec<(String, T, Api)> {
        vec![
            ("llvmpipe (LLVM 19)".into(), T::Cpu, Api::Vulkan),
            ("Intel UHD 770".into(), T::IntegratedGpu, Api::Vulkan),
            ("NVIDIA H100".into(), T::DiscreteGpu, Api::Gl),
            ("NVIDIA H100".into(), T::DiscreteGpu, Api::Vulkan),
        ]
    }

    #[test]
    fn picks_the_best_hardware_adapter_and_software_only_when_allowed() {
        assert_eq!(pick(&infos(), None, false).unwrap(), Some(3), "discrete Vulkan, not GL");
        assert_eq!(pick(&infos()[..2], None, false).unwrap(), Some(1));
        assert_eq!(pick(&infos()[..1], None, false).unwrap(), None, "auto falls back to cpu");
        assert_eq!(pick(&infos()[..1], None, true).unwrap(), Some(0), "gpu takes lavapipe");
        assert_eq!(pick(&[], None, true).unwrap(), None);
    }

    #[test]
    fn wgpu_adapter_name_selects_by_substring_or_names_what_exists() {
        assert_eq!(pick(&infos(), Some("LLVMpipe"), false).unwrap(), Some(0));
        assert_eq!(pick(&infos(), Some("h100"), true).unwrap(), Some(3), "the GL one is skipped");
        let e = pick(&infos(), Some("radeon"), true).unwrap_err().to_string();
        assert!(e.contains("radeon") && e.contains("Intel UHD 770") && !e.contains('\n'), "{e}");
        let e = pick(&[], Some("x"), true).unwrap_err().to_string();
        assert!(e.contains("found: none"), "{e}");
    }
}
