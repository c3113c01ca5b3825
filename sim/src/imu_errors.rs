//! IMU error models beyond white noise and bias random walk (`[imu.errors]`,
//! issue #13): scale factor, axis misalignment, gyro-to-accel rotation,
//! gyro g-sensitivity, turn-on bias, Gauss-Markov bias instability,
//! quantization and saturation.
//!
//! # Model
//!
//! The IMU frame `I` is the accelerometer frame (as in Kalibr); the gyro
//! triad sits in its own frame `G`, rotated by `R_gyro_from_imu`. With the
//! true body rate `w` and specific force `f = R_world_from_imu^T (a - g)`,
//! both in `I`:
//!
//! ```text
//! w_raw = T_g R_gyro_from_imu w + T_s f + b_g + n_g
//! a_raw = T_a f                      + b_a + n_a
//! w_m = clip(quant(w_raw, gyro_lsb_rad_s), gyro_range_rad_s)     (per axis)
//! a_m = clip(quant(a_raw, accel_lsb_mps2), accel_range_mps2)
//! T = (I + diag(s)) M,   M = | 1     0     0 |
//!                            | m_yx  1     0 |
//!                            | m_zx  m_zy  1 |
//! quant(x, q) = q round(x / q),   clip(x, r) = clamp(x, -r, r)
//! ```
//!
//! Row `i` of `M` is sensing axis `i` in its triad's reference frame, to first
//! order (a small-angle, lower-triangular form like Kalibr's
//! scale-misalignment model and OpenVINS's `kalibr` intrinsics; the matrices
//! written here are the definition, a consumer maps them to its own
//! parametrization): the x axis defines the frame, y lies in its x-y plane
//! tilted by `m_yx` towards x, z is tilted by `m_zx`, `m_zy`. A unit rate about x thus reads
//! `(1 + s_x, (1 + s_y) m_yx, (1 + s_z) m_zx)`. `T_s` [rad/s per m/s²] maps
//! the specific force in `I` to the gyro axes. Quantization comes before the
//! clip, so a saturated axis reads exactly `±range`; 0 turns either off.
//!
//! The bias `b = initial + turn_on + random_walk + gauss_markov` is the total
//! additive bias, recorded as the truth ([`crate::imu::TruthState`]). The
//! Gauss-Markov part is the exact discretization of `db = -b/τ dt + q dW`:
//!
//! ```text
//! b_{k+1} = φ b_k + σ sqrt(1 - φ²) N(0, I),   φ = exp(-Δt/τ),   b_0 ~ N(0, σ² I)
//! ```
//!
//! (stationary from the start: variance σ², lag-1 autocorrelation φ).
//!
//! # Randomness
//!
//! Streams 0 (white noise) and 1 (random walk) of the IMU seed are as
//! before. Stream 2 draws the per-run constants ([`ImuIntrinsicsTruth::draw`],
//! a fixed order of 30 normals whatever the σ are), stream 3 the
//! Gauss-Markov processes (6 normals per sample, gyro then accel). With every
//! field zero nothing is applied and the stream is bit-identical to the
//! plain model.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, check_non_negative};

/// Largest accepted σ of a scale factor [-] or a misalignment or triad
/// rotation angle \[rad\]: the model is the small-error one of the datasheets.
pub const MAX_SMALL_SIGMA: f64 = 0.1;

/// ChaCha8 stream of the IMU seed holding the per-run constant draws.
pub const INTRINSICS_STREAM: u64 = 2;
/// ChaCha8 stream of the IMU seed holding the Gauss-Markov drive noise.
pub const GAUSS_MARKOV_STREAM: u64 = 3;

/// IMU error sources, the `[imu.errors]` table. Every field defaults to 0
/// (off). σ fields are standard deviations of per-axis (per-element) draws
/// made once per run from the IMU seed. Typical magnitudes are for a
/// consumer / industrial MEMS IMU (ADIS16448 / BMI088 class).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuErrorsConfig {
    /// σ of the gyro scale-factor error `s_g` per axis [-, fraction; 1e-3 =
    /// 1000 ppm = 0.1 %]. Typical 1e-3 to 1e-2. Default 0.
    pub gyro_scale_sigma: f64,
    /// σ of each gyro misalignment angle `m_yx, m_zx, m_zy` \[rad\]. Typical
    /// 1e-3 (0.06°). Default 0.
    pub gyro_misalignment_sigma_rad: f64,
    /// σ of the accelerometer scale-factor error `s_a` per axis [-].
    /// Typical 1e-3 to 1e-2. Default 0.
    pub accel_scale_sigma: f64,
    /// σ of each accelerometer misalignment angle \[rad\]. Typical 1e-3.
    /// Default 0.
    pub accel_misalignment_sigma_rad: f64,
    /// σ of each component of the rotation vector of `R_gyro_from_imu`
    /// (gyro triad vs accelerometer triad) \[rad\]. Typical 1e-3. Default 0.
    pub gyro_to_accel_rotation_sigma_rad: f64,
    /// σ of each element of the gyro g-sensitivity `T_s` [rad/s per m/s²]
    /// (datasheets: °/s/g; 0.1 °/s/g = 1.78e-4). Typical 3e-5 to 2e-4.
    /// Default 0.
    pub gyro_g_sensitivity_sigma: f64,
    /// σ of the gyro turn-on bias per axis, added to `initial_gyro_bias`
    /// [rad/s]. Typical 1e-3 to 1e-2 (0.06 to 0.6 °/s). Default 0.
    pub turn_on_gyro_bias_sigma: f64,
    /// σ of the accelerometer turn-on bias per axis, added to
    /// `initial_accel_bias` [m/s²]. Typical 0.02 to 0.2. Default 0.
    pub turn_on_accel_bias_sigma: f64,
    /// Stationary σ of the gyro Gauss-Markov bias instability per axis
    /// [rad/s]. Typical 3e-5 to 1e-4 (6 to 20 °/h). Default 0.
    pub gyro_bias_instability_sigma: f64,
    /// Correlation time of the gyro Gauss-Markov process \[s\]; must be > 0
    /// when its σ is. Typical 10 to 1000. Default 0.
    pub gyro_bias_instability_tau_s: f64,
    /// Stationary σ of the accelerometer Gauss-Markov bias instability per
    /// axis [m/s²]. Typical 1e-4 to 1e-3 (10 to 100 µg). Default 0.
    pub accel_bias_instability_sigma: f64,
    /// Correlation time of the accelerometer Gauss-Markov process \[s\]; must
    /// be > 0 when its σ is. Typical 10 to 1000. Default 0.
    pub accel_bias_instability_tau_s: f64,
    /// Gyro measurement range, per axis `±range` [rad/s]; 0 = unlimited.
    /// Typical 34.9 (±2000 °/s). Default 0.
    pub gyro_range_rad_s: f64,
    /// Accelerometer measurement range, per axis [m/s²]; 0 = unlimited.
    /// Typical 157 (±16 g). Default 0.
    pub accel_range_mps2: f64,
    /// Gyro quantization step (LSB) [rad/s]; 0 = none. Typical 1.07e-3
    /// (16 bit over ±2000 °/s). Default 0.
    pub gyro_lsb_rad_s: f64,
    /// Accelerometer quantization step (LSB) [m/s²]; 0 = none. Typical
    /// 4.8e-3 (16 bit over ±16 g). Default 0.
    pub accel_lsb_mps2: f64,
}

impl ImuErrorsConfig {
    /// True when every source is off (the default); the table is then left
    /// out of the serialized scenario.
    pub fn is_off(&self) -> bool {
        *self == Self::default()
    }

    /// Checks every field; `name` is the path prefix (normally `imu.errors`).
    pub fn validate(&self, name: &str) -> Result<(), ConfigError> {
        let small = [
            ("gyro_scale_sigma", self.gyro_scale_sigma),
            (
                "gyro_misalignment_sigma_rad",
                self.gyro_misalignment_sigma_rad,
            ),
            ("accel_scale_sigma", self.accel_scale_sigma),
            (
                "accel_misalignment_sigma_rad",
                self.accel_misalignment_sigma_rad,
            ),
            (
                "gyro_to_accel_rotation_sigma_rad",
                self.gyro_to_accel_rotation_sigma_rad,
            ),
        ];
        for (field, v) in small {
            let field = format!("{name}.{field}");
            check_non_negative(&field, v)?;
            if v > MAX_SMALL_SIGMA {
                return Err(ConfigError::new(
                    field,
                    format!("must be <= {MAX_SMALL_SIGMA} (small-error model), got {v}"),
                ));
            }
        }
        let plain = [
            ("gyro_g_sensitivity_sigma", self.gyro_g_sensitivity_sigma),
            ("turn_on_gyro_bias_sigma", self.turn_on_gyro_bias_sigma),
            ("turn_on_accel_bias_sigma", self.turn_on_accel_bias_sigma),
            ("gyro_range_rad_s", self.gyro_range_rad_s),
            ("accel_range_mps2", self.accel_range_mps2),
        ];
        for (field, v) in plain {
            check_non_negative(&format!("{name}.{field}"), v)?;
        }
        for (sensor, sigma, tau) in [
            (
                "gyro",
                self.gyro_bias_instability_sigma,
                self.gyro_bias_instability_tau_s,
            ),
            (
                "accel",
                self.accel_bias_instability_sigma,
                self.accel_bias_instability_tau_s,
            ),
        ] {
            check_non_negative(&format!("{name}.{sensor}_bias_instability_sigma"), sigma)?;
            let field = format!("{name}.{sensor}_bias_instability_tau_s");
            check_non_negative(&field, tau)?;
            if sigma > 0.0 && tau <= 0.0 {
                return Err(ConfigError::new(
                    field,
                    "must be > 0 when the bias instability sigma is",
                ));
            }
        }
        for (field, lsb, range) in [
            ("gyro_lsb_rad_s", self.gyro_lsb_rad_s, self.gyro_range_rad_s),
            ("accel_lsb_mps2", self.accel_lsb_mps2, self.accel_range_mps2),
        ] {
            let field = format!("{name}.{field}");
            check_non_negative(&field, lsb)?;
            if lsb > 0.0 && range > 0.0 && lsb >= range {
                return Err(ConfigError::new(
                    field,
                    format!("must be smaller than the range {range}, got {lsb}"),
                ));
            }
        }
        Ok(())
    }
}

/// The realized per-run IMU intrinsics (drawn from stream 2 of the IMU
/// seed): what a calibration of this simulated unit should find. Serde form:
/// nalgebra's (matrices column-major, quaternion `[x, y, z, w]`);
/// [`ImuIntrinsicsTruth::to_yaml`] writes matrices row-major.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImuIntrinsicsTruth {
    /// Gyro scale-factor errors `s_g` per axis [-].
    pub gyro_scale: Vector3<f64>,
    /// Gyro misalignment `(m_yx, m_zx, m_zy)` \[rad\].
    pub gyro_misalignment_rad: Vector3<f64>,
    /// Accelerometer scale-factor errors `s_a` per axis [-].
    pub accel_scale: Vector3<f64>,
    /// Accelerometer misalignment `(m_yx, m_zx, m_zy)` \[rad\].
    pub accel_misalignment_rad: Vector3<f64>,
    /// `T_g = (I + diag(s_g)) M_g` [-], acting on rates in the gyro frame.
    pub gyro_scale_misalignment: Matrix3<f64>,
    /// `T_a = (I + diag(s_a)) M_a` [-], acting on specific force in `I`.
    pub accel_scale_misalignment: Matrix3<f64>,
    /// `R_gyro_from_imu`: maps IMU (accelerometer) frame vectors to the gyro
    /// triad's frame.
    pub rot_gyro_from_imu: UnitQuaternion<f64>,
    /// Gyro g-sensitivity `T_s` [rad/s per m/s²]: gyro axes from specific
    /// force in `I`.
    pub gyro_g_sensitivity: Matrix3<f64>,
    /// Gyro turn-on bias [rad/s] (included in the truth bias).
    pub turn_on_gyro_bias: Vector3<f64>,
    /// Accelerometer turn-on bias [m/s²] (included in the truth bias).
    pub turn_on_accel_bias: Vector3<f64>,
}

/// `(I + diag(scale)) M(misalignment)`, the lower-triangular convention of
/// the module doc.
pub fn scale_misalignment(scale: &Vector3<f64>, misalignment_rad: &Vector3<f64>) -> Matrix3<f64> {
    let m = misalignment_rad;
    let unit_lower = Matrix3::new(1.0, 0.0, 0.0, m.x, 1.0, 0.0, m.y, m.z, 1.0);
    Matrix3::from_diagonal(&scale.add_scalar(1.0)) * unit_lower
}

impl ImuIntrinsicsTruth {
    /// Draws the per-run constants from stream 2 of `seed`, always the same
    /// 30 normals in this order: gyro scale, gyro misalignment, accel scale,
    /// accel misalignment, gyro-to-accel rotation vector, `T_s` (row-major),
    /// gyro turn-on bias, accel turn-on bias; each scaled by its σ.
    pub fn draw(cfg: &ImuErrorsConfig, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(INTRINSICS_STREAM);
        let mut v3 = |sigma: f64| {
            Vector3::from_fn(|_, _| {
                let z: f64 = StandardNormal.sample(&mut rng);
                sigma * z
            })
        };
        let gyro_scale = v3(cfg.gyro_scale_sigma);
        let gyro_misalignment_rad = v3(cfg.gyro_misalignment_sigma_rad);
        let accel_scale = v3(cfg.accel_scale_sigma);
        let accel_misalignment_rad = v3(cfg.accel_misalignment_sigma_rad);
        let rotation = v3(cfg.gyro_to_accel_rotation_sigma_rad);
        let rows = [
            v3(cfg.gyro_g_sensitivity_sigma),
            v3(cfg.gyro_g_sensitivity_sigma),
            v3(cfg.gyro_g_sensitivity_sigma),
        ];
        let turn_on_gyro_bias = v3(cfg.turn_on_gyro_bias_sigma);
        let turn_on_accel_bias = v3(cfg.turn_on_accel_bias_sigma);
        Self {
            gyro_scale,
            gyro_misalignment_rad,
            accel_scale,
            accel_misalignment_rad,
            gyro_scale_misalignment: scale_misalignment(&gyro_scale, &gyro_misalignment_rad),
            accel_scale_misalignment: scale_misalignment(&accel_scale, &accel_misalignment_rad),
            rot_gyro_from_imu: UnitQuaternion::from_scaled_axis(rotation),
            gyro_g_sensitivity: Matrix3::from_rows(&rows.map(|r| r.transpose())),
            turn_on_gyro_bias,
            turn_on_accel_bias,
        }
    }

    /// YAML (matrices row-major, `{:?}` floats, so values round-trip).
    pub fn to_yaml(&self) -> String {
        let v = |x: &Vector3<f64>| format!("[{:?}, {:?}, {:?}]", x.x, x.y, x.z);
        let m = |x: &Matrix3<f64>| {
            let d: Vec<String> = (0..9).map(|k| format!("{:?}", x[(k / 3, k % 3)])).collect();
            format!("\n  rows: 3\n  cols: 3\n  data: [{}]", d.join(", "))
        };
        let q = self.rot_gyro_from_imu.quaternion();
        format!(
            "# Realized IMU intrinsics of this run (sim crate, imu_errors.rs); matrices row-major.\n\
             # w_m = T_g R_gyro_from_imu w + T_s f + b_g + n_g;  a_m = T_a f + b_a + n_a\n\
             # T = (I + diag(scale)) [[1,0,0],[m_yx,1,0],[m_zx,m_zy,1]]\n\
             gyro_scale: {}\ngyro_misalignment_rad: {}  # [m_yx, m_zx, m_zy]\n\
             accel_scale: {}\naccel_misalignment_rad: {}  # [m_yx, m_zx, m_zy]\n\
             T_g:{}\nT_a:{}\nR_gyro_from_imu:{}\n\
             q_gyro_from_imu_xyzw: [{:?}, {:?}, {:?}, {:?}]\n\
             T_s:{}  # [rad/s per m/s^2]\n\
             turn_on_gyro_bias: {}  # [rad/s]\nturn_on_accel_bias: {}  # [m/s^2]\n",
            v(&self.gyro_scale),
            v(&self.gyro_misalignment_rad),
            v(&self.accel_scale),
            v(&self.accel_misalignment_rad),
            m(&self.gyro_scale_misalignment),
            m(&self.accel_scale_misalignment),
            m(&self.rot_gyro_from_imu.to_rotation_matrix().into_inner()),
            q.i,
            q.j,
            q.k,
            q.w,
            m(&self.gyro_g_sensitivity),
            v(&self.turn_on_gyro_bias),
            v(&self.turn_on_accel_bias),
        )
    }
}

/// Per-axis quantization then clipping (0 turns either off).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Digitizer {
    /// Quantization step [sensor unit]; 0 = none.
    pub lsb: f64,
    /// Range `±range` [sensor unit]; 0 = unlimited.
    pub range: f64,
}

impl Digitizer {
    /// `clip(quant(x))` per axis; `x` unchanged when both are off.
    pub fn apply(&self, x: Vector3<f64>) -> Vector3<f64> {
        let mut y = x;
        if self.lsb > 0.0 {
            y = y.map(|c| self.lsb * (c / self.lsb).round());
        }
        if self.range > 0.0 {
            y = y.map(|c| c.clamp(-self.range, self.range));
        }
        y
    }
}

/// The deterministic part of the error model, precomputed once per run.
/// Parts whose σ are all zero are `None` and skipped, so they leave the
/// inputs bit for bit.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuErrorModel {
    /// `T_g R_gyro_from_imu`, or `None` (identity).
    gyro_from_imu: Option<Matrix3<f64>>,
    /// `T_a`, or `None` (identity).
    accel_from_imu: Option<Matrix3<f64>>,
    /// `T_s`, or `None` (zero).
    g_sensitivity: Option<Matrix3<f64>>,
    /// Gyro quantization and range.
    pub gyro_digitizer: Digitizer,
    /// Accelerometer quantization and range.
    pub accel_digitizer: Digitizer,
}

impl ImuErrorModel {
    /// The model of `truth` with the parts `cfg` switches on.
    pub fn new(cfg: &ImuErrorsConfig, truth: &ImuIntrinsicsTruth) -> Self {
        let gyro_on = cfg.gyro_scale_sigma > 0.0
            || cfg.gyro_misalignment_sigma_rad > 0.0
            || cfg.gyro_to_accel_rotation_sigma_rad > 0.0;
        let accel_on = cfg.accel_scale_sigma > 0.0 || cfg.accel_misalignment_sigma_rad > 0.0;
        Self {
            gyro_from_imu: gyro_on.then(|| {
                truth.gyro_scale_misalignment * truth.rot_gyro_from_imu.to_rotation_matrix()
            }),
            accel_from_imu: accel_on.then_some(truth.accel_scale_misalignment),
            g_sensitivity: (cfg.gyro_g_sensitivity_sigma > 0.0).then_some(truth.gyro_g_sensitivity),
            gyro_digitizer: Digitizer {
                lsb: cfg.gyro_lsb_rad_s,
                range: cfg.gyro_range_rad_s,
            },
            accel_digitizer: Digitizer {
                lsb: cfg.accel_lsb_mps2,
                range: cfg.accel_range_mps2,
            },
        }
    }

    /// `ImuErrorModel::new(cfg, &ImuIntrinsicsTruth::draw(cfg, seed))`.
    pub fn from_seed(cfg: &ImuErrorsConfig, seed: u64) -> Self {
        Self::new(cfg, &ImuIntrinsicsTruth::draw(cfg, seed))
    }

    /// Gyro response before bias, noise and digitizing:
    /// `T_g R_gyro_from_imu w_imu + T_s f_imu` [rad/s].
    pub fn measure_gyro(&self, w_imu: &Vector3<f64>, f_imu: &Vector3<f64>) -> Vector3<f64> {
        let w = match &self.gyro_from_imu {
            Some(t) => t * w_imu,
            None => *w_imu,
        };
        match &self.g_sensitivity {
            Some(s) => w + s * f_imu,
            None => w,
        }
    }

    /// Accelerometer response before bias, noise and digitizing: `T_a f_imu`
    /// [m/s²].
    pub fn measure_accel(&self, f_imu: &Vector3<f64>) -> Vector3<f64> {
        match &self.accel_from_imu {
            Some(t) => t * f_imu,
            None => *f_imu,
        }
    }
}

/// One first-order Gauss-Markov process per axis of one sensor (module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaussMarkov {
    /// Stationary σ [sensor unit].
    pub sigma: f64,
    /// `φ = exp(-Δt/τ)`.
    pub phi: f64,
    /// Drive σ per step, `σ sqrt(1 - φ²)`.
    pub drive_sigma: f64,
}

impl GaussMarkov {
    /// The process of stationary `sigma`, correlation time `tau_s`, step `dt_s`.
    pub fn new(sigma: f64, tau_s: f64, dt_s: f64) -> Self {
        let phi = (-dt_s / tau_s).exp();
        Self {
            sigma,
            phi,
            drive_sigma: sigma * (-(-2.0 * dt_s / tau_s).exp_m1()).sqrt(),
        }
    }
}

/// The gyro and accelerometer Gauss-Markov bias instabilities of one run
/// (stream 3), stepped along the bias track.
#[derive(Debug, Clone)]
pub struct BiasInstability {
    rng: ChaCha8Rng,
    gyro: Option<GaussMarkov>,
    accel: Option<GaussMarkov>,
    x_gyro: Vector3<f64>,
    x_accel: Vector3<f64>,
}

impl BiasInstability {
    /// The processes at sample 0 (stationary draw), or `None` when both σ
    /// are zero.
    pub fn new(cfg: &ImuErrorsConfig, dt_s: f64, seed: u64) -> Option<Self> {
        let on = |s: f64, tau: f64| (s > 0.0).then(|| GaussMarkov::new(s, tau, dt_s));
        let gyro = on(
            cfg.gyro_bias_instability_sigma,
            cfg.gyro_bias_instability_tau_s,
        );
        let accel = on(
            cfg.accel_bias_instability_sigma,
            cfg.accel_bias_instability_tau_s,
        );
        if gyro.is_none() && accel.is_none() {
            return None;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(GAUSS_MARKOV_STREAM);
        let mut z = || Vector3::from_fn(|_, _| StandardNormal.sample(&mut rng));
        let (zg, za): (Vector3<f64>, Vector3<f64>) = (z(), z());
        Some(Self {
            x_gyro: zg * gyro.map_or(0.0, |p| p.sigma),
            x_accel: za * accel.map_or(0.0, |p| p.sigma),
            rng,
            gyro,
            accel,
        })
    }

    /// `(b_g + x_g, b_a + x_a)` at the current sample; a sensor whose σ is
    /// zero keeps its bias untouched.
    pub fn add_to(&self, b_g: Vector3<f64>, b_a: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        (
            if self.gyro.is_some() {
                b_g + self.x_gyro
            } else {
                b_g
            },
            if self.accel.is_some() {
                b_a + self.x_accel
            } else {
                b_a
            },
        )
    }

    /// Steps both processes by one sample (6 normals, gyro then accel).
    pub fn advance(&mut self) {
        for (p, x) in [
            (self.gyro, &mut self.x_gyro),
            (self.accel, &mut self.x_accel),
        ] {
            for k in 0..3 {
                let z: f64 = StandardNormal.sample(&mut self.rng);
                if let Some(p) = p {
                    x[k] = p.phi * x[k] + p.drive_sigma * z;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
