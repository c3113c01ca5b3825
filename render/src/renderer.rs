//! The renderer: scene upload, per-camera render targets, the two passes, readback.
//!
//! # Pipeline (per camera, per frame)
//!
//! 1. **Undistorted pass (GPU).** The scene is drawn unlit (gray = texture albedo, trilinear,
//!    no anisotropy, back faces culled, meshes near to far) into an `R8Unorm` colour target
//!    plus a `Depth32Float` depth buffer by an ideal pinhole camera with the same pose,
//!    focal lengths `s·fx, s·fy` (`s` = [`RenderOptions::supersample`]) and a field of view
//!    covering the rays of every output pixel plus a margin. Depth is reversed-Z with an
//!    infinite far plane, `d = near / z`, cleared to 0 (= nothing hit): relative depth
//!    precision ≈ 6e-8 at any range.
//! 2. **Readback** of both through mapped buffers with 256-byte-aligned rows, reused every
//!    frame; one submit and one wait for all cameras.
//! 3. **Remap (CPU)** through the distortion table of [`crate::remap`] (bilinear, exact
//!    f64 ray positions), gray and metric depth, rows split over the cores.
//!
//! # Accuracy
//!
//! The geometry of the output image is exact up to the f32 bilinear weights (≈ 1e-6 px) and
//! f32 vertex positions (≈ 1e-6 relative). Edges in the undistorted render are
//! point-sampled (no MSAA), so an edge's position within one pixel is quantized to `1/s`
//! output pixels: the centroid of an 8 cm marker is recovered to ≤ 0.26 px at `s = 1` and
//! ≤ 0.07 px at `s = 2` (`tests/projection.rs`). Depth is exact to f32 precision on planar
//! surfaces (9e-5 m worst over the test points); at creases and silhouettes it falls back
//! to the nearest texel (error ≤ half a pixel's depth gradient; 8 mm worst against the
//! simulator's ray casts, `tests/sim_world.rs`).

use std::ops::Range;
use std::sync::mpsc;

/// Longest wait for the readback buffers to be mapped.
const MAP_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(60);

use nalgebra::{Isometry3, Matrix4, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{CameraModel, Distortion};
use crate::effects::Photometric;
use crate::error::RenderError;
use crate::gpu::{self, GpuContext};
use crate::image::{DepthImage, GrayImage};
use crate::mesh::Scene;
use crate::remap::RemapTable;
use crate::texture::{self, TextureSpec, TextureStyle, texture_dim_for_extent};

/// Rendering options (shared by all cameras of a renderer).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderOptions {
    /// Procedural texture parameters (texel density etc.).
    pub texture_style: TextureStyle,
    /// Resolution of the undistorted render relative to the output focal length. 1.0 is
    /// fastest; 2.0 anti-aliases geometric edges (4 exactly mapped taps per output pixel)
    /// at about 4x the GPU cost. Marker centroid error: ≤ 0.26 px at 1.0, ≤ 0.07 px at 2.0.
    pub supersample: f64,
    /// Near clipping plane, metres.
    pub near_m: f64,
    /// Gray level where no surface is hit, `[0, 1]`.
    pub background_gray: f32,
    /// Margin around the undistorted extent of the image, render texels.
    pub margin_px: u32,
    /// Read back depth images (skip to save ~1/3 of the readback cost).
    pub depth: bool,
    /// Photometric effects applied after readback (`None` = ideal albedo image).
    pub photometric: Option<Photometric>,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            texture_style: TextureStyle::default(),
            supersample: 1.0,
            near_m: 0.05,
            background_gray: 0.0,
            margin_px: 3,
            depth: true,
            photometric: None,
        }
    }
}

/// One rendered frame: an image and a depth image per camera, with the poses used.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderedFrame {
    /// Timestamp, integer nanoseconds (as passed to [`Renderer::render`]).
    pub t_ns: i64,
    /// 8-bit gray image per camera.
    pub images: Vec<GrayImage>,
    /// Depth per camera (empty when [`RenderOptions::depth`] is off).
    pub depths: Vec<DepthImage>,
    /// Pose of each camera in the world frame.
    pub world_from_camera: Vec<Isometry3<f64>>,
}

/// Pinhole parameters of the undistorted render of one camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UndistortedView {
    /// Width, texels.
    pub width: u32,
    /// Height, texels.
    pub height: u32,
    /// Focal length x, texels.
    pub fx: f64,
    /// Focal length y, texels.
    pub fy: f64,
    /// Principal point x (pixel-centre convention), texels.
    pub cx: f64,
    /// Principal point y, texels.
    pub cy: f64,
}

const GRAY_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R8Unorm;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Vertex {
    position: [f32; 3],
    uv: [f32; 2],
}

struct Draw {
    bind_group: wgpu::BindGroup,
    indices: Range<u32>,
    /// Bounding sphere (world frame) for frustum culling.
    centre: Vector3<f64>,
    radius: f64,
    /// Bounding box (world frame) for near-to-far ordering.
    lo: Vector3<f64>,
    hi: Vector3<f64>,
}

struct CameraTarget {
    model: CameraModel,
    view: UndistortedView,
    uniform: wgpu::Buffer,
    camera_bind_group: wgpu::BindGroup,
    gray: wgpu::Texture,
    gray_view: wgpu::TextureView,
    depth: wgpu::Texture,
    depth_view: wgpu::TextureView,
    gray_readback: wgpu::Buffer,
    depth_readback: wgpu::Buffer,
    gray_row_bytes: u32,
    depth_row_bytes: u32,
    remap: RemapTable,
}

/// Headless renderer of one static scene for a fixed set of cameras.
///
/// Holds only `Send + Sync` wgpu handles on the process-wide device, so it can be moved to a
/// producer thread and stream frames while the estimator runs.
pub struct Renderer {
    ctx: &'static GpuContext,
    mesh_pipeline: wgpu::RenderPipeline,
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    draws: Vec<Draw>,
    cameras: Vec<CameraTarget>,
    options: RenderOptions,
}

fn align_256(n: u32) -> u32 {
    n.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
}

/// Pinhole view covering the undistorted extent of the whole image (with a one-pixel ring
/// beyond the border, for the footprint filter) plus a margin.
fn undistorted_view(
    index: usize,
    model: &CameraModel,
    options: &RenderOptions,
    limit: u32,
) -> Result<UndistortedView, RenderError> {
    let k = &model.intrinsics;
    if model.distortion == Distortion::None && options.supersample == 1.0 {
        // The output image itself: the remap is an exact copy.
        return Ok(UndistortedView {
            width: model.width,
            height: model.height,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
        });
    }
    let (mut lo, mut hi) = (Vector2::repeat(f64::MAX), Vector2::repeat(f64::MIN));
    let (w, h) = (model.width as i64, model.height as i64);
    let mut visit = |u: i64, v: i64| {
        let pd = Vector2::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy);
        if let Some(n) = model.undistort(pd) {
            lo = lo.inf(&n);
            hi = hi.sup(&n);
        }
    };
    // The extreme rays of radtan/equidistant lie on the border; scan it densely and the
    // interior sparsely (a non-monotonic model may bulge inside).
    for u in -1..=w {
        visit(u, -1);
        visit(u, h);
    }
    for v in -1..=h {
        visit(-1, v);
        visit(w, v);
    }
    for v in (0..h).step_by(8) {
        for u in (0..w).step_by(8) {
            visit(u, v);
        }
    }
    let s = options.supersample;
    let (fx, fy) = (s * k.fx, s * k.fy);
    let margin = options.margin_px as f64 + 1.0;
    let width_f = (hi.x - lo.x) * fx + 2.0 * margin;
    let height_f = (hi.y - lo.y) * fy + 2.0 * margin;
    if !(width_f.is_finite() && height_f.is_finite())
        || width_f > limit as f64
        || height_f > limit as f64
    {
        return Err(RenderError::RenderTargetTooLarge {
            camera: index,
            width: width_f.min(u32::MAX as f64) as u32,
            height: height_f.min(u32::MAX as f64) as u32,
            limit,
        });
    }
    let (width, height) = (width_f.ceil() as u32, height_f.ceil() as u32);
    // Centre the covered extent in the (rounded-up) target.
    let cx = -lo.x * fx + margin + (width as f64 - width_f) / 2.0;
    let cy = -lo.y * fy + margin + (height as f64 - height_f) / 2.0;
    Ok(UndistortedView {
        width,
        height,
        fx,
        fy,
        cx,
        cy,
    })
}

impl UndistortedView {
    /// `clip_from_camera` for wgpu (NDC y up, z ∈ [0, 1]) with reversed-Z, infinite far.
    fn clip_from_camera(&self, near: f64) -> Matrix4<f64> {
        let (w, h) = (self.width as f64, self.height as f64);
        Matrix4::new(
            2.0 * self.fx / w,
            0.0,
            2.0 * (self.cx + 0.5) / w - 1.0,
            0.0,
            0.0,
            -2.0 * self.fy / h,
            1.0 - 2.0 * (self.cy + 0.5) / h,
            0.0,
            0.0,
            0.0,
            0.0,
            near,
            0.0,
            0.0,
            1.0,
            0.0,
        )
    }
}

impl Renderer {
    /// Upload a scene (textures generated here, once) and set up one target per camera.
    ///
    /// # Errors
    /// No adapter (with the packages to install), an invalid camera, a field of view too
    /// wide for the device's texture limit, or a malformed mesh.
    pub fn new(
        scene: &Scene,
        cameras: &[CameraModel],
        options: RenderOptions,
    ) -> Result<Self, RenderError> {
        let ctx = gpu::context()?;
        let device = &ctx.device;
        for c in cameras {
            c.validate()?;
        }
        if !(options.supersample > 0.0 && options.supersample <= 4.0) {
            return Err(RenderError::InvalidCamera {
                field: "supersample",
                reason: format!("{} not in (0, 4]", options.supersample),
            });
        }

        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("render shaders"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shaders.wgsl").into()),
        });

        // --- Layouts -------------------------------------------------------------------
        let camera_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("camera"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let material_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("material"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
            ],
        });
        // --- Pipelines -----------------------------------------------------------------
        let mesh_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("mesh"),
            bind_group_layouts: &[Some(&camera_layout), Some(&material_layout)],
            immediate_size: 0,
        });
        let vertex_attributes = [
            wgpu::VertexAttribute {
                format: wgpu::VertexFormat::Float32x3,
                offset: 0,
                shader_location: 0,
            },
            wgpu::VertexAttribute {
                format: wgpu::VertexFormat::Float32x2,
                offset: 12,
                shader_location: 1,
            },
        ];
        let mesh_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("mesh"),
            layout: Some(&mesh_layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_mesh"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<Vertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &vertex_attributes,
                })],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                front_face: wgpu::FrontFace::Ccw,
                cull_mode: Some(wgpu::Face::Back),
                ..Default::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Greater),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_mesh"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: GRAY_FORMAT,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        // --- Geometry and textures -----------------------------------------------------
        let style = options.texture_style;
        let mut vertex_data: Vec<Vertex> = Vec::new();
        let mut index_data: Vec<u32> = Vec::new();
        // Texture key → (spec, width, height); meshes grouped by key into one draw each.
        let mut keys: Vec<(TextureSpec, u32, u32)> = Vec::new();
        let mut mesh_key = Vec::with_capacity(scene.meshes.len());
        for (i, m) in scene.meshes.iter().enumerate() {
            if m.positions.len() != m.surface_m.len() {
                return Err(RenderError::InvalidMesh {
                    mesh: i,
                    reason: format!(
                        "{} positions but {} surface coordinates",
                        m.positions.len(),
                        m.surface_m.len()
                    ),
                });
            }
            if m.indices.len() % 3 != 0
                || m.indices.iter().any(|&k| k as usize >= m.positions.len())
            {
                return Err(RenderError::InvalidMesh {
                    mesh: i,
                    reason: "index out of range or not a triangle list".into(),
                });
            }
            let (w, h) = match m.texture {
                TextureSpec::Solid { .. } => (1, 1),
                TextureSpec::Procedural { .. } => (
                    texture_dim_for_extent(m.texture_extent_m[0], &style),
                    texture_dim_for_extent(m.texture_extent_m[1], &style),
                ),
            };
            let key = (m.texture, w, h);
            let k = keys.iter().position(|x| *x == key).unwrap_or_else(|| {
                keys.push(key);
                keys.len() - 1
            });
            mesh_key.push(k);
        }
        let chains = generate_textures(&keys, &style);
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("albedo"),
            address_mode_u: wgpu::AddressMode::Repeat,
            address_mode_v: wgpu::AddressMode::Repeat,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            mipmap_filter: wgpu::MipmapFilterMode::Linear,
            anisotropy_clamp: 1,
            ..Default::default()
        });
        let bind_groups: Vec<wgpu::BindGroup> = chains
            .iter()
            .map(|chain| {
                let view = upload_texture(ctx, chain);
                device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("material"),
                    layout: &material_layout,
                    entries: &[
                        wgpu::BindGroupEntry {
                            binding: 0,
                            resource: wgpu::BindingResource::TextureView(&view),
                        },
                        wgpu::BindGroupEntry {
                            binding: 1,
                            resource: wgpu::BindingResource::Sampler(&sampler),
                        },
                    ],
                })
            })
            .collect();
        // One draw per mesh (sorted near to far per camera and frame, for early depth
        // rejection); bind groups shared between meshes with the same texture.
        let mut draws = Vec::new();
        for (mi, m) in scene.meshes.iter().enumerate() {
            let k = mesh_key[mi];
            let start = index_data.len() as u32;
            let base = vertex_data.len() as u32;
            let (tw, th) = (keys[k].1 as f64, keys[k].2 as f64);
            let tpm = style.texels_per_metre;
            let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
            for (p, s) in m.positions.iter().zip(&m.surface_m) {
                lo = lo.inf(&p.coords);
                hi = hi.sup(&p.coords);
                vertex_data.push(Vertex {
                    position: [p.x as f32, p.y as f32, p.z as f32],
                    uv: [(s[0] * tpm / tw) as f32, (s[1] * tpm / th) as f32],
                });
            }
            index_data.extend(m.indices.iter().map(|&i| i + base));
            let end = index_data.len() as u32;
            if end > start {
                draws.push(Draw {
                    bind_group: bind_groups[k].clone(),
                    indices: start..end,
                    centre: (lo + hi) / 2.0,
                    radius: (hi - lo).norm() / 2.0,
                    lo,
                    hi,
                });
            }
        }
        if vertex_data.is_empty() {
            vertex_data.push(Vertex {
                position: [0.0; 3],
                uv: [0.0; 2],
            });
            index_data.extend([0, 0, 0]);
        }
        let vertices = create_buffer_init(
            ctx,
            "vertices",
            bytemuck::cast_slice(&vertex_data),
            wgpu::BufferUsages::VERTEX,
        );
        let indices = create_buffer_init(
            ctx,
            "indices",
            bytemuck::cast_slice(&index_data),
            wgpu::BufferUsages::INDEX,
        );

        // --- Per-camera targets --------------------------------------------------------
        let limit = ctx.limits.max_texture_dimension_2d;
        let mut targets = Vec::with_capacity(cameras.len());
        for (ci, model) in cameras.iter().enumerate() {
            let view = undistorted_view(ci, model, &options, limit)?;
            let tex = |label, w, h, format, usage| {
                device.create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d {
                        width: w,
                        height: h,
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage,
                    view_formats: &[],
                })
            };
            let usage = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
            let gray = tex(
                "undistorted gray",
                view.width,
                view.height,
                GRAY_FORMAT,
                usage,
            );
            let depth = tex(
                "undistorted depth",
                view.width,
                view.height,
                DEPTH_FORMAT,
                usage,
            );
            let uniform = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("camera"),
                size: 64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let camera_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("camera"),
                layout: &camera_layout,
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
            targets.push(CameraTarget {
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
            });
        }
        Ok(Self {
            ctx,
            mesh_pipeline,
            vertices,
            indices,
            draws,
            cameras: targets,
            options,
        })
    }

    /// The cameras, in the order of [`RenderedFrame::images`].
    pub fn cameras(&self) -> Vec<CameraModel> {
        self.cameras.iter().map(|c| c.model).collect()
    }

    /// The undistorted pinhole view rendered for camera `index` before the remap.
    pub fn undistorted_view(&self, index: usize) -> Option<UndistortedView> {
        self.cameras.get(index).map(|c| c.view)
    }

    /// The options this renderer was built with.
    pub fn options(&self) -> &RenderOptions {
        &self.options
    }

    /// Change the photometric effects (exposure, noise, …) for the following frames.
    pub fn set_photometric(&mut self, photometric: Option<Photometric>) {
        self.options.photometric = photometric;
    }

    /// Adapter the renderer runs on, e.g. `"llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)"`.
    pub fn adapter_name(&self) -> String {
        format!(
            "{} ({:?})",
            self.ctx.adapter_info.name, self.ctx.adapter_info.backend
        )
    }

    /// Render one frame: one pose per camera (`world_from_camera`, camera frame x right,
    /// y down, z forward), stamped `t_ns`.
    ///
    /// # Errors
    /// Wrong number of poses, or a failed readback (device lost).
    pub fn render(
        &mut self,
        world_from_camera: &[Isometry3<f64>],
        t_ns: i64,
    ) -> Result<RenderedFrame, RenderError> {
        let mut frame = self.render_ideal(world_from_camera, t_ns)?;
        if let Some(p) = &self.options.photometric {
            for (ci, img) in frame.images.iter_mut().enumerate() {
                p.apply(img, ci as u64, t_ns);
            }
        }
        Ok(frame)
    }

    /// Render with motion blur: the images are the mean of one render per sub-frame pose
    /// (`subframes[k][camera]`, spread over the exposure time), effects applied once to the
    /// mean. Depth and the reported pose are those of the middle sub-frame.
    ///
    /// # Errors
    /// As [`Renderer::render`]; also when `subframes` is empty.
    pub fn render_motion_blur(
        &mut self,
        subframes: &[Vec<Isometry3<f64>>],
        t_ns: i64,
    ) -> Result<RenderedFrame, RenderError> {
        if subframes.is_empty() {
            return Err(RenderError::PoseCount {
                expected: self.cameras.len(),
                got: 0,
            });
        }
        let mid = subframes.len() / 2;
        let mut sums: Vec<Vec<f32>> = self
            .cameras
            .iter()
            .map(|c| vec![0.0; (c.model.width * c.model.height) as usize])
            .collect();
        let mut middle = None;
        for (k, poses) in subframes.iter().enumerate() {
            let f = self.render_ideal(poses, t_ns)?;
            for (s, img) in sums.iter_mut().zip(&f.images) {
                for (a, &b) in s.iter_mut().zip(&img.data) {
                    *a += b as f32;
                }
            }
            if k == mid {
                middle = Some(f);
            }
        }
        let mut frame = middle.expect("mid < len");
        let n = subframes.len() as f32;
        for (img, s) in frame.images.iter_mut().zip(&sums) {
            for (d, &v) in img.data.iter_mut().zip(s) {
                *d = (v / n + 0.5).min(255.0) as u8;
            }
        }
        if let Some(p) = &self.options.photometric {
            for (ci, img) in frame.images.iter_mut().enumerate() {
                p.apply(img, ci as u64, t_ns);
            }
        }
        Ok(frame)
    }

    fn render_ideal(
        &mut self,
        world_from_camera: &[Isometry3<f64>],
        t_ns: i64,
    ) -> Result<RenderedFrame, RenderError> {
        if world_from_camera.len() != self.cameras.len() {
            return Err(RenderError::PoseCount {
                expected: self.cameras.len(),
                got: world_from_camera.len(),
            });
        }
        let ctx = self.ctx;
        let near = self.options.near_m;
        for (cam, pose) in self.cameras.iter().zip(world_from_camera) {
            let m = cam.view.clip_from_camera(near) * pose.inverse().to_homogeneous();
            let m32: Matrix4<f32> = m.cast();
            ctx.queue
                .write_buffer(&cam.uniform, 0, bytemuck::cast_slice(m32.as_slice()));
        }
        let mut encoder = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        let bg = self.options.background_gray as f64;
        for (cam, pose) in self.cameras.iter().zip(world_from_camera) {
            let order = draw_order(&self.draws, &cam.view, pose);
            {
                let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("undistorted"),
                    color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                        view: &cam.gray_view,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Clear(wgpu::Color {
                                r: bg,
                                g: 0.0,
                                b: 0.0,
                                a: 1.0,
                            }),
                            store: wgpu::StoreOp::Store,
                        },
                    })],
                    depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                        view: &cam.depth_view,
                        depth_ops: Some(wgpu::Operations {
                            load: wgpu::LoadOp::Clear(0.0),
                            store: wgpu::StoreOp::Store,
                        }),
                        stencil_ops: None,
                    }),
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                });
                pass.set_pipeline(&self.mesh_pipeline);
                pass.set_bind_group(0, &cam.camera_bind_group, &[]);
                pass.set_vertex_buffer(0, self.vertices.slice(..));
                pass.set_index_buffer(self.indices.slice(..), wgpu::IndexFormat::Uint32);
                for &i in &order {
                    let d = &self.draws[i];
                    pass.set_bind_group(1, &d.bind_group, &[]);
                    pass.draw_indexed(d.indices.clone(), 0, 0..1);
                }
            }
            let size = wgpu::Extent3d {
                width: cam.view.width,
                height: cam.view.height,
                depth_or_array_layers: 1,
            };
            let copy = |encoder: &mut wgpu::CommandEncoder, tex, aspect, buf, row| {
                encoder.copy_texture_to_buffer(
                    wgpu::TexelCopyTextureInfo {
                        texture: tex,
                        mip_level: 0,
                        origin: wgpu::Origin3d::ZERO,
                        aspect,
                    },
                    wgpu::TexelCopyBufferInfo {
                        buffer: buf,
                        layout: wgpu::TexelCopyBufferLayout {
                            offset: 0,
                            bytes_per_row: Some(row),
                            rows_per_image: Some(cam.view.height),
                        },
                    },
                    size,
                );
            };
            copy(
                &mut encoder,
                &cam.gray,
                wgpu::TextureAspect::All,
                &cam.gray_readback,
                cam.gray_row_bytes,
            );
            if self.options.depth {
                let aspect = wgpu::TextureAspect::DepthOnly;
                copy(
                    &mut encoder,
                    &cam.depth,
                    aspect,
                    &cam.depth_readback,
                    cam.depth_row_bytes,
                );
            }
        }
        ctx.queue.submit([encoder.finish()]);

        let (tx, rx) = mpsc::channel();
        let mut pending = 0;
        for cam in &self.cameras {
            let bufs: &[&wgpu::Buffer] = if self.options.depth {
                &[&cam.gray_readback, &cam.depth_readback]
            } else {
                &[&cam.gray_readback]
            };
            for b in bufs {
                let tx = tx.clone();
                b.map_async(wgpu::MapMode::Read, .., move |r| {
                    let _ = tx.send(r);
                });
                pending += 1;
            }
        }
        drop(tx);
        ctx.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        // The device is shared: another thread's poll may be the one running our
        // map callbacks, so wait for them on the channel (polling again while
        // waiting) instead of expecting them to have run already.
        let deadline = std::time::Instant::now() + MAP_TIMEOUT;
        let mut received = 0;
        while received < pending {
            match rx.recv_timeout(std::time::Duration::from_millis(20)) {
                Ok(Ok(())) => received += 1,
                Ok(Err(e)) => return Err(RenderError::Readback(e.to_string())),
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if std::time::Instant::now() > deadline {
                        return Err(RenderError::Readback(format!(
                            "buffer map callbacks did not run within {} s",
                            MAP_TIMEOUT.as_secs()
                        )));
                    }
                    ctx.device
                        .poll(wgpu::PollType::Poll)
                        .map_err(|e| RenderError::Readback(e.to_string()))?;
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(RenderError::Readback(
                        "buffer map callback was dropped without running".into(),
                    ));
                }
            }
        }
        let mut images = Vec::with_capacity(self.cameras.len());
        let mut depths = Vec::new();
        let near = self.options.near_m as f32;
        for cam in &self.cameras {
            let (w, h) = cam.remap.size();
            {
                let view = cam
                    .gray_readback
                    .get_mapped_range(..)
                    .map_err(|e| RenderError::Readback(e.to_string()))?;
                let mut data = vec![0u8; w * h];
                cam.remap.gray(&view, &mut data);
                images.push(GrayImage {
                    width: w as u32,
                    height: h as u32,
                    data,
                });
            }
            cam.gray_readback.unmap();
            if self.options.depth {
                {
                    let view = cam
                        .depth_readback
                        .get_mapped_range(..)
                        .map_err(|e| RenderError::Readback(e.to_string()))?;
                    let src: &[f32] = bytemuck::cast_slice(&view);
                    let mut data = vec![0f32; w * h];
                    cam.remap
                        .depth(src, cam.depth_row_bytes as usize / 4, near, &mut data);
                    depths.push(DepthImage {
                        width: w as u32,
                        height: h as u32,
                        data,
                    });
                }
                cam.depth_readback.unmap();
            }
        }
        Ok(RenderedFrame {
            t_ns,
            images,
            depths,
            world_from_camera: world_from_camera.to_vec(),
        })
    }
}

/// Draws whose bounding sphere meets the view frustum, nearest first.
fn draw_order(
    draws: &[Draw],
    view: &UndistortedView,
    world_from_camera: &Isometry3<f64>,
) -> Vec<usize> {
    let camera_from_world = world_from_camera.inverse();
    // Frustum side planes through the optical centre, inward normals, camera frame.
    let (w, h) = (view.width as f64, view.height as f64);
    let xs = [(-0.5 - view.cx) / view.fx, (w - 0.5 - view.cx) / view.fx];
    let ys = [(-0.5 - view.cy) / view.fy, (h - 0.5 - view.cy) / view.fy];
    let normals = [
        Vector3::new(1.0, 0.0, -xs[0]).normalize(),
        Vector3::new(-1.0, 0.0, xs[1]).normalize(),
        Vector3::new(0.0, 1.0, -ys[0]).normalize(),
        Vector3::new(0.0, -1.0, ys[1]).normalize(),
    ];
    let eye = world_from_camera.translation.vector;
    let mut keyed: Vec<(f64, usize)> = draws
        .iter()
        .enumerate()
        .filter_map(|(i, d)| {
            let c = camera_from_world * nalgebra::Point3::from(d.centre);
            let visible = normals.iter().all(|n| n.dot(&c.coords) >= -d.radius) && c.z >= -d.radius;
            // Distance from the eye to the box (walls are thin boxes: their real distance).
            let gap = (d.lo - eye).sup(&Vector3::zeros()).sup(&(eye - d.hi));
            visible.then(|| (gap.norm(), i))
        })
        .collect();
    keyed.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    keyed.into_iter().map(|(_, i)| i).collect()
}

fn create_buffer_init(
    ctx: &GpuContext,
    label: &str,
    data: &[u8],
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    // Sizes must be multiples of 4 (COPY_BUFFER_ALIGNMENT) and non-zero.
    let size = (data.len() as u64).max(4).div_ceil(4) * 4;
    let buf = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size,
        usage: usage | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut padded = data.to_vec();
    padded.resize(size as usize, 0);
    ctx.queue.write_buffer(&buf, 0, &padded);
    buf
}

fn upload_texture(ctx: &GpuContext, chain: &texture::MipChain) -> wgpu::TextureView {
    let tex = ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("albedo"),
        size: wgpu::Extent3d {
            width: chain.width,
            height: chain.height,
            depth_or_array_layers: 1,
        },
        mip_level_count: chain.levels.len() as u32,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: GRAY_FORMAT,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    for (level, data) in chain.levels.iter().enumerate() {
        let w = (chain.width >> level).max(1);
        let h = (chain.height >> level).max(1);
        ctx.queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &tex,
                mip_level: level as u32,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            data,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(w),
                rows_per_image: Some(h),
            },
            wgpu::Extent3d {
                width: w,
                height: h,
                depth_or_array_layers: 1,
            },
        );
    }
    tex.create_view(&Default::default())
}

/// Generate all textures, in parallel over the available cores (each one deterministic).
fn generate_textures(
    keys: &[(TextureSpec, u32, u32)],
    style: &TextureStyle,
) -> Vec<texture::MipChain> {
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .min(keys.len().max(1));
    let mut out: Vec<Option<texture::MipChain>> = vec![None; keys.len()];
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(&mut out);
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if i >= keys.len() {
                        break;
                    }
                    let (spec, w, h) = keys[i];
                    let chain = texture::build_texture(&spec, w, h, style);
                    results.lock().expect("texture worker panicked")[i] = Some(chain);
                }
            });
        }
    });
    out.into_iter()
        .map(|c| c.expect("every texture generated"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renderer_is_send() {
        fn assert_send<T: Send>() {}
        assert_send::<Renderer>();
    }
}
