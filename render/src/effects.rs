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
use serde::{Deserialize, Serialize};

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

fn normal(rng: &mut ChaCha8Rng) -> f32 {
    // Box-Muller; u1 ∈ (0, 1] avoids ln(0).
    let u1: f32 = 1.0 - rng.random::<f32>();
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

impl Photometric {
    /// Apply to an image of camera `camera` at `t_ns`, in place.
    pub fn apply(&self, image: &mut GrayImage, camera: u64, t_ns: i64) {
        let seed =
            self.seed ^ camera.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (t_ns as u64).rotate_left(17);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (w, h) = (image.width as f32, image.height as f32);
        let (cx, cy) = ((w - 1.0) / 2.0, (h - 1.0) / 2.0);
        let rmax2 = cx * cx + cy * cy;
        let noisy = self.full_well_e > 0.0 || self.read_noise_sigma > 0.0;
        let blurred =
            (self.defocus_sigma_px > 0.0).then(|| gaussian_blur(image, self.defocus_sigma_px));
        for (i, px) in image.data.iter_mut().enumerate() {
            let (u, v) = (
                (i as u32 % image.width) as f32,
                (i as u32 / image.width) as f32,
            );
            let rho2 = ((u - cx).powi(2) + (v - cy).powi(2)) / rmax2.max(1.0);
            let albedo = blurred.as_ref().map_or(*px as f32, |b| b[i]);
            let mut s = albedo / 255.0 * self.gain * (1.0 - self.vignetting * rho2);
            if noisy {
                if self.full_well_e > 0.0 {
                    let ne = s.max(0.0) * self.full_well_e;
                    s = (ne + ne.sqrt() * normal(&mut rng)) / self.full_well_e;
                }
                if self.read_noise_sigma > 0.0 {
                    s += self.read_noise_sigma / 255.0 * normal(&mut rng);
                }
            }
            *px = (s.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
        }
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
