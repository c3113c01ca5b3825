//! Optional photometric effects, applied on the CPU after readback.
//!
//! Model, per pixel with albedo image `a ∈ [0, 1]` and normalized radius `ρ` (1 at the
//! image corner): signal `s = a · gain · (1 − vignetting · ρ²)`; shot noise: `s` expressed in
//! electrons `n_e = s · full_well_e` is replaced by a Gaussian with variance `n_e` (Poisson
//! approximation); read noise: Gaussian with `read_noise_sigma` gray levels; then clamped
//! and quantized to 8 bits. Noise is drawn from a `ChaCha8Rng` seeded by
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
}

impl Default for Photometric {
    fn default() -> Self {
        Self {
            gain: 1.0,
            vignetting: 0.0,
            full_well_e: 0.0,
            read_noise_sigma: 0.0,
            seed: 0,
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
        for (i, px) in image.data.iter_mut().enumerate() {
            let (u, v) = (
                (i as u32 % image.width) as f32,
                (i as u32 / image.width) as f32,
            );
            let rho2 = ((u - cx).powi(2) + (v - cy).powi(2)) / rmax2.max(1.0);
            let mut s = *px as f32 / 255.0 * self.gain * (1.0 - self.vignetting * rho2);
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
