//! Optional photometric effects, applied on the CPU after readback.
//!
//! Model, per pixel with albedo image `a ∈ [0, 1]` and normalized radius `ρ` (1 at the
//! image corner): signal `s = a · gain · (1 − vignetting · ρ²)`; shot noise: `s` expressed in
//! electrons `n_e = s · full_well_e` is replaced by a Gaussian with variance `n_e` (Poisson
//! approximation); read noise: Gaussian with `read_noise_sigma` gray levels; then clamped
//! and quantized to 8 bits. Defocus ([`Photometric::defocus_sigma_px`]) blurs the albedo
//! image with a Gaussian point-spread function before any of this (it is optical). Noise is drawn from a `ChaCha8Rng` seeded by
//! `(seed, camera, t_ns)`, so a frame's noise does not depend on which frames came before.
//! Motion blur is [`crate::Renderer::render_motion_blur`].

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::box_muller;
use crate::image::GrayImage;

/// Photometric effect parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Photometric {
    /// Exposure × gain multiplier on the albedo (1 = albedo maps to full scale).
    pub gain: f32,
    /// Vignetting strength: relative light loss at the image corner (0 = none).
    pub vignetting: f32,
    /// Electrons at full scale for shot noise (0 disables shot noise). 10⁴ is a typical
    /// small-pixel sensor.
    pub full_well_e: f32,
    /// Gaussian read noise, standard deviation in gray levels (of 255).
    pub read_noise_sigma: f32,
    /// Seed of the noise stream.
    pub seed: u64,
    /// Defocus: standard deviation of the Gaussian point-spread function in output
    /// pixels (0 = a perfectly focused lens).
    #[serde(default)]
    pub defocus_sigma_px: f32,
}

impl Default for Photometric {
    fn default() -> Self {
        Self {
            gain: 1.0,
            vignetting: 0.0,
            full_well_e: 0.0,
            read_noise_sigma: 0.0,
            seed: 0,
            defocus_sigma_px: 0.0,
        }
    }
}

/// Rows of an image processed by one task of [`Photometric::apply`].
const ROWS_PER_TASK: usize = 32;

impl Photometric {
    /// Apply to an image of camera `camera` at `t_ns`, in place.
    ///
    /// Each pixel draws a fixed number of words from the frame's noise
    /// stream (two per Gaussian), in raster order; the rows are processed in
    /// parallel blocks, each seeking its own copy of the stream to its first
    /// pixel's word, so the result is the same, bit for bit, as one pass in
    /// raster order.
    pub fn apply(&self, image: &mut GrayImage, camera: u64, t_ns: i64) {
        let seed =
            self.seed ^ camera.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (t_ns as u64).rotate_left(17);
        let rng = ChaCha8Rng::seed_from_u64(seed);
        let blurred =
            (self.defocus_sigma_px > 0.0).then(|| gaussian_blur(image, self.defocus_sigma_px));
        let width = image.width as usize;
        let height = image.height as usize;
        let block = (ROWS_PER_TASK * width).max(1);
        image
            .data
            .par_chunks_mut(block)
            .enumerate()
            .for_each(|(b, pixels)| {
                let first = b * block;
                let mut rng = rng.clone();
                rng.set_word_pos((first * self.words_per_pixel()) as u128);
                let albedo = blurred.as_ref().map(|a| &a[first..first + pixels.len()]);
                self.apply_pixels(pixels, first, width, height, albedo, &mut rng);
            });
    }

    /// Words of the noise stream one pixel draws.
    fn words_per_pixel(&self) -> usize {
        box_muller::WORDS_PER_NORMAL
            * (usize::from(self.full_well_e > 0.0) + usize::from(self.read_noise_sigma > 0.0))
    }

    /// The effects on `pixels`, the pixels from raster index `first` on of a
    /// `width × height` image, drawing from `rng` (positioned at `first`'s
    /// words); `albedo` replaces their values when the image was blurred.
    ///
    /// One row segment at a time: its noise words in stream order (as one
    /// pixel after the other drew them), then its normals and its pixels in
    /// one pass that vectorizes ([`shade_row`]).
    fn apply_pixels(
        &self,
        pixels: &mut [u8],
        first: usize,
        width: usize,
        height: usize,
        albedo: Option<&[f32]>,
        rng: &mut ChaCha8Rng,
    ) {
        let width = width.max(1);
        let (w, h) = (width as f32, height as f32);
        let (cx, cy) = ((w - 1.0) / 2.0, (h - 1.0) / 2.0);
        let rmax2 = (cx * cx + cy * cy).max(1.0);
        // (u − cx)² per column: the same product the pixel's `powi(2)` is.
        let du2: Vec<f32> = (0..width).map(|u| (u as f32 - cx).powi(2)).collect();
        let mut words = vec![0u32; self.words_per_pixel() * width];
        let mut normals =
            vec![0.0f32; self.words_per_pixel() / box_muller::WORDS_PER_NORMAL * width];
        let mut gray = vec![0.0f32; width];
        let wide = wide_lanes();
        let mut p = 0;
        while p < pixels.len() {
            let (col, row) = ((first + p) % width, (first + p) / width);
            let len = (width - col).min(pixels.len() - p);
            let seg = &mut pixels[p..p + len];
            let words = &mut words[..self.words_per_pixel() * len];
            words.iter_mut().for_each(|w| *w = rng.random());
            let gray = match albedo {
                Some(a) => &a[p..p + len],
                None => {
                    gray[..len]
                        .iter_mut()
                        .zip(seg.iter())
                        .for_each(|(g, &v)| *g = f32::from(v));
                    &gray[..len]
                }
            };
            let row = Row {
                gray,
                du2: &du2[col..col + len],
                dv2: (row as f32 - cy).powi(2),
                rmax2,
                words,
            };
            shade_row(self, &row, &mut normals, seg, wide);
            p += len;
        }
    }
}

/// One row segment's inputs to [`shade_row`].
struct Row<'a> {
    /// The pixels' values before the effects, in gray levels.
    gray: &'a [f32],
    /// `(u − cx)²` of each pixel's column.
    du2: &'a [f32],
    /// `(v − cy)²` of the row.
    dv2: f32,
    /// The squared radius of the image corner (at least 1).
    rmax2: f32,
    /// The segment's noise words, [`Photometric::words_per_pixel`] per pixel.
    words: &'a [u32],
}

/// Whether this CPU runs [`shade_row`]'s AVX2 and FMA copy.
fn wide_lanes() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma");
    #[allow(unreachable_code)]
    false
}

/// The effects of `p` on one row segment `out`, with `normals` as scratch;
/// the AVX2 and FMA copy when `wide` (which the CPU must have). Both copies
/// give the same bits: AVX2 widens the lanes of the same operations, and
/// FMA only makes [`box_muller`]'s explicit `mul_add` one instruction (Rust
/// never fuses on its own).
fn shade_row(p: &Photometric, row: &Row<'_>, normals: &mut [f32], out: &mut [u8], wide: bool) {
    #[cfg(target_arch = "x86_64")]
    if wide {
        #[target_feature(enable = "avx2,fma")]
        fn shade_row_wide(p: &Photometric, row: &Row<'_>, normals: &mut [f32], out: &mut [u8]) {
            shade_row_body(p, row, normals, out);
        }
        // SAFETY: `wide` is true only where `wide_lanes` found AVX2 and FMA
        // on this CPU (or in the tests, on a CPU they checked).
        #[allow(unsafe_code)]
        unsafe {
            shade_row_wide(p, row, normals, out)
        };
        return;
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = wide;
    shade_row_body(p, row, normals, out);
}

#[inline(always)]
fn shade_row_body(p: &Photometric, row: &Row<'_>, normals: &mut [f32], out: &mut [u8]) {
    match (p.full_well_e > 0.0, p.read_noise_sigma > 0.0) {
        (true, true) => shade::<true, true>(p, row, normals, out),
        (true, false) => shade::<true, false>(p, row, normals, out),
        (false, true) => shade::<false, true>(p, row, normals, out),
        (false, false) => shade::<false, false>(p, row, normals, out),
    }
}

/// [`shade_row_body`] for shot noise on or off (`SHOT`) and read noise on
/// or off (`READ`), with the operations, in order, of the per-pixel model in
/// the module doc.
#[inline(always)]
fn shade<const SHOT: bool, const READ: bool>(
    p: &Photometric,
    row: &Row<'_>,
    normals: &mut [f32],
    out: &mut [u8],
) {
    let n = out.len();
    let per = usize::from(SHOT) + usize::from(READ);
    let normals = &mut normals[..per * n];
    box_muller::normals(row.words, normals);
    let (gray, du2) = (&row.gray[..n], &row.du2[..n]);
    for j in 0..n {
        let rho2 = (du2[j] + row.dv2) / row.rmax2;
        let mut s = gray[j] / 255.0 * p.gain * (1.0 - p.vignetting * rho2);
        if SHOT {
            let ne = s.max(0.0) * p.full_well_e;
            s = (ne + ne.sqrt() * normals[per * j]) / p.full_well_e;
        }
        if READ {
            s += p.read_noise_sigma / 255.0 * normals[per * j + usize::from(SHOT)];
        }
        out[j] = (s.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
    }
}

/// `image` convolved with a normalized Gaussian of standard deviation `sigma` pixels
/// (separable, kernel radius `⌈3σ⌉`, edges clamped), as gray levels in `[0, 255]`.
pub fn gaussian_blur(image: &GrayImage, sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as i64;
    let mut kernel: Vec<f32> = (-r..=r)
        .map(|k| (-(k * k) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let total: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= total);
    let (w, h) = (image.width as i64, image.height as i64);
    let at = |x: i64, y: i64| y.clamp(0, h - 1) as usize * w as usize + x.clamp(0, w - 1) as usize;
    let mut rows = vec![0.0f32; image.data.len()];
    for y in 0..h {
        for x in 0..w {
            rows[at(x, y)] = (-r..=r)
                .zip(&kernel)
                .map(|(k, c)| c * image.data[at(x + k, y)] as f32)
                .sum();
        }
    }
    let mut out = vec![0.0f32; image.data.len()];
    for y in 0..h {
        for x in 0..w {
            out[at(x, y)] = (-r..=r)
                .zip(&kernel)
                .map(|(k, c)| c * rows[at(x, y + k)])
                .sum();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The per-pixel normal before the batches: two words of `rng`, then
    /// Box-Muller through libm ([`box_muller::libm_normal`]).
    fn normal(rng: &mut ChaCha8Rng) -> f32 {
        let (w1, w2) = (rng.random(), rng.random());
        box_muller::libm_normal(w1, w2)
    }

    /// The effect as one pass in raster order over one noise stream: the
    /// implementation before the rows were processed in parallel, verbatim.
    fn sequential(p: &Photometric, image: &mut GrayImage, camera: u64, t_ns: i64) {
        let seed =
            p.seed ^ camera.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (t_ns as u64).rotate_left(17);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (w, h) = (image.width as f32, image.height as f32);
        let (cx, cy) = ((w - 1.0) / 2.0, (h - 1.0) / 2.0);
        let rmax2 = cx * cx + cy * cy;
        let noisy = p.full_well_e > 0.0 || p.read_noise_sigma > 0.0;
        let blurred = (p.defocus_sigma_px > 0.0).then(|| gaussian_blur(image, p.defocus_sigma_px));
        for (i, px) in image.data.iter_mut().enumerate() {
            let (u, v) = (
                (i as u32 % image.width) as f32,
                (i as u32 / image.width) as f32,
            );
            let rho2 = ((u - cx).powi(2) + (v - cy).powi(2)) / rmax2.max(1.0);
            let albedo = blurred.as_ref().map_or(*px as f32, |b| b[i]);
            let mut s = albedo / 255.0 * p.gain * (1.0 - p.vignetting * rho2);
            if noisy {
                if p.full_well_e > 0.0 {
                    let ne = s.max(0.0) * p.full_well_e;
                    s = (ne + ne.sqrt() * normal(&mut rng)) / p.full_well_e;
                }
                if p.read_noise_sigma > 0.0 {
                    s += p.read_noise_sigma / 255.0 * normal(&mut rng);
                }
            }
            *px = (s.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
        }
    }

    /// Shot and read noise, read noise with defocus, shot noise alone, no
    /// noise.
    fn settings() -> [Photometric; 4] {
        [
            Photometric {
                full_well_e: 10_000.0,
                read_noise_sigma: 2.0,
                vignetting: 0.3,
                gain: 1.2,
                seed: 7,
                ..Photometric::default()
            },
            Photometric {
                read_noise_sigma: 1.5,
                seed: 3,
                defocus_sigma_px: 0.8,
                ..Photometric::default()
            },
            Photometric {
                full_well_e: 5_000.0,
                ..Photometric::default()
            },
            Photometric {
                vignetting: 0.5,
                ..Photometric::default()
            },
        ]
    }

    #[test]
    fn parallel_rows_give_the_sequential_bits() {
        for (w, h) in [(752u32, 480u32), (37, 101), (5, 1), (64, 32)] {
            let data: Vec<u8> = (0..w * h).map(|i| (i * 37 % 251) as u8).collect();
            for p in settings() {
                let mut a = GrayImage {
                    width: w,
                    height: h,
                    data: data.clone(),
                };
                let mut b = a.clone();
                p.apply(&mut a, 1, 123_456_789);
                sequential(&p, &mut b, 1, 123_456_789);
                assert_eq!(a.data, b.data, "{w}x{h} {p:?}");
            }
        }
    }

    #[test]
    fn the_avx2_and_baseline_copies_give_the_same_bits() {
        if !wide_lanes() {
            eprintln!("skipped: this CPU has no AVX2 and FMA, so only the baseline copy runs");
            return;
        }
        let n = 333;
        let gray: Vec<f32> = (0..n).map(|j| (j * 71 % 256) as f32).collect();
        let du2: Vec<f32> = (0..n).map(|j| (j as f32 - 166.0).powi(2)).collect();
        let words: Vec<u32> = (0..4 * n as u32)
            .map(|i| i.wrapping_mul(0x9e37_79b9) ^ (i << 7))
            .collect();
        for p in settings() {
            let row = Row {
                gray: &gray,
                du2: &du2,
                dv2: 900.0,
                rmax2: 80_000.0,
                words: &words[..p.words_per_pixel() * n],
            };
            let (mut a, mut b) = (vec![0u8; n], vec![0u8; n]);
            let mut normals = vec![0.0; 2 * n];
            shade_row(&p, &row, &mut normals, &mut a, false);
            shade_row(&p, &row, &mut normals, &mut b, true);
            assert_eq!(a, b, "{p:?}");
            assert!(a.iter().any(|&v| v != a[0]), "a constant row tests nothing");
        }
    }

    #[test]
    fn gaussian_blur_spreads_a_point_with_its_sigma_and_keeps_the_mass() {
        let (w, h) = (41u32, 41u32);
        let mut data = vec![0u8; (w * h) as usize];
        data[(20 * w + 20) as usize] = 255;
        let img = GrayImage {
            width: w,
            height: h,
            data,
        };
        let b = gaussian_blur(&img, 1.5);
        let mass: f32 = b.iter().sum();
        assert!((mass - 255.0).abs() < 0.01, "{mass}");
        let var_x: f32 = b
            .iter()
            .enumerate()
            .map(|(i, v)| v * ((i as u32 % w) as f32 - 20.0).powi(2))
            .sum::<f32>()
            / mass;
        assert!((var_x - 2.25).abs() < 0.05, "{var_x}");
    }

    #[test]
    fn defocus_off_is_the_old_effect() {
        let img = GrayImage {
            width: 16,
            height: 8,
            data: (0..128).map(|i| (i * 2) as u8).collect(),
        };
        let p = Photometric {
            full_well_e: 10_000.0,
            read_noise_sigma: 1.0,
            ..Photometric::default()
        };
        let (mut a, mut b) = (img.clone(), img.clone());
        p.apply(&mut a, 0, 5);
        Photometric {
            defocus_sigma_px: 1.0,
            ..p
        }
        .apply(&mut b, 0, 5);
        assert_ne!(a.data, b.data);
        let mut c = img.clone();
        p.apply(&mut c, 0, 5);
        assert_eq!(a.data, c.data);
    }
}
