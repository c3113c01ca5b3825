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
//! surfaces. Where the cell holds an occlusion edge (the step of `d` across the cell matches
//! the step on neither side, within [`DEPTH_PLANAR_RELATIVE`]) the nearest texel is taken
//! instead of blending two surfaces.
//!
//! Measured on lavapipe (2 cores, loaded machine): the same remap as a GPU fragment pass
//! cost 12.7 ms per 752x480 frame (its four depth-texture loads alone 6 ms), the CPU table
//! about 1-2 ms, so the CPU path is the one kept.

use nalgebra::Vector2;

use crate::camera::CameraModel;
use crate::renderer::UndistortedView;

/// Tolerance (relative to `d`) of the smoothness test that decides between bilinear and
/// nearest depth: on a plane `d` is affine, so steps match to rounding; across an occlusion
/// edge they differ by the depth jump.
pub const DEPTH_PLANAR_RELATIVE: f32 = 2e-3;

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

/// A gray tap with the source offset resolved and 8-bit weights (as GPU samplers use: the
/// position is quantized to 1/256 texel, ≤ 0.002 px).
#[derive(Clone, Copy, Debug, PartialEq)]
struct GrayTap {
    /// Offset of the top-left texel in the readback buffer; `u32::MAX` = invalid.
    offset: u32,
    wx: u16,
    wy: u16,
}

/// The per-camera table.
#[derive(Clone, Debug)]
pub(crate) struct RemapTable {
    width: usize,
    height: usize,
    taps_per_pixel: usize,
    /// Width of the undistorted render, texels.
    src_width: usize,
    gray_stride: usize,
    gray: Vec<GrayTap>,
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
    /// Table for `model` rendered as `view`; the gray readback has `gray_stride` bytes/row.
    pub(crate) fn new(
        model: &CameraModel,
        view: &UndistortedView,
        supersample: f64,
        gray_stride: usize,
    ) -> Self {
        let gray_tap = |t: Tap| {
            if t.x0 == u16::MAX {
                return GrayTap {
                    offset: u32::MAX,
                    wx: 0,
                    wy: 0,
                };
            }
            // Round to 1/256; a weight of 256 stays within the 2x2 footprint.
            let q = |f: f32| (f * 256.0).round() as u16;
            GrayTap {
                offset: (t.y0 as usize * gray_stride + t.x0 as usize) as u32,
                wx: q(t.fx),
                wy: q(t.fy),
            }
        };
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
                    gray.push(gray_tap(c));
                } else {
                    for (du, dv) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
                        gray.push(gray_tap(tap_for(model, view, uf + du, vf + dv)));
                    }
                }
            }
        }
        Self {
            width: w,
            height: h,
            taps_per_pixel,
            src_width: view.width as usize,
            gray_stride,
            gray,
            centre,
        }
    }

    /// Remap the gray readback (row stride as given to [`RemapTable::new`]) into `out`.
    pub(crate) fn gray(&self, src: &[u8], out: &mut [u8]) {
        let k = self.taps_per_pixel;
        let stride = self.gray_stride;
        // Bilinear in 8.8 fixed point: Σ w·I with weights summing to 2^16.
        let sample = |t: &GrayTap| -> u32 {
            let i = t.offset as usize;
            let (r0, r1) = (&src[i..i + 2], &src[i + stride..i + stride + 2]);
            let (wx, wy) = (t.wx as u32, t.wy as u32);
            let top = r0[0] as u32 * (256 - wx) + r0[1] as u32 * wx;
            let bottom = r1[0] as u32 * (256 - wx) + r1[1] as u32 * wx;
            top * (256 - wy) + bottom * wy
        };
        par_rows(out, self.width, |row, line| {
            let taps = &self.gray[row * self.width * k..(row + 1) * self.width * k];
            if k == 1 {
                for (px, t) in line.iter_mut().zip(taps) {
                    *px = if t.offset == u32::MAX {
                        0
                    } else {
                        ((sample(t) + (1 << 15)) >> 16) as u8
                    };
                }
                return;
            }
            for (px, t) in line.iter_mut().zip(taps.chunks_exact(k)) {
                let (mut acc, mut valid) = (0u32, 0u32);
                for tap in t.iter().filter(|t| t.offset != u32::MAX) {
                    acc += sample(tap);
                    valid += 1;
                }
                *px = acc
                    .checked_div(valid)
                    .map_or(0, |m| ((m + (1 << 15)) >> 16) as u8);
            }
        });
    }

    /// Remap the reversed-Z depth buffer (`stride` f32 per row) into metric `z` (`+inf`
    /// where nothing was hit, NaN where the ray is undefined).
    pub(crate) fn depth(&self, src: &[f32], stride: usize, near: f32, out: &mut [f32]) {
        let (width_src, rows_src) = (self.src_width, src.len() / stride);
        par_rows(out, self.width, |row, line| {
            let taps = &self.centre[row * self.width..(row + 1) * self.width];
            for (px, tap) in line.iter_mut().zip(taps) {
                if tap.x0 == u16::MAX {
                    *px = f32::NAN;
                    continue;
                }
                let (x0, y0) = (tap.x0 as usize, tap.y0 as usize);
                let at = |x: usize, y: usize| src[y * stride + x];
                let (a, b, c, d) = (
                    at(x0, y0),
                    at(x0 + 1, y0),
                    at(x0, y0 + 1),
                    at(x0 + 1, y0 + 1),
                );
                let dv = if a.min(b).min(c).min(d) > 0.0 && {
                    // Smooth inside the cell: along each of its rows and columns the step
                    // across the cell matches the step on at least one side.
                    let tol = DEPTH_PLANAR_RELATIVE * a.max(b).max(c).max(d);
                    let (xm, xp) = (x0.saturating_sub(1), (x0 + 2).min(width_src - 1));
                    let (ym, yp) = (y0.saturating_sub(1), (y0 + 2).min(rows_src - 1));
                    let smooth = |before: f32, p: f32, q: f32, after: f32| {
                        let step = q - p;
                        (step - (p - before)).abs() <= tol || (step - (after - q)).abs() <= tol
                    };
                    smooth(at(xm, y0), a, b, at(xp, y0))
                        && smooth(at(xm, y0 + 1), c, d, at(xp, y0 + 1))
                        && smooth(at(x0, ym), a, c, at(x0, yp))
                        && smooth(at(x0 + 1, ym), b, d, at(x0 + 1, yp))
                } {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{CameraIntrinsics, CameraModel};

    #[test]
    fn pinhole_identity_copies_exactly() {
        let k = CameraIntrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 31.5,
            cy: 23.5,
        };
        let model = CameraModel::pinhole(64, 48, k);
        let view = UndistortedView {
            width: 64,
            height: 48,
            fx: 100.0,
            fy: 100.0,
            cx: 31.5,
            cy: 23.5,
        };
        let t = RemapTable::new(&model, &view, 1.0, 256);
        let src: Vec<u8> = (0..256 * 48).map(|i| (i * 7 % 251) as u8).collect();
        let mut out = vec![0u8; 64 * 48];
        t.gray(&src, &mut out);
        for v in 0..48 {
            assert_eq!(&out[v * 64..(v + 1) * 64], &src[v * 256..v * 256 + 64]);
        }
        let d: Vec<f32> = (0..64 * 48).map(|i| 0.01 + i as f32 * 1e-6).collect();
        let mut z = vec![0f32; 64 * 48];
        t.depth(&d, 64, 0.05, &mut z);
        for i in 0..64 * 48 {
            assert!((z[i] - 0.05 / d[i]).abs() < 1e-6);
        }
    }
}
