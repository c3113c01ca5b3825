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
//!
//! # Files
//!
//! | file | what |
//! |---|---|
//! | `renderer.rs` | [`RenderOptions`], [`RenderedFrame`], [`Renderer`]: setup and the public calls |
//! | `renderer/view.rs` | [`UndistortedView`]: the extent to cover, the projection matrix |
//! | `renderer/pipeline.rs` | shaders, bind-group layouts, vertex format, the mesh pipeline |
//! | `renderer/textures.rs` | texture keys, parallel generation, upload, material bind groups |
//! | `renderer/scene.rs` | mesh validation, vertex and index buffers, draws, culling and order |
//! | `renderer/targets.rs` | per-camera targets, uniforms, readback buffers, remap table |
//! | `renderer/frame.rs` | one ideal frame: uniforms, undistorted passes, copies, one submit |
//! | `renderer/readback.rs` | mapping the readback buffers, waiting, remap into the images |

mod frame;
mod pipeline;
mod readback;
mod scene;
mod targets;
mod textures;
mod view;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::camera::CameraModel;
use crate::effects::Photometric;
use crate::error::RenderError;
use crate::gpu::{self, GpuContext};
use crate::image::{DepthImage, GrayImage};
use crate::mesh::Scene;
use crate::texture::{TextureStyle, TextureStyles};

use pipeline::Layouts;
use scene::SceneBuffers;
use targets::CameraTarget;
pub use view::UndistortedView;

/// Rendering options (shared by all cameras of a renderer).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderOptions {
    /// Procedural texture parameters (texel density etc.).
    pub texture_style: TextureStyle,
    /// Surfaces whose procedural texture has this seed use this style instead of
    /// [`RenderOptions::texture_style`] (an appearance group's seed is
    /// [`crate::sim_world::appearance_group_seed`]). Empty: one style for the world.
    #[serde(default)]
    pub texture_overrides: Vec<(u64, TextureStyle)>,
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
            texture_overrides: Vec::new(),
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

/// Headless renderer of one static scene for a fixed set of cameras.
///
/// Holds only `Send + Sync` wgpu handles on the process-wide device, so it can be moved to a
/// producer thread and stream frames while the estimator runs.
pub struct Renderer {
    ctx: &'static GpuContext,
    mesh_pipeline: wgpu::RenderPipeline,
    scene: SceneBuffers,
    /// The moving objects (None without any).
    moving: Option<scene::MovingBuffers>,
    cameras: Vec<CameraTarget>,
    options: RenderOptions,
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
        Self::with_moving(scene, &Scene::default(), cameras, options)
    }

    /// [`Renderer::new`] with moving objects: `moving` holds one mesh per
    /// object in its own body frame, drawn where the last
    /// [`Renderer::set_moving_poses`] put it (its texture moves with it).
    ///
    /// # Errors
    /// As [`Renderer::new`].
    pub fn with_moving(
        scene: &Scene,
        moving: &Scene,
        cameras: &[CameraModel],
        options: RenderOptions,
    ) -> Result<Self, RenderError> {
        let ctx = gpu::context()?;
        for c in cameras {
            c.validate()?;
        }
        if !(options.supersample > 0.0 && options.supersample <= 4.0) {
            return Err(RenderError::InvalidCamera {
                field: "supersample",
                reason: format!("{} not in (0, 4]", options.supersample),
            });
        }
        let module = pipeline::shader_module(&ctx.device);
        let layouts = Layouts::new(&ctx.device);
        let mesh_pipeline = pipeline::mesh_pipeline(&ctx.device, &module, &layouts);
        let styles = TextureStyles {
            base: options.texture_style,
            by_seed: &options.texture_overrides,
        };
        let scene = scene::upload_scene(ctx, scene, &styles, &layouts.material)?;
        let moving = if moving.meshes.is_empty() {
            None
        } else {
            Some(scene::MovingBuffers::upload(
                ctx,
                moving,
                &styles,
                &layouts.material,
            )?)
        };
        let cameras = cameras
            .iter()
            .enumerate()
            .map(|(ci, model)| CameraTarget::new(ctx, ci, model, &options, &layouts.camera))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            ctx,
            mesh_pipeline,
            scene,
            moving,
            cameras,
            options,
        })
    }

    /// Places the moving objects for the following renders: one
    /// `world_from_body` per mesh of the `moving` scene (nothing to do
    /// without moving objects).
    ///
    /// # Errors
    /// A pose count that is not the number of moving meshes.
    pub fn set_moving_poses(
        &mut self,
        world_from_body: &[Isometry3<f64>],
    ) -> Result<(), RenderError> {
        match self.moving.as_mut() {
            Some(m) => m.set_poses(self.ctx, world_from_body),
            None if world_from_body.is_empty() => Ok(()),
            None => Err(RenderError::PoseCount {
                expected: 0,
                got: world_from_body.len(),
            }),
        }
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
}

impl Renderer {
    /// Render a rolling-shutter frame in row bands: `bands[b][camera]` is the
    /// pose of each camera at the exposure time of band `b`, and band `b` of
    /// `bands.len()` equal bands (rows `b·h/K .. (b+1)·h/K`) is taken from
    /// the render at that pose. Images and depth are composed band by band;
    /// the reported poses are band 0's (the first row, the frame's stamp).
    /// The residual error against a per-row shutter is the motion over half
    /// a band's readout (`readout / (2K)`). Effects are applied once, to the
    /// composed image.
    ///
    /// # Errors
    /// As [`Renderer::render`]; also when `bands` is empty.
    pub fn render_rolling_shutter(
        &mut self,
        bands: &[Vec<Isometry3<f64>>],
        t_ns: i64,
    ) -> Result<RenderedFrame, RenderError> {
        let Some(first) = bands.first() else {
            return Err(RenderError::PoseCount {
                expected: self.cameras.len(),
                got: 0,
            });
        };
        let mut frame = self.render_ideal(first, t_ns)?;
        let k = bands.len();
        for (b, poses) in bands.iter().enumerate().skip(1) {
            let f = self.render_ideal(poses, t_ns)?;
            for (dst, src) in frame.images.iter_mut().zip(&f.images) {
                let (w, h) = (dst.width as usize, dst.height as usize);
                let rows = (b * h / k)..((b + 1) * h / k);
                dst.data[rows.start * w..rows.end * w]
                    .copy_from_slice(&src.data[rows.start * w..rows.end * w]);
            }
            for (dst, src) in frame.depths.iter_mut().zip(&f.depths) {
                let (w, h) = (dst.width as usize, dst.height as usize);
                let rows = (b * h / k)..((b + 1) * h / k);
                dst.data[rows.start * w..rows.end * w]
                    .copy_from_slice(&src.data[rows.start * w..rows.end * w]);
            }
        }
        if let Some(p) = &self.options.photometric {
            for (ci, img) in frame.images.iter_mut().enumerate() {
                p.apply(img, ci as u64, t_ns);
            }
        }
        Ok(frame)
    }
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
