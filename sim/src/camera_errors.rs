//! Camera errors the estimator is not told about: the per-run *true*
//! calibration drawn around the scenario's *nominal* one, rolling shutter,
//! correlated pixel noise and wrong associations.
//!
//! # Nominal and true calibration
//! A scenario's `[[cameras]]` table is the nominal calibration: what the
//! estimator is told and what `sensor.yaml` exports. Per run the simulator
//! draws the true calibration from `[cameras.errors]` (all σ default to 0, so
//! true = nominal and every existing figure is unchanged):
//!
//! ```text
//! fx = fx0 + σ_f z1        fy = fy0 + σ_f z2        (independent, [px])
//! cx = cx0 + σ_c z3        cy = cy0 + σ_c z4
//! k_j = k_j0 + σ_k[j] z    (one σ per distortion coefficient)
//! R_imu_from_cam = R0 · Exp(σ_R z_R)     (z_R ∈ R³, camera-frame perturbation)
//! p_cam_in_imu   = p0 + σ_p z_p
//! time_offset    = time_offset0 + e_t + σ_t z_t   (cameras[0]'s, whole rig)
//! ```
//!
//! The z are standard normals from stream [`CALIBRATION_STREAM`] of the
//! camera's seed, drawn in this fixed order (4 + 4 + 3 + 3 + 1) whatever the
//! σ, so switching one error source on or off leaves the others' draws
//! unchanged. The time offset is a property of the rig's clock, not of one
//! lens: it is drawn once, from `cameras[0]`'s seed and σ, and applied to
//! every camera (the other cameras' `time_offset_sigma_s` must be 0), so a
//! stereo pair stays synchronized.
//!
//! # Rolling shutter
//! With `rolling_shutter_readout_s = T > 0`, row `v` of a frame stamped at
//! (true) time `t` is exposed at `t + (v / (height − 1)) · T`: the first row
//! at the stamp, the last one `T` later (the convention of OpenVINS's and
//! Kalibr's rolling-shutter models, with the stamp at the first row). Every
//! observation is projected from the pose at its own row's time (a
//! fixed-point iteration on the row, converged to 1e-6 px).
//!
//! # Correlated pixel noise
//! Per track, beside the white `pixel_noise_px`, a first-order Gauss-Markov
//! offset `e_k = φ e_{k−1} + σ √(1 − φ²) w_k`, `φ = exp(−Δt / τ)`, started
//! from its stationary law N(0, σ²) when the track starts (a landmark not
//! reported in the previous frame of the camera starts a new track).
//!
//! # Wrong associations
//! With probability `wrong_association_rate` an observation is labelled with
//! the wrong id: the reported pixel is that of another landmark visible in the
//! same frame (the nearest one in the image, as a tracker that jumps to a
//! neighbouring corner would report) while the id stays the tracked one. Each
//! such observation is listed in the frame's truth
//! ([`crate::camera::FeatureFrame::wrong_associations`]).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::config::{CameraConfig, ConfigError};

/// Stream of a camera's seed that draws its true calibration.
pub const CALIBRATION_STREAM: u64 = 4;
/// Stream of a camera's seed that drives its correlated pixel noise.
pub const CORRELATED_NOISE_STREAM: u64 = 2;
/// Stream of a camera's seed that drives its wrong associations.
pub const WRONG_ASSOCIATION_STREAM: u64 = 3;

/// `[cameras.errors]`: what the real camera does that its nominal
/// calibration does not say. Every field defaults to 0 (off).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct CameraErrorsConfig {
    /// Std-dev of the true focal lengths `fx`, `fy` around the nominal ones
    /// \[px\] (each drawn independently). Kalibr reports 1σ of about 0.1–0.5 px
    /// for a 752 x 480 camera.
    pub focal_length_sigma_px: f64,
    /// Std-dev of the true principal point `cx`, `cy` \[px\].
    pub principal_point_sigma_px: f64,
    /// Std-dev of each true distortion coefficient, one entry per coefficient
    /// (same count as `distortion.coefficients`), or empty for none.
    pub distortion_sigma: Vec<f64>,
    /// Std-dev per axis of the camera-IMU rotation error \[rad\]
    /// (`R_true = R_nominal · Exp(δθ)`, δθ in the camera frame).
    pub rotation_sigma_rad: f64,
    /// Std-dev per axis of the camera-IMU translation error \[m\].
    pub translation_sigma_m: f64,
    /// Std-dev of the camera-IMU time offset error \[s\]; only `cameras[0]`'s
    /// may be nonzero (the offset is the rig's, see the module docs).
    pub time_offset_sigma_s: f64,
    /// A fixed camera-IMU time offset error \[s\] added to the drawn one:
    /// true `time_offset_s` = nominal + this + σ z (e.g. an unsynchronized
    /// rig whose nominal calibration says 0). `cameras[0]` only.
    pub time_offset_error_s: f64,
    /// Rolling-shutter readout time, first row to last row \[s\]; 0 = global
    /// shutter.
    pub rolling_shutter_readout_s: f64,
    /// Stationary std-dev per axis of the per-track correlated pixel noise
    /// \[px\] (first-order Gauss-Markov, beside `pixel_noise_px`).
    pub correlated_noise_px: f64,
    /// Correlation time of the correlated pixel noise \[s\]; must be > 0 when
    /// `correlated_noise_px > 0`.
    pub correlated_noise_tau_s: f64,
    /// Fraction of observations labelled with the wrong landmark id, in
    /// [0, 0.5].
    pub wrong_association_rate: f64,
}

impl CameraErrorsConfig {
    /// True when every error is off (`correlated_noise_tau_s` alone is
    /// not an error; every field is listed so a new one must be added here).
    pub fn is_zero(&self) -> bool {
        let Self {
            focal_length_sigma_px,
            principal_point_sigma_px,
            distortion_sigma,
            rotation_sigma_rad,
            translation_sigma_m,
            time_offset_sigma_s,
            time_offset_error_s,
            rolling_shutter_readout_s,
            correlated_noise_px,
            correlated_noise_tau_s: _,
            wrong_association_rate,
        } = self;
        [
            *focal_length_sigma_px,
            *principal_point_sigma_px,
            *rotation_sigma_rad,
            *translation_sigma_m,
            *time_offset_sigma_s,
            *time_offset_error_s,
            *rolling_shutter_readout_s,
            *correlated_noise_px,
            *wrong_association_rate,
        ]
        .iter()
        .chain(distortion_sigma.iter())
        .all(|v| *v == 0.0)
    }

    /// Checks every field; `name` is the table path (e.g. `cameras[0].errors`),
    /// `coefficients` the camera's distortion coefficient count, `camera` its
    /// index.
    pub fn validate(
        &self,
        name: &str,
        coefficients: usize,
        camera: usize,
    ) -> Result<(), ConfigError> {
        let sigma = |field: &str, v: f64| -> Result<(), ConfigError> {
            if !v.is_finite() || v < 0.0 {
                return Err(ConfigError::new(
                    format!("{name}.{field}"),
                    format!("must be finite and >= 0, got {v}"),
                ));
            }
            Ok(())
        };
        sigma("focal_length_sigma_px", self.focal_length_sigma_px)?;
        sigma("principal_point_sigma_px", self.principal_point_sigma_px)?;
        if !self.distortion_sigma.is_empty() && self.distortion_sigma.len() != coefficients {
            return Err(ConfigError::new(
                format!("{name}.distortion_sigma"),
                format!(
                    "needs one entry per distortion coefficient ({coefficients}) or none, got {}",
                    self.distortion_sigma.len()
                ),
            ));
        }
        for (j, v) in self.distortion_sigma.iter().enumerate() {
            sigma(&format!("distortion_sigma[{j}]"), *v)?;
        }
        sigma("rotation_sigma_rad", self.rotation_sigma_rad)?;
        if self.rotation_sigma_rad > 0.2 {
            return Err(ConfigError::new(
                format!("{name}.rotation_sigma_rad"),
                format!(
                    "{} rad is not a calibration error (at most 0.2)",
                    self.rotation_sigma_rad
                ),
            ));
        }
        sigma("translation_sigma_m", self.translation_sigma_m)?;
        if self.translation_sigma_m > 0.5 {
            return Err(ConfigError::new(
                format!("{name}.translation_sigma_m"),
                format!(
                    "{} m is not a calibration error (at most 0.5)",
                    self.translation_sigma_m
                ),
            ));
        }
        sigma("time_offset_sigma_s", self.time_offset_sigma_s)?;
        if self.time_offset_sigma_s > 0.1 {
            return Err(ConfigError::new(
                format!("{name}.time_offset_sigma_s"),
                "must be at most 0.1 s",
            ));
        }
        if camera > 0 && self.time_offset_sigma_s > 0.0 {
            return Err(ConfigError::new(
                format!("{name}.time_offset_sigma_s"),
                "the time offset is the rig's: set it on cameras[0] only",
            ));
        }
        if !self.time_offset_error_s.is_finite() || self.time_offset_error_s.abs() > 0.1 {
            return Err(ConfigError::new(
                format!("{name}.time_offset_error_s"),
                format!(
                    "must be finite and within +-0.1 s, got {}",
                    self.time_offset_error_s
                ),
            ));
        }
        if camera > 0 && self.time_offset_error_s != 0.0 {
            return Err(ConfigError::new(
                format!("{name}.time_offset_error_s"),
                "the time offset is the rig's: set it on cameras[0] only",
            ));
        }
        sigma("rolling_shutter_readout_s", self.rolling_shutter_readout_s)?;
        if self.rolling_shutter_readout_s > 0.1 {
            return Err(ConfigError::new(
                format!("{name}.rolling_shutter_readout_s"),
                "must be at most 0.1 s",
            ));
        }
        sigma("correlated_noise_px", self.correlated_noise_px)?;
        sigma("correlated_noise_tau_s", self.correlated_noise_tau_s)?;
        if self.correlated_noise_px > 0.0 && self.correlated_noise_tau_s <= 0.0 {
            return Err(ConfigError::new(
                format!("{name}.correlated_noise_tau_s"),
                "must be > 0 when correlated_noise_px > 0",
            ));
        }
        sigma("wrong_association_rate", self.wrong_association_rate)?;
        if self.wrong_association_rate > 0.5 {
            return Err(ConfigError::new(
                format!("{name}.wrong_association_rate"),
                "must be in [0, 0.5]",
            ));
        }
        Ok(())
    }
}

/// Draws the true calibration of every camera (see the module docs):
/// `seeds[i]` is camera `i`'s seed. The returned configs have the true
/// intrinsics, distortion, `imu_from_cam` and `time_offset_s`; their other
/// fields (and `errors`) are the nominal ones.
pub fn draw_true_cameras(nominal: &[CameraConfig], seeds: &[u64]) -> Vec<CameraConfig> {
    let mut time_offset_error_s = 0.0;
    let mut out = Vec::with_capacity(nominal.len());
    for (i, (cam, seed)) in nominal.iter().zip(seeds).enumerate() {
        let e = &cam.errors;
        if e.is_zero() {
            out.push(cam.clone());
            continue;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(*seed);
        rng.set_stream(CALIBRATION_STREAM);
        let mut z = || -> f64 { StandardNormal.sample(&mut rng) };
        let mut t = cam.clone();
        t.intrinsics[0] += e.focal_length_sigma_px * z();
        t.intrinsics[1] += e.focal_length_sigma_px * z();
        t.intrinsics[2] += e.principal_point_sigma_px * z();
        t.intrinsics[3] += e.principal_point_sigma_px * z();
        let zk: [f64; 4] = [z(), z(), z(), z()];
        for (j, k) in t.distortion.coefficients.iter_mut().enumerate() {
            *k += e.distortion_sigma.get(j).copied().unwrap_or(0.0) * zk[j];
        }
        let d_rot = Vector3::new(z(), z(), z()) * e.rotation_sigma_rad;
        let d_trans = Vector3::new(z(), z(), z()) * e.translation_sigma_m;
        let zt = z();
        if i == 0 {
            time_offset_error_s = e.time_offset_error_s + e.time_offset_sigma_s * zt;
        }
        let nominal_iso = cam.imu_from_cam_isometry();
        let rot = nominal_iso.rotation * UnitQuaternion::from_scaled_axis(d_rot);
        let p = nominal_iso.translation.vector + d_trans;
        t.imu_from_cam = isometry_row_major(&Isometry3::from_parts(Translation3::from(p), rot));
        out.push(t);
    }
    if time_offset_error_s != 0.0 {
        for c in &mut out {
            c.time_offset_s += time_offset_error_s;
        }
    }
    out
}

/// An isometry as a row-major 4x4 (the `imu_from_cam` layout).
pub fn isometry_row_major(iso: &Isometry3<f64>) -> [f64; 16] {
    let m = iso.to_homogeneous();
    let mut out = [0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            out[r * 4 + c] = m[(r, c)];
        }
    }
    out
}

/// Per-track correlated pixel noise (first-order Gauss-Markov per axis).
#[derive(Debug, Clone)]
pub struct CorrelatedNoise {
    sigma_px: f64,
    phi: f64,
    rng: ChaCha8Rng,
    /// Offset of every track alive in the previous frame, by landmark id.
    state: std::collections::HashMap<u64, nalgebra::Vector2<f64>>,
}

impl CorrelatedNoise {
    /// `None` when the noise is off; `period_s` is the camera's frame period.
    pub fn new(errors: &CameraErrorsConfig, period_s: f64, seed: u64) -> Option<Self> {
        (errors.correlated_noise_px > 0.0).then(|| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(CORRELATED_NOISE_STREAM);
            Self {
                sigma_px: errors.correlated_noise_px,
                phi: (-period_s / errors.correlated_noise_tau_s).exp(),
                rng,
                state: Default::default(),
            }
        })
    }

    /// Offsets of one frame's observations (ids sorted ascending, as the
    /// camera reports them): tracks seen in the previous frame continue, the
    /// others start from the stationary law; tracks not seen end.
    pub fn step(&mut self, ids: &[u64]) -> Vec<nalgebra::Vector2<f64>> {
        let mut next = std::collections::HashMap::with_capacity(ids.len());
        let q = self.sigma_px * (1.0 - self.phi * self.phi).sqrt();
        let out = ids
            .iter()
            .map(|id| {
                let w = nalgebra::Vector2::new(
                    StandardNormal.sample(&mut self.rng),
                    StandardNormal.sample(&mut self.rng),
                );
                let e = match self.state.get(id) {
                    Some(prev) => prev * self.phi + w * q,
                    None => w * self.sigma_px,
                };
                next.insert(*id, e);
                e
            })
            .collect();
        self.state = next;
        out
    }
}
