//! Small image-analysis tools to measure rendered images without OpenCV: a FAST-9 corner
//! detector, grid coverage, and a pyramidal Lucas-Kanade tracker.
//!
//! FAST-9 (Rosten & Drummond 2006): a pixel `p` is a corner when 9 contiguous pixels of the
//! 16 on the Bresenham circle of radius 3 are all brighter than `I(p) + t` or all darker
//! than `I(p) − t`. Score: the sum of `|I(c) − I(p)| − t` over the circle pixels beyond the
//! threshold; 3x3 non-maximum suppression.
//!
//! Lucas-Kanade (Bouguet's pyramidal formulation): per level, Gauss-Newton on the
//! translation of a square window, gradients from central differences of the previous
//! image, bilinear interpolation, coarse-to-fine with the estimate doubled per level.

use crate::image::GrayImage;

/// Offsets of the 16-pixel Bresenham circle of radius 3, clockwise from the top.
const CIRCLE: [(i32, i32); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// A detected corner.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corner {
    /// Column, pixels.
    pub u: u32,
    /// Row, pixels.
    pub v: u32,
    /// FAST score.
    pub score: f32,
}

fn fast_score(img: &GrayImage, u: u32, v: u32, t: i32) -> f32 {
    let w = img.width as i32;
    let p = img.data[(v * img.width + u) as usize] as i32;
    let mut ring = [0i32; 16];
    for (k, (dx, dy)) in CIRCLE.iter().enumerate() {
        ring[k] = img.data[((v as i32 + dy) * w + u as i32 + dx) as usize] as i32 - p;
    }
    for sign in [1, -1] {
        // Longest contiguous run (wrapping) of circle pixels beyond the threshold.
        let mut run = 0;
        let mut best = 0;
        for k in 0..32 {
            if sign * ring[k % 16] > t {
                run += 1;
                best = best.max(run);
            } else {
                run = 0;
            }
        }
        if best >= 9 {
            return ring.iter().map(|&d| (sign * d - t).max(0) as f32).sum();
        }
    }
    0.0
}

/// FAST-9 corners with threshold `t` (gray levels) and 3x3 non-maximum suppression.
pub fn fast9(img: &GrayImage, t: u8) -> Vec<Corner> {
    let (w, h) = (img.width, img.height);
    if w < 7 || h < 7 {
        return Vec::new();
    }
    let mut score = vec![0.0f32; (w * h) as usize];
    for v in 3..h - 3 {
        for u in 3..w - 3 {
            score[(v * w + u) as usize] = fast_score(img, u, v, t as i32);
        }
    }
    let mut out = Vec::new();
    for v in 4..h - 4 {
        for u in 4..w - 4 {
            let s = score[(v * w + u) as usize];
            if s <= 0.0 {
                continue;
            }
            let mut is_max = true;
            'n: for dv in -1i32..=1 {
                for du in -1i32..=1 {
                    if (du, dv) == (0, 0) {
                        continue;
                    }
                    let o = score[((v as i32 + dv) as u32 * w + (u as i32 + du) as u32) as usize];
                    // Ties broken towards the earlier pixel in scan order.
                    if o > s || (o == s && (dv < 0 || (dv == 0 && du < 0))) {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if is_max {
                out.push(Corner { u, v, score: s });
            }
        }
    }
    out
}

/// Corners per cell of a `cols × rows` grid over the image, row-major.
pub fn grid_counts(
    corners: &[Corner],
    width: u32,
    height: u32,
    cols: u32,
    rows: u32,
) -> Vec<usize> {
    let mut counts = vec![0; (cols * rows) as usize];
    for c in corners {
        let i = (c.u * cols / width).min(cols - 1);
        let j = (c.v * rows / height).min(rows - 1);
        counts[(j * cols + i) as usize] += 1;
    }
    counts
}

/// Fraction of the cells of a `cols × rows` grid over the image holding at least one corner.
pub fn grid_coverage(corners: &[Corner], width: u32, height: u32, cols: u32, rows: u32) -> f64 {
    let counts = grid_counts(corners, width, height, cols, rows);
    counts.iter().filter(|&&n| n > 0).count() as f64 / counts.len() as f64
}

/// Float image used by the tracker.
#[derive(Clone, Debug)]
struct FImage {
    w: usize,
    h: usize,
    d: Vec<f32>,
}

impl FImage {
    fn from_gray(g: &GrayImage) -> Self {
        Self {
            w: g.width as usize,
            h: g.height as usize,
            d: g.data.iter().map(|&v| v as f32).collect(),
        }
    }
    fn at(&self, x: usize, y: usize) -> f32 {
        self.d[y * self.w + x]
    }
    /// Bilinear sample at pixel-centre coordinates; `None` outside.
    fn sample(&self, x: f32, y: f32) -> Option<f32> {
        if !(x >= 0.0 && y >= 0.0 && x < (self.w - 1) as f32 && y < (self.h - 1) as f32) {
            return None;
        }
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let a = self.at(x0, y0) * (1.0 - fx) + self.at(x0 + 1, y0) * fx;
        let b = self.at(x0, y0 + 1) * (1.0 - fx) + self.at(x0 + 1, y0 + 1) * fx;
        Some(a * (1.0 - fy) + b * fy)
    }
    /// Half resolution with a [1 4 6 4 1]/16 blur (Bouguet's pyramid).
    fn down(&self) -> Self {
        let (w, h) = (self.w, self.h);
        let k = [1.0, 4.0, 6.0, 4.0, 1.0];
        let clampi = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
        let mut tmp = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for (t, kk) in k.iter().enumerate() {
                    s += kk * self.at(clampi(x as isize + t as isize - 2, w), y);
                }
                tmp[y * w + x] = s / 16.0;
            }
        }
        let (nw, nh) = (w.div_ceil(2), h.div_ceil(2));
        let mut d = vec![0.0f32; nw * nh];
        for y in 0..nh {
            for x in 0..nw {
                let mut s = 0.0;
                for (t, kk) in k.iter().enumerate() {
                    s += kk
                        * tmp[clampi(2 * y as isize + t as isize - 2, h) * w + (2 * x).min(w - 1)];
                }
                d[y * nw + x] = s / 16.0;
            }
        }
        Self { w: nw, h: nh, d }
    }
}

/// Pyramidal Lucas-Kanade parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LkParams {
    /// Half window size (window is `2·half + 1` square).
    pub half_window: i32,
    /// Pyramid levels above the base.
    pub levels: u32,
    /// Gauss-Newton iterations per level.
    pub iterations: u32,
    /// Stop when the update is below this, pixels.
    pub epsilon: f32,
}

impl Default for LkParams {
    fn default() -> Self {
        Self {
            half_window: 10,
            levels: 3,
            iterations: 30,
            epsilon: 0.005,
        }
    }
}

/// Track points from `prev` to `next`; `None` for points lost (out of the image, or a
/// singular structure tensor). Points are `(u, v)` in pixel-centre coordinates.
pub fn track_lk(
    prev: &GrayImage,
    next: &GrayImage,
    points: &[[f32; 2]],
    p: &LkParams,
) -> Vec<Option<[f32; 2]>> {
    let mut pa = vec![FImage::from_gray(prev)];
    let mut pb = vec![FImage::from_gray(next)];
    for _ in 0..p.levels {
        let a = pa.last().expect("non-empty").down();
        let b = pb.last().expect("non-empty").down();
        pa.push(a);
        pb.push(b);
    }
    points
        .iter()
        .map(|pt| track_point(&pa, &pb, *pt, p))
        .collect()
}

/// One point tracked coarse to fine through the pyramids `pa` (previous) and `pb` (next).
fn track_point(pa: &[FImage], pb: &[FImage], pt: [f32; 2], p: &LkParams) -> Option<[f32; 2]> {
    let mut g = [0.0f32, 0.0];
    for level in (0..=p.levels as usize).rev() {
        let scale = 1.0 / (1u32 << level) as f32;
        let (a, b) = (&pa[level], &pb[level]);
        let (x, y) = (pt[0] * scale, pt[1] * scale);
        let window = Template::around(a, x, y, p.half_window);
        let Some((template, det)) = window.and_then(|t| t.det().map(|det| (t, det))) else {
            if level == 0 {
                return None;
            }
            g = [g[0] * 2.0, g[1] * 2.0];
            continue;
        };
        let d = template.refine(b, det, x, y, g, p)?;
        g = [g[0] + d[0], g[1] + d[1]];
        if level > 0 {
            g = [g[0] * 2.0, g[1] * 2.0];
        }
    }
    Some([pt[0] + g[0], pt[1] + g[1]])
}

/// The window of a point in the previous image: samples and the structure tensor.
struct Template {
    /// `(intensity, ∂x, ∂y, dx, dy)` per window offset `(dx, dy)`.
    samples: Vec<(f32, f32, f32, i32, i32)>,
    gxx: f64,
    gxy: f64,
    gyy: f64,
}

impl Template {
    /// The `(2n + 1)²` window around `(x, y)` with central-difference gradients; `None`
    /// when any sample falls outside the image.
    fn around(a: &FImage, x: f32, y: f32, n: i32) -> Option<Self> {
        let mut samples = Vec::with_capacity(((2 * n + 1) * (2 * n + 1)) as usize);
        let (mut gxx, mut gxy, mut gyy) = (0.0f64, 0.0f64, 0.0f64);
        let mut ok = true;
        for dy in -n..=n {
            for dx in -n..=n {
                let (sx, sy) = (x + dx as f32, y + dy as f32);
                match (
                    a.sample(sx, sy),
                    a.sample(sx + 1.0, sy),
                    a.sample(sx - 1.0, sy),
                    a.sample(sx, sy + 1.0),
                    a.sample(sx, sy - 1.0),
                ) {
                    (Some(i), Some(xp), Some(xm), Some(yp), Some(ym)) => {
                        let (ix, iy) = ((xp - xm) * 0.5, (yp - ym) * 0.5);
                        gxx += (ix * ix) as f64;
                        gxy += (ix * iy) as f64;
                        gyy += (iy * iy) as f64;
                        samples.push((i, ix, iy, dx, dy));
                    }
                    _ => ok = false,
                }
            }
        }
        ok.then_some(Self {
            samples,
            gxx,
            gxy,
            gyy,
        })
    }

    /// The structure tensor's determinant; `None` when it is near singular (no texture
    /// or an edge).
    fn det(&self) -> Option<f64> {
        let (gxx, gxy, gyy) = (self.gxx, self.gxy, self.gyy);
        let det = gxx * gyy - gxy * gxy;
        if det < 1e-6 * (gxx + gyy).powi(2).max(1e-12) {
            None
        } else {
            Some(det)
        }
    }

    /// Gauss-Newton on the displacement `d` from the guess `g` at one level; `None` when the
    /// window leaves the next image.
    fn refine(
        &self,
        b: &FImage,
        det: f64,
        x: f32,
        y: f32,
        g: [f32; 2],
        p: &LkParams,
    ) -> Option<[f32; 2]> {
        let (gxx, gxy, gyy) = (self.gxx, self.gxy, self.gyy);
        let mut d = [0.0f32, 0.0];
        for _ in 0..p.iterations {
            let (mut bx, mut by) = (0.0f64, 0.0f64);
            for &(i, ix, iy, dx, dy) in &self.samples {
                let j = b.sample(x + g[0] + d[0] + dx as f32, y + g[1] + d[1] + dy as f32)?;
                let e = (i - j) as f64;
                bx += e * ix as f64;
                by += e * iy as f64;
            }
            let sx = ((gyy * bx - gxy * by) / det) as f32;
            let sy = ((gxx * by - gxy * bx) / det) as f32;
            d = [d[0] + sx, d[1] + sy];
            if sx.abs() < p.epsilon && sy.abs() < p.epsilon {
                break;
            }
        }
        Some(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_finds_the_corner_of_a_square() {
        let (w, h) = (40u32, 40u32);
        let mut data = vec![200u8; (w * h) as usize];
        for v in 20..40 {
            for u in 20..40 {
                data[(v * w + u) as usize] = 30;
            }
        }
        let img = GrayImage {
            width: w,
            height: h,
            data,
        };
        let c = fast9(&img, 20);
        assert!(
            c.iter()
                .any(|c| (c.u as i32 - 20).abs() <= 1 && (c.v as i32 - 20).abs() <= 1),
            "{c:?}"
        );
        // Straight edges are not corners.
        assert!(c.iter().all(|c| c.u < 24 && c.v < 24));
    }

    #[test]
    fn lk_recovers_a_shift() {
        let (w, h) = (80u32, 80u32);
        let f = |x: f32, y: f32| {
            128.0 + 60.0 * (x * 0.21).sin() * (y * 0.17).cos() + 30.0 * (0.05 * x * y).sin()
        };
        let mk = |s: f32| GrayImage {
            width: w,
            height: h,
            data: (0..w * h)
                .map(|i| f((i % w) as f32 - s, (i / w) as f32 - 0.5 * s) as u8)
                .collect(),
        };
        let (a, b) = (mk(0.0), mk(2.3));
        let r = track_lk(&a, &b, &[[40.0, 40.0]], &LkParams::default());
        let q = r[0].unwrap();
        assert!(
            (q[0] - 42.3).abs() < 0.1 && (q[1] - 41.15).abs() < 0.1,
            "{q:?}"
        );
    }
}
