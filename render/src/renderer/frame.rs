//! One ideal frame (no photometric effects): the camera uniforms, the undistorted pass of
//! every camera and the copies of its targets into the readback buffers, in one command
//! buffer and one submit; then the readback and remap of [`super::readback`].

use nalgebra::{Isometry3, Matrix4};

use crate::error::RenderError;

use super::readback;
use super::scene::draw_order;
use super::targets::CameraTarget;
use super::{RenderedFrame, Renderer};

impl Renderer {
    /// Render, read back and remap one frame without photometric effects.
    pub(super) fn render_ideal(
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
        self.write_camera_uniforms(world_from_camera);
        let mut encoder = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        for (cam, pose) in self.cameras.iter().zip(world_from_camera) {
            let order = draw_order(&self.scene.draws, &cam.view, pose);
            let moving_order = self
                .moving
                .as_ref()
                .map(|m| draw_order(&m.buffers.draws, &cam.view, pose))
                .unwrap_or_default();
            self.encode_undistorted_pass(&mut encoder, cam, &order, &moving_order);
            encode_readback_copies(&mut encoder, cam, self.options.depth);
        }
        ctx.queue.submit([encoder.finish()]);
        readback::map_and_wait(ctx, &self.cameras, self.options.depth)?;
        let (images, depths) = readback::remap_mapped(&self.cameras, &self.options)?;
        Ok(RenderedFrame {
            t_ns,
            images,
            depths,
            world_from_camera: world_from_camera.to_vec(),
        })
    }

    /// Each camera's `clip_from_world = clip_from_camera · camera_from_world`, as f32.
    fn write_camera_uniforms(&self, world_from_camera: &[Isometry3<f64>]) {
        let near = self.options.near_m;
        for (cam, pose) in self.cameras.iter().zip(world_from_camera) {
            let m = cam.view.clip_from_camera(near) * pose.inverse().to_homogeneous();
            let m32: Matrix4<f32> = m.cast();
            self.ctx
                .queue
                .write_buffer(&cam.uniform, 0, bytemuck::cast_slice(m32.as_slice()));
        }
    }

    /// The undistorted pass of one camera: clear gray to the background and depth to 0
    /// (nothing hit), then the draws in `order`.
    fn encode_undistorted_pass(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        cam: &CameraTarget,
        order: &[usize],
        moving_order: &[usize],
    ) {
        let bg = self.options.background_gray as f64;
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
        pass.set_vertex_buffer(0, self.scene.vertices.slice(..));
        pass.set_index_buffer(self.scene.indices.slice(..), wgpu::IndexFormat::Uint32);
        for &i in order {
            let d = &self.scene.draws[i];
            pass.set_bind_group(1, &d.bind_group, &[]);
            pass.draw_indexed(d.indices.clone(), 0, 0..1);
        }
        if let Some(m) = &self.moving {
            pass.set_vertex_buffer(0, m.buffers.vertices.slice(..));
            pass.set_index_buffer(m.buffers.indices.slice(..), wgpu::IndexFormat::Uint32);
            for &i in moving_order {
                let d = &m.buffers.draws[i];
                pass.set_bind_group(1, &d.bind_group, &[]);
                pass.draw_indexed(d.indices.clone(), 0, 0..1);
            }
        }
    }
}

/// Copy one camera's gray target (and its depth, with `depth`) into its readback buffers.
fn encode_readback_copies(encoder: &mut wgpu::CommandEncoder, cam: &CameraTarget, depth: bool) {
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
        encoder,
        &cam.gray,
        wgpu::TextureAspect::All,
        &cam.gray_readback,
        cam.gray_row_bytes,
    );
    if depth {
        copy(
            encoder,
            &cam.depth,
            wgpu::TextureAspect::DepthOnly,
            &cam.depth_readback,
            cam.depth_row_bytes,
        );
    }
}
