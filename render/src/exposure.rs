//! The image sensor behind the rendered camera: exposure time and analog gain, fixed or
//! set by an auto-exposure loop with its lag, and the per-frame [`Photometric`] effects
//! they give (brightness, shot noise at the gain's electrons per gray level, read noise,
//! vignetting, defocus).
//!
//! Model. A surface of radiance `a ∈ [0, 1]` (the rendered albedo image: texture times
//! its lighting) reaches gray level `255 · a · E / E_fs` for an exposure `E = t_exp · G`
//! (exposure time times analog gain), where `E_fs` ([`SensorModel::full_scale_exposure_s`])
//! is the exposure that brings radiance 1 to full scale. At gain `G` full scale is
//! `full_well_e / G` electrons (the gain amplifies after the photodiode), so shot noise
//! grows with the gain; read noise, input-referred, is `read_noise_dn · G` gray levels.
//! Motion blur over `t_exp` is rendered by averaging sub-frames (see
//! [`SensorModel::blur_subframes`] and [`crate::Renderer::render_motion_blur`]).
//!
//! At its [`Default`] the model is today's rendered camera: no exposure dependence
//! (`E_fs = 0`: brightness 1), no motion blur, shot noise of 10⁴ e⁻ at full scale and 1 gray
//! level of read noise.

use serde::{Deserialize, Serialize};

use crate::effects::Photometric;
use crate::texture::first_out_of_range;

/// Automatic exposure: after every frame the exposure moves towards the one that brings
/// the frame's mean gray level to `target_mean_dn`, through a first-order low-pass of time
/// constant `time_constant_s` (the lag that makes brightness step when the view turns
/// from a lit area to a dim corner). Exposure time first, up to `max_exposure_s`, then
/// analog gain up to `max_gain`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AutoExposure {
    /// Switch it on (off: the exposure stays at [`SensorModel::exposure_s`], gain 1).
    pub enabled: bool,
    /// Mean gray level (of 255) the loop aims at.
    pub target_mean_dn: f32,
    /// Time constant of the loop's low-pass, seconds.
    pub time_constant_s: f64,
    /// Longest exposure time, seconds.
    pub max_exposure_s: f64,
    /// Largest analog gain (≥ 1).
    pub max_gain: f64,
}

impl Default for AutoExposure {
    fn default() -> Self {
        Self {
            enabled: false,
            target_mean_dn: 110.0,
            time_constant_s: 0.25,
            max_exposure_s: 0.015,
            max_gain: 4.0,
        }
    }
}

/// The sensor's settings (see the module docs for the model).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorModel {
    /// Electrons at full scale at unity gain (0 disables shot noise).
    pub full_well_e: f32,
    /// Read noise at unity gain, gray levels (of 255); it scales with the analog gain.
    pub read_noise_dn: f32,
    /// Relative light loss at the image corner (0 = none).
    pub vignetting: f32,
    /// Defocus: standard deviation of the Gaussian point-spread function, pixels.
    pub defocus_sigma_px: f32,
    /// Exposure time, seconds (the initial one under auto exposure). 0 = instantaneous:
    /// no motion blur.
    pub exposure_s: f64,
    /// The exposure (time × gain, seconds) that brings radiance 1 to full scale: the
    /// scene's brightness. 0 = brightness independent of the exposure (gain 1 on the
    /// albedo). Auto exposure needs it.
    pub full_scale_exposure_s: f64,
    /// Most sub-frames rendered and averaged over the exposure for motion blur; a frame
    /// gets one per [`BLUR_STEP_PX`] of image motion during its exposure, at least 2.
    /// 1 renders every frame at its instant (no motion blur, the exposure still sets
    /// the brightness and the noise).
    pub motion_blur_subframes: usize,
    /// The auto-exposure loop.
    pub auto_exposure: AutoExposure,
}

/// Image motion between two motion-blur sub-frames, pixels (at most).
pub const BLUR_STEP_PX: f64 = 1.0;

impl Default for SensorModel {
    fn default() -> Self {
        Self {
            full_well_e: 10_000.0,
            read_noise_dn: 1.0,
            vignetting: 0.0,
            defocus_sigma_px: 0.0,
            exposure_s: 0.0,
            full_scale_exposure_s: 0.0,
            motion_blur_subframes: 16,
            auto_exposure: AutoExposure::default(),
        }
    }
}

/// One frame's exposure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exposure {
    /// Exposure time, seconds.
    pub time_s: f64,
    /// Analog gain (≥ 1).
    pub gain: f64,
}

impl SensorModel {
    /// A field that is out of range, as `(field, message)` (field names as in the
    /// scenario's `[rendering.sensor]`).
    pub fn invalid_field(&self) -> Option<(&'static str, String)> {
        let ae = &self.auto_exposure;
        let checks: [(&'static str, f64, bool); 9] = [
            (
                "full_well_e",
                self.full_well_e as f64,
                self.full_well_e >= 0.0,
            ),
            (
                "read_noise_dn",
                self.read_noise_dn as f64,
                self.read_noise_dn >= 0.0,
            ),
            (
                "vignetting",
                self.vignetting as f64,
                (0.0..1.0).contains(&self.vignetting),
            ),
            (
                "defocus_sigma_px",
                self.defocus_sigma_px as f64,
                (0.0..=10.0).contains(&self.defocus_sigma_px),
            ),
            (
                "exposure_s",
                self.exposure_s,
                (0.0..=1.0).contains(&self.exposure_s),
            ),
            (
                "full_scale_exposure_s",
                self.full_scale_exposure_s,
                (0.0..=10.0).contains(&self.full_scale_exposure_s),
            ),
            (
                "auto_exposure.time_constant_s",
                ae.time_constant_s,
                ae.time_constant_s > 0.0,
            ),
            (
                "auto_exposure.max_exposure_s",
                ae.max_exposure_s,
                ae.max_exposure_s > 0.0 && ae.max_exposure_s <= 1.0,
            ),
            (
                "auto_exposure.max_gain",
                ae.max_gain,
                (1.0..=64.0).contains(&ae.max_gain),
            ),
        ];
        if let Some(bad) = first_out_of_range(&checks) {
            return Some(bad);
        }
        if !(1.0..=254.0).contains(&ae.target_mean_dn) {
            return Some((
                "auto_exposure.target_mean_dn",
                format!("{} is not in [1, 254]", ae.target_mean_dn),
            ));
        }
        if !(1..=64).contains(&self.motion_blur_subframes) {
            return Some((
                "motion_blur_subframes",
                format!("{} is not in [1, 64]", self.motion_blur_subframes),
            ));
        }
        if ae.enabled && self.full_scale_exposure_s <= 0.0 {
            return Some((
                "full_scale_exposure_s",
                "auto exposure needs the scene's full-scale exposure (> 0)".into(),
            ));
        }
        if (ae.enabled || self.full_scale_exposure_s > 0.0) && self.exposure_s <= 0.0 {
            return Some((
                "exposure_s",
                "auto exposure and a scene brightness (full_scale_exposure_s) need an exposure time (> 0)".into(),
            ));
        }
        None
    }

    /// The exposure of the first frame.
    pub fn initial_exposure(&self) -> Exposure {
        Exposure {
            time_s: self.exposure_s,
            gain: 1.0,
        }
    }

    /// The photometric effects of a frame taken with `exposure`, noise stream `seed`.
    pub fn photometric(&self, exposure: Exposure, seed: u64) -> Photometric {
        let brightness = if self.full_scale_exposure_s > 0.0 {
            (exposure.time_s * exposure.gain / self.full_scale_exposure_s) as f32
        } else {
            1.0
        };
        let g = exposure.gain;
        Photometric {
            gain: brightness,
            vignetting: self.vignetting,
            full_well_e: (self.full_well_e as f64 / g) as f32,
            read_noise_sigma: (self.read_noise_dn as f64 * g) as f32,
            seed,
            defocus_sigma_px: self.defocus_sigma_px,
        }
    }

    /// The exposure of the next frame, `dt_s` later, after a frame taken with `current`
    /// whose mean gray level was `mean_dn` (unchanged without auto exposure).
    pub fn next_exposure(&self, current: Exposure, mean_dn: f64, dt_s: f64) -> Exposure {
        let ae = &self.auto_exposure;
        if !ae.enabled {
            return current;
        }
        let e = current.time_s * current.gain;
        let wanted = e * ae.target_mean_dn as f64 / mean_dn.max(1.0);
        let alpha = 1.0 - (-dt_s.max(0.0) / ae.time_constant_s).exp();
        let e_max = ae.max_exposure_s * ae.max_gain;
        let e_new = (e.ln() + alpha * (wanted.ln() - e.ln()))
            .exp()
            .clamp(1e-6, e_max);
        let time_s = e_new.min(ae.max_exposure_s);
        Exposure {
            time_s,
            gain: (e_new / time_s).max(1.0),
        }
    }

    /// Sub-frames to average for an exposure during which the image moves `motion_px`
    /// pixels: none below half a [`BLUR_STEP_PX`] or without an exposure time (render the
    /// instant), else one per step, at least 2, at most
    /// [`SensorModel::motion_blur_subframes`].
    pub fn blur_subframes(&self, exposure: Exposure, motion_px: f64) -> usize {
        if exposure.time_s <= 0.0
            || self.motion_blur_subframes <= 1
            || motion_px < 0.5 * BLUR_STEP_PX
        {
            return 0;
        }
        ((motion_px / BLUR_STEP_PX).ceil() as usize + 1).clamp(2, self.motion_blur_subframes.max(2))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_todays_camera() {
        let s = SensorModel::default();
        let p = s.photometric(s.initial_exposure(), 7);
        assert_eq!(
            p,
            Photometric {
                full_well_e: 10_000.0,
                read_noise_sigma: 1.0,
                seed: 7,
                ..Photometric::default()
            }
        );
        assert_eq!(s.blur_subframes(s.initial_exposure(), 50.0), 0);
        assert!(s.invalid_field().is_none());
    }

    #[test]
    fn gain_raises_the_noise_and_exposure_the_brightness() {
        let s = SensorModel {
            full_scale_exposure_s: 0.02,
            exposure_s: 0.01,
            ..SensorModel::default()
        };
        let p = s.photometric(
            Exposure {
                time_s: 0.01,
                gain: 4.0,
            },
            0,
        );
        assert!((p.gain - 2.0).abs() < 1e-6);
        assert!((p.full_well_e - 2500.0).abs() < 1e-3);
        assert!((p.read_noise_sigma - 4.0).abs() < 1e-6);
    }

    #[test]
    fn auto_exposure_converges_with_its_lag_and_saturates() {
        let mut s = SensorModel {
            full_scale_exposure_s: 0.02,
            exposure_s: 0.005,
            ..SensorModel::default()
        };
        s.auto_exposure.enabled = true;
        // A scene of mean radiance 0.2: the target needs E = 110 / 255 / 0.2 · 0.02 s.
        let want = 110.0 / 255.0 / 0.2 * 0.02;
        let mut e = s.initial_exposure();
        let mut after_tau = 0.0;
        for k in 0..200 {
            let mean = 255.0 * 0.2 * e.time_s * e.gain / 0.02;
            e = s.next_exposure(e, mean, 0.05);
            if k == 4 {
                after_tau = e.time_s * e.gain;
            }
        }
        assert!(((e.time_s * e.gain) / want - 1.0).abs() < 1e-3);
        // Lag: after one time constant (5 frames of 50 ms) about 63 % of the way in log.
        let frac = (after_tau / 0.005f64).ln() / (want / 0.005f64).ln();
        assert!((0.55..0.72).contains(&frac), "{frac}");
        assert!(e.time_s <= 0.015 + 1e-12 && e.gain > 1.0);
        // A black scene saturates at the longest exposure and the largest gain.
        for _ in 0..200 {
            e = s.next_exposure(e, 0.0, 0.05);
        }
        assert!((e.time_s - 0.015).abs() < 1e-12 && (e.gain - 4.0).abs() < 1e-9);
        // Off: the exposure never moves.
        s.auto_exposure.enabled = false;
        assert_eq!(s.next_exposure(e, 3.0, 0.05), e);
    }

    #[test]
    fn blur_subframes_follow_the_motion() {
        let s = SensorModel {
            exposure_s: 0.01,
            ..SensorModel::default()
        };
        let e = s.initial_exposure();
        assert_eq!(s.blur_subframes(e, 0.2), 0);
        assert_eq!(s.blur_subframes(e, 0.8), 2);
        assert_eq!(s.blur_subframes(e, 5.0), 6);
        assert_eq!(s.blur_subframes(e, 500.0), 16);
        let sharp = SensorModel {
            motion_blur_subframes: 1,
            ..s
        };
        assert_eq!(sharp.blur_subframes(e, 500.0), 0);
    }

    #[test]
    fn bad_fields_are_named() {
        let s = SensorModel {
            vignetting: 1.5,
            ..SensorModel::default()
        };
        assert_eq!(s.invalid_field().unwrap().0, "vignetting");
        let mut s = SensorModel::default();
        s.auto_exposure.enabled = true;
        assert_eq!(s.invalid_field().unwrap().0, "full_scale_exposure_s");
        let s = SensorModel {
            full_scale_exposure_s: 0.02,
            ..SensorModel::default()
        };
        assert_eq!(s.invalid_field().unwrap().0, "exposure_s");
        let s = SensorModel {
            read_noise_dn: f32::NAN,
            ..SensorModel::default()
        };
        assert_eq!(s.invalid_field().unwrap().0, "read_noise_dn");
    }
}
