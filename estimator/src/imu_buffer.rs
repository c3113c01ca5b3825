//! The IMU samples buffered between images: checked on arrival (finite,
//! strictly increasing time, gaps counted), pruned once an image no longer
//! needs them, and bounded while the filter is not initialized.

use crate::error::InputError;
use crate::report::SkipCounts;
use crate::types::ImuMeasurement;

/// Samples kept while not initialized (bounded memory for a caller that
/// streams IMU before initializing).
const PRE_INIT_BUFFER: usize = 4096;

/// Time constant of the running spread of the measurements \[s\]
/// ([`ImuBuffer::motion_spread`]).
pub const MOTION_SPREAD_WINDOW_S: f64 = 1.0;

/// Buffered IMU samples in time order.
#[derive(Default)]
pub(crate) struct ImuBuffer {
    samples: Vec<ImuMeasurement>,
    last_ns: Option<i64>,
    spread: MotionSpread,
}

/// Exponentially weighted mean and variance of the gyro and accelerometer
/// measurements over about [`MOTION_SPREAD_WINDOW_S`]: how much the motion
/// varies, the scale of what the IMU would have shown during a gap.
#[derive(Clone, Copy, Default)]
struct MotionSpread {
    mean_gyro: nalgebra::Vector3<f64>,
    mean_accel: nalgebra::Vector3<f64>,
    var_gyro: f64,
    var_accel: f64,
    started: bool,
}

impl MotionSpread {
    fn push(&mut self, m: &ImuMeasurement, dt_s: f64) {
        if !self.started {
            self.mean_gyro = m.gyro;
            self.mean_accel = m.accel;
            self.started = true;
            return;
        }
        let a = (dt_s / MOTION_SPREAD_WINDOW_S).clamp(0.0, 1.0);
        let (dg, da) = (m.gyro - self.mean_gyro, m.accel - self.mean_accel);
        self.mean_gyro += dg * a;
        self.mean_accel += da * a;
        // Per-axis variance, averaged over the three axes.
        self.var_gyro = (1.0 - a) * (self.var_gyro + a * dg.norm_squared() / 3.0);
        self.var_accel = (1.0 - a) * (self.var_accel + a * da.norm_squared() / 3.0);
    }
}

impl ImuBuffer {
    /// The buffered samples, oldest first.
    pub fn samples(&self) -> &[ImuMeasurement] {
        &self.samples
    }

    /// Per-axis standard deviations `(gyro [rad/s], accel [m/s²])` of the
    /// accepted measurements over about the last [`MOTION_SPREAD_WINDOW_S`]
    /// (exponentially weighted).
    pub fn motion_spread(&self) -> (f64, f64) {
        (self.spread.var_gyro.sqrt(), self.spread.var_accel.sqrt())
    }

    /// Buffer `m`. NaN/inf and non-increasing timestamps are rejected and
    /// counted in `skipped` (a repeated stamp, a duplicate, also in
    /// `imu_repeated_stamp`), as are gaps longer than `max_gap_s` (those are
    /// kept). Before initialization only the newest [`PRE_INIT_BUFFER`]
    /// samples are kept.
    pub fn push(
        &mut self,
        m: &ImuMeasurement,
        max_gap_s: f64,
        initialized: bool,
        skipped: &mut SkipCounts,
    ) -> Result<(), InputError> {
        if !m.gyro.iter().chain(m.accel.iter()).all(|v| v.is_finite()) {
            skipped.imu_non_finite += 1;
            return Err(InputError::NonFinite { t_ns: m.t_ns });
        }
        if let Some(last) = self.last_ns {
            if m.t_ns <= last {
                skipped.imu_not_increasing += 1;
                if m.t_ns == last {
                    skipped.imu_repeated_stamp += 1;
                }
                return Err(InputError::NotIncreasing {
                    t_ns: m.t_ns,
                    last_ns: last,
                });
            }
            let dt_s = (m.t_ns - last) as f64 * 1e-9;
            if dt_s > max_gap_s {
                skipped.imu_gaps += 1;
            } else {
                // The jump across a gap is not a sample of the motion: the
                // spread stays that of the measurements before it.
                self.spread.push(m, dt_s);
            }
        } else {
            self.spread.push(m, 0.0);
        }
        self.last_ns = Some(m.t_ns);
        self.samples.push(*m);
        if !initialized && self.samples.len() > PRE_INIT_BUFFER {
            let drop = self.samples.len() - PRE_INIT_BUFFER;
            self.samples.drain(..drop);
        }
        Ok(())
    }

    /// Drop samples no longer needed to interpolate at `t_ns`.
    pub fn prune(&mut self, t_ns: i64) {
        let i = self.samples.partition_point(|m| m.t_ns <= t_ns);
        if i > 1 {
            self.samples.drain(..i - 1);
        }
    }
}
