//! Distortion remap on the CPU: from the undistorted render to the distorted output image,
//! through a table computed once per camera.
//!
//! For output pixel `(u, v)` the table holds where its ray (`undistort` of the pixel, exact
//! to 1e-12 in normalized units, computed in f64) lands in the undistorted render, as the
//! top-left texel of the bilinear footprint and the two f32 weights. With supersampling
//! (`s ≥ 1.5`) the gray is the mean of 4 such taps at the sub-pixel positions
//! `(u ± 1/4, v ± 1/4)`, each mapped exactly (a box filter over the pixel).
//!
//! Depth uses the tap of the pixel centre: the depth buffer holds `d = near / z`, which is
//! affine in screen space on a plane, so bilinear interpolation of `d` is exact on planar
//! surfaces; where the four texels differ by more than [`DEPTH_EDGE_RELATIVE`] (an
//! occlusion edge) the nearest texel is taken instead of blending two surfaces.
//!
//! Measured on lavapipe (2 cores, loaded machine): the same remap as a GPU fragment pass
//! cost 12.7 ms per 752x480 frame (its four depth-texture loads alone 6 ms), the CPU table
//! about 1-2 ms, so the CPU path is the one kept.

use nalgebra::Vector2;

use crate::camera::CameraModel;
use crate::renderer::UndistortedView;

/// Largest relative spread of the four depth texels that is still interpolated.
pub const DEPTH_EDGE_RELATIVE: f32 = 0.01;

/// One bilinear tap into the undistorted render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Tap {
    /// Top-left texel; `u16::MAX` = this ray is undefined (not invertible).
    x0: u16,
    y0: u16,
    fx: f32,
    fy: f32,
}

const INVALID: Tap = Tap {
    x0: u16::MAX,
    y0: u16::MAX,
    fx: 0.0,
    fy: 0.0,
};

/// The per-camera table.
#[derive(Clone, Debug)]
pub(crate) struct RemapTable {
    width: usize,
    height: usize,
    taps_per_pixel: usize,
    gray: Vec<Tap>,
    centre: Vec<Tap>,
}

fn tap_for(model: &CameraModel, view: &UndistortedView, u: f64, v: f64) -> Tap {
    let k = &model.intrinsics;
    let pd = Vector2::new((u - k.cx) / k.fx, (v - k.cy) / k.fy);
    let Some(n) = model.undistort(pd) else {
        return INVALID;
    };
    // Render pixel coordinates (pixel centres at integers).
    let x = view.fx * n.x + view.cx;
    let y = view.fy * n.y + view.cy;
    let (w, h) = (view.width as f64, view.height as f64);
    if !(x >= 0.0 && y >= 0.0 && x <= w - 1.0 && y <= h - 1.0) {
        return INVALID;
    }
    let x0 = x.floor().min(w - 2.0).max(0.0);
    let y0 = y.floor().min(h - 2.0).max(0.0);
    Tap {
        x0: x0 as u16,
        y0: y0 as u16,
        fx: (x - x0) as f32,
        fy: (y - y0) as f32,
    }
}

impl RemapTable {
    pub(crate) fn new(model: &CameraModel, view: &UndistortedView, supersample: f64) -> Self {
        let (w, h) = (model.width as usize, model.height as usize);
        let taps_per_pixel = if supersample >= 1.5 { 4 } else { 1 };
        let mut gray = Vec::with_capacity(w * h * taps_per_pixel);
        let mut centre = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let (uf, vf) = (u as f64, v as f64);
                let c = tap_for(model, view, uf, vf);
                centre.push(c);
                if taps_per_pixel == 1 {
                    gray.push(c);
                } else {
                    for (du, dv) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
                        gray.push(tap_for(model, view, uf + du, vf + dv));
                    }
                }
            }
        }
        Self {
            width: w,
            height: h,
            taps_per_pixel,
            gray,
            centre,
        }
    }

    /// Remap the gray render (`stride` bytes per row) into `out` (`width * height`).
    pub(crate) fn gray(&self, src: &[u8], stride: usize, out: &mut [u8]) {
        let k = self.taps_per_pixel;
        par_rows(out, self.width, |row, line| {
            let taps = &self.gray[row * self.width * k..(row + 1) * self.width * k];
            for (px, t) in line.iter_mut().zip(taps.chunks_exact(k)) {
                let mut acc = 0.0f32;
                let mut valid = 0;
                for tap in t {
                    if tap.x0 == u16::MAX {
                        continue;
                    }
                    let i = tap.y0 as usize * stride + tap.x0 as usize;
                    let (a, b) = (src[i] as f32, src[i + 1] as f32);
                    let (c, d) = (src[i + stride] as f32, src[i + stride + 1] as f32);
                    let top = a + (b - a) * tap.fx;
                    let bottom = c + (d - c) * tap.fx;
                    acc += top + (bottom - top) * tap.fy;
                    valid += 1;
                }
                *px = if valid == 0 {
                    0
                } else {
                    (acc / valid as f32 + 0.5) as u8
                };
            }
        });
    }

    /// Remap the reversed-Z depth buffer (`stride` f32 per row) into metric `z` (`+inf`
    /// where nothing was hit, NaN where the ray is undefined).
    pub(crate) fn depth(&self, src: &[f32], stride: usize, near: f32, out: &mut [f32]) {
        par_rows(out, self.width, |row, line| {
            let taps = &self.centre[row * self.width..(row + 1) * self.width];
            for (px, tap) in line.iter_mut().zip(taps) {
                if tap.x0 == u16::MAX {
                    *px = f32::NAN;
                    continue;
                }
                let i = tap.y0 as usize * stride + tap.x0 as usize;
                let (a, b, c, d) = (src[i], src[i + 1], src[i + stride], src[i + stride + 1]);
                let hi = a.max(b).max(c).max(d);
                let lo = a.min(b).min(c).min(d);
                let dv = if lo > 0.0 && hi - lo <= DEPTH_EDGE_RELATIVE * hi {
                    let top = a + (b - a) * tap.fx;
                    let bottom = c + (d - c) * tap.fx;
                    top + (bottom - top) * tap.fy
                } else {
                    match (tap.fx >= 0.5, tap.fy >= 0.5) {
                        (false, false) => a,
                        (true, false) => b,
                        (false, true) => c,
                        (true, true) => d,
                    }
                };
                *px = if dv > 0.0 { near / dv } else { f32::INFINITY };
            }
        });
    }

    /// Output size.
    pub(crate) fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
}

/// Run `f(row, line)` over the rows of `out` on the available cores.
fn par_rows<T: Send>(out: &mut [T], width: usize, f: impl Fn(usize, &mut [T]) + Sync) {
    let rows = out.len() / width.max(1);
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .clamp(1, 4);
    if threads == 1 || rows < 64 {
        for (r, line) in out.chunks_exact_mut(width).enumerate() {
            f(r, line);
        }
        return;
    }
    let rows_per = rows.div_ceil(threads);
    std::thread::scope(|s| {
        for (c, chunk) in out.chunks_mut(rows_per * width).enumerate() {
            let f = &f;
            s.spawn(move || {
                for (r, line) in chunk.chunks_exact_mut(width).enumerate() {
                    f(c * rows_per + r, line);
                }
            });
        }
    });
}
