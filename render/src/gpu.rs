//! The one shared wgpu device of the process, created lazily on first use.
//!
//! Adapter choice: every adapter of the Vulkan and GL backends (or the backends named in
//! `WGPU_BACKEND`) is listed; a real GPU is preferred over a software one, and Vulkan over
//! GL at equal type. On a machine without a GPU that is Mesa's lavapipe (`llvmpipe` Vulkan
//! ICD, package `mesa-vulkan-drivers`), with Mesa's GL (`llvmpipe` via EGL) as fallback.

use std::sync::OnceLock;

use crate::error::RenderError;

/// The shared device, queue and a description of the adapter behind them.
#[derive(Debug)]
pub struct GpuContext {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// Adapter information (name, backend, device type).
    pub adapter_info: wgpu::AdapterInfo,
    /// Limits the device was created with.
    pub limits: wgpu::Limits,
}

/// Why the context could not be created (kept for the life of the process).
#[derive(Clone, Debug)]
enum Failure {
    NoAdapter { tried: String },
    RequestDevice { adapter: String, reason: String },
}

static CONTEXT: OnceLock<Result<GpuContext, Failure>> = OnceLock::new();

fn adapter_rank(info: &wgpu::AdapterInfo) -> (u8, u8) {
    let ty = match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    };
    let backend = if info.backend == wgpu::Backend::Vulkan {
        0
    } else {
        1
    };
    (ty, backend)
}

fn create() -> Result<GpuContext, Failure> {
    // Vulkan first; GL only if Vulkan has no adapter (probing EGL is slow and noisy on a
    // headless machine). `WGPU_BACKEND` overrides both.
    let forced = std::env::var_os("WGPU_BACKEND").is_some();
    let mut backends = wgpu::Backends::empty();
    let mut adapters = Vec::new();
    for candidate in [wgpu::Backends::VULKAN, wgpu::Backends::GL] {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = if forced {
            wgpu::Backends::VULKAN | wgpu::Backends::GL
        } else {
            candidate
        };
        let desc = desc.with_env();
        backends |= desc.backends;
        let instance = wgpu::Instance::new(desc);
        adapters = pollster::block_on(instance.enumerate_adapters(backends));
        if !adapters.is_empty() || forced {
            break;
        }
    }
    adapters.sort_by_key(|a| adapter_rank(&a.get_info()));
    let tried = format!("backends {backends:?}, {} adapter(s)", adapters.len());
    let mut last_err = None;
    for adapter in adapters {
        let info = adapter.get_info();
        let limits = adapter.limits();
        let req = wgpu::DeviceDescriptor {
            label: Some("render"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        };
        match pollster::block_on(adapter.request_device(&req)) {
            Ok((device, queue)) => {
                return Ok(GpuContext {
                    device,
                    queue,
                    adapter_info: info,
                    limits,
                });
            }
            Err(e) => {
                last_err = Some(Failure::RequestDevice {
                    adapter: format!("{} ({:?})", info.name, info.backend),
                    reason: e.to_string(),
                })
            }
        }
    }
    Err(last_err.unwrap_or(Failure::NoAdapter { tried }))
}

/// The process-wide device, created on first call.
///
/// # Errors
/// [`RenderError::NoAdapter`] (naming the packages to install) when neither a GPU nor a
/// software rasterizer is available. The failure is remembered: later calls return it too.
pub fn context() -> Result<&'static GpuContext, RenderError> {
    match CONTEXT.get_or_init(create) {
        Ok(ctx) => Ok(ctx),
        Err(Failure::NoAdapter { tried }) => Err(RenderError::NoAdapter {
            tried: tried.clone(),
        }),
        Err(Failure::RequestDevice { adapter, reason }) => Err(RenderError::RequestDevice {
            adapter: adapter.clone(),
            reason: reason.clone(),
        }),
    }
}
