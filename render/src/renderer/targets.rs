//! Per-camera render targets: the undistorted gray and depth textures, the camera uniform
//! and its bind group, the readback buffers (rows aligned to 256 bytes) and the remap table.

use crate::camera::CameraModel;
use crate::error::RenderError;
use crate::gpu::GpuContext;
use crate::remap::RemapTable;

use super::pipeline::{DEPTH_FORMAT, GRAY_FORMAT};
use super::view::undistorted_view;
use super::{RenderOptions, UndistortedView};

/// Everything one camera renders into and reads back from, reused every frame.
pub(super) struct CameraTarget {
    pub(super) model: CameraModel,
    pub(super) view: UndistortedView,
    /// `clip_from_world`, f32, column-major (64 bytes).
    pub(super) uniform: wgpu::Buffer,
    pub(super) camera_bind_group: wgpu::BindGroup,
    pub(super) gray: wgpu::Texture,
    pub(super) gray_view: wgpu::TextureView,
    pub(super) depth: wgpu::Texture,
    pub(super) depth_view: wgpu::TextureView,
    pub(super) gray_readback: wgpu::Buffer,
    pub(super) depth_readback: wgpu::Buffer,
    pub(super) gray_row_bytes: u32,
    pub(super) depth_row_bytes: u32,
    pub(super) remap: RemapTable,
}

fn align_256(n: u32) -> u32 {
    n.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
}

impl CameraTarget {
    /// The target of camera `index`.
    ///
    /// # Errors
    /// A field of view too wide for the device's texture limit.
    pub(super) fn new(
        ctx: &GpuContext,
        index: usize,
        model: &CameraModel,
        options: &RenderOptions,
        camera_layout: &wgpu::BindGroupLayout,
    ) -> Result<Self, RenderError> {
        let device = &ctx.device;
        let limit = ctx.limits.max_texture_dimension_2d;
        let view = undistorted_view(index, model, options, limit)?;
        let usage = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let gray = target_texture(device, "undistorted gray", &view, GRAY_FORMAT, usage);
        let depth = target_texture(device, "undistorted depth", &view, DEPTH_FORMAT, usage);
        let uniform = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("camera"),
            size: 64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let camera_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("camera"),
            layout: camera_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: uniform.as_entire_binding(),
            }],
        });
        let gray_row_bytes = align_256(view.width);
        let depth_row_bytes = align_256(view.width * 4);
        let readback = |label, bytes: u32| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: bytes as u64 * view.height as u64,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        Ok(Self {
            model: *model,
            view,
            uniform,
            camera_bind_group,
            gray_view: gray.create_view(&Default::default()),
            gray,
            depth_view: depth.create_view(&Default::default()),
            depth,
            gray_readback: readback("gray readback", gray_row_bytes),
            depth_readback: readback("depth readback", depth_row_bytes),
            gray_row_bytes,
            depth_row_bytes,
            remap: RemapTable::new(model, &view, options.supersample, gray_row_bytes as usize),
        })
    }
}

/// A single-level 2D texture the size of the undistorted view.
fn target_texture(
    device: &wgpu::Device,
    label: &str,
    view: &UndistortedView,
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width: view.width,
            height: view.height,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    })
}
