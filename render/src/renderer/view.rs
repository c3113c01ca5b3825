//! The undistorted pinhole view of each camera: the extent it must cover (every output
//! pixel's ray plus a margin) and its reversed-Z, infinite-far projection matrix.

use nalgebra::{Matrix4, Vector2};

use crate::camera::{CameraModel, Distortion};
use crate::error::RenderError;

use super::RenderOptions;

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

/// Pinhole view covering the undistorted extent of the whole image (with a one-pixel ring
/// beyond the border, for the footprint filter) plus a margin.
pub(super) fn undistorted_view(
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
    pub(super) fn clip_from_camera(&self, near: f64) -> Matrix4<f64> {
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
