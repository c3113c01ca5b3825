//! Readback: map every camera's readback buffers after the frame's submit, wait for them
//! on the shared device, and remap them (gray, metric depth) into the output images.

use std::sync::mpsc;

use crate::error::RenderError;
use crate::gpu::GpuContext;
use crate::image::{DepthImage, GrayImage};

use super::RenderOptions;
use super::targets::CameraTarget;

/// Longest wait for the readback buffers to be mapped.
const MAP_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(60);

/// Map the gray (and, with `depth`, depth) readback buffer of every camera and wait until
/// all are mapped.
///
/// # Errors
/// A failed poll or map, or callbacks that did not run within [`MAP_TIMEOUT`].
pub(super) fn map_and_wait(
    ctx: &GpuContext,
    cameras: &[CameraTarget],
    depth: bool,
) -> Result<(), RenderError> {
    let (tx, rx) = mpsc::channel();
    let mut pending = 0;
    for cam in cameras {
        let bufs: &[&wgpu::Buffer] = if depth {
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
    Ok(())
}

/// Remap the mapped buffers of every camera into its output images and unmap them: one
/// gray image per camera, and one depth image per camera with [`RenderOptions::depth`].
///
/// # Errors
/// A buffer that cannot be read.
pub(super) fn remap_mapped(
    cameras: &[CameraTarget],
    options: &RenderOptions,
) -> Result<(Vec<GrayImage>, Vec<DepthImage>), RenderError> {
    let mut images = Vec::with_capacity(cameras.len());
    let mut depths = Vec::new();
    let near = options.near_m as f32;
    for cam in cameras {
        images.push(remap_gray(cam)?);
        if options.depth {
            depths.push(remap_depth(cam, near)?);
        }
    }
    Ok((images, depths))
}

/// The output gray image of one camera from its mapped gray buffer (unmapped afterwards).
fn remap_gray(cam: &CameraTarget) -> Result<GrayImage, RenderError> {
    let (w, h) = cam.remap.size();
    let image = {
        let view = cam
            .gray_readback
            .get_mapped_range(..)
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        let mut data = vec![0u8; w * h];
        cam.remap.gray(&view, &mut data);
        GrayImage {
            width: w as u32,
            height: h as u32,
            data,
        }
    };
    cam.gray_readback.unmap();
    Ok(image)
}

/// The output metric depth of one camera from its mapped depth buffer (`d = near / z`),
/// unmapped afterwards.
fn remap_depth(cam: &CameraTarget, near: f32) -> Result<DepthImage, RenderError> {
    let (w, h) = cam.remap.size();
    let image = {
        let view = cam
            .depth_readback
            .get_mapped_range(..)
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        let src: &[f32] = bytemuck::cast_slice(&view);
        let mut data = vec![0f32; w * h];
        cam.remap
            .depth(src, cam.depth_row_bytes as usize / 4, near, &mut data);
        DepthImage {
            width: w as u32,
            height: h as u32,
            data,
        }
    };
    cam.depth_readback.unmap();
    Ok(image)
}
