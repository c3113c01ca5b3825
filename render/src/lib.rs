//! Headless wgpu camera for the simulator: rendered grayscale images of the world's shapes
//! with exact ground truth (pose, metric depth), on a GPU or Mesa's lavapipe.
//!
//! | module | what |
//! |---|---|
//! | [`camera`] | pinhole + radtan / equidistant models, `project` / `unproject` |
//! | [`mesh`] | the neutral [`Scene`] and tessellation of shapes into textured meshes |
//! | [`texture`] | seeded procedural dead-leaves textures with mip chains |
//! | [`gpu`] | the one shared device of the process |
//! | [`renderer`] | [`Renderer`]: undistorted GPU pass, readback |
//! | [`remap`] | distortion remap table (CPU), gray and depth |
//! | [`effects`] | noise, gain, vignetting, defocus (motion blur in [`Renderer::render_motion_blur`]) |
//! | [`exposure`] | the sensor: exposure time, analog gain, auto exposure, per-frame effects |
//! | [`image`] | [`GrayImage`], [`DepthImage`], atomic PNG writers |
//! | [`analysis`] | FAST-9, grid coverage, pyramidal LK (to measure the images) |
//! | [`bench`](mod@bench) | frames/s of render + readback |
//! | [`sim_world`] | `sim::World` → [`Scene`] |
//!
//! Frames: `world_from_camera` maps camera coordinates (x right, y down, z forward) to
//! world coordinates; pixel centres are at integer coordinates (see [`camera`]). Time is
//! integer nanoseconds.
//!
//! Requirements on a machine without a GPU: `apt-get install -y mesa-vulkan-drivers
//! libvulkan1` (lavapipe). wgpu's GL backend (Mesa llvmpipe through EGL) is the fallback.
#![deny(missing_docs)]

pub mod analysis;
pub mod bench;
mod box_muller;
pub mod camera;
pub mod effects;
pub mod error;
pub mod exposure;
pub mod gpu;
pub mod image;
pub mod mesh;
pub mod remap;
pub mod renderer;
pub mod sim_world;
pub mod texture;

pub use camera::{CameraIntrinsics, CameraModel, Distortion};
pub use effects::Photometric;
pub use error::RenderError;
pub use exposure::{AutoExposure, Exposure, SensorModel};
pub use image::{DepthImage, GrayImage, write_depth_png_mm, write_gray_png};
pub use mesh::{Scene, TexturedMesh, shape_mesh};
pub use renderer::{RenderOptions, RenderedFrame, Renderer, UndistortedView};
pub use texture::{TextureSpec, TextureStyle, TextureStyles};
